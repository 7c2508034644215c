"""The offline avoidance scenario with several intruders (issue 9), in-process and via the CLI."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from gcs.core.mission import MissionConfig
from gcs.experiments import loop
from gcs.experiments.loop import LoopConfig, run_multi
from tests.helpers.runs import delaygcs_output
from vehicle_sim.scenarios import multi_intruder_specs


@pytest.mark.parametrize("delay", [1, pytest.param(3, marks=pytest.mark.slow)])
def test_three_intruders_goal_reached_no_collision_full_containment(delay: int) -> None:
    result = run_multi(3, delay, delay)
    m = result.metrics
    assert m["goal_reached"] and not m["collision"]
    assert m["infeasible_steps"] == 0
    assert m["n_intruders"] == 3 and [r["sysid"] for r in m["intruders"]] == [2, 3, 4]
    for r in m["intruders"]:
        assert r["containment_rate"] == 1.0, r
        assert not r["collision"] and r["min_separation_m"] >= m["safety_radius_m"], r
    # a real multi-intruder encounter: the plan was bound by the half-spaces of several
    # intruders (the crosser and the holder; the thesis intruder is passed wide once the
    # drone has dodged the crosser, its rows never tight)
    constraining = [r["sysid"] for r in m["intruders"] if r["constrained_steps"] > 0]
    assert len(constraining) >= 2, m["intruders"]
    assert m["min_separation_m"] == min(r["min_separation_m"] for r in m["intruders"])
    # the true separations agree with the paths the result carries
    for r in m["intruders"]:
        path = result.intruders_pos_ned_m[r["sysid"]]
        sep = np.linalg.norm(result.own_pos_ned_m - path, axis=1).min()
        assert sep == pytest.approx(r["min_separation_m"])
    # one half-space (row) per intruder at every step, and one predicted set per plan step
    snap = result.snapshots[-1]
    assert len(snap["halfspaces"]) == 3
    assert {k: len(v) for k, v in snap["horizon_sets"].items()} == {2: 9, 3: 9, 4: 9}


def test_one_intruder_of_the_multi_geometry_is_the_thesis_run() -> None:
    # K = 1 through the general path is the thesis avoidance run: the same intruder flight
    # and the same closed loop, exactly (offline no solve is cut by the clock)
    multi = run_multi(1, 1, 1)
    single = loop.run_avoidance(1, 1)
    np.testing.assert_array_equal(multi.intruder_pos_ned_m, single.intruder_pos_ned_m)
    np.testing.assert_array_equal(multi.own_pos_ned_m, single.own_pos_ned_m)
    assert "intruders" not in single.metrics


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"intruders": ()}, "must not be empty"),
        (
            {"intruders": multi_intruder_specs(2), "mission": MissionConfig(kind="tracking")},
            "kind='avoidance'",
        ),
        ({"intruders": multi_intruder_specs(1) * 2}, "duplicate sysids"),
    ],
)
def test_loop_config_rejects_bad_intruder_lists(kwargs: dict[str, object], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        LoopConfig(**kwargs)  # type: ignore[arg-type]


@pytest.mark.parametrize("n", [0, 4])
def test_builtin_geometry_bounds(n: int) -> None:
    with pytest.raises(ValueError, match=r"1\.\.3"):
        multi_intruder_specs(n)


def test_cli_avoidance_with_three_intruders_writes_plot_and_set_figure(tmp_path: Path) -> None:
    m = json.loads(
        delaygcs_output(
            "scenario", "avoidance", "--intruders", "3", "--json", "--out", str(tmp_path)
        )
    )
    for key in (
        "goal_reached",
        "collision",
        "min_separation_m",
        "containment_rate",
        "path_length_m",
        "solve_ms_p99",
        "n_intruders",
        "intruders",
    ):
        assert key in m, key
    assert m["goal_reached"] and not m["collision"] and m["containment_rate"] == 1.0
    assert all(r["containment_rate"] == 1.0 for r in m["intruders"])
    for key in ("figure", "sets_figure"):
        assert Path(m[key]).stat().st_size > 10_000
    table = delaygcs_output("scenario", "multi", "--out", str(tmp_path / "multi"))
    assert "per intruder" in table and "sets figure written" in table
