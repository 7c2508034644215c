"""Link faults in the delay line and the proxy (issue 8): duplication, reordering, loss
bounds and a cut of the link for T s then restored.

Delay-line tests use a fake clock (times are arguments); the proxy tests run it
in-process over real UDP on 127.0.0.1.
"""

from __future__ import annotations

import asyncio
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from gcs import thesis
from gcs.steplog import read_jsonl
from tests.conftest import DelaygcsProcess, MavPeer, SimProcess
from tests.helpers.proxy import start_proxy_rig
from tests.helpers.runs import LiveFlight, evaluate, summary_of, wait_steps
from vehicle_sim.latency import DelayConfig, DelayLine
from vehicle_sim.params import ParamStore
from vehicle_sim.proxy import ProxyConfig

LOCALHOST = "127.0.0.1"


def run_line(
    line: DelayLine[int], push_times_s: np.ndarray, until_s: float, step_s: float = 1e-3
) -> list[tuple[float, int]]:
    """Push item i at ``push_times_s[i]`` and pop on a fake clock ticking every ``step_s``."""
    out: list[tuple[float, int]] = []
    k_push = 0
    for k in range(math.ceil(until_s / step_s) + 1):
        t = k * step_s
        while k_push < len(push_times_s) and push_times_s[k_push] <= t:
            line.push(k_push, float(push_times_s[k_push]))
            k_push += 1
        out += [(t, item) for item in line.pop_due(t)]
    return out


@pytest.mark.parametrize("dup_pct", [0.0, 10.0, 50.0, 100.0])
def test_duplication_rate_and_every_copy_delivered(dup_pct: float) -> None:
    n = 2000
    line: DelayLine[int] = DelayLine(
        DelayConfig(delay_ms=20.0, dup_pct=dup_pct), np.random.default_rng(3)
    )
    got = run_line(line, np.arange(n) * 2e-3, n * 2e-3 + 0.1)
    counts = np.bincount([i for _, i in got], minlength=n)
    assert set(np.unique(counts)) <= {1, 2}
    n_dup = int(np.sum(counts == 2))
    p = dup_pct / 100
    assert abs(n_dup - n * p) <= 4 * math.sqrt(n * p * (1 - p)) + 1e-9, n_dup
    assert line.stats.duplicated == n_dup
    assert line.stats.released == n + n_dup == line.stats.pushed + n_dup
    # FIFO (no reorder): the release sequence never goes back
    assert all(np.diff([i for _, i in got]) >= 0)


def test_duplicate_copies_take_their_own_jitter_when_reordering() -> None:
    line: DelayLine[int] = DelayLine(
        DelayConfig(delay_ms=10.0, jitter_ms=50.0, dup_pct=100.0, reorder=True),
        np.random.default_rng(4),
    )
    due = {}
    for i in range(200):
        first = line.push(i, i * 1e-3)
        assert first is not None
        due[i] = first
    entries = sorted((e.due_s, e.item) for e in line._heap)
    per_item: dict[int, list[float]] = {}
    for d, i in entries:
        per_item.setdefault(i, []).append(d)
    gaps = np.array([abs(v[1] - v[0]) for v in per_item.values()])
    assert all(len(v) == 2 for v in per_item.values())
    assert np.mean(gaps > 1e-3) > 0.9  # two independent U[0, 50 ms] draws
    assert all(0.01 <= d - i * 1e-3 <= 0.06 + 1e-12 for d, i in entries)


def test_reorder_lets_later_items_overtake_and_fifo_does_not() -> None:
    times = np.arange(500) * 2e-3
    for reorder, expect_inversions in ((True, True), (False, False)):
        line: DelayLine[int] = DelayLine(
            DelayConfig(delay_ms=5.0, jitter_ms=40.0, reorder=reorder), np.random.default_rng(5)
        )
        order = [i for _, i in run_line(line, times, 1.2)]
        assert sorted(order) == list(range(500))
        assert bool(np.any(np.diff(order) < 0)) is expect_inversions


@pytest.mark.parametrize("loss_pct", [0.0, 10.0, 30.0, 50.0])
def test_loss_per_direction_rate(loss_pct: float) -> None:
    n = 4000
    line: DelayLine[int] = DelayLine(DelayConfig(loss_pct=loss_pct), np.random.default_rng(6))
    got = run_line(line, np.arange(n) * 1e-3, n * 1e-3 + 0.01)
    p = loss_pct / 100
    lost = n - len(got)
    assert lost == line.stats.dropped
    assert abs(lost - n * p) <= 4 * math.sqrt(n * p * (1 - p)) + 1e-9


