"""``delaygcs sim`` over real UDP on 127.0.0.1: latency, robustness, failsafes, truth, shutdown."""

from __future__ import annotations

import json
import signal
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from tests.helpers.runs import cli_options, connect

M = mavlink2
LOCALHOST = "127.0.0.1"
# MavPeer and SimProcess come from the fixtures of tests/conftest.py
MavPeer = Any
SimProcess = Any
pytestmark = [pytest.mark.integration, pytest.mark.serial]

PX4_OFFBOARD = 6 << 16
PX4_LOITER = (4 << 16) | (3 << 24)
PX4_LAND = (4 << 16) | (6 << 24)


def timesync_rtts_ms(
    peer: MavPeer, n: int, gap_s: float = 0.02, settle_s: float = 1.0
) -> list[float]:
    """Round trips (ms) of n TIMESYNC requests sent every ``gap_s``, pipelined, in send order."""
    sent: list[int] = []
    got: dict[int, float] = {}
    deadline = time.monotonic() + n * gap_s + settle_s
    next_send = time.monotonic()
    while time.monotonic() < deadline and len(got) < n:
        now = time.monotonic()
        if len(sent) < n and now >= next_send:
            ts1 = time.monotonic_ns()
            sent.append(ts1)
            peer.send(M.MAVLink_timesync_message(0, ts1))
            next_send = now + gap_s
        wait = (next_send if len(sent) < n else deadline) - time.monotonic()
        for _t, m in peer.recv(max(wait, 1e-4)):
            if m.get_type() == "TIMESYNC" and m.ts1 in sent and m.ts1 not in got:
                got[m.ts1] = (time.monotonic_ns() - m.ts1) / 1e6
    return [got[t] for t in sent if t in got]


def exit_stats(sim: SimProcess) -> list[dict[str, Any]]:
    assert sim.stop() == 0
    time.sleep(0.2)
    for line in reversed(sim.lines):
        if line.startswith("{") and "sim_stats" in line:
            return list(json.loads(line)["sim_stats"])
    raise AssertionError("no stats line in:\n" + sim.output())


@pytest.mark.parametrize(("up_ms", "down_ms"), [(100, 200), (0, 50), (300, 300)])
def test_timesync_round_trip_is_uplink_plus_downlink(
    start_sim: Callable[..., SimProcess],
    mav_peer: Callable[..., MavPeer],
    up_ms: int,
    down_ms: int,
) -> None:
    _sim, peer = connect(
        start_sim, mav_peer, "--uplink-ms", str(up_ms), "--downlink-ms", str(down_ms)
    )
    rtts = timesync_rtts_ms(peer, 8)
    assert len(rtts) == 8
    err = np.array(rtts) - (up_ms + down_ms)
    assert np.median(err) == pytest.approx(0.0, abs=10.0), rtts
    assert err.min() >= -1.0, rtts  # never early
    # the machine is shared: allow a scheduling outlier or two, not a systematic error
    assert np.sum(np.abs(err) <= 10.0) >= 6, rtts


def test_param_set_changes_delay_at_run_time(
    start_sim: Callable[..., SimProcess], mav_peer: Callable[..., MavPeer]
) -> None:
    _sim, peer = connect(start_sim, mav_peer)
    before = timesync_rtts_ms(peer, 5)
    assert max(before) < 10.0, before
    peer.send(M.MAVLink_param_set_message(1, 1, b"SIM_LAT_UP_MS", 150.0, 9))
    got = peer.wait_for("PARAM_VALUE", 3.0, cond=lambda m: m.param_id == "SIM_LAT_UP_MS")
    assert got is not None and got[1].param_value == 150.0
    peer.send(M.MAVLink_param_set_message(1, 1, b"SIM_LAT_DN_MS", 60.0, 9))
    assert peer.wait_for("PARAM_VALUE", 3.0, cond=lambda m: m.param_id == "SIM_LAT_DN_MS")
    after = timesync_rtts_ms(peer, 5)
    assert np.median(after) == pytest.approx(210.0, abs=10.0), after


