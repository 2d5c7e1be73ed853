"""The lock-step quadrotor SITL over MAVLink 2 / UDP (README.md); `python -m sitl`."""