@pytest.mark.parametrize("field", ["loss_pct", "dup_pct"])
@pytest.mark.parametrize("value", [-1.0, 100.5, math.nan, math.inf])
def test_probability_bounds_are_checked(field: str, value: float) -> None:
    kwargs: dict[str, Any] = {field: value}
    with pytest.raises(ValueError):
        DelayConfig(**kwargs)


def test_cut_drops_everything_in_the_window_then_restores() -> None:
    line: DelayLine[int] = DelayLine(DelayConfig(delay_ms=100.0), np.random.default_rng(7))
    line.cut(start_s=1.0, duration_s=5.0)
    times = np.arange(0, 8.0, 0.01)
    got = run_line(line, times, 8.5)
    rel = np.array([t for t, _ in got])
    pushed_at = times[[i for _, i in got]]
    # nothing arrives in [1, 6) s; what was pushed before 0.9 s arrived before 1 s
    assert not np.any((rel >= 1.0) & (rel < 6.0))
    assert np.all(pushed_at[rel < 1.0] < 0.9 + 1e-9)
    # restored: everything pushed from 6 s on arrives, 100 ms later
    after = pushed_at >= 6.0 - 1e-9
    assert np.sum(after) == np.sum(times >= 6.0 - 1e-9)
    assert np.allclose(rel[after] - pushed_at[after], 0.1, atol=1.5e-3)
    assert line.stats.cut == len(times) - len(got) == line.stats.pushed - line.stats.released
    assert not line.cut_active(6.0) and line.cut_active(5.999)


def test_cut_from_config_change_starts_at_the_next_datagram_once() -> None:
    params = ParamStore()
    line: DelayLine[int] = DelayLine(params.downlink_config(), np.random.default_rng(8))
    assert line.push(0, 0.0) == 0.0
    assert params.set("SIM_CUT_S", 5.0)
    line.set_config(params.downlink_config())
    assert line.push(1, 2.0) is None  # the cut started at this push: [2, 7)
    assert line.push(2, 6.99) is None
    assert line.push(3, 7.0) == 7.0
    # another parameter changes: the still-set SIM_CUT_S does not cut again
    assert params.set("SIM_LAT_DN_MS", 10.0)
    line.set_config(params.downlink_config())
    assert line.push(4, 8.0) == pytest.approx(8.01)
    # 0 then T again: a second cut
    params.set("SIM_CUT_S", 0.0)
    line.set_config(params.downlink_config())
    params.set("SIM_CUT_S", 1.0)
    line.set_config(params.downlink_config())
    assert line.pop_due(9.0) == [0, 3, 4]  # the release starts the cut at 9 s
    assert line.push(5, 9.5) is None and line.push(6, 10.0) is not None
    assert line.stats.cut == 3


def test_cut_params_and_bounds() -> None:
    p = ParamStore({"SIM_DUP_PCT": 20.0, "SIM_CUT_S": 0.0})
    assert p.uplink_config().dup_pct == 20.0 and p.downlink_config().dup_pct == 20.0
    assert not p.set("SIM_DUP_PCT", 101.0) and not p.set("SIM_CUT_S", -1.0)
    with pytest.raises(ValueError):
        DelayLine(DelayConfig(), np.random.default_rng(0)).cut(0.0, -1.0)
    with pytest.raises(ValueError):
        ProxyConfig(listen=(LOCALHOST, 0), vehicle=None, gcs=(LOCALHOST, 1), cut_for_s=-1.0)


