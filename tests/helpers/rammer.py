"""An intruder from the outside world that flies into the controlled vehicle.

No method keeps a drone safe from an intruder that outflies every bound the sets assume;
what a ground station owes then is the truth. :class:`Rammer` is such an intruder, as a
MAVLink peer on a real UDP socket on 127.0.0.1: it subscribes to the controlled simulator's
telemetry (a GCS HEARTBEAT to its port, as any ground station would) and reports itself at
the controlled vehicle's position plus ``offset_ned_m``, in the same frame (it copies the
vehicle's GPS_GLOBAL_ORIGIN), with the same velocity, so its track is smooth and passes the
reachability gate. It acknowledges every command, as an autopilot would.
"""

from __future__ import annotations

import time

from pymavlink.dialects.v20 import common as mavlink2

from bench.stack import LOCALHOST
from tests.helpers.fake_autopilot import LoopbackPeer


class Rammer(LoopbackPeer):
    """Intruder ``sysid`` glued to the vehicle that streams to ``vehicle_port``.

    Parameters
    ----------
    gcs_port : int
        The GCS's UDP port on 127.0.0.1: where the intruder's telemetry goes.
    vehicle_port : int
        The controlled simulator's UDP port: where its telemetry is asked for.
    offset_ned_m : tuple of float
        Where the intruder reports itself relative to the controlled vehicle, m.
    """

    def __init__(
        self,
        gcs_port: int,
        vehicle_port: int,
        *,
        sysid: int = 2,
        offset_ned_m: tuple[float, float, float] = (0.3, 0.0, 0.0),
    ) -> None:
        super().__init__((LOCALHOST, gcs_port), sysid, "rammer")
        self.vehicle = (LOCALHOST, vehicle_port)
        self.offset = offset_ned_m
        self.as_gcs = mavlink2.MAVLink(None, srcSystem=200, srcComponent=190)
        self.parser = mavlink2.MAVLink(None)
        self.reports = 0

    def _send(self, msg: mavlink2.MAVLink_message, to: tuple[str, int] | None = None) -> None:
        mav = self.as_gcs if to == self.vehicle else self.mav
        self.sock.sendto(msg.pack(mav), to or self.gcs)

    def run(self) -> None:
        t0 = time.monotonic()
        next_hb = 0.0
        while not self.stop.is_set():
            now = time.monotonic() - t0
            if now >= next_hb:
                gcs_hb = mavlink2.MAVLink_heartbeat_message(
                    mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3
                )
                self._send(gcs_hb, self.vehicle)  # subscribe to the vehicle's telemetry
                hb = mavlink2.MAVLink_heartbeat_message(
                    mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_PX4, 0x81, 0, 4, 3
                )
                self._send(hb)
                next_hb = now + 1.0
            try:
                data, sender = self.sock.recvfrom(65536)
            except TimeoutError:
                continue
            for msg in self.parser.parse_buffer(data) or ():
                self._on(msg, sender, int(now * 1e3))

    def _on(self, msg: mavlink2.MAVLink_message, sender: tuple[str, int], boot_ms: int) -> None:
        kind = msg.get_type()
        if sender == self.vehicle and msg.get_srcSystem() == 1:
            if kind == "LOCAL_POSITION_NED":
                dn, de, dd = self.offset
                self._send(
                    mavlink2.MAVLink_local_position_ned_message(
                        boot_ms, msg.x + dn, msg.y + de, msg.z + dd, msg.vx, msg.vy, msg.vz
                    )
                )
                self.reports += 1
            elif kind == "GPS_GLOBAL_ORIGIN":  # the same frame as the vehicle's
                self._send(
                    mavlink2.MAVLink_gps_global_origin_message(
                        msg.latitude, msg.longitude, msg.altitude, 0
                    )
                )
        elif kind == "COMMAND_LONG" and msg.target_system == self.mav.srcSystem:
            self._send(self.accept(msg))
