"""``gcs.experiments.evaluate`` on small synthetic step and truth logs (real files, real CLI)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from gcs.cli import main as cli
from gcs.experiments.evaluate import COLLISION_DISTANCE_M, TruthTable, evaluate
from gcs.steplog import StepLogWriter, read_jsonl

T0 = 1_800_000_000.0
DT = 0.1
OWN, INTR = 1, 2


def _truth(n: int, gap_m: float, rng: np.random.Generator) -> list[dict[str, Any]]:
    """Intruder flying north at 2 m/s; own vehicle ``gap_m`` east of it, both sampled at 50 Hz."""
    out = []
    for i in range(n):
        t = T0 + 0.02 * i + rng.uniform(0, 1e-4)
        p_i = [2.0 * (t - T0), 0.0, -10.0]
        out.append(
            {
                "t_unix": t,
                "t_sim": t - T0,
                "sysid": INTR,
                "pos_ned_m": p_i,
                "vel_ned_m_s": [2.0, 0.0, 0.0],
            }
        )
        out.append(
            {
                "t_unix": t,
                "t_sim": t - T0,
                "sysid": OWN,
                "pos_ned_m": [p_i[0], gap_m, -10.0],
                "vel_ned_m_s": [2.0, 0.0, 0.0],
            }
        )
    return out


def _steps(n: int, *, center_offset_m: float, radius_m: float, gap_m: float) -> list[dict]:
    """Step records whose predicted sets are balls around the (offset) true intruder position."""
    recs = []
    for k in range(n):
        t = T0 + 1.0 + k * DT
        sets = []
        for j in range(1, 4):
            tj = t + j * DT
            c = [2.0 * (tj - T0) + center_offset_m, 0.0, -10.0]
            sets.append(
                {
                    "sysid": INTR,
                    "t_unix": tj,
                    "center_ned_m": c,
                    "shape_m2": (radius_m**2 * np.eye(3)).tolist(),
                }
            )
        recs.append(
            {
                "t_unix": t,
                "step": 50 + k,
                "own": {
                    "sysid": OWN,
                    "pos_ned_m": [2.0 * (t - 0.2 - T0), gap_m, -10.0],
                    "t_unix": t - 0.2,
                    "meas_step_t_unix": t - 0.2,
                },
                "predicted_sets": sets,
                "own_predicted": {
                    "t_unix": t + 0.2,
                    "pos_ned_m": [2.0 * (t + 0.2 - T0) + 0.1, gap_m, -10.0],
                },
                "delays": {"downlink_ms": 205.0 + (k % 3)},
            }
        )
    return recs


@pytest.mark.parametrize(
    ("offset_m", "radius_m", "expected_rate"),
    [(0.0, 0.5, 1.0), (0.3, 0.5, 1.0), (0.8, 0.5, 0.0), (0.0, 1e-3, 1.0)],
)
def test_containment_rate_of_balls_around_the_truth(
    offset_m: float, radius_m: float, expected_rate: float
) -> None:
    rng = np.random.default_rng(5)
    truth = TruthTable(_truth(300, 3.0, rng))
    res = evaluate(
        _steps(20, center_offset_m=offset_m, radius_m=radius_m, gap_m=3.0), truth, downlink_ms=200.0
    )
    assert res["containment_rate"] == pytest.approx(expected_rate)
    assert res["sets_evaluated"] == 60
    assert res["steps_evaluated"] == 20
    assert res["min_separation_m"] == pytest.approx(3.0, abs=1e-9)
    assert res["collision"] is False
    assert res["own_prediction_error_m_mean"] == pytest.approx(0.1, abs=1e-6)
    assert res["own_measurement_error_m_max"] == pytest.approx(0.0, abs=1e-6)
    assert res["downlink_delay_error_ms"] == pytest.approx(6.0)


def test_sets_outside_the_truth_span_are_not_evaluated_and_collisions_are_flagged() -> None:
    rng = np.random.default_rng(6)
    truth = TruthTable(_truth(60, 0.3, rng))  # 1.2 s of truth: steps from T0 + 1 s barely fit
    res = evaluate(_steps(20, center_offset_m=0.0, radius_m=0.5, gap_m=0.3), truth)
    assert 0 < res["sets_evaluated"] < 60
    assert res["containment_rate"] == 1.0
    assert res["min_separation_m"] == pytest.approx(0.3, abs=1e-9)
    assert res["min_separation_m"] < COLLISION_DISTANCE_M and res["collision"] is True
    assert res["downlink_delay_error_ms"] is None


def test_truth_interpolates_linearly_and_is_nan_outside() -> None:
    tt = TruthTable(
        [
            {"t_unix": 10.0, "sysid": 3, "pos_ned_m": [0.0, 0.0, 0.0]},
            {"t_unix": 12.0, "sysid": 3, "pos_ned_m": [2.0, -4.0, 1.0]},
        ]
    )
    np.testing.assert_allclose(tt.position(3, 11.0), [1.0, -2.0, 0.5])
    assert np.all(np.isnan(tt.position(3, 12.5)))
    assert np.all(np.isnan(tt.position(9, 11.0)))


def test_cli_json_joins_real_files(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rng = np.random.default_rng(7)
    log, truth = tmp_path / "steps.jsonl", tmp_path / "truth.jsonl"
    with StepLogWriter(log) as w:
        for rec in _steps(10, center_offset_m=0.0, radius_m=0.5, gap_m=2.0):
            w.write(rec)
    truth.write_text("".join(json.dumps(r) + "\n" for r in _truth(200, 2.0, rng)) + '{"torn')
    assert len(list(read_jsonl(log))) == 10
    code = cli.main(
        ["evaluate", "--log", str(log), "--truth", str(truth), "--downlink-ms", "200", "--json"]
    )
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert code == 0
    for key in (
        "containment_rate",
        "steps_evaluated",
        "min_separation_m",
        "collision",
        "downlink_delay_error_ms",
    ):
        assert key in out
    assert out["containment_rate"] == 1.0 and out["steps_evaluated"] == 10
