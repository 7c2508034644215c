"""Pure parts of the service: step record -> /predictions body, the separation metric."""

from __future__ import annotations

import numpy as np
import pytest

from api.service import snapshot_public
from bench.bench_api import step_record


@pytest.mark.parametrize(("n", "with_plan"), [(1, False), (9, True), (9, False), (20, True)])
def test_snapshot_maps_each_horizon_step_to_its_halfspace_and_plan(n: int, with_plan: bool) -> None:
    rec = step_record(np.random.default_rng(n), n, with_plan=with_plan)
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
