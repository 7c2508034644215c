"""Benchmark: the per-intruder prediction of one MPC step (exact support values).

For one delayed state measurement and horizon ``N = 20``, the MPC needs, for
each future step ``j = tau + 1 .. tau + N`` (``tau`` = delay in steps), the
exact support value of the predicted set along one half-space normal per step
(ARCHITECTURE.md, "Reachable sets" and "Safety constraints"):

    rho_j = l_j^T A^{n_j} x + sum_{i < n_j} sqrt(l_j^T A^i G W G^T A^iT l_j),  n_j = tau + j.

Rows compare :meth:`gcs.core.prediction.DelayedStatePredictor.support_many` (cached
factors, one batched matmul and a cumulative sum) with a plain-loop numpy
baseline measured in the same run (a Python loop over j and i with
``numpy.linalg.matrix_power`` each time), for the double integrator and the
12-state quadrotor model. Times are medians in microseconds.

Run with ``python -m bench.bench_prediction``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from functools import partial

import numpy as np

from bench.cli import table_main

HORIZON = 20
DELAYS = (0, 1, 2, 4, 10)
DT_S = 0.1


def _median_us(fn: Callable[[], object], repeats: int, inner: int) -> float:
    """Median over ``repeats`` batches of the mean time of ``inner`` calls, in µs."""
    fn()  # warm up (cache growth, imports)
    samples = np.empty(repeats)
    for r in range(repeats):
        t0 = time.perf_counter()
        for _ in range(inner):
            fn()
        samples[r] = (time.perf_counter() - t0) / inner
    return float(np.median(samples) * 1e6)


def _baseline(
    a: np.ndarray, gwg: np.ndarray, x: np.ndarray, steps: np.ndarray, dirs: np.ndarray
) -> np.ndarray:
    """The obvious loop: matrix_power per term, no caching."""
    out = np.empty(steps.shape[0])
    for j in range(steps.shape[0]):
        n, ell = int(steps[j]), dirs[j]
        value = float(ell @ np.linalg.matrix_power(a, n) @ x)
        for i in range(n):
            ai = np.linalg.matrix_power(a, i)
            value += float(np.sqrt(max(ell @ ai @ gwg @ ai.T @ ell, 0.0)))
        out[j] = value
    return out


def rows_prediction(repeats: int = 15) -> list[dict[str, object]]:
    """One row per (model, delay): µs per call of ``support_many`` vs. the plain loop.

    Returns
    -------
    list of dict
        Keys ``model``, ``dim``, ``delay_steps``, ``horizon``, ``support_many_us``,
        ``loop_us``, ``speedup``, ``max_abs_diff`` (agreement of the two).
    """
    from gcs.core.disturbance import sound_acceleration_disturbance
    from gcs.core.models import double_integrator3, quadrotor12
    from gcs.core.prediction import DelayedStatePredictor
    from gcs.core.sets import Ellipsoid

    rng = np.random.default_rng(0)
    qa = np.diag([9.0, 9.0, 4.0])
    a6, _ = double_integrator3(DT_S)
    a12, _ = quadrotor12(DT_S)
    g12 = np.zeros((12, 3))
    g12[3:6] = DT_S * np.eye(3)
    models: list[tuple[str, np.ndarray, np.ndarray | None, Ellipsoid]] = [
        ("double_integrator", a6, None, sound_acceleration_disturbance(qa, DT_S)),
        ("quadrotor12", a12, g12, Ellipsoid(center=np.zeros(3), shape=qa)),
    ]
    rows: list[dict[str, object]] = []
    for name, a, g, w in models:
        pred = DelayedStatePredictor(a, g, w)
        dim = a.shape[0]
        g_mat = np.eye(dim) if g is None else g
        gwg = g_mat @ np.asarray(w.shape) @ g_mat.T
        x = np.asarray(rng.normal(size=dim))
        for tau in DELAYS:
            steps = tau + 1 + np.arange(HORIZON)
            dirs = rng.normal(size=(HORIZON, dim))
            fast = pred.support_many(x, steps, dirs)
            slow = _baseline(a, gwg, x, steps, dirs)
            t_fast = _median_us(partial(pred.support_many, x, steps, dirs), repeats, 200)
            t_loop = _median_us(partial(_baseline, a, gwg, x, steps, dirs), max(3, repeats // 3), 3)
            rows.append(
                {
                    "model": name,
                    "dim": dim,
                    "delay_steps": tau,
                    "horizon": HORIZON,
                    "support_many_us": t_fast,
                    "loop_us": t_loop,
                    "speedup": t_loop / t_fast,
                    "max_abs_diff": float(np.max(np.abs(fast - slow))),
                }
            )
    return rows


def rows_intruder_models(steps: tuple[int, ...] = (1, 4, 9, 15)) -> list[dict[str, object]]:
    """How large each intruder model's predicted position set grows (thesis Eq. 3.16, the
    disturbance sound for inputs that vary within a step): the bounded-acceleration double
    integrator of :mod:`gcs.thesis` (the model the GCS uses) and the linearised quadrotor
    driven by the airframe's own thrust and torque bounds (the thesis' model, with the
    controlled drone's airframe), both from an exactly known state.

    Each row: ``model``, ``steps``, ``largest_semi_axis_m`` and ``smallest_semi_axis_m`` of
    the position set (min-trace ellipsoid), ``vertical_semi_axis_m``.
    """
    from gcs import thesis
    from gcs.core.disturbance import sound_acceleration_disturbance, sound_input_disturbance
    from gcs.core.models import double_integrator3, quadrotor12, quadrotor12_continuous
    from gcs.core.mpc import MPCConfig
    from gcs.core.prediction import DelayedStatePredictor
    from gcs.experiments.scenarios import accel_shape_m2_s4

    dt = thesis.DT_S
    a6, _ = double_integrator3(dt)
    qa = accel_shape_m2_s4(thesis.INTRUDER_MAX_ACC_H_M_S2, thesis.INTRUDER_MAX_ACC_V_M_S2)
    a_c, b_c = quadrotor12_continuous()
    _, _, u_lo, u_hi = MPCConfig().bounds()
    qu = 4.0 * np.diag(np.maximum(np.abs(u_lo), np.abs(u_hi)) ** 2)  # the box's outer ellipsoid
    a12, _ = quadrotor12(dt)
    w6 = sound_acceleration_disturbance(qa, dt)
    w12 = sound_input_disturbance(a_c, b_c, qu, dt)
    models = (
        ("double_integrator (2 / 1 m/s^2)", DelayedStatePredictor(a6, None, w6), 6),
        ("quadrotor12 (airframe's inputs)", DelayedStatePredictor(a12, None, w12), 12),
    )
    rows: list[dict[str, object]] = []
    for name, pred, dim in models:
        sets = pred.predict(np.zeros(dim), max(steps))
        for n in steps:
            pos = sets[n - 1].project([0, 1, 2])
            axes = np.sqrt(np.clip(np.linalg.eigvalsh(pos.shape), 0.0, None))
            rows.append(
                {
                    "model": name,
                    "steps": n,
                    "largest_semi_axis_m": float(axes.max()),
                    "smallest_semi_axis_m": float(axes.min()),
                    "vertical_semi_axis_m": float(np.sqrt(pos.shape[2, 2])),
                }
            )
    return rows


main = table_main(
    rows_prediction,
    f"per-intruder MPC prediction: N = {HORIZON} steps, one direction per step (µs)",
)
"""Print the table."""


if __name__ == "__main__":
    raise SystemExit(main())
