"""The wire contract that the SITL (`sitl/`) and its clients (`gcs_scripts/`) share.

- `wire.params`: the MAVLink parameter table (names, units, ranges, when a change acts), how a
  float32 PARAM_SET value is read, and the `--param NAME=VALUE` text of the command line;
- `wire.controls`: HIL_ACTUATOR_CONTROLS' normalised float32 controls <-> motor voltages.

One definition, imported by both sides, holding no I/O; it stands on `vehicle/` (the parameters
it names), and `vehicle/` knows nothing of MAVLink.
"""
