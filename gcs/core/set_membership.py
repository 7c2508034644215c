r"""The weight of the Schweppe ellipsoid family in the set-membership update (thesis Eq. 2.8).

:meth:`gcs.core.sets.Ellipsoid.measurement_update` bounds the intersection of a
predicted set and a measurement set by one member :math:`Q_+(q)` of Schweppe's
(1968) family; :func:`min_trace_weight` picks the member of least trace.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.optimize


def min_trace_weight(
    e2: np.ndarray, mu: np.ndarray, f_col: np.ndarray, tr_q: float, rank_rtol: float
) -> tuple[float, float]:
    r"""The Schweppe weight q of least trace of :math:`Q_+(q)`, and that trace.

    In the generalised eigenbasis of :meth:`gcs.core.sets.Ellipsoid.measurement_update`:
    :math:`\operatorname{tr} Q_+(q) = \beta(q)\,(\operatorname{tr} Q - q \sum_i f_i/(1 + q\mu_i))`
    with :math:`\beta(q) = 1 + q (1 - \sum_i \hat e_i^2/(1 + q\mu_i))`; a log-spaced grid,
    refined by a bounded Brent search on :math:`\log q`. Eigenvalues below ``rank_rtol``
    times the largest count as zero.
    """

    def beta(q: np.ndarray) -> np.ndarray:
        return 1.0 + q * (1.0 - np.sum(e2 / (1.0 + np.multiply.outer(q, mu)), axis=-1))

    mu_max = float(mu[-1])

    def trace_of(q: np.ndarray) -> np.ndarray:
        gain = np.sum(f_col / (1.0 + np.multiply.outer(q, mu)), axis=-1)
        return np.asarray(beta(q) * (tr_q - q * gain))

    mu_pos = mu[mu > rank_rtol * mu_max]
    lo = math.log(1e-6 / mu_max)
    hi = math.log(1e6 / float(mu_pos[0]))
    grid = np.exp(np.linspace(lo, hi, 41))
    values = trace_of(grid)
    i_best = int(np.argmin(values))
    best_q, best_val = float(grid[i_best]), float(values[i_best])
    lo_i, hi_i = max(i_best - 1, 0), min(i_best + 1, grid.size - 1)

    def trace_at_log(lq: float) -> float:
        q = math.exp(lq)
        den = 1.0 + q * mu
        b_q = 1.0 + q * (1.0 - float(np.sum(e2 / den)))
        return b_q * (tr_q - q * float(np.sum(f_col / den)))

    res = scipy.optimize.minimize_scalar(
        trace_at_log,
        bounds=(math.log(grid[lo_i]), math.log(grid[hi_i])),
        method="bounded",
        options={"xatol": 1e-6},
    )
    if res.success and float(res.fun) < best_val:
        best_q, best_val = math.exp(float(res.x)), float(res.fun)
    return best_q, best_val
