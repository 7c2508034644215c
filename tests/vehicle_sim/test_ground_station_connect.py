"""A ground station connects cleanly (issue 21): the sequence QGroundControl plays on connect,
each request answered within 1 s, against ``delaygcs sim`` directly and through ``delaygcs
serve``'s forwarding to a named ground station; and MAVProxy's ``wp list``, ``fence list``
and ``rally list`` return without a timeout, an uploaded mission comes back.

The ground station is a real UDP socket on 127.0.0.1 speaking pymavlink (sysid 254: a second
ground station beside ``serve``'s 255); the simulator and the service are the real ones.
"""

from __future__ import annotations

import asyncio
import socket
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as M

from api.service import GcsService
from api.settings import Settings
from api.store import MissionStore
from tests.conftest import LOCALHOST, SimProcess
from tests.helpers.runs import cli_options, local_addr
from tests.vehicle_sim.test_interop_mavproxy import MavProxy

pytestmark = pytest.mark.integration

ANSWER_WITHIN_S = 1.0


class GroundStation:
    """A ground station on a UDP socket: sends to ``to``, times each request's answer."""

    def __init__(self, sock: socket.socket, to: tuple[str, int]) -> None:
        self.sock, self.to = sock, to
        self.sock.settimeout(0.05)
        self.tx = M.MAVLink(None, srcSystem=254, srcComponent=190)
        self.rx = M.MAVLink(None)
        self.rx.robust_parsing = True

    def request(self, msg: Any, done: Callable[[list[Any]], bool]) -> float:
        """Send ``msg``; the time until ``done(messages of sysid 1 received since)``."""
        got: list[Any] = []
        t0 = time.monotonic()
        self.sock.sendto(msg.pack(self.tx), self.to)
        while time.monotonic() - t0 < 5.0:
            try:
                data = self.sock.recv(65536)
            except TimeoutError:
                continue
            got += [m for m in self.rx.parse_buffer(data) or [] if m.get_srcSystem() == 1]
            if done(got):
                return time.monotonic() - t0
        raise AssertionError(f"no answer to {msg.get_type()}: got {[m.get_type() for m in got]}")


def _of(kind: str, **fields: Any) -> Callable[[list[Any]], bool]:
    """Done once a message of ``kind`` with these field values came."""
    return lambda got: any(
        m.get_type() == kind and all(getattr(m, k) == v for k, v in fields.items()) for m in got
    )


def connect_sequence(gs: GroundStation) -> dict[str, float]:
    """QGroundControl's connect: heartbeat, versions, parameters, the three lists, a rate."""
    t: dict[str, float] = {}
    gcs_hb = M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3)
    t["HEARTBEAT"] = gs.request(gcs_hb, _of("HEARTBEAT"))
    req = M.MAVLink_command_long_message(1, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0)
    t["AUTOPILOT_VERSION"] = gs.request(req, _of("AUTOPILOT_VERSION"))
    # PROTOCOL_VERSION (300) is in no dialect pymavlink has: refused at once, as ArduPilot
    # does, and QGroundControl then keeps the MAVLink 2 the heartbeats came in
    req = M.MAVLink_command_long_message(1, 1, 512, 0, 300, 0, 0, 0, 0, 0, 0)
    t["PROTOCOL_VERSION"] = gs.request(
        req, _of("COMMAND_ACK", command=512, result=M.MAV_RESULT_UNSUPPORTED)
    )

    def all_params(got: list[Any]) -> bool:
        values = [m for m in got if m.get_type() == "PARAM_VALUE"]
        return bool(values) and len({m.param_index for m in values}) == values[0].param_count

    t["PARAM_REQUEST_LIST"] = gs.request(M.MAVLink_param_request_list_message(1, 1), all_params)
    for kind, name in ((0, "mission"), (1, "fence"), (2, "rally")):
        req = M.MAVLink_mission_request_list_message(1, 1, kind)
        t[f"MISSION_REQUEST_LIST {name}"] = gs.request(
            req, _of("MISSION_COUNT", mission_type=kind, count=0)
        )
    interval = M.MAVLink_command_long_message(1, 1, 511, 0, 33, 200_000, 0, 0, 0, 0, 0)
    t["SET_MESSAGE_INTERVAL"] = gs.request(
        interval, _of("COMMAND_ACK", command=511, result=M.MAV_RESULT_ACCEPTED)
    )
    return t


