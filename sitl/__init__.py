"""The lock-step quadrotor SITL over MAVLink 2 / UDP (docs/sitl.md); `python -m sitl`."""