def test_jitter_spread(
    start_sim: Callable[..., SimProcess], mav_peer: Callable[..., MavPeer]
) -> None:
    """With reordering, RTT = U + D + j_up + j_down, j ~ U[0, J] each (triangular on [0, 2J])."""
    up, down, jit = 50.0, 50.0, 40.0
    _sim, peer = connect(
        start_sim,
        mav_peer,
        "--uplink-ms",
        "50",
        "--downlink-ms",
        "50",
        "--jitter-ms",
        "40",
        "--reorder",
        "--seed",
        "3",
    )
    rtts = np.array(timesync_rtts_ms(peer, 40, gap_s=0.01))
    assert len(rtts) == 40
    extra = rtts - (up + down)
    assert extra.min() >= -2.0 and extra.max() <= 2 * jit + 10.0, rtts
    # triangular on [0, 2J]: mean J, sd J / sqrt(6); 4-sigma on the mean of 40 (+ 3 ms slack)
    assert abs(extra.mean() - jit) < 4 * jit / np.sqrt(6) / np.sqrt(40) + 3.0, rtts
    assert extra.max() - extra.min() > jit  # the spread is really there


def test_loss_rates(start_sim: Callable[..., SimProcess], mav_peer: Callable[..., MavPeer]) -> None:
    sim, peer = connect(start_sim, mav_peer, "--loss-up", "30", "--loss-down", "20", "--seed", "5")
    n = 300
    # read while sending: a reader that sleeps overflows its socket buffer, which is loss too
    replies = timesync_rtts_ms(peer, n, gap_s=0.004, settle_s=0.5)
    p = 0.7 * 0.8
    assert abs(len(replies) - n * p) <= 4 * np.sqrt(n * p * (1 - p)), len(replies)
    stats = exit_stats(sim)[0]
    up = stats["uplink"]
    assert up["pushed"] >= n
    assert abs(up["dropped"] / up["pushed"] - 0.3) < 4 * np.sqrt(0.21 / up["pushed"])
    down = stats["downlink"]
    assert abs(down["dropped"] / down["pushed"] - 0.2) < 4 * np.sqrt(0.16 / down["pushed"])


@pytest.mark.parametrize("kind", ["px4", "ardupilot"])
def test_unknown_commands_unsupported_and_garbage_never_stops_it(
    start_sim: Callable[..., SimProcess], mav_peer: Callable[..., MavPeer], kind: str
) -> None:
    sim, peer = connect(start_sim, mav_peer, "--autopilot", kind)
    rng = np.random.default_rng(8)
    for cmd in (31000, 1, 20, 60000):
        peer.send(peer.command_long(1, cmd, 1, 2, 3))
        got = peer.wait_for("COMMAND_ACK", 3.0, cond=lambda m, c=cmd: m.command == c)
        assert got is not None and got[1].result == M.MAV_RESULT_UNSUPPORTED
    good = peer.pack(M.MAVLink_timesync_message(0, 1))
    bad_crc = bytearray(good)
    bad_crc[-2] ^= 0x55
    peer.send_raw(bytes(bad_crc))
    for _ in range(100):
        peer.send_raw(rng.bytes(int(rng.integers(1, 600))))
    peer.send_raw(b"")
    peer.send_raw(b"\xfd" * 280)
    peer.send(peer.command_long(42, M.MAV_CMD_COMPONENT_ARM_DISARM, 1))  # foreign target
    # still alive and answering
    assert timesync_rtts_ms(peer, 2) and peer.wait_for("HEARTBEAT", 3.0)
    assert sim.proc.poll() is None
    counters = exit_stats(sim)[0]["endpoint"]
    assert counters["bad_crc"] >= 1
    assert counters["wrong_target"] >= 1
    assert counters["bad_data"] + counters.get("unknown_msg", 0) >= 50


