"""ArduPilot's motor outputs -> our rotors' controls (docs/ardupilot.md section 3).

ArduPilot's motor N is SERVO N, pwm[N - 1]. With FRAME_CLASS 1 (quad):
- X (FRAME_TYPE 1): M1 front-right CCW, M2 back-left CCW, M3 front-left CW, M4 back-right CW:
  our X frame's rotors 0..3 in the same order (vehicle/mixer.py);
- plus: ArduPilot's PLUS (FRAME_TYPE 0) spins front and back clockwise, our plus frame
  counter-clockwise, so the profile uses PLUSREV (FRAME_TYPE 6): M1 right CW, M2 left CW,
  M3 front CCW, M4 back CCW, i.e. our rotors 0 (front), 1 (right), 2 (rear), 3 (left) are driven
  by M3, M1, M4, M2.
A PWM value maps to the control c = (pwm - PWM_MIN) / (PWM_MAX - PWM_MIN), clamped to [0, 1]
(a disarmed ArduPilot sends PWM_MIN: c = 0), then to the voltage Vmin + c (Vmax - Vmin).
"""
from __future__ import annotations

PWM_MIN_US = 1000
PWM_MAX_US = 2000
FRAME_TYPE = {"x": 1, "plus": 6}
PWM_INDEX = {"x": (0, 1, 2, 3), "plus": (2, 0, 3, 1)}
"""PWM_INDEX[frame][i]: the pwm[] entry (ArduPilot's motor number - 1) that drives our rotor i."""
_SPAN_US = float(PWM_MAX_US - PWM_MIN_US)


def controls_from_pwm(pwm_us, index: tuple[int, int, int, int]) -> tuple[float, float, float, float]:
    """Our rotors' controls in [0, 1] from ArduPilot's pwm[] (us), through PWM_INDEX[frame]."""
    a, b, c, d = [0.0 if p <= PWM_MIN_US else 1.0 if p >= PWM_MAX_US else (p - PWM_MIN_US) / _SPAN_US
                  for p in map(pwm_us.__getitem__, index)]
    return a, b, c, d
