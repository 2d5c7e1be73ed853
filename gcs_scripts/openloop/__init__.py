"""The paper's open-loop experiments: the natural responses from hover and the reference flights
flown with the flatness feedforward (docs/scenarios.md).

- `schedule`: a `Schedule` of open-loop controls, flown offline or through a SITL;
- `scenarios`: the paper's scenarios as schedules, and the verdicts of the natural responses;
- `flatness`: the flat state (attitude, rates, rotor speeds) along a reference;
- `feedforward`: the voltages that fly a reference exactly on the model.
"""
