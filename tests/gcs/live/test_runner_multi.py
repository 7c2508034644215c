"""Issue 9 in the runner: K intruders (telemetry and ADS-B), live delay floors, batched sets.

* the batched delayed-state path of :class:`gcs.core.mission.MissionCore` gives the same
  half-spaces and sets as one :func:`gcs.core.safety.halfspaces` call per intruder;
* ``delaygcs run --intruder 2,3 --intruder 4`` and the configuration limits;
* ADSB_VEHICLE datagrams relayed by the controlled vehicle become intruders keyed
  by :func:`gcs.link.adsb.intruder_key`; live floors (``set_delay_floors``);
* acceptance 1 (integration, real UDP on 127.0.0.1): three intruders, two by
  telemetry and one only as ADS-B traffic, cross the route: goal reached, no
  collision, 100 % containment for every intruder (truth log);
* acceptance 2 (integration): the downlink delay goes 100 -> 400 ms mid-mission
  (PARAM_SET SIM_LAT_DN_MS to the simulated vehicles + the runner's live floor
  update, what ``PUT /link`` does): no collision, the planner's downlink steps
  follow within 2 s, containment stays 100 %.
"""

from __future__ import annotations

import argparse
import asyncio
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from gcs import thesis
from gcs.cli import run as run_cli
from gcs.core.compensation import CommandHistory
from gcs.core.mission import IntruderMeasurement, MissionConfig, MissionCore, OwnMeasurement
from gcs.core.safety import Method
from gcs.experiments.evaluate import COLLISION_DISTANCE_M, TruthTable, evaluate
from gcs.geo import Home, ned_to_global
from gcs.link.adsb import icao_of_key, intruder_key
from gcs.link.transport import Datagram
from gcs.live.config import RunnerConfig
from gcs.live.runner import MissionRunner
from gcs.steplog import read_jsonl
from tests.conftest import LOCALHOST
from tests.helpers.runs import LiveFlight, runner_config
from vehicle_sim.adsb import SIM_ICAO_BASE, icao_of_sysid
from vehicle_sim.telemetry import home_position_message

# ---------------------------------------------------------------- batched sets


