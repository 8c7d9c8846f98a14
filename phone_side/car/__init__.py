"""The car runtime: camera, policy inference, instruction cache, control loop, actuators,
advisor link, watchdog and recorder. It imports `shared` and itself, never the lab or the
server, so a car installs it alone (`pip install -e '.[car]'`)."""
