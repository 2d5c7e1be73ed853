"""Checking the samples the view receives: schema version 1 of docs/zenoh.md section 2, and the
reference of section 8. A sample that fails is refused with a one-line reason (Malformed); the
view counts it and shows nothing of it."""
from __future__ import annotations

import math

import orjson

from wire.zenoh import FRAME_TOPICS, REFERENCE_TOPIC, SCHEMA_VERSION

MAX_SAMPLE_BYTES = 4096
"""A state, motors or wind sample is a few hundred bytes; a longer one is refused."""
MAX_REFERENCE_BYTES = 1 << 20
"""A reference path (about 40 bytes a point) of at most this many bytes."""
MAX_ID_CHARS = 64
"""A vehicle id of at most this many characters."""
MAX_ROTORS = 16
"""Entries of rotor_radps and volts_v at most."""
TOPICS = (*FRAME_TOPICS, REFERENCE_TOPIC)
"""The keys the view subscribes to (events and params it does not show)."""
_VECTORS = {  # topic: {field: length, or None for any length >= 1}
    "state": {"pos_enu_m": 3, "vel_enu_mps": 3, "quat_wxyz_enu_flu": 4, "euler_rad_enu": 3},
    "motors": {"rotor_radps": None, "volts_v": None},
    "wind": {"force_enu_n": 3},
}


class Malformed(ValueError):
    """A sample the view cannot show; the message says why."""


def parse(key: str, payload: bytes) -> tuple[str, str, dict]:
    """(vehicle id, topic, sample) of a sample on `<prefix>/<id>/<topic>`, checked."""
    *_, vehicle_id, topic = key.split("/")
    if len(vehicle_id) > MAX_ID_CHARS:
        raise Malformed(f"vehicle id longer than {MAX_ID_CHARS} characters")
    limit = MAX_REFERENCE_BYTES if topic == "reference" else MAX_SAMPLE_BYTES
    if len(payload) > limit:
        raise Malformed(f"{topic} sample of {len(payload)} bytes, more than {limit}")
    try:
        data = orjson.loads(payload)
    except orjson.JSONDecodeError:
        raise Malformed("not JSON") from None
    if not isinstance(data, dict):
        raise Malformed("not a JSON object")
    if data.get("schema_version") != SCHEMA_VERSION:
        raise Malformed(f"schema_version {data.get('schema_version')!r}, not {SCHEMA_VERSION}")
    if data.get("vehicle_id") != vehicle_id:
        raise Malformed(f"vehicle_id {data.get('vehicle_id')!r} on the key of vehicle {vehicle_id!r}")
    if topic == "reference":
        _check_reference(data)
    else:
        if not isinstance(data.get("t_us"), int) or isinstance(data["t_us"], bool):
            raise Malformed("t_us missing or not an integer")
        for name, length in _VECTORS[topic].items():
            _check_vector(data, name, length)
        if topic == "state":
            _check_number(data, "t_s")
    return vehicle_id, topic, data


def _check_reference(data: dict) -> None:
    points, times = data.get("points_enu_m"), data.get("t_s")
    if not isinstance(points, list) or not points or not isinstance(times, list) or len(times) != len(points):
        raise Malformed("points_enu_m and t_s must be lists of the same length >= 1")
    for point in points:
        if not (isinstance(point, list) and len(point) == 3 and all(_finite(v) for v in point)):
            raise Malformed("a point of points_enu_m is not 3 finite numbers")
    if not all(_finite(t) for t in times):
        raise Malformed("t_s holds something else than finite numbers")


def _check_vector(data: dict, name: str, length: int | None) -> None:
    value = data.get(name)
    if not (isinstance(value, list) and value and (len(value) <= MAX_ROTORS if length is None else len(value) == length)
            and all(_finite(v) for v in value)):
        raise Malformed(f"{name} missing or not {length or 'some'} finite numbers")


def _check_number(data: dict, name: str) -> None:
    if not _finite(data.get(name)):
        raise Malformed(f"{name} missing or not a finite number")


def _finite(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