class Streamer:
    """Sends GCS heartbeats and (optionally) setpoints from a thread at fixed wall periods."""

    def __init__(self, peer: MavPeer, hb_period_s: float, sp_period_s: float) -> None:
        self.peer = peer
        self.hb = threading.Event()
        self.sp = threading.Event()
        self._stop = threading.Event()
        self.target = (2.0, 8.0, -10.0)
        self._hb_period_s = hb_period_s
        self._sp_period_s = sp_period_s
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self) -> None:
        next_hb = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            if self.hb.is_set() and now >= next_hb:
                self.peer.send(self.peer.heartbeat())
                next_hb = now + self._hb_period_s
            if self.sp.is_set():
                n, e, d = self.target
                self.peer.send(
                    M.MAVLink_set_position_target_local_ned_message(
                        0, 1, 1, M.MAV_FRAME_LOCAL_NED, 0x09F8, n, e, d, 0, 0, 0, 0, 0, 0, 0, 0
                    )
                )
            time.sleep(self._sp_period_s)

    def close(self) -> None:
        self._stop.set()
        self._t.join(2)


def wait_mode(peer: MavPeer, custom: int, timeout_s: float) -> float | None:
    """Wall time at which a HEARTBEAT first shows ``custom``, or None."""
    got = peer.wait_for(
        "HEARTBEAT", timeout_s, cond=lambda m: m.get_srcSystem() == 1 and m.custom_mode == custom
    )
    return None if got is None else got[0]


@pytest.mark.parametrize(
    ("kind", "guided", "hold", "land", "sp_timeout_s"),
    [("px4", PX4_OFFBOARD, PX4_LOITER, PX4_LAND, 1.0), ("ardupilot", 4, 5, 9, 3.0)],
)
def test_setpoint_timeout_then_gcs_loss_hold_then_land(
    start_sim: Callable[..., SimProcess],
    mav_peer: Callable[..., MavPeer],
    kind: str,
    guided: int,
    hold: int,
    land: int,
    sp_timeout_s: float,
) -> None:
    k = 5.0  # speed-up: 1 s of simulation is 0.2 s of wall time
    _sim, peer = connect(start_sim, mav_peer, "--autopilot", kind, "--speedup", str(k))
    st = Streamer(peer, hb_period_s=1.0 / k, sp_period_s=0.05 / k)
    try:
        st.hb.set()
        peer.send(peer.command_long(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1))
        assert peer.wait_for("COMMAND_ACK", 3.0, cond=lambda m: m.result == 0)
        peer.send(
            peer.command_long(
                1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 488.0 + 10.0 if kind == "px4" else 10.0
            )
        )
        assert peer.wait_for("LOCAL_POSITION_NED", 20.0, cond=lambda m: m.z < -9.5)
        st.sp.set()
        time.sleep(0.5 / k)
        if kind == "px4":
            peer.send(peer.command_long(1, M.MAV_CMD_DO_SET_MODE, 1, 6, 0))
        else:
            peer.send(peer.command_long(1, M.MAV_CMD_DO_SET_MODE, 1, 4, 0))
        assert wait_mode(peer, guided, 3.0) is not None
        # 1) setpoints stop -> HOLD after the firmware's timeout
        st.sp.clear()
        t_stop = time.monotonic()
        t_hold = wait_mode(peer, hold, 10.0)
        assert t_hold is not None
        # heartbeats are 1 Hz of simulation: the change shows within timeout + 1 s
        assert (t_hold - t_stop) * k == pytest.approx(sp_timeout_s + 0.5, abs=0.8)
        # 2) back to guided with setpoints, then the GCS heartbeat stops
        st.sp.set()
        time.sleep(0.5 / k)
        peer.send(peer.command_long(1, M.MAV_CMD_DO_SET_MODE, 1, 6 if kind == "px4" else 4, 0))
        assert wait_mode(peer, guided, 3.0) is not None
        st.hb.clear()
        t_hb = time.monotonic()
        t_hold2 = wait_mode(peer, hold, 10.0)
        t_land = wait_mode(peer, land, 15.0)
        assert t_hold2 is not None and t_land is not None
        # FS_GCS_TIMEOUT 3 s, then FS_GCS_LAND_S 5 s (heartbeat granularity 1 s)
        assert (t_hold2 - t_hb) * k == pytest.approx(3.5, abs=1.0)
        assert (t_land - t_hold2) * k == pytest.approx(5.0, abs=1.2)
    finally:
        st.close()


