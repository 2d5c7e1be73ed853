"""System identification from a recorded flight (docs/identification.md): the excitation flight
(`excitation`, `flight`), the decoding of the lock-step bundles of a tlog (`log`), the one-frame
model the SITL integrates (`dynamics`), the fits (`fit`), the report and the parameter file
(`report`) and the command line (`cli`). On the wire only: nothing here imports sitl/."""
