"""Issue 5 acceptance 2-6 end to end: real ``delaygcs sim``/``proxy``/``run`` processes, UDP on
127.0.0.1.

* tracking with (tau_u, tau_d) = (1, 1) and (2, 2) steps, zero jitter: no collision,
  100 % containment, lower mean speed with the larger delay (truth log); the same runs
  check the measured delays (acceptance 5: downlink within 10 ms of the injected
  value, TIMESYNC round trip within 10 ms of up + down);
* avoidance on the ArduPilot encoding behind ``delaygcs proxy`` (the simulator adds
  no latency of its own, the proxy 100/200 ms): acceptance 3 and 4 in one flight
  (acceptance 1 in test_runner.py flies the PX4 encoding);
* the .tlog read by pymavlink's ``mavlogdump.py`` holds both directions (acceptance 6).
"""

from __future__ import annotations

import re
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from gcs import thesis
from gcs.experiments.evaluate import COLLISION_DISTANCE_M
from gcs.live.config import RunnerConfig
from gcs.live.grid import delay_steps
from gcs.steplog import read_jsonl
from tests.conftest import SimProcess
from tests.helpers.runs import (
    LiveFlight,
    assert_safe,
    cli_options,
    evaluate,
    local_addr,
    proxy_args,
    summary_of,
)

pytestmark = [pytest.mark.integration, pytest.mark.slow]

MAVLOGDUMP = Path(sys.executable).parent / "mavlogdump.py"
_DUMP_LINE = re.compile(r"^\S+ \S+: (\w+) \{.*\} srcSystem=(\d+)", re.MULTILINE)


