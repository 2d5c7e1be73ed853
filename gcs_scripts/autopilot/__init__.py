"""A ground-station client of a real autopilot (PX4, ArduPilot) over pymavlink, on the wire only.

- `link`: the connection, HEARTBEAT and identification, commands with COMMAND_ACK, arm, modes,
  take-off, land, the landed state;
- `modes`: each autopilot's custom_mode numbers;
- `mission`: the MAVLink mission protocol (upload, download, clear) and the items;
- `plan_files`: QGroundControl `.plan` (JSON) and `QGC WPL 110` files;
- `paths`: the paper's line and circle as missions and as offboard setpoints;
- `truth`: the SITL's true state beside the flight, and the tracking errors;
- `commands`: `python -m gcs_scripts mission|offboard`.
"""