@pytest.mark.integration
def test_proxy_scheduled_cut_and_duplication_over_udp() -> None:
    async def main() -> dict[str, Any]:
        loop = asyncio.get_running_loop()
        rig = await start_proxy_rig(
            uplink=DelayConfig(dup_pct=100.0),
            downlink=DelayConfig(),
            cut_at_s=0.3,
            cut_for_s=0.4,
            seed=1,
        )
        t0 = rig.t_start_s
        sent: list[tuple[float, int]] = []
        for k in range(100):  # 1 s of traffic both ways at 100 Hz
            sent.append((loop.time() - t0, k))
            rig.vehicle.send(k.to_bytes(2, "big"), rig.listen)
            rig.gcs.send(k.to_bytes(2, "big"), rig.gcs_side)
            await asyncio.sleep(0.01)
        await asyncio.sleep(0.1)
        report = rig.proxy.report()
        rig.close()
        return {
            "sent": sent,
            "down": [(t - t0, d) for t, d, _ in rig.gcs.got],
            "up": [(t - t0, d) for t, d, _ in rig.vehicle.got],
            "report": report,
        }

    r = asyncio.run(main())
    sent_t = {k: t for t, k in r["sent"]}
    for direction in ("down", "up"):
        ks = [int.from_bytes(d, "big") for _, d in r[direction]]
        times = np.array([sent_t[k] for k in ks])
        # nothing sent well inside the cut [0.3, 0.7) s got through, traffic well outside did
        assert not np.any((times > 0.32) & (times < 0.68)), direction
        outside = [k for t, k in r["sent"] if t < 0.28 or t > 0.72]
        assert set(outside) <= set(ks), direction
    up = [int.from_bytes(d, "big") for _, d in r["up"]]
    assert all(up.count(k) == 2 for k in set(up))  # 100 % duplication, uplink only
    rep = r["report"]
    assert rep["uplink"]["cut"] > 20 and rep["downlink"]["cut"] > 20
    assert rep["up_out"] == len(up)


# --- end-to-end missions over real UDP: `delaygcs run avoidance` against `delaygcs sim` ---


def _param_set_all(ports: dict[int, int], name: str, value: float, *, ack: bool = True) -> None:
    """PARAM_SET ``name`` on every simulated vehicle from a side MAVLink client.

    With ``ack`` the PARAM_VALUE echo is awaited (retried); a cut also swallows its own
    echo, so it is sent once without (the simulator's counters show it took effect).
    """
    peer = MavPeer(0, sysid=254)
    try:
        for sysid, port in ports.items():
            if not ack:
                peer.send(
                    mavlink2.MAVLink_param_set_message(sysid, 1, name.encode(), value, 9),
                    (LOCALHOST, port),
                )
                continue
            for _ in range(5):
                peer.send(
                    mavlink2.MAVLink_param_set_message(sysid, 1, name.encode(), value, 9),
                    (LOCALHOST, port),
                )
                got = peer.wait_for("PARAM_VALUE", 1.0, cond=lambda m: m.param_id == name)
                if got is not None and got[1].param_value == value:
                    break
            else:
                raise AssertionError(f"sysid {sysid}: no PARAM_VALUE {name}={value}")
    finally:
        peer.close()


def _fly(flight: LiveFlight, *more_sim_args: str) -> tuple[DelaygcsProcess, SimProcess, Path, Path]:
    """``run avoidance`` against both vehicles with 20 ms jitter; the step log and the truth."""
    run = flight.run("avoidance", timeout_s=55, extra=("--infeasible-hold-s", "3", "--json"))
    sim = flight.sim(extra=("--jitter-ms", "20", "--param", "SIM_INTR_DELAY_S=8", *more_sim_args))
    return run, sim, flight.steps, flight.truth


def _assert_clean_and_safe(summary: dict[str, Any], steps: Path, truth: Path) -> dict[str, Any]:
    """No collision (truth), 100 % containment, a mission end with a reason."""
    assert summary["status"] in (
        "goal_reached",
        "infeasible_hold",
        "vehicle_lost",
        "vehicle_failsafe",
    ), summary
    assert summary["reason"], summary
    metrics = evaluate(steps, [truth], 100)
    assert metrics["steps_evaluated"] > 50, metrics
    assert metrics["containment_rate"] == 1.0, metrics
    assert metrics["collision"] is False, metrics
    assert metrics["min_separation_m"] >= thesis.SAFETY_RADIUS_M, metrics
    return metrics


