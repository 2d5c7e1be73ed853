"""Barometer: static pressure (hPa) and temperature (degC) of the International Standard
Atmosphere at the vehicle's altitude above mean sea level (troposphere, below 11 km).

p = p0 (T / T0)^(g0 / (R L)), T = T0 - L h, with p0 = 1013.25 hPa, T0 = 288.15 K,
L = 0.0065 K/m, g0 = 9.80665 m/s^2, R = 287.05287 J/(kg K) (ISO 2533). PX4 turns pressure back
into altitude with the same formula. The default noise, 0.01 hPa per 250 Hz sample (about 0.08 m
of altitude at 500 m), is what PX4's preflight checks were seen to accept (docs/px4.md, section
6); the temperature carries no noise.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .noise import density_for_std, measure

P0_HPA = 1013.25
T0_K = 288.15
LAPSE_K_PER_M = 0.0065
G0_MPS2 = 9.80665
R_AIR_J_PER_KGK = 287.05287
_EXPONENT = G0_MPS2 / (R_AIR_J_PER_KGK * LAPSE_K_PER_M)  # 5.25588
KELVIN_AT_0_DEGC = 273.15


TROPOSPHERE_M = (-2000.0, 11000.0)
"""Altitudes are clamped to the range of the formula (a runaway vehicle reads its edge)."""


def isa_temperature_k(alt_amsl_m: float) -> float:
    lo, hi = TROPOSPHERE_M
    return T0_K - LAPSE_K_PER_M * min(hi, max(lo, alt_amsl_m))


def isa_pressure_hpa(alt_amsl_m: float) -> float:
    return P0_HPA * (isa_temperature_k(alt_amsl_m) / T0_K) ** _EXPONENT


def isa_altitude_m(pressure_hpa: float) -> float:
    """The inverse of isa_pressure_hpa: altitude above mean sea level, m (pressures below 1 hPa
    read as 1 hPa)."""
    return T0_K / LAPSE_K_PER_M * (1.0 - (max(pressure_hpa, 1.0) / P0_HPA) ** (1.0 / _EXPONENT))


@dataclass(frozen=True)
class BaroParams:
    noise_density_hpa_rthz: float = density_for_std(0.01, 0.004)
    """White noise density of the pressure, hPa/sqrt(Hz) (0.000632: 0.01 hPa per sample at 250 Hz)."""
    bias_hpa: float = 0.0


@dataclass(frozen=True)
class BaroReading:
    pressure_hpa: float
    pressure_alt_m: float
    """ISA altitude of the measured pressure, m above mean sea level."""
    temperature_degc: float


class Barometer:
    def __init__(self, params: BaroParams, rng: np.random.Generator):
        self.params = params
        self._rng = rng

    def sample(self, alt_amsl_m: float, dt_s: float, noise_scale: float = 1.0, faulted=None) -> BaroReading:
        """One reading at the true altitude above mean sea level (m), the white noise times
        noise_scale; `faulted((pressure_hpa,)) -> (pressure_hpa,) or None` (sitl.sensors.faults)
        applied to the pressure before the altitude is computed from it (None: no reading, None)."""
        p = self.params
        pressure = measure(self._rng, (isa_pressure_hpa(alt_amsl_m),), (p.bias_hpa,),
                           p.noise_density_hpa_rthz * noise_scale, dt_s)
        if faulted is not None:
            pressure = faulted(pressure)
            if pressure is None:
                return None
        (pressure_hpa,) = pressure
        return BaroReading(pressure_hpa, isa_altitude_m(pressure_hpa),
                           isa_temperature_k(alt_amsl_m) - KELVIN_AT_0_DEGC)
