"""The SITL's own UDP link beside an autopilot that drives the vehicle (PX4, ArduPilot): ground
stations watch the true state and tune the simulator's parameters as usual (sitl.server.UdpLink),
but the autopilot owns the controls and the clock: HIL_ACTUATOR_CONTROLS over UDP is refused with
a STATUSTEXT, and so is the reset command MAV_CMD_USER_1 (COMMAND_ACK DENIED; time cannot go back
under a running autopilot: restarting the autopilot resets the vehicle)."""
from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink2

from wire.commands import MAV_CMD_RESET
from sitl.server import UdpLink


class ObserverLink(UdpLink):
    def __init__(self, *args, driver: str, **kwargs):
        """driver: the autopilot's name in the refusals ("PX4", "ArduPilot")."""
        super().__init__(*args, **kwargs)
        self.driver = driver
        self._drop_key = f"udp_controls_{driver.lower()}_drives"

    def on_message(self, msg, peer, now_s: float) -> None:
        core = self.core
        mid = msg.get_msgId()
        if mid == mavlink2.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS:
            core.drops[self._drop_key] += 1
            self.send(peer.addr, [core.statustext(f"rejected: {self.driver} drives this vehicle", kind="rejected")])
        elif mid == mavlink2.MAVLINK_MSG_ID_COMMAND_LONG and msg.command == MAV_CMD_RESET:
            self.send(peer.addr, [mavlink2.MAVLink_command_ack_message(MAV_CMD_RESET, mavlink2.MAV_RESULT_DENIED),
                                  core.statustext(f"rejected: restart {self.driver} to reset", kind="rejected")])
        else:
            super().on_message(msg, peer, now_s)