@pytest.mark.integration
@pytest.mark.slow
def test_mission_with_30_pct_loss_both_ways_jitter_reorder_and_dups_is_safe(
    flight: LiveFlight,
) -> None:
    # 1 Hz heartbeats both ways and the GCS failsafe of ArduCopter's default (FS_GCS_TIMEOUT
    # 5 s, read off the SITL binary; PX4's COM_DL_LOSS_T is 10 s): at 30 % loss it takes 4
    # lost in a row (p = 0.008 per beat) to put the vehicle in its failsafe HOLD, about once
    # in three missions; the GCS resumes from it, and its 10 s stale limit needs 10 lost in
    # a row (p = 6e-6) to give up. (With the simulator's stricter 3 s default two lost beats
    # and a little jitter suffice, p ~ 0.09 per beat: 4 holds a mission, beyond max_resumes
    # often enough to make this test fail one run in several.)
    run, sim, steps, truth = _fly(
        flight,
        "--reorder",
        "--dup-pct",
        "10",
        "--param",
        "FS_GCS_TIMEOUT=5",
    )
    wait_steps(steps, 3, 40)  # the mission runs: from now on 30 % loss each way
    for name in ("SIM_LOSS_DN", "SIM_LOSS_UP"):
        _param_set_all(sim.ports, name, 30.0)
    summary = summary_of(run, 60)
    sim.stop()
    stats = json.loads(next(ln for ln in sim.lines if "sim_stats" in ln))
    metrics = _assert_clean_and_safe(summary, steps, truth)
    assert summary["status"] == "goal_reached", summary
    for v in stats["sim_stats"]:  # the faults were there, both ways, on both vehicles
        for d in ("uplink", "downlink"):
            assert v[d]["dropped"] > 0.2 * (v[d]["pushed"] - 300), v
        assert v["downlink"]["duplicated"] > 0.05 * v["downlink"]["pushed"], v
    lines = list(read_jsonl(steps))
    ages = np.array([ln["intruders"][0]["age_s"] for ln in lines if ln["intruders"]])
    print(
        json.dumps(
            {
                "summary": summary,
                "metrics": metrics,
                "sim": stats,
                "age_p50": float(np.median(ages)),
                "age_max": float(ages.max()),
                "hold_steps": summary["hold_steps"],
                "resumes": summary["resumes"],
            }
        )
    )


def _cut_phases(lines: list[dict[str, Any]], t_cut: float) -> dict[str, Any]:
    """The steps of a cut at ``t_cut``: during the gap, the first fresh one, the first resumed."""
    after = [ln for ln in lines if ln["t_unix"] > t_cut]
    gap = [ln for ln in after if ln["link"]["gap"]]
    assert gap, "no link gap seen"
    t_back = next(
        ln["t_unix"] for ln in after if ln["t_unix"] > gap[0]["t_unix"] and not ln["link"]["gap"]
    )
    resumed = [ln for ln in after if ln["t_unix"] >= t_back and ln["command"]["source"] == "mpc"]
    return {
        "gap": gap,
        "t_gap0": gap[0]["t_unix"],
        "t_back": t_back,
        "t_resumed": resumed[0]["t_unix"] if resumed else None,
    }


