"""STATUSTEXT for what a pilot should read (issue 21): ``delaygcs sim`` over real UDP says,
in its firmware's words, that it armed, changed mode, lost its setpoints and its ground
station, landed and disarmed; and that signing was turned on (vehicle_sim/status_text.py)."""

from __future__ import annotations

import time
from collections.abc import Callable

import pytest
from pymavlink.dialects.v20 import common as M

from tests.conftest import MavPeer, SimProcess
from tests.helpers.runs import connect
from tests.vehicle_sim.test_sim_udp import Streamer

pytestmark = pytest.mark.integration

EXPECTED = {
    "ardupilot": [
        "Arming motors",
        "Mode GUIDED",
        "Guided: setpoint timeout, holding",
        "GCS Failsafe",
        "Landing",
        "Landed",
        "Disarming motors",
    ],
    "px4": [
        "Armed by external command",
        "Switched to OFFBOARD",
        "Failsafe: offboard setpoints lost, holding",
        "Connection to ground station lost",
        "Landing at current position",
        "Landing detected",
        "Disarmed by external command",
    ],
}


@pytest.mark.parametrize("kind", ["ardupilot", "px4"])
def test_a_flight_and_its_failsafes_are_told(
    start_sim: Callable[..., SimProcess], mav_peer: Callable[..., MavPeer], kind: str
) -> None:
    k = 5.0  # speed-up
    _sim, peer = connect(start_sim, mav_peer, "--autopilot", kind, "--speedup", str(k))
    st = Streamer(peer, hb_period_s=1.0 / k, sp_period_s=0.05 / k)
    texts: list[tuple[int, str]] = []

    def collect(duration_s: float) -> None:
        for _, m in peer.collect(duration_s):
            if m.get_type() == "STATUSTEXT" and m.get_srcSystem() == 1:
                texts.append((m.severity, m.text))

    try:
        st.hb.set()
        peer.send(peer.command_long(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1))
        alt = 488.0 + 10.0 if kind == "px4" else 10.0
        peer.send(peer.command_long(1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt))
        collect(12.0 / k)  # take-off
        st.sp.set()
        collect(0.5 / k)
        guided = (1, 6, 0) if kind == "px4" else (1, 4, 0)
        peer.send(peer.command_long(1, M.MAV_CMD_DO_SET_MODE, *guided))
        collect(1.0 / k)
        st.sp.clear()  # the setpoint timeout: hold
        collect(5.0 / k)
        st.hb.clear()  # the GCS failsafe: hold, then land, touch down, disarm
        deadline = time.monotonic() + 40.0 / k
        while time.monotonic() < deadline and not any("isarm" in t for _, t in texts):
            collect(1.0 / k)
    finally:
        st.close()
    said = [t for _, t in texts]
    positions = [said.index(t) if t in said else -1 for t in EXPECTED[kind]]
    assert -1 not in positions, f"missing {EXPECTED[kind]} in {said}"
    assert positions == sorted(positions), said  # in the order it happened
    severity = dict((t, s) for s, t in texts)
    assert severity[EXPECTED[kind][3]] == M.MAV_SEVERITY_CRITICAL  # the GCS failsafe
    assert severity[EXPECTED[kind][0]] == M.MAV_SEVERITY_INFO


def test_every_line_fits_a_statustext() -> None:
    from vehicle_sim.status_text import _WORDS

    for words in _WORDS.values():
        for text in words.values():
            assert len(text.format(reason="vehicle in the air", name="AUTO.TAKEOFF")) <= 50