def following_from_intruder_start(truths: list[Path], window_s: float) -> dict[str, float]:
    """How the follower (sysid 1) tracked the intruder (sysid 2) over ``window_s`` s.

    From the instant the intruder starts its path (horizontal speed above 0.2
    m/s), from the truth log:

    * ``t_start``: that instant, Unix s;
    * ``own_speed_m_s``: the follower's mean horizontal speed;
    * ``gap_m``: the mean follower-intruder distance over the second half;
    * ``speed_from_common_start_m_s``: the thesis' measure (§3.3.2: the follower
      starts at the intruder's initial state, fixed horizon): the ground the
      follower has covered along the intruder's path from that common start,
      i.e. the intruder's path length minus the final gap, over the window.
    """
    rec = [r for truth in truths for r in read_jsonl(truth)]
    t = {s: np.array([r["t_unix"] for r in rec if r["sysid"] == s]) for s in (1, 2)}
    p = {s: np.array([r["pos_ned_m"] for r in rec if r["sysid"] == s]) for s in (1, 2)}
    v = {s: np.array([r["vel_ned_m_s"] for r in rec if r["sysid"] == s]) for s in (1, 2)}
    t_start = float(t[2][np.argmax(np.linalg.norm(v[2][:, :2], axis=1) > 0.2)])
    t_end = t_start + window_s
    own = (t[1] >= t_start) & (t[1] <= t_end)
    assert own.sum() > 100
    intr_pos = np.column_stack([np.interp(t[1][own], t[2], p[2][:, i]) for i in range(3)])
    gaps = np.linalg.norm(p[1][own] - intr_pos, axis=1)
    flown = (t[2] >= t_start) & (t[2] <= t_end)
    path_m = float(np.sum(np.linalg.norm(np.diff(p[2][flown], axis=0), axis=1)))
    return {
        "t_start": t_start,
        "own_speed_m_s": float(np.mean(np.linalg.norm(v[1][own, :2], axis=1))),
        "gap_m": float(np.mean(gaps[len(gaps) // 2 :])),
        "speed_from_common_start_m_s": (path_m - float(gaps[-1])) / window_s,
    }


# serial: its delay checks (10 ms of the injected one-way delay) measure the GCS's own
# scheduling too, which CPU-bound neighbours in the parallel part stretch (20 ms seen)
@pytest.mark.serial
def test_tracking_two_delays_safe_slower_with_more_delay_and_delays_measured(
    flight: LiveFlight,
) -> None:
    follow: dict[int, dict[str, float]] = {}
    for steps in (1, 2):
        ms = 100 * steps
        fly = flight.again(f"delay_{steps}")
        run = fly.run(
            "tracking",
            uplink_ms=ms,
            downlink_ms=ms,
            timeout_s=60,
            extra=("--duration-s", "19", "--json"),
        )
        # one process; the intruder hovers until sim time 16 s, so the follower (airborne
        # after ~8-10 s) first settles at its equilibrium gap behind it in both runs
        sim = fly.sim(
            uplink_ms=ms,
            downlink_ms=ms,
            extra=("--param", "SIM_INTR_PATH=1", "--param", "SIM_INTR_DELAY_S=16"),
        )
        summary = summary_of(run, 75)
        sim.stop()
        assert summary["status"] == "completed", summary
        measured = summary["measured_delays_ms"]
        # acceptance 5 (zero jitter): one-way downlink and round trip
        assert abs(measured["downlink"] - ms) <= 10.0, measured
        assert abs(measured["rtt"] - 2 * ms) <= 10.0, measured
        steps_log = fly.steps
        metrics = evaluate(steps_log, [fly.truth], ms)
        assert_safe(metrics)
        assert abs(metrics["downlink_delay_error_ms"]) <= 10.0
        lines = list(read_jsonl(steps_log))
        # planning uplink: the configured bound, raised only where the echo measures more
        # (less the runner's known upward bias), in whole steps
        slack_s = 1e-3 * RunnerConfig().measured_delay_slack_ms
        for ln in lines:
            d = ln["delays"]
            measured_s = None if d["uplink_ms"] is None else 1e-3 * d["uplink_ms"]
            want = delay_steps(
                d["uplink_floor_ms"], measured_s, thesis.DT_S, measured_slack_s=slack_s
            )
            assert d["uplink_floor_ms"] == ms and d["uplink_steps"] == want >= steps, d
        follow[steps] = f = following_from_intruder_start([fly.truth], 10.0)
        assert lines[0]["t_unix"] + 4.0 < f["t_start"] < lines[-1]["t_unix"] - 10.0
    # The larger delay's larger sets hold the follower further back; in steady following
    # both match the intruder's 2 m/s, so over a fixed horizon from a common start (the
    # thesis' set-up, §3.3.2) the follower with the larger delay has the lower mean speed.
    assert follow[2]["gap_m"] > follow[1]["gap_m"], follow
    assert follow[2]["speed_from_common_start_m_s"] < follow[1]["speed_from_common_start_m_s"], (
        follow
    )


def test_ardupilot_avoidance_through_the_proxy_is_safe_and_logged(
    flight: LiveFlight, udp_port: Callable[[], int], start_proxy: Callable[..., SimProcess]
) -> None:
    proxy_port = udp_port()
    truth_c, truth_i = flight.truth, flight.dir / "truth_i.jsonl"
    run = flight.run("avoidance", downlink_ms=200, timeout_s=85, extra=("--json",))
    start_proxy(*proxy_args(proxy_port, flight.gcs_port, uplink_ms=100, downlink_ms=200))
    # the controlled ArduPilot-style vehicle has no latency of its own: only the proxy's
    flight.start_sim(
        *cli_options(
            autopilot="ardupilot", sysid=1, port=0, gcs=local_addr(proxy_port), truth=truth_c
        )
    )
    flight.sim(
        vehicles=None,
        sysid=2,
        truth=truth_i,
        downlink_ms=200,
        extra=("--role", "intruder", "--param", "SIM_INTR_DELAY_S=9"),
    )
    summary = summary_of(run, 95)
    assert summary["status"] == "goal_reached", summary
    # ArduPilot: velocity setpoints, led by the jerk ramp (gcs.live.guided.velocity_lead_steps)
    assert (summary["setpoint"], summary["velocity_lead_steps"]) == ("vel", 2)
    metrics = evaluate(flight.steps, [truth_c, truth_i], 200)
    assert_safe(metrics)
    assert metrics["min_separation_m"] >= COLLISION_DISTANCE_M
    # acceptance 6: pymavlink's mavlogdump reads the tlog; both directions are in it
    dump = subprocess.run(
        [sys.executable, str(MAVLOGDUMP), "--show-source", str(flight.log_dir / "mission.tlog")],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert dump.returncode == 0, dump.stderr[-2000:]
    senders = {(int(m.group(2)), m.group(1)) for m in _DUMP_LINE.finditer(dump.stdout)}
    assert {
        (255, "SET_POSITION_TARGET_LOCAL_NED"),
        (255, "HEARTBEAT"),
        (255, "COMMAND_LONG"),
        (1, "LOCAL_POSITION_NED"),
        (1, "COMMAND_ACK"),
        (2, "LOCAL_POSITION_NED"),
    } <= senders
