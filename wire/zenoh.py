"""The Zenoh side of the contract (docs/zenoh.md): where a SITL's samples meet their readers, under
which keys, and the schema version of their JSON.

Keys are `<prefix>/<vehicle id>/<topic>` (`key`); the SITL publishes TOPICS (the FRAME_TOPICS with
each frame, `events` and `params` when they happen), a scenario of gcs_scripts publishes
REFERENCE_TOPIC beside them. Every sample is a JSON object that starts with "schema_version"
(SCHEMA_VERSION) and "vehicle_id". On one machine, SITL instance N listens on
`local_endpoint(N)`. Only names and numbers live here: opening a session is each side's business.
"""
from __future__ import annotations

DEFAULT_PREFIX = "quadsitl"
"""The keys' prefix unless --zenoh-prefix says otherwise."""
SCHEMA_VERSION = 1
FRAME_TOPICS = ("state", "motors", "wind")
"""Published with each frame (while someone subscribes)."""
TOPICS = (*FRAME_TOPICS, "events", "params")
"""What the SITL publishes."""
REFERENCE_TOPIC = "reference"
"""A scenario's reference path (gcs_scripts --zenoh)."""
LOCAL_PORT = 7447


VIEW_ENDPOINT = "tcp/127.0.0.1:7440"
"""Where a running `python -m sitl.view` listens; a SITL with no Zenoh session option, and a
scenario's own SITL, connect there too, so that the view sees a flight from its first frame."""


def local_endpoint(instance: int = 0) -> str:
    """The loopback endpoint of SITL instance N: tcp/127.0.0.1:7447+N."""
    return f"tcp/127.0.0.1:{LOCAL_PORT + instance}"


def key(prefix: str, vehicle_id: str, topic: str) -> str:
    """The key of one vehicle's topic: <prefix>/<vehicle id>/<topic>."""
    return f"{prefix}/{vehicle_id}/{topic}"
