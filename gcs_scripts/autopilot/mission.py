"""Mission items and the MAVLink mission protocol (upload, download, clear), client side.

Upload: MISSION_COUNT, then the autopilot asks each item (MISSION_REQUEST_INT, or the older
MISSION_REQUEST) and we answer with MISSION_ITEM_INT, until its MISSION_ACK. Download:
MISSION_REQUEST_LIST -> MISSION_COUNT, then MISSION_REQUEST_INT per item -> MISSION_ITEM_INT, and
our MISSION_ACK. When the awaited answer does not come within the protocol's timeout, the last
message is sent again, up to `retries` times (the protocol's retransmission); a repeated request
is answered again. A MISSION_ACK other than ACCEPTED raises link.Refused with its result.

Global frames carry latitude/longitude in degrees (1e7 on the wire) and altitude in m; local
frames (MAV_FRAME_LOCAL_NED) carry x, y in m (1e4 on the wire, as the protocol specifies).
"""
from __future__ import annotations

from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from .link import Autopilot, NoAnswer, Refused

GLOBAL_FRAMES = {mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_FRAME_GLOBAL_INT,
                 mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT,
                 mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT}
MISSION = mavlink.MAV_MISSION_TYPE_MISSION


@dataclass(frozen=True)
class Item:
    """One mission item: a MAV_CMD, its MAV_FRAME, param1..4 and x, y, z (lat/lon deg and alt m in a
    global frame; m in a local one)."""

    command: int
    frame: int = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT
    params: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    autocontinue: bool = True

    def wire_xy(self) -> tuple[int, int]:
        """x, y as MISSION_ITEM_INT carries them."""
        scale = 1e7 if self.frame in GLOBAL_FRAMES else 1e4
        return round(self.x * scale), round(self.y * scale)

    @classmethod
    def from_message(cls, m) -> "Item":
        """From a MISSION_ITEM_INT."""
        scale = 1e7 if m.frame in GLOBAL_FRAMES else 1e4
        return cls(m.command, m.frame, (m.param1, m.param2, m.param3, m.param4), m.x / scale, m.y / scale, m.z,
                   bool(m.autocontinue))

    def close_to(self, other: "Item", tol: float = 1e-6) -> bool:
        """The same item up to the wire's rounding (1e-7 deg, 1e-4 m, float32)."""
        same = self.command == other.command and self.frame == other.frame and self.autocontinue == other.autocontinue
        values = zip((*self.params, self.x, self.y, self.z), (*other.params, other.x, other.y, other.z))
        return same and all(abs(a - b) <= tol * max(1.0, abs(a)) for a, b in values)


def _item_message(ap: Autopilot, seq: int, item: Item):
    x, y = item.wire_xy()
    return ap.conn.mav.mission_item_int_encode(ap.system, ap.component, seq, item.frame, item.command, 0,
                                               int(item.autocontinue), *item.params, x, y, item.z, MISSION)


def _mission_type(m) -> int:
    return getattr(m, "mission_type", MISSION)


def upload(ap: Autopilot, items: list[Item], progress=None) -> None:
    """Write `items` (seq 0..N-1) to the autopilot. progress(sent, total) after each item."""
    count = ap.conn.mav.mission_count_encode(ap.system, ap.component, len(items), MISSION)
    last, tries, sent = count, 0, set()
    while True:
        ap.conn.mav.send(last)
        try:
            m = ap.wait(lambda m: m.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK")
                        and _mission_type(m) == MISSION, ap.timeout_s, "MISSION_REQUEST_INT or MISSION_ACK")
        except NoAnswer:
            tries += 1
            if tries >= ap.retries:
                raise NoAnswer(f"mission upload: no answer after {tries} tries "
                               f"({len(sent)} of {len(items)} items asked)") from None
            continue
        tries = 0
        if m.get_type() == "MISSION_ACK":
            if m.type != mavlink.MAV_MISSION_ACCEPTED:
                raise Refused(f"mission upload refused: {_ack_name(m.type)}{ap.last_words()}")
            if len(sent) < len(items):
                raise Refused(f"mission upload: the autopilot accepted after {len(sent)} of {len(items)} items")
            return
        if not 0 <= m.seq < len(items):
            raise Refused(f"mission upload: the autopilot asked for item {m.seq} of {len(items)}")
        last = _item_message(ap, m.seq, items[m.seq])
        sent.add(m.seq)
        if progress:
            progress(len(sent), len(items))


def download(ap: Autopilot) -> list[Item]:
    """Read the autopilot's mission (for ArduPilot, seq 0 is home)."""
    n = _exchange(ap, ap.conn.mav.mission_request_list_encode(ap.system, ap.component, MISSION),
                  lambda m: m.get_type() == "MISSION_COUNT" and _mission_type(m) == MISSION, "MISSION_COUNT").count
    items = []
    for seq in range(n):
        m = _exchange(ap, ap.conn.mav.mission_request_int_encode(ap.system, ap.component, seq, MISSION),
                      lambda m, seq=seq: m.get_type() == "MISSION_ITEM_INT" and m.seq == seq
                      and _mission_type(m) == MISSION, f"MISSION_ITEM_INT {seq}")
        items.append(Item.from_message(m))
    ap.conn.mav.mission_ack_send(ap.system, ap.component, mavlink.MAV_MISSION_ACCEPTED, MISSION)
    return items


def clear(ap: Autopilot) -> None:
    """MISSION_CLEAR_ALL, until its MISSION_ACK."""
    _acked(ap, ap.conn.mav.mission_clear_all_encode(ap.system, ap.component, MISSION), "mission clear")


def _exchange(ap: Autopilot, msg, match, what: str):
    """Send msg until an answer matching `match` comes (retries), a MISSION_ACK refusal raising."""
    for _ in range(ap.retries):
        ap.conn.mav.send(msg)
        try:
            m = ap.wait(lambda m: match(m) or (m.get_type() == "MISSION_ACK" and _mission_type(m) == MISSION),
                        ap.timeout_s, what)
        except NoAnswer:
            continue
        if not match(m):
            raise Refused(f"{what}: refused with {_ack_name(m.type)}{ap.last_words()}")
        return m
    raise NoAnswer(f"no {what} from {ap.address} after {ap.retries} tries{ap.last_words()}")


def _acked(ap: Autopilot, msg, what: str) -> None:
    _exchange(ap, msg, lambda m: m.get_type() == "MISSION_ACK" and _mission_type(m) == MISSION
              and m.type == mavlink.MAV_MISSION_ACCEPTED, f"MISSION_ACK for {what}")


def _ack_name(result: int) -> str:
    entry = mavlink.enums["MAV_MISSION_RESULT"].get(result)
    return entry.name if entry else f"MAV_MISSION_RESULT {result}"