def test_two_vehicles_ports_sysids_truth_and_speedup(
    start_sim: Callable[..., SimProcess], mav_peer: Callable[..., MavPeer], tmp_path: Path
) -> None:
    truth = tmp_path / "truth.jsonl"
    sim, peer = connect(
        start_sim, mav_peer, *cli_options(vehicles="controlled,intruder", truth=truth, speedup=2)
    )
    assert sorted(sim.ports) == [1, 2] and sim.ports[1] != sim.ports[2]
    seen: dict[int, Any] = {}
    times: dict[int, list[tuple[float, int]]] = {1: [], 2: []}
    for t, m in peer.collect(2.0):
        if m.get_type() == "HEARTBEAT":
            seen[m.get_srcSystem()] = m
        if m.get_type() == "SYSTEM_TIME":
            times[m.get_srcSystem()].append((t, m.time_boot_ms))
    assert seen[1].custom_mode == 3 << 16  # POSCTL: idle on the ground
    assert seen[2].custom_mode == (4 << 16) | (4 << 24)  # AUTO.MISSION: flying its path
    assert seen[2].base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    # time_boot_ms runs at twice the wall clock
    (t_a, b_a), (t_b, b_b) = times[1][0], times[1][-1]
    assert (b_b - b_a) / 1000 / (t_b - t_a) == pytest.approx(2.0, rel=0.15)
    # each vehicle answers on its own port with its own sysid
    for sysid, port in sim.ports.items():
        ts1 = time.monotonic_ns()
        peer.send(M.MAVLink_timesync_message(0, ts1), to=(LOCALHOST, port))
        got = peer.wait_for("TIMESYNC", 2.0, cond=lambda m, ts1=ts1: m.ts1 == ts1)
        assert got is not None and got[1].get_srcSystem() == sysid
    t_before_stop = time.time()
    assert sim.stop() == 0
    rows = [json.loads(line) for line in truth.read_text().splitlines()]
    by_id = {1: [r for r in rows if r["sysid"] == 1], 2: [r for r in rows if r["sysid"] == 2]}
    for rs in by_id.values():
        assert set(rs[0]) == {
            "t_unix",
            "t_sim",
            "sysid",
            "pos_ned_m",
            "vel_ned_m_s",
            "acc_ned_m_s2",
            "quat_wxyz",
            "origin",  # the vehicle's home: its local frame's WGS84 origin
        }
        dt = np.diff([r["t_sim"] for r in rs])
        assert np.allclose(dt, 0.02)  # 50 Hz of simulation time
        assert abs(rs[-1]["t_unix"] - t_before_stop) < 1.0
        assert np.diff([r["t_unix"] for r in rs]).mean() == pytest.approx(0.01, rel=0.05)
    assert by_id[1][-1]["pos_ned_m"] == pytest.approx([-2.0, 8.0, 0.0], abs=0.05)
    moved = np.subtract(by_id[2][-1]["pos_ned_m"], by_id[2][0]["pos_ned_m"])
    assert np.linalg.norm(moved) > 1.0  # the intruder flies its waypoints


def test_sigint_shuts_down_cleanly(
    start_sim: Callable[..., SimProcess], mav_peer: Callable[..., MavPeer]
) -> None:
    sim, _peer = connect(start_sim, mav_peer)
    sim.proc.send_signal(signal.SIGINT)
    assert sim.proc.wait(timeout=10) == 0
