"""The thesis experiments through the CLI, asserted on the numbers the commands write.

Issue 2 acceptance 7 (Figs. 2.2/2.3 sizes) and issue 3 acceptance 5 (Table 3.1
avoidance for delays 1-4, tracking for (1,1), (2,2), (3,1)).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from itertools import pairwise
from pathlib import Path
from typing import Any

import pytest

from gcs.experiments.loop import WALL_CLOCK_METRICS
from tests.helpers.runs import delaygcs_output


def test_prediction_scenario_sizes_from_written_files(tmp_path: Path) -> None:
    tau = 4
    out = delaygcs_output(
        "scenario", "prediction", "--delay-steps", str(tau), "--steps", "20", "--out", str(tmp_path)
    )
    assert "prediction.png" in out
    assert (tmp_path / "prediction.png").stat().st_size > 10_000
    rows = json.loads((tmp_path / "prediction_sizes.json").read_text())["rows"]
    assert [r["step"] for r in rows] == list(range(1, 21))
    ds_area = [r["ds_area_m2"] for r in rows]
    ic_area = [r["ic_area_m2"] for r in rows]
    ds_vol = [r["ds_volume_m3"] for r in rows]
    # delayed-state sets: constant once tau steps have passed (Fig. 2.3) ...
    after = ds_area[tau - 1 :]
    assert max(after) == pytest.approx(min(after), rel=1e-9)
    assert max(ds_vol[tau - 1 :]) == pytest.approx(min(ds_vol[tau - 1 :]), rel=1e-9)
    # ... and growing before
    assert all(b > a for a, b in pairwise(ds_area[:tau]))
    # initial-condition sets keep growing (Fig. 2.2), and equal the delayed ones up to tau
    assert all(b > a for a, b in pairwise(ic_area))
    assert ic_area[:tau] == pytest.approx(ds_area[:tau], rel=1e-9)
    assert ic_area[-1] > 100 * ds_area[-1]
    csv_lines = (tmp_path / "prediction_sizes.csv").read_text().splitlines()
    assert csv_lines[0].startswith("step,t_s,ic_area_m2")
    assert len(csv_lines) == 21


@pytest.mark.slow
def test_avoidance_thesis_delays_reach_goal_safely_and_longer_with_delay(tmp_path: Path) -> None:
    results = []
    for d in (1, 2, 3, 4):
        out = delaygcs_output(
            "scenario",
            "avoidance",
            "--uplink-steps",
            str(d),
            "--downlink-steps",
            str(d),
            "--json",
            "--out",
            str(tmp_path),
        )
        m = json.loads(out)
        for key in (
            "goal_reached",
            "collision",
            "min_separation_m",
            "safety_radius_m",
            "path_length_m",
            "steps",
            "infeasible_steps",
            "solve_ms_median",
            "solve_ms_p99",
        ):
            assert key in m, key
        assert m["goal_reached"] is True
        assert m["collision"] is False
        assert m["min_separation_m"] >= m["safety_radius_m"]
        assert m["violation"] == "none"  # and the run says so
        assert m["containment_rate"] == 1.0
        results.append(m)
    paths = [m["path_length_m"] for m in results]
    assert all(b >= a for a, b in pairwise(paths)), paths
    assert (tmp_path / "avoidance_u4_d4.png").exists()


@pytest.mark.slow
def test_tracking_never_collides_and_slows_with_delay() -> None:
    speeds = {}
    runs = {}
    for u, d in ((1, 1), (2, 2), (3, 1)):
        m = json.loads(
            delaygcs_output(
                "scenario",
                "tracking",
                "--uplink-steps",
                str(u),
                "--downlink-steps",
                str(d),
                "--json",
            )
        )
        for key in ("mean_speed_m_s", "mean_gap_m", "stops", "min_separation_m", "collision"):
            assert key in m, key
        assert m["collision"] is False
        assert m["min_separation_m"] >= m["safety_radius_m"]
        assert m["containment_rate"] == 1.0
        speeds[(u, d)] = m["mean_speed_m_s"]
        runs[(u, d)] = m
    assert speeds[(2, 2)] <= speeds[(1, 1)]
    # (3, 1) flies as (2, 2) (issue 18 point 7): the own state is predicted exactly to the
    # instant the command acts (Eq. 3.15, gcs/core/compensation.py), the intruder's set
    # tau_u + tau_d + j steps past its measurement, the tracking reference lags
    # tau_u + tau_d + N steps: the plan sees the delays only through their sum
    flown = ("min_separation_m", "path_length_m", "mean_speed_m_s", "mean_gap_m", "control_effort")
    for key in flown:
        assert runs[(3, 1)][key] == pytest.approx(runs[(2, 2)][key], rel=1e-6, abs=1e-9), key
    assert runs[(3, 1)]["stops"] == runs[(2, 2)]["stops"]


def _twice(*args: str) -> tuple[str, str]:
    """Run ``delaygcs ARGS`` in two processes at once (different hash seeds, both cores
    busy, so the clock and the load differ between them); both outputs."""
    procs = [
        subprocess.Popen(
            [sys.executable, "-m", "gcs.cli", *args, *extra],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env={**os.environ, "PYTHONHASHSEED": seed},
        )
        for seed, extra in (("1", ("--out", "run1")), ("2", ("--out", "run2")))
    ]
    outs = []
    for proc in procs:
        out, err = proc.communicate(timeout=300)
        assert proc.returncode == 0, err
        outs.append(out)
    return outs[0], outs[1]


def _without_wall_clock(metrics: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in metrics.items() if k not in WALL_CLOCK_METRICS}


def test_avoidance_scenario_is_the_same_run_after_run(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # no solver time limit offline: every metric but the measured solve times is identical
    monkeypatch.chdir(tmp_path)
    first, second = (json.loads(out) for out in _twice("scenario", "avoidance", "--json"))
    assert set(first) == set(second) and set(WALL_CLOCK_METRICS) <= set(first)
    for m in (first, second):
        m.pop("figure")
    assert _without_wall_clock(first) == _without_wall_clock(second)
    assert (tmp_path / "run1" / "avoidance_u1_d1.png").exists()


@pytest.mark.slow
def test_thesis_report_is_the_same_run_after_run(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    first, second = (json.loads(out) for out in _twice("scenario", "thesis", "--json"))
    for a, b in zip(first["rows"], second["rows"], strict=True):
        a.pop("solve_p99_ms")
        b.pop("solve_p99_ms")
        assert a == b
    # the report differs only in its section of solver times
    reports = [(tmp_path / f"run{i}" / "thesis_report.md").read_text() for i in (1, 2)]
    head = [r.split("## Solver time on this machine")[0] for r in reports]
    assert head[0] == head[1] and "## Tracking" in head[0]
    # every figure is in the report, captioned with the thesis figure it reproduces
    # (issue 18 point 6), and written beside it
    report = reports[0]
    for figure in ("Figs. 2.2 and 2.3", "Fig. 2.3", "Fig. 3.3", "Fig. 3.4", "Fig. A.2"):
        assert figure in report, figure
    for figure in ("3.6", "3.7", "3.8", "3.9"):
        assert f"(cf. thesis Fig. {figure})" in report, figure
    images = [line.split("(")[-1].rstrip(")") for line in report.splitlines() if line[:2] == "!["]
    assert len(images) == 4 + 4 + 4  # avoidance, tracking, sets and half-spaces
    for name in images:
        assert (tmp_path / "run1" / name).stat().st_size > 10_000, name
