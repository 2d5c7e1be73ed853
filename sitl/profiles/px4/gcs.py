"""The SITL's own UDP link in the PX4 profile: ground stations watch the true state and tune the
simulator's parameters as usual (sitl.server.UdpLink), but PX4 drives the vehicle and owns its
clock: HIL_ACTUATOR_CONTROLS over UDP is refused with a STATUSTEXT, and so is the reset command
MAV_CMD_USER_1 (COMMAND_ACK DENIED; time cannot go back under a running PX4: restart PX4, which
resets the vehicle)."""
from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink2

from sitl.core import MAV_CMD_USER_1
from sitl.server import UdpLink


class ObserverLink(UdpLink):
    def on_message(self, msg, peer, now_s: float) -> None:
        core = self.core
        if msg.id == mavlink2.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS:
            core.drops["udp_controls_px4_drives"] += 1
            self.send(peer.addr, [core.statustext("rejected: PX4 drives this vehicle", kind="rejected")])
        elif msg.id == mavlink2.MAVLINK_MSG_ID_COMMAND_LONG and msg.command == MAV_CMD_USER_1:
            self.send(peer.addr, [mavlink2.MAVLink_command_ack_message(MAV_CMD_USER_1, mavlink2.MAV_RESULT_DENIED),
                                  core.statustext("rejected: restart PX4 to reset", kind="rejected")])
        else:
            super().on_message(msg, peer, now_s)
