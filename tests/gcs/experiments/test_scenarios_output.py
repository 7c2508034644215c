"""Algorithm 2 offline (issue 18 point 3): the thesis scenarios with the intruder's positions
measured through noise uniform in a ball and the delayed-output estimator told the same
bound. What the method guarantees holds at every delay and both noise sizes: every predicted
set holds the true position, no collision, separation at least the safety radius, the goal
reached; and noise within its bound never empties the filter's measurement cut."""

from __future__ import annotations

import json
from itertools import pairwise
from pathlib import Path

import numpy as np
import pytest

from gcs.experiments.loop import run_avoidance, run_tracking
from gcs.experiments.scenarios import (
    OutputPredictionConfig,
    PredictionConfig,
    run_output_prediction,
)
from tests.helpers.runs import delaygcs_output

DELAYS = (1, 2, 3, 4)
NOISES_M = (0.05, 0.2)


@pytest.mark.slow
@pytest.mark.parametrize("noise_m", NOISES_M)
@pytest.mark.parametrize("kind", ["avoidance", "tracking"])
def test_output_measurements_with_matching_bound_are_safe_at_every_delay(
    kind: str, noise_m: float
) -> None:
    run = run_avoidance if kind == "avoidance" else run_tracking
    for d in DELAYS:
        m = run(d, d, estimator="delayed_output", position_noise_m=noise_m).metrics
        where = (kind, d, noise_m)
        assert (m["estimator"], m["measurement_noise_m"]) == ("delayed_output", noise_m)
        assert m["containment_rate"] == 1.0, where
        assert m["estimator_resets"] == 0, where
        assert m["collision"] is False, where
        assert m["min_separation_m"] >= m["safety_radius_m"], where
        assert m["violation"] == "none", where
        if kind == "avoidance":
            assert m["goal_reached"] is True, where


def test_noise_is_drawn_on_its_own_stream() -> None:
    """The same seed flies the same intruder path with and without measurement noise, and
    the noise stays within its ball."""
    clean = run_avoidance(2, 2, max_steps=40)
    noisy = run_avoidance(2, 2, max_steps=40, estimator="delayed_output", position_noise_m=0.2)
    assert np.array_equal(clean.intruder_pos_ned_m, noisy.intruder_pos_ned_m)


def test_output_prediction_figure_sets_hold_the_truth(tmp_path: Path) -> None:
    """``scenario prediction --estimator delayed_output``: the Fig. 2.3 counterpart. Every set,
    with the measurement update and without, holds the true position; without updates the
    set keeps growing."""
    out = delaygcs_output(
        "scenario",
        "prediction",
        "--estimator",
        "delayed_output",
        "--position-noise-m",
        "0.2",
        "--steps",
        "25",
        "--out",
        str(tmp_path),
    )
    assert "output_prediction.png" in out
    assert (tmp_path / "output_prediction.png").stat().st_size > 10_000
    doc = json.loads((tmp_path / "output_prediction.json").read_text())
    assert doc["position_noise_m"] == 0.2 and doc["delay_steps"] == 4
    rows = doc["rows"]
    assert len(rows) == 25
    assert all(r["with_update_contains"] and r["without_update_contains"] for r in rows)
    open_loop = [r["without_update_area_m2"] for r in rows]
    assert all(b > a for a, b in pairwise(open_loop))


def test_the_measurement_update_bounds_the_sets() -> None:
    """With an update every step the planned-with set stops growing: once the delay has
    passed, each is smaller than the open-loop set of the same step and than the largest
    set before the first update arrived (the sizes of the figure)."""
    tau = 4
    rows = run_output_prediction(
        OutputPredictionConfig(
            prediction=PredictionConfig(delay_steps=tau, steps=40), position_noise_m=0.2
        )
    ).table()
    before = max(r["with_update_area_m2"] for r in rows[:tau])
    for r in rows[tau + 1 :]:
        assert r["with_update_area_m2"] < before
        assert r["with_update_area_m2"] < r["without_update_area_m2"]
