"""Closed-loop evaluation in simulation time, through a real advisor process over zenoh."""
