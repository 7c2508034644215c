"""Micro-benchmarks of the ellipsoid calculus (gcs/core/sets.py) and, later, the predictors.

Run ``python -m bench.bench_sets``. Each section is a ``rows_*() -> list[dict]``
function; :func:`main` prints every section listed in :data:`SECTIONS` through
``gcs.console.emit_table``, so another section is added by appending one entry.
Times are microseconds per call: the median over several batches of repeated
calls on the same inputs, timed with ``time.perf_counter``.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from gcs.console import emit_table
from gcs.core.sets import Ellipsoid

#: Dimensions benchmarked: the 6-state double integrator and the 12-state quadrotor.
DIMS = (6, 12)


def time_us(fn: Callable[[], object], *, number: int = 200, batches: int = 7) -> float:
    """Median over ``batches`` of the mean time of ``number`` calls of ``fn``, in µs."""
    fn()  # warm caches (e.g. a lazily computed eigen-decomposition) before timing
    per_call = []
    for _ in range(batches):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        per_call.append((time.perf_counter() - t0) / number * 1e6)
    return statistics.median(per_call)


def _psd(rng: np.random.Generator, n: int, rank: int) -> np.ndarray:
    g = rng.standard_normal((n, rank))
    return g @ g.T


def _ops(n: int, rng: np.random.Generator) -> list[tuple[str, Callable[[], object]]]:
    """The timed calls for dimension n (inputs built once, outside the timing)."""
    e = Ellipsoid(rng.standard_normal(n), _psd(rng, n, n) + np.eye(n))
    e_w = Ellipsoid(np.zeros(n), _psd(rng, n, 3))
    a_mat = np.eye(n) + 0.1 * rng.standard_normal((n, n))
    a = rng.standard_normal(n)
    root = float(np.sqrt(a @ e.shape @ a))
    b = float(a @ e.center) - 0.3 * root
    h_mat = np.eye(n)[:3]
    v_mat = 0.05 * np.eye(3)
    z = h_mat @ e.center + 0.1
    dirs = rng.standard_normal((20, n))
    pts = e.center + 0.1 * dirs
    return [
        ("Ellipsoid(...) validated", lambda: Ellipsoid(e.center, e.shape)),
        ("affine", lambda: e.affine(a_mat)),
        ("minkowski_sum min-trace", lambda: e.minkowski_sum(e_w)),
        ("minkowski_sum direction-tight", lambda: e.minkowski_sum(e_w, direction=a)),
        ("cut_halfspace", lambda: e.cut_halfspace(a, b)),
        ("cut_strip", lambda: e.cut_strip(a, b, 0.5 * root)),
        ("measurement_update (m=3)", lambda: e.measurement_update(h_mat, z, v_mat)),
        ("support x20 directions", lambda: e.support(dirs)),
        ("contains x20 points", lambda: e.contains(pts)),
    ]


def rows_ops(seed: int = 0, number: int = 200, batches: int = 7) -> list[dict[str, Any]]:
    """µs per ellipsoid operation for n = 6 and 12.

    Inputs: a full-rank E, a rank-3 disturbance-like E_w (as G W G^T), a cut
    through E at normalised depth 0.3, a strip of half the extent, a 3-output
    position measurement, 20 directions / points.

    Returns
    -------
    list of dict
        Keys ``section``, ``op``, ``n``, ``us_per_call``.
    """
    rng = np.random.default_rng(seed)
    return [
        {
            "section": "sets",
            "op": name,
            "n": n,
            "us_per_call": time_us(fn, number=number, batches=batches),
        }
        for n in DIMS
        for name, fn in _ops(n, rng)
    ]


#: (title, rows function) printed by :func:`main`, in order. Append new sections here.
def _rows_prediction() -> list[dict[str, Any]]:
    from bench.bench_prediction import rows_prediction

    return [dict(r) for r in rows_prediction()]


SECTIONS: list[tuple[str, Callable[[], list[dict[str, Any]]]]] = [
    ("ellipsoid operations (µs per call, median of batches)", rows_ops),
    (
        "per-intruder MPC prediction: exact supports, N = 20, one direction per step "
        "(target <= 100 µs; baseline: plain numpy loop in the same run)",
        _rows_prediction,
    ),
]


def main() -> int:
    """Print every benchmark section as a table."""
    for title, rows_fn in SECTIONS:
        emit_table(rows_fn(), title=title)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
