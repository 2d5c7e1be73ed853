"""The Zenoh side of the view: subscribers to every vehicle's state, motors, wind and reference
under a prefix, and the queries of a late joiner (the state of vehicles standing still, the
references published before the view started), all feeding a Fleet. Zenoh calls the subscribers
on its own threads; nothing here waits for the browser."""
from __future__ import annotations

import threading

import zenoh

from .fleet import Fleet
from .samples import TOPICS

QUERY_TIMEOUT_S = 2.0
REFERENCE_POLL_S = 2.0
"""While a vehicle has no reference, `<prefix>/*/reference` is queried this often (wall s): a
scenario started after the view, whose one put this view missed while it joined, is found so."""


def attach(session: zenoh.Session, prefix: str, fleet: Fleet, stop: threading.Event) -> None:
    """Subscribe fleet to `<prefix>/*/<topic>` and start the queries' thread (it ends with stop)."""
    for topic in TOPICS:
        session.declare_subscriber(f"{prefix}/*/{topic}", lambda sample: _receive(fleet, sample))
    threading.Thread(target=_queries, args=(session, prefix, fleet, stop), name="view-queries", daemon=True).start()


def _receive(fleet: Fleet, sample: zenoh.Sample) -> None:
    fleet.receive(str(sample.key_expr), sample.payload.to_bytes())


def _queries(session: zenoh.Session, prefix: str, fleet: Fleet, stop: threading.Event) -> None:
    _query(session, f"{prefix}/*/state", fleet)
    _query(session, f"{prefix}/*/reference", fleet)
    while not stop.wait(REFERENCE_POLL_S):
        if fleet.missing_references():
            _query(session, f"{prefix}/*/reference", fleet)


def _query(session: zenoh.Session, key: str, fleet: Fleet) -> None:
    try:
        for reply in session.get(key, timeout=QUERY_TIMEOUT_S):
            if reply.ok is not None:
                _receive(fleet, reply.ok)
    except zenoh.ZError:  # the session is closing
        pass