@pytest.mark.integration
@pytest.mark.slow
def test_mission_with_a_5_s_cut_of_both_links_holds_then_resumes_to_the_goal(
    flight: LiveFlight,
) -> None:
    # the simulator's defaults: setpoint timeout 1 s -> HOLD, GCS heartbeat lost 3 s -> HOLD,
    # LAND only 5 s later: a 5 s cut leaves it holding, the GCS (stale limit 10 s) resumes
    run, sim, steps, truth = _fly(flight)
    wait_steps(steps, 100, 45)  # 10 s into the mission
    t_cut = time.time()
    _param_set_all(sim.ports, "SIM_CUT_S", 5.0, ack=False)  # both vehicles, both directions
    summary = summary_of(run, 60)
    time.sleep(1.0)
    sim.stop()
    stats = json.loads(next(ln for ln in sim.lines if "sim_stats" in ln))
    metrics = _assert_clean_and_safe(summary, steps, truth)
    assert summary["status"] == "goal_reached", summary
    assert summary["resumes"] >= 1 and 4.0 < summary["longest_silence_s"] < 10.0, summary
    # the cut took effect on both vehicles, both directions
    for v in stats["sim_stats"]:
        assert v["uplink"]["cut"] > 0 and v["downlink"]["cut"] > 100, v
    # the GCS kept predicting from the newest measurement: its age and the set grow
    lines = list(read_jsonl(steps))
    during = [ln for ln in lines if t_cut + 0.5 < ln["t_unix"] < t_cut + 5.0 and ln["intruders"]]
    assert len(during) >= 10
    ages = np.array([ln["intruders"][0]["age_s"] for ln in during])
    size = np.array([np.trace(np.array(ln["predicted_sets"][0]["shape_m2"])) for ln in during])
    assert np.all(np.diff(ages) > 0) and np.all(np.diff(size) > 0)
    # ... and did not fly a plan from the stale own state: it held from the gap on
    ph = _cut_phases(lines, t_cut)
    assert ph["t_gap0"] < t_cut + 1.0
    assert all(ln["command"]["source"] == "hold" for ln in ph["gap"])
    assert all(ln["command"]["vel_ned_m_s"] == [0.0, 0.0, 0.0] for ln in ph["gap"])
    # the vehicle, without setpoints, holds: from the setpoint timeout (1 s) on it stops
    own = [r for r in read_jsonl(truth) if r["sysid"] == 1]
    t_own = np.array([r["t_unix"] for r in own])
    speed = np.linalg.norm(np.array([r["vel_ned_m_s"] for r in own]), axis=1)
    held = (t_own > t_cut + 3.0) & (t_own < t_cut + 5.0)
    assert held.sum() > 20 and float(speed[held].max()) < 0.3, float(speed[held].max())
    # the link back, the mission resumed within a few steps and flew on to the goal
    assert ph["t_resumed"] is not None and ph["t_resumed"] - ph["t_back"] < 2.0, ph
    moving = (t_own > ph["t_resumed"] + 1.0) & (t_own < ph["t_resumed"] + 3.0)
    assert float(speed[moving].max()) > 0.5
    assert own[-1]["pos_ned_m"][2] < -thesis.ALTITUDE_M + 1.0  # left holding in the air
    print(
        json.dumps(
            {
                "summary": summary,
                "metrics": metrics,
                "cut_stats": stats,
                "t_gap_from_cut_s": ph["t_gap0"] - t_cut,
                "t_back_from_cut_s": ph["t_back"] - t_cut,
                "resume_after_link_back_s": ph["t_resumed"] - ph["t_back"],
                "ages": ages.tolist()[::5],
                "trace_m2": size.tolist()[::5],
                "hold_speed_max": float(speed[held].max()),
            }
        )
    )


@pytest.mark.integration
@pytest.mark.slow
def test_cut_longer_than_the_vehicle_failsafe_ends_the_mission_without_overriding_it(
    flight: LiveFlight,
) -> None:
    # GCS failsafe at 1.5 s, LAND 1 s later: the vehicle is landing when the 5 s cut ends
    run, sim, steps, truth = _fly(
        flight,
        "--param",
        "FS_GCS_TIMEOUT=1.5",
        "--param",
        "FS_GCS_LAND_S=1",
    )
    wait_steps(steps, 60, 45)
    t_cut = time.time()
    _param_set_all(sim.ports, "SIM_CUT_S", 5.0, ack=False)
    summary = summary_of(run, 60)
    time.sleep(2.0)
    sim.stop()
    metrics = _assert_clean_and_safe(summary, steps, truth)
    assert summary["status"] == "vehicle_failsafe", summary
    assert "LAND" in summary["reason"] and summary["resumes"] == 0, summary
    lines = list(read_jsonl(steps))
    ph = _cut_phases(lines, t_cut)
    assert all(ln["command"]["source"] == "hold" for ln in lines if ln["t_unix"] >= ph["t_gap0"])
    # the GCS ended the mission within a step or two of the heartbeat that repeats the LAND
    # (a change of mode is believed once repeated, gcs.link.tracker: one heartbeat period,
    # 1 s, after it first heard the vehicle again)
    repeat_s = 1.0
    assert lines[-1]["t_unix"] - ph["t_back"] < 1.5 + repeat_s, (lines[-1]["t_unix"], ph["t_back"])
    # and the vehicle went on landing: no mode command or hold from the GCS stopped it
    own = [r for r in read_jsonl(truth) if r["sysid"] == 1]
    z_end = own[-1]["pos_ned_m"][2]
    z_cut_end = next(r["pos_ned_m"][2] for r in own if r["t_unix"] > t_cut + 5.0)
    assert z_end > z_cut_end + 1.0, (z_cut_end, z_end)  # lower (NED z grows downwards)
    print(
        json.dumps(
            {
                "summary": summary,
                "metrics": metrics,
                "t_back_from_cut_s": ph["t_back"] - t_cut,
                "z_cut_end": z_cut_end,
                "z_end": z_end,
            }
        )
    )
