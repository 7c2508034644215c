"""Pure parts of the service: step record -> /predictions body, the separation metric."""

from __future__ import annotations

import numpy as np
import pytest

from api.service import snapshot_public


def _record(rng: np.random.Generator, n: int, with_plan: bool) -> dict:
    normals = rng.normal(size=(n, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    shapes = [(m @ m.T + np.eye(3)).tolist() for m in rng.normal(size=(n, 3, 3))]
    rec = {
        "t_unix": 1000.0,
        "step": 60,
        "own": {
            "sysid": 1,
            "pos_ned_m": [0.0, 0.0, -10.0],
            "vel_ned_m_s": [1.0, 0.0, 0.0],
            "t_unix": 999.8,
            "age_s": 0.2,
            "meas_step": 58,
        },
        "intruders": [
            {
                "sysid": 2,
                "pos_ned_m": [3.0, 4.0, -10.0],
                "vel_ned_m_s": [0.0, 5.0, 0.0],
                "t_unix": 999.7,
                "age_s": 0.3,
                "meas_step": 57,
            }
        ],
        "predicted_sets": [
            {
                "sysid": 2,
                "t_unix": 1000.1 + 0.1 * j,
                "target_step": 62 + j,
                "plan_index": j + 1,
                "center_ned_m": [float(j), 0.0, -10.0],
                "shape_m2": shapes[j],
            }
            for j in range(n)
        ],
        "own_predicted": {"pos_ned_m": [0.1, 0.0, -10.0]},
        "halfspaces": [{"normals": normals.tolist(), "offsets": list(range(n))}],
        "command": {"pos_ned_m": [0.2, 0.0, -10.0]},
        "solver": {"status": "SOLVED", "solve_time_ms": 0.5},
        "delays": {"uplink_steps": 1},
    }
    if with_plan:
        rec["plan"] = {"pos_ned_m": [[0.1 * i, 0.0, -10.0] for i in range(n + 1)]}
    return rec


@pytest.mark.parametrize(("n", "with_plan"), [(1, False), (9, True), (9, False), (20, True)])
def test_snapshot_maps_each_horizon_step_to_its_halfspace_and_plan(n: int, with_plan: bool) -> None:
    rec = _record(np.random.default_rng(n), n, with_plan)
    snap = snapshot_public("m1", "running", rec, (1.0, 2.0, -10.0))
    assert [h.plan_index for h in snap.horizon] == list(range(1, n + 1))
    for j, h in enumerate(snap.horizon):
        assert h.halfspace_normal == rec["halfspaces"][0]["normals"][j]
        assert h.halfspace_offset_m == j
        assert h.shape_m2 == rec["predicted_sets"][j]["shape_m2"]
        # plan row 0 is the effect instant; plan index j+1 is row j+1
        assert h.plan_pos_ned_m == (rec["plan"]["pos_ned_m"][j + 1] if with_plan else None)
    assert snap.own.age_s == 0.2 and snap.intruders[0].sysid == 2
    assert snap.goal_ned_m == [1.0, 2.0, -10.0] and snap.uplink_steps == 1
