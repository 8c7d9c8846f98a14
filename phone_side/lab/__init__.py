"""The lab: simulator, data collection, training and export, closed-loop evaluation and dataset
tools. It uses the car runtime as a library and starts the advisor as a process."""