@pytest.mark.parametrize("method", ["tangent", "closest", "above", "behind"])
@pytest.mark.parametrize("model", ["double_integrator3", "quadrotor12"])
def test_batched_halfspaces_equal_the_per_intruder_ones(method: Method, model: str) -> None:
    rng = np.random.default_rng(9)
    cfg = MissionConfig(horizon_steps=20, n_intruders=10, halfspace_method=method, model=model)  # type: ignore[arg-type]
    batched, each = MissionCore(cfg), MissionCore(cfg)
    each.batched = False
    for k in range(20, 26):
        own = OwnMeasurement(
            state=np.r_[rng.normal(size=3) * 4, rng.normal(size=batched.nx - 3)], step=k - 1
        )
        ints = [
            IntruderMeasurement(
                sysid=2 + i,
                state=np.r_[rng.normal(size=3) * 6, rng.normal(size=3)],
                step=k - 1 - int(rng.integers(0, 40)),
            )
            for i in range(int(rng.integers(1, 11)))
        ]
        if method == "behind":
            ints[0] = IntruderMeasurement(sysid=2, state=np.r_[1.0, 2.0, -3.0, 0, 0, 0], step=k)
        a = batched.step(k, own, ints, CommandHistory(), 1)
        b = each.step(k, own, ints, CommandHistory(), 1)
        assert len(a.halfspaces) == len(b.halfspaces) == len(ints)
        for ha, hb in zip(a.halfspaces, b.halfspaces, strict=True):
            np.testing.assert_allclose(ha.normals, hb.normals, rtol=0, atol=1e-12)
            np.testing.assert_allclose(ha.offsets, hb.offsets, rtol=1e-12, atol=1e-9)
        for pa, pb in zip(a.predicted_sets, b.predicted_sets, strict=True):
            assert (pa.sysid, pa.target_step) == (pb.sysid, pb.target_step)
            np.testing.assert_allclose(pa.center_ned_m, pb.center_ned_m, rtol=0, atol=1e-9)
            np.testing.assert_allclose(pa.shape_m2, pb.shape_m2, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(a.u, b.u, rtol=0, atol=1e-6)


# ---------------------------------------------------------------- configuration


def _parse(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    run_cli.add_arguments(parser)
    return parser.parse_args(["avoidance", *argv])


@pytest.mark.parametrize(
    ("argv", "want"),
    [
        ((), [[2]]),
        (("--intruder", "2,3,4"), [[2, 3, 4]]),
        (("--intruder", "2,3", "--intruder", "5"), [[2, 3], [5]]),
    ],
)
def test_run_cli_takes_comma_separated_and_repeated_intruders(
    argv: tuple[str, ...], want: list[list[int]]
) -> None:
    args = _parse(*argv)
    assert (args.intruder or [[2]]) == want


def test_run_cli_rejects_bad_sysids() -> None:
    with pytest.raises(SystemExit):
        _parse("--intruder", "2,x")
    with pytest.raises(SystemExit):
        _parse("--intruder", "300")


def test_runner_config_limits_and_mpc_size() -> None:
    runner = MissionRunner(RunnerConfig(intruder_sysids=(2, 3), adsb_intruders=2))
    assert runner.mission_config.n_intruders == 4
    RunnerConfig(intruder_sysids=tuple(range(2, 12)))  # ten: allowed
    with pytest.raises(ValueError, match="at most 10"):
        RunnerConfig(intruder_sysids=tuple(range(2, 11)), adsb_intruders=2)
    with pytest.raises(ValueError, match="repeated"):
        RunnerConfig(intruder_sysids=(2, 2))
    with pytest.raises(ValueError, match="adsb_intruders"):
        RunnerConfig(adsb_intruders=-1)


def test_live_delay_floors() -> None:
    runner = MissionRunner(RunnerConfig(uplink_ms=100.0, downlink_ms=100.0))
    assert runner.delay_floors_ms == (100.0, 100.0)
    runner.set_delay_floors(downlink_ms=400.0)
    assert runner.delay_floors_ms == (100.0, 400.0)
    runner.set_delay_floors(uplink_ms=0.0)
    assert runner.delay_floors_ms == (0.0, 400.0)
    with pytest.raises(ValueError):
        runner.set_delay_floors(uplink_ms=float("nan"))
    assert runner.delay_floors_ms == (0.0, 400.0)


def _datagram(mav: mavlink2.MAVLink, msg: Any, rx_s: float) -> Datagram:
    return Datagram(
        data=msg.pack(mav), addr=(LOCALHOST, 14555), rx_time_s=rx_s, link="udpin:127.0.0.1:14550"
    )


def test_adsb_datagrams_become_keyed_intruders_on_the_grid() -> None:
    t0 = 1.7e9
    runner = MissionRunner(RunnerConfig(intruder_sysids=(), adsb_intruders=1), clock=lambda: t0)
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    home = Home(lat_deg=47.0, lon_deg=8.0, alt_m=500.0)
    target = np.array([30.0, -20.0, -10.0])
    lat, lon, alt = ned_to_global(target, home)
    icao = icao_of_sysid(4)
    adsb = mavlink2.MAVLink_adsb_vehicle_message(
        icao,
        round(lat * 1e7),
        round(lon * 1e7),
        mavlink2.ADSB_ALTITUDE_TYPE_PRESSURE_QNH,
        round(alt * 1e3),
        9000,
        200,
        0,
        b"SIM004",
        14,
        0,
        mavlink2.ADSB_FLAGS_VALID_COORDS
        | mavlink2.ADSB_FLAGS_VALID_ALTITUDE
        | mavlink2.ADSB_FLAGS_VALID_HEADING
        | mavlink2.ADSB_FLAGS_VALID_VELOCITY
        | mavlink2.ADSB_FLAGS_VERTICAL_VELOCITY_VALID,
        0,
    )
    # the runner takes the ground link's traffic while it flies; here it is fed directly
    runner.ingest_adsb(runner.ground.feed(_datagram(mav, adsb, t0)).events)  # no home: dropped
    assert runner.adsb.counters["no_home"] == 1
    hp = home_position_message(home)
    runner.ingest_adsb(runner.ground.feed(_datagram(mav, hp, t0)).events)
    runner.ingest_adsb(runner.ground.feed(_datagram(mav, adsb, t0)).events)
    assert runner.adsb.counters["accepted"] == 1
    dt = runner.dt_s
    k, t_origin = 100, t0 + 0.25 - 100 * dt  # step k is 0.25 s after reception
    got = runner._adsb_measurements(k, t_origin, np.zeros(3), min_age_s=0.1)
    assert len(got) == 1
    track, (pv, step, t_meas, age) = got[0]
    assert track.key == intruder_key(icao) and icao_of_key(track.key) == SIM_ICAO_BASE + 4
    # no downlink estimate yet: the report is the 100 ms floor old at reception, so
    # 0.35 s old at step k: ceil(0.35 s / 0.1 s) = 4 steps back
    assert step == k - 4
    # position carried back at the measured velocity to the grid instant of its step
    vel = np.array([0.0, 2.0, 0.0])  # heading 90 deg, 2 m/s, level
    np.testing.assert_allclose(pv[3:], vel, atol=1e-9)
    np.testing.assert_allclose(pv[:3], target - vel * (t_meas - (t_origin + step * dt)), atol=0.05)
    assert age == pytest.approx(0.35)


# ---------------------------------------------------------------- end to end


def per_intruder_metrics(steps_path: Path, truths: list[Path]) -> dict[int, dict[str, Any]]:
    """:func:`gcs.experiments.evaluate.evaluate` for each intruder key on its own, keyed by
    the sim sysid.

    An ADS-B key is mapped back to the simulated vehicle through its ICAO address
    (:func:`vehicle_sim.adsb.icao_of_sysid`).
    """
    truth = TruthTable(r for t in truths for r in read_jsonl(t))
    records = list(read_jsonl(steps_path))
    keys = sorted({int(p["sysid"]) for r in records for p in r["predicted_sets"]})
    out = {}
    for key in keys:
        icao = icao_of_key(key)
        sysid = key if icao is None else icao - SIM_ICAO_BASE
        only = [
            {
                **r,
                "predicted_sets": [
                    {**p, "sysid": sysid} for p in r["predicted_sets"] if int(p["sysid"]) == key
                ],
            }
            for r in records
        ]
        out[sysid] = evaluate(only, truth)
    return out


@pytest.mark.integration
@pytest.mark.slow
def test_three_intruders_one_only_by_adsb_goal_reached_safely_all_contained(
    flight: LiveFlight,
) -> None:
    run = flight.run(
        "avoidance",
        intruders="2,3",
        timeout_s=100,
        extra=(
            "--adsb-intruders",
            "1",
            "--adsb-ignore",
            f"{icao_of_sysid(2):X},{icao_of_sysid(3):X}",
            "--json",
        ),
    )
    flight.sim(
        vehicles="controlled,intruder,intruder,intruder",
        extra=(
            "--param",
            "SIM_INTR_PATH=2",
            "--param",
            "SIM_INTR_DELAY_S=9",
            "--vehicle-param",
            "1:SIM_ADSB_OUT=1",
            "--vehicle-param",
            "4:SIM_TELEM_OFF=1",
        ),
    )
    run.proc.wait(timeout=120)
    run.stop()
    assert run.proc.returncode == 0, "\n".join(run.lines[-40:])
    metrics = per_intruder_metrics(flight.steps, [flight.truth])
    assert sorted(metrics) == [2, 3, 4], metrics  # 4: its ADS-B key, mapped back
    for sysid, m in metrics.items():
        assert m["steps_evaluated"] >= 0.9 * m["steps_logged"] > 100, (sysid, m)
        assert m["containment_rate"] == 1.0, (sysid, m)
        assert m["collision"] is False, (sysid, m)
        assert m["min_separation_m"] >= COLLISION_DISTANCE_M, (sysid, m)
    lines = list(read_jsonl(flight.steps))
    adsb_key = intruder_key(icao_of_sysid(4))
    assert any(r["sysid"] == adsb_key for ln in lines for r in ln["intruders"])


async def _fly_with_delay_change(
    runner: MissionRunner, sim_sysids: tuple[int, ...], change_after_s: float, new_dn_ms: float
) -> tuple[Any, float]:
    """Fly; ``change_after_s`` into the loop raise the sims' downlink delay and the floor."""
    task = asyncio.create_task(runner.run())
    assert runner.config.log_dir is not None
    steps = runner.config.log_dir / "steps.jsonl"
    while not (steps.exists() and steps.stat().st_size > 0):
        if task.done():
            return await task, float("nan")
        await asyncio.sleep(0.05)
    await asyncio.sleep(change_after_s)
    t_change = runner._clock()
    runner.set_delay_floors(downlink_ms=new_dn_ms)
    assert runner.links is not None
    for sysid in sim_sysids:
        runner.links.send(sysid, runner.codec.param_set(sysid, "SIM_LAT_DN_MS", new_dn_ms))
    return await task, t_change


@pytest.mark.integration
@pytest.mark.slow
def test_downlink_100_to_400_ms_mid_mission_is_followed_and_stays_safe(flight: LiveFlight) -> None:
    config = runner_config(
        flight.gcs_port, uplink_ms=100.0, downlink_ms=100.0, timeout_s=100.0, log_dir=flight.log_dir
    )
    runner = MissionRunner(config)
    flight.sim(extra=("--param", "SIM_INTR_DELAY_S=9"))
    summary, t_change = asyncio.run(_fly_with_delay_change(runner, (1, 2), 3.0, 400.0))
    assert summary.status == "goal_reached", summary
    lines = list(read_jsonl(flight.steps))
    t = np.array([ln["t_unix"] for ln in lines])
    dn = np.array([ln["delays"]["downlink_steps"] for ln in lines])
    assert np.all(dn[t < t_change - 0.2] == 1), dn
    assert np.all(dn[t >= t_change + 2.0] >= 4), dn  # followed within 2 s
    # the measurement ages (vehicle timestamps, independent of the floor) follow too
    after = t >= t_change + 2.0
    own_age = np.array([ln["own"]["age_s"] for ln in lines])
    intr_age = np.array(
        [min((r["age_s"] for r in ln["intruders"]), default=np.inf) for ln in lines]
    )
    assert own_age[after].min() >= 0.38 and intr_age[after].min() >= 0.38
    # the measured downlink (not only the floor) reaches the new delay
    meas = np.array([ln["delays"]["downlink_ms"] or 0.0 for ln in lines])
    late = meas[t >= t_change + 4.0]
    assert late.size > 10 and np.median(late) == pytest.approx(400.0, abs=20.0), late
    m = per_intruder_metrics(flight.steps, [flight.truth])
    assert sorted(m) == [2]
    assert m[2]["containment_rate"] == 1.0 and m[2]["collision"] is False, m
    assert m[2]["min_separation_m"] >= thesis.SAFETY_RADIUS_M, m
