"""The thesis experiments on DAQP (issue 19): ``scenario thesis --solver daqp`` flies the
Clarabel paths to within 0.05 m, and every result keeps its verdict."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gcs.cli.main import main
from gcs.experiments.loop import run_thesis, summary_row

PATH_TOLERANCE_M = 0.05


def _verdicts(row: dict[str, object]) -> dict[str, object]:
    """What a run says, as yes/no: the safety verdicts, the goal, full containment, and
    whether it had steps without a plan (tracking: stops)."""
    out = {k: row[k] for k in ("collision", "violation") if k in row}
    out["contained"] = row["contain"] == 1.0
    out["any_infeasible"] = int(row["infeasible"]) > 0  # type: ignore[call-overload]
    if "goal" in row:
        out["goal"] = row["goal"]
    if "stops" in row:
        out["any_stop"] = int(row["stops"]) > 0  # type: ignore[call-overload]
    return out


@pytest.mark.slow
def test_the_thesis_experiments_fly_the_same_on_daqp() -> None:
    clarabel = run_thesis()
    daqp = run_thesis(solver="daqp")
    for want, got in zip(
        clarabel[0] + clarabel[1], daqp[0] + daqp[1], strict=True
    ):  # avoidance d = 1..4, tracking (1,1), (2,2), (3,1), (1,1) on the other model
        # DAQP flew every step it did not hand to Clarabel; Clarabel flew all without it
        by = got.metrics["steps_by_solver"]
        assert by["daqp"] == got.metrics["steps"] - got.metrics["solver_fallbacks"] > 0, by
        assert want.metrics["steps_by_solver"] == {"clarabel": want.metrics["steps"]}
        assert got.own_pos_ned_m.shape == want.own_pos_ned_m.shape
        gap = np.linalg.norm(got.own_pos_ned_m - want.own_pos_ned_m, axis=1).max()
        assert gap <= PATH_TOLERANCE_M, (summary_row(want), gap)
        assert _verdicts(summary_row(got)) == _verdicts(summary_row(want))
        # DAQP hands Clarabel only steps that have no plan
        assert got.metrics["solver_fallbacks"] <= got.metrics["infeasible_steps"]


def test_scenario_says_which_solver_it_flew(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["scenario", "avoidance", "--solver", "daqp", "--json"]) == 0
    m = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert m["solver"] == "daqp" and m["steps_by_solver"]["daqp"] > 0
    assert m["goal_reached"] is True and m["collision"] is False
    assert m["min_separation_m"] >= m["safety_radius_m"] and m["containment_rate"] == 1.0