def _assert_answered(times: dict[str, float]) -> None:
    slow = {k: round(v, 3) for k, v in times.items() if v > ANSWER_WITHIN_S}
    assert not slow, f"answered later than {ANSWER_WITHIN_S} s: {slow} (all: {times})"


def test_the_connect_sequence_is_answered_directly(
    start_sim: Callable[..., SimProcess],
) -> None:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((LOCALHOST, 0))
    try:
        sim = start_sim(*cli_options(port=0, gcs=local_addr(sock.getsockname()[1])))
        times = connect_sequence(GroundStation(sock, (LOCALHOST, sim.ports[1])))
    finally:
        sock.close()
    _assert_answered(times)


def test_the_connect_sequence_is_answered_through_serve(
    start_sim: Callable[..., SimProcess], udp_port: Callable[[], int], tmp_path: Path
) -> None:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((LOCALHOST, 0))
    gcs_port = udp_port()
    start_sim(*cli_options(port=0, gcs=local_addr(gcs_port)))

    async def main() -> dict[str, float]:
        cfg = Settings(
            listen=f"udpin:{LOCALHOST}:{gcs_port}",
            data_dir=tmp_path,
            forward=[f"udpout:{LOCALHOST}:{sock.getsockname()[1]}"],
        )
        service = GcsService(cfg, MissionStore(tmp_path / "m.sqlite3"), clock=time.time)
        await service.start()
        try:
            await asyncio.sleep(1.5)  # the vehicle heard: its route known
            gs = GroundStation(sock, (LOCALHOST, gcs_port))
            return await asyncio.to_thread(connect_sequence, gs)
        finally:
            await service.close()

    try:
        times = asyncio.run(main())
    finally:
        sock.close()
    _assert_answered(times)


@pytest.mark.interop
def test_mavproxy_lists_return_and_a_mission_comes_back(
    start_sim: Callable[..., SimProcess], udp_port: Callable[[], int], tmp_path: Path
) -> None:
    port = udp_port()
    start_sim(*cli_options(port=0, gcs=local_addr(port), autopilot="ardupilot"))
    (tmp_path / "way.txt").write_text(
        "QGC WPL 110\n"
        "0\t1\t0\t16\t0\t0\t0\t0\t-35.363262\t149.165237\t584.000000\t1\n"
        "1\t0\t3\t22\t0\t0\t0\t0\t0.000000\t0.000000\t10.000000\t1\n"
        "2\t0\t3\t16\t0\t0\t0\t0\t-35.362000\t149.165000\t10.000000\t1\n"
    )
    mp = MavProxy(f"udpin:{LOCALHOST}:{port}", tmp_path)
    try:
        mp.wait_for(r"online system 1", 20)
        for command, pattern in (
            ("wp list", r"Requesting 0 waypoints"),
            ("fence list", r"Requesting 0 fence items"),
            ("rally list", r"Requesting 0 rally items"),
        ):
            i = len(mp.lines)
            mp.send(command)
            mp.wait_for(pattern, 5, start=i)
        i = len(mp.lines)
        mp.send("wp load way.txt")
        mp.wait_for(r"Got MISSION_ACK: TYPE_MISSION: ACCEPTED", 5, start=i)
        i = len(mp.lines)
        mp.send("wp list")
        mp.wait_for(r"Saved 3 waypoints", 5, start=i)
        assert any("-35.3620000000 149.1650000000 10.000000" in ln for ln in mp.lines[i:])
        mp.send("exit")
    finally:
        mp.close()
    assert not any("timeout" in ln.lower() for ln in mp.lines), mp.lines
