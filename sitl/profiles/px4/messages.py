"""The messages the PX4 profile sends to PX4: HIL_SENSOR, HIL_GPS and HIL_STATE_QUATERNION.

Units are those PX4's simulator_mavlink reads: HIL_SENSOR m/s^2 (specific force), rad/s, gauss,
all FRD, pressure hPa, temperature degC; HIL_GPS degE7, mm above mean sea level, cm, cm/s, cdeg,
time_usec UTC (PX4 copies it into time_utc_usec); HIL_STATE_QUATERNION as the SITL's bundle
builds it, except its accelerations in mm/s^2, since PX4 divides them by 1000 and reads m/s^2.
"""
from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mavlink2

from sitl import bundle
from sitl.bundle import I16, I32, U16, saturate
from sitl.sensors import GpsReading, ImuReading

ACCEL_BITS = 0b111
GYRO_BITS = 0b111 << 3
MAG_BITS = 0b111 << 6
BARO_BITS = (1 << 9) | (1 << 11) | (1 << 12)
"""abs_pressure, pressure_alt and temperature: PX4 takes a baro sample only with all three."""
FIELDS_UPDATED = ACCEL_BITS | GYRO_BITS | MAG_BITS | BARO_BITS  # 7167
COG_UNKNOWN = 65535


def hil_sensor(r: ImuReading, time_usec: int):
    """HIL_SENSOR id 0 (PX4's clock) with accelerometer, gyroscope, magnetometer and barometer; a
    sensor without a reading (a fault's) is left out of fields_updated, its fields zero."""
    b = r.baro
    updated = FIELDS_UPDATED
    vectors = []
    for reading, bits in ((r.accel_mps2_frd, ACCEL_BITS), (r.gyro_radps_frd, GYRO_BITS), (r.mag_ga_frd, MAG_BITS)):
        if reading is None:
            updated &= ~bits
        vectors += reading or (0.0, 0.0, 0.0)
    if b is None:
        updated &= ~BARO_BITS
        baro = (0.0, 0.0, 0.0, 0.0)
    else:
        baro = (b.pressure_hpa, 0.0, b.pressure_alt_m, b.temperature_degc)
    return mavlink2.MAVLink_hil_sensor_message(time_usec, *vectors, *baro, updated, 0)


def hil_gps(g: GpsReading):
    vn, ve, vd = g.vel_mps_ned
    speed_cms = g.ground_speed_mps * 100.0
    cog = saturate(g.course_deg * 100.0, U16) % 36000 if math.isfinite(speed_cms) else COG_UNKNOWN
    return mavlink2.MAVLink_hil_gps_message(
        g.time_utc_us, g.fix_type,
        saturate(g.lat_deg * 1e7, I32), saturate(g.lon_deg * 1e7, I32), saturate(g.alt_amsl_m * 1000.0, I32),
        saturate(g.eph_m * 100.0, U16), saturate(g.epv_m * 100.0, U16),
        saturate(speed_cms, U16), saturate(vn * 100.0, I16), saturate(ve * 100.0, I16), saturate(vd * 100.0, I16),
        cog, g.satellites, 0, 0)


def hil_state_quaternion(state: bundle.VehicleState):
    """The bundle's HIL_STATE_QUATERNION of t_k with xacc..zacc in mm/s^2 (PX4's reading)."""
    msg = bundle.state_bundle(state)[-1]
    msg.xacc, msg.yacc, msg.zacc = (saturate(a * 1000.0, I16) for a in state.accel_frd_mps2)
    return msg
