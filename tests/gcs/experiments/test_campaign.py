"""The Monte Carlo safety campaign (:mod:`gcs.experiments.campaign`, ``delaygcs campaign``).

Acceptance 5 of issue 8: ``delaygcs campaign --missions 200`` on a Dask
LocalCluster of 2 workers; the report's numbers are read back and checked
(0 collisions, 100 % containment). The controlled drone is the simulator's
autopilot on the 6-DOF plant; intruders fly up to 3.5 m/s.
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from gcs import thesis
from gcs.cli import campaign as campaign_cli
from gcs.core.sets import Ellipsoid
from gcs.experiments.campaign import (
    BEHAVIOURS,
    CAMPAIGN_MISSION,
    ENCOUNTER_DISTANCE_M,
    CampaignConfig,
    _newest_available,
    _sampling,
    draw_mission,
    run_batch,
    run_mission,
    summarise,
)
from gcs.experiments.tally import contained


@pytest.mark.parametrize("index", range(0, 400, 7))
def test_drawn_missions_are_deterministic_and_in_range(index: int) -> None:
    cfg = CampaignConfig(seed=3)
    spec = draw_mission(index, cfg)
    assert spec == draw_mission(index, cfg)
    assert spec != draw_mission(index, CampaignConfig(seed=4))
    assert 1 <= spec.uplink_steps <= 4 and 1 <= spec.downlink_steps <= 4
    assert 0.0 <= spec.jitter_p <= cfg.jitter_p_max and 0.0 <= spec.loss_p <= cfg.loss_p_max
    assert spec.behaviour in BEHAVIOURS
    route = float(np.linalg.norm(np.subtract(spec.goal_ned_m, spec.own_start_ned_m)))
    assert cfg.route_m[0] - 1e-9 <= route <= cfg.route_m[1] + 1e-9


def test_every_behaviour_is_drawn() -> None:
    cfg = CampaignConfig(seed=0)
    assert {draw_mission(i, cfg).behaviour for i in range(60)} == set(BEHAVIOURS)


def test_intruders_faster_than_the_drone_are_drawn() -> None:
    cfg = CampaignConfig(seed=0)
    speeds = np.array([draw_mission(i, cfg).intruder_cruise_m_s for i in range(200)])
    assert speeds.max() <= 3.5 and speeds.min() >= 1.0
    fast = [draw_mission(i, cfg).behaviour for i in np.flatnonzero(speeds > 3.0)]
    assert len(fast) > 10 and {"line", "waypoints"} <= set(fast)


@pytest.mark.parametrize(
    ("rate_hz", "expected"),
    [(400.0, (40, 2, 1)), (200.0, (20, 1, 1)), (100.0, (10, 1, 2)), (50.0, (5, 1, 4))],
)
def test_physics_sampling(rate_hz: float, expected: tuple[int, int, int]) -> None:
    """(ticks per step, ticks per separation sample, intruder substeps per sample)."""
    assert _sampling(0.1, 1.0 / rate_hz) == expected


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"physics_rate_hz": 300.0}, "physics tick"),
        ({"physics_rate_hz": 0.0}, "physics_rate_hz"),
        ({"mission": replace(CAMPAIGN_MISSION, model="hexacopter")}, "model"),  # type: ignore[arg-type]
        ({"intruder_cruise_m_s": (2.0, 1.0)}, "intruder_cruise_m_s"),
        ({"delay_steps": (3, 1)}, "delay_steps"),
        ({"mission": replace(CAMPAIGN_MISSION, horizon_steps=61)}, "horizon_steps"),
        ({"mission": replace(CAMPAIGN_MISSION, kind="tracking")}, "avoidance"),
    ],
)
def test_config_rejects_bad_values(kwargs: dict[str, object], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        CampaignConfig(**kwargs)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("arrive", "lost", "expected"),
    [
        # delay 2, nothing lost: at k the newest is k - 2
        ([2, 3, 4, 5, 6], [0, 0, 0, 0, 0], [-1, -1, 0, 1, 2]),
        # step 1 lost: the GCS keeps step 0 one step longer
        ([2, 3, 4, 5, 6], [0, 1, 0, 0, 0], [-1, -1, 0, 0, 2]),
        # jitter: step 1 arrives late (4) after step 2 (4): newest is 2, never back to 1
        ([2, 4, 4, 5, 6], [0, 0, 0, 0, 0], [-1, -1, 0, 0, 2]),
        # reordered: step 2 arrives before step 1; step 1's late arrival changes nothing
        ([1, 4, 3, 4, 5], [0, 0, 0, 0, 0], [-1, 0, 0, 2, 3]),
    ],
)
def test_newest_available_measurement(
    arrive: list[int], lost: list[int], expected: list[int]
) -> None:
    got = _newest_available(np.array(arrive), np.array(lost, dtype=bool), len(expected))
    assert got.tolist() == expected


def test_containment_check_matches_ellipsoid_contains() -> None:
    rng = np.random.default_rng(11)
    n = 200
    centers = rng.normal(size=(n, 3))
    m = rng.normal(size=(n, 3, 3))
    shapes = m @ np.swapaxes(m, 1, 2) + 0.1 * np.eye(3)
    points = centers + rng.normal(scale=1.5, size=(n, 3))
    got = contained(centers, shapes, points)
    want = [
        Ellipsoid(center=c, shape=q).contains(p)
        for c, q, p in zip(centers, shapes, points, strict=True)
    ]
    assert got.tolist() == [bool(w) for w in want]
    assert 20 < int(got.sum()) < n - 20  # both outcomes occur


def test_one_mission_is_an_encounter_and_safe() -> None:
    out = run_mission(draw_mission(5, CampaignConfig(seed=0)))
    assert out.encounter and out.route_miss_m <= ENCOUNTER_DISTANCE_M
    assert not out.collision and out.containment_rate == 1.0
    assert out.checked > 100 and len(out.solve_ms) == sum(out.statuses.values())
    assert out.own_pos_ned_m is not None and out.own_pos_ned_m.shape == (out.steps_run + 1, 3)


@pytest.mark.parametrize("index", [5, 17])
def test_a_mission_with_noisy_positions_and_the_matching_bound_is_safe(index: int) -> None:
    """Algorithm 2 in the campaign (issue 18 point 3): positions through 0.2 m of noise, the
    delayed-output estimator with that bound; the same drawn mission as with Algorithm 1."""
    mission = replace(CAMPAIGN_MISSION, estimator="delayed_output", position_noise_m=0.2)
    config = CampaignConfig(seed=0, mission=mission)
    out = run_mission(draw_mission(index, config))
    assert out.spec.as_json()["estimator"] == "delayed_output"
    assert not out.collision and out.containment_rate == 1.0 and out.checked > 100
    assert out.estimator_resets == 0
    clean = run_mission(draw_mission(index, CampaignConfig(seed=0)))
    assert out.intruder_pos_ned_m is not None and clean.intruder_pos_ned_m is not None
    n = min(out.steps_run, clean.steps_run)  # each ends at its goal
    assert np.array_equal(out.intruder_pos_ned_m[:n], clean.intruder_pos_ned_m[:n])  # same draws


def test_head_on_circling_intruder_is_passed_safely_within_the_stopping_time_horizon() -> None:
    """Seed 0, mission 761: a circling intruder met head-on (closing at ~6.8 m/s).

    The campaign's horizon covers the time to stop from the speed cap at the MPC's
    acceleration bound, so a braking plan fits inside it
    (``gcs.experiments.campaign.HORIZON_STEPS``);
    the thesis' 9 steps do not. That the 9-step horizon collided in this mission is one
    closed loop's outcome (``delaygcs campaign --missions 1000 --horizon-steps 9``), not
    asserted here; passing it safely at the default is what the method must do.
    """
    cfg = CampaignConfig(missions=1000)
    mpc = cfg.mission.mpc_config()
    stop_s = mpc.max_speed_m_s / mpc.max_acc_m_s2
    assert cfg.mission.horizon_steps * mpc.dt_s >= stop_s - 1e-9 > 9 * mpc.dt_s
    default = run_mission(draw_mission(761, cfg))
    assert not default.collision and default.containment_rate == 1.0
    assert default.min_separation_m >= thesis.SAFETY_RADIUS_M


def test_the_drone_is_flown_by_the_autopilot_on_the_6dof_plant() -> None:
    """Not the MPC's model: the flown path differs from the plan's, and the rate matters little."""
    spec = draw_mission(7, CampaignConfig(seed=1))
    out = run_mission(spec)
    assert out.own_pos_ned_m is not None
    # the MPC's model would hold the altitude of a planar plan exactly; the autopilot's loops
    # on the 6-DOF plant do not
    alt_err = np.abs(out.own_pos_ned_m[:, 2] - spec.own_start_ned_m[2])
    assert alt_err.max() > 1e-4
    # the same missions at the live 400 Hz end the same, safely (the plant itself converges
    # at first order in its rate: tests/vehicle_sim/test_autopilot.py)
    for i in range(5):
        slow = run_mission(draw_mission(i, CampaignConfig(seed=1)))
        fast = run_mission(draw_mission(i, CampaignConfig(seed=1, physics_rate_hz=400.0)))
        assert fast.own_pos_ned_m is not None and slow.own_pos_ned_m is not None
        assert (fast.collision, fast.goal_reached) == (slow.collision, slow.goal_reached)
        for o in (slow, fast):
            assert o.min_separation_m >= thesis.SAFETY_RADIUS_M and o.containment_rate == 1.0


def test_summary_counts_what_the_missions_measured() -> None:
    cfg = CampaignConfig(missions=4, seed=2, keep_trajectories=False)
    outs = run_batch(range(4), cfg)
    s = summarise(outs, elapsed_s=2.0, workers=1)
    assert s["missions"] == 4 and s["missions_per_minute"] == pytest.approx(120.0)
    assert s["sets_checked"] == sum(o.checked for o in outs)
    assert s["control_steps"] == sum(len(o.solve_ms) for o in outs)
    assert s["min_separation_m"]["min"] == min(o.min_separation_m for o in outs)
    assert sum(s["behaviours"].values()) == 4


def test_progress_line() -> None:
    line = campaign_cli.progress_line(50, 200, 10.0)
    assert line.startswith("[" + "#" * 8 + "." * 22 + "]")
    assert " 50/200 missions" in line and "300 missions/min" in line


@pytest.mark.slow
def test_campaign_cli_200_missions_on_a_local_cluster_of_2(tmp_path: Path) -> None:
    """Acceptance 5: the CLI on Dask, report read back: 0 collisions, 100 % containment."""
    pytest.importorskip("dask.distributed")
    parser = argparse.ArgumentParser()
    campaign_cli.add_arguments(parser)
    args = parser.parse_args(
        ["--missions", "200", "--workers", "2", "--out", str(tmp_path), "--seed", "8"]
    )
    assert campaign_cli.run(args) == 0
    report = json.loads((tmp_path / "campaign.json").read_text())
    s = report["summary"]
    assert s["missions"] == 200 and len(report["missions"]) == 200
    assert s["workers"] == 2
    assert s["collisions"] == 0
    assert s["containment_rate"] == 1.0 and s["sets_checked"] > 100_000
    assert s["encounters"] >= 190  # an actual encounter in (nearly) every mission
    assert s["min_separation_m"]["min"] > 0.45
    # the summary tells every mission that came inside the safety radius (issue 20)
    inside = sum(m["min_separation_m"] < s["safety_radius_m"] for m in report["missions"])
    assert s["below_safety_radius"] == inside
    assert math.isfinite(s["missions_per_minute"])
    assert sorted(m["index"] for m in report["missions"]) == list(range(200))
    md = (tmp_path / "campaign.md").read_text()
    assert "| collisions | 0 |" in md and "| containment rate | 1 |" in md
    for png in ("campaign_histograms.png", "campaign_worst.png"):
        assert (tmp_path / png).stat().st_size > 10_000


@pytest.mark.slow
def test_campaign_on_a_running_scheduler() -> None:
    """``--scheduler tcp://...``: the same campaign on the workers of a running scheduler."""
    distributed = pytest.importorskip("dask.distributed")
    from gcs.experiments.campaign import run_campaign

    with distributed.LocalCluster(
        n_workers=1,
        threads_per_worker=1,
        processes=False,
        protocol="tcp",
        host="127.0.0.1",
        dashboard_address=":0",
    ) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        seen: list[int] = []
        outs, summary = run_campaign(
            CampaignConfig(missions=6, seed=1),
            scheduler=cluster.scheduler_address,
            batch_size=2,
            progress=lambda done, total, _t: seen.append(done),
        )
    assert [o.spec.index for o in outs] == list(range(6))
    assert seen == [2, 4, 6] and summary["workers"] == 1
    direct = run_batch(range(6), CampaignConfig(missions=6, seed=1))
    assert [o.min_separation_m for o in outs] == [o.min_separation_m for o in direct]
