"""The wire contract that the SITL (`sitl/`) and its clients (`gcs_scripts/`) share.

- `wire.params`: the MAVLink parameter table (names, units, ranges, when a change acts), how a
  float32 PARAM_SET value is read, and the `--param NAME=VALUE` text of the command line;
- `wire.controls`: HIL_ACTUATOR_CONTROLS' normalised float32 controls <-> motor voltages;
- `wire.bundle`: the lock-step state bundle's messages, layout and time rule, and its decoding;
- `wire.commands`: the SITL's own COMMAND_LONG commands (reset, drop report);
- `wire.zenoh`: the Zenoh keys, topics, schema version and local endpoints;
- `wire.tlog`: the telemetry log's record format;
- `wire.faults`: the fault timeline's grammar (`--fault`, TOML fault files, docs/faults.md);
- `wire.ros2_messages`, `wire.ros2_graph`: the ROS 2 messages of a vehicle's state and how
  rmw_zenoh and zenoh-bridge-ros2dds name them on Zenoh (docs/ros2.md);
- `wire.mcap_writer`: MCAP files of those messages, written into a stream the caller opens.

One definition, imported by both sides, holding no I/O; it stands on `vehicle/` (the
parameters it names), and `vehicle/` knows nothing of MAVLink.
"""
