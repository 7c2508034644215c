"""The thesis' geometric figures (issue 18 point 6): the half-space each normal rule gives for
one pair (Fig. A.2) is a sound row -- its offset is the set's support plus the safety
radius, so every point of the set lies at least the radius from it -- and the rules give
different rows; Fig. 3.3 draws a binding row of a real run."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gcs.experiments.figures import (
    RULES,
    hyperplane_examples,
    write_halfspace_figure,
    write_hyperplane_rules,
)
from gcs.experiments.loop import run_avoidance


def test_every_rule_gives_a_sound_half_space_for_the_example_pair() -> None:
    examples = hyperplane_examples()
    assert [e["rule"] for e in examples] == list(RULES)
    rng = np.random.default_rng(32)
    for e in examples:
        a, b = e["normal_ned"], e["offset_m"]
        c, q, r = e["center_ned_m"], e["shape_m2"], e["radius_m"]
        assert abs(np.linalg.norm(a) - 1.0) < 1e-12
        assert abs(b - (a @ c + np.sqrt(a @ q @ a) + r)) < 1e-9  # support + radius
        # points of the set (boundary and inside) are at least r on the forbidden side
        u = rng.normal(size=(500, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        pts = c + (u * rng.random((500, 1)) ** (1 / 3)) @ np.linalg.cholesky(q).T
        assert np.all(b - pts @ a >= r - 1e-9), e["rule"]
        assert abs(a[1]) < 1e-12  # in the north-down plane the figure draws
    normals = np.array([e["normal_ned"] for e in examples])
    gram = normals @ normals.T
    assert np.all(gram[~np.eye(len(RULES), dtype=bool)] < 1 - 1e-6)  # four different rows
    by_rule = {e["rule"]: e["normal_ned"] for e in examples}
    assert by_rule["above"][2] < 0  # towards up
    assert by_rule["behind"][0] < 0  # against the travel (north)


def test_the_figures_are_written(tmp_path: Path) -> None:
    assert write_hyperplane_rules(tmp_path).stat().st_size > 10_000
    run = run_avoidance(4, 4, max_steps=200)
    assert write_halfspace_figure(run, tmp_path).stat().st_size > 10_000
