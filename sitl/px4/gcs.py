"""The SITL's own UDP link in the PX4 profile: ground stations watch the true state and tune the
simulator's parameters as usual (sitl.server.UdpLink), but PX4 drives the vehicle, so
HIL_ACTUATOR_CONTROLS over UDP is refused with a STATUSTEXT."""
from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink2

from sitl.server import UdpLink


class ObserverLink(UdpLink):
    def on_message(self, msg, peer, now_s: float) -> None:
        if msg.id == mavlink2.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS:
            self.core.drops["udp_controls_px4_drives"] += 1
            self.send(peer.addr, [self.core.statustext("rejected: PX4 drives this vehicle", kind="rejected")])
            return
        super().on_message(msg, peer, now_s)
