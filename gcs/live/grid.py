r"""The control grid of a live mission: measurements placed by their age, delays in steps.

GCS step :math:`k` runs at :math:`t_0 + k\,\Delta t`; a measurement :math:`a` seconds old
is given the step :math:`k - \lceil a/\Delta t \rceil` (ARCHITECTURE.md "Time").
"""

from __future__ import annotations

import math

import numpy as np


def measurement_step(k: int, age_s: float, dt_s: float) -> int:
    r"""Grid step of a measurement ``age_s`` old at step ``k``: :math:`k - \lceil a/\Delta t\rceil`.

    Ages below zero (clock jitter) count as zero; 1 µs of slack keeps an age
    of exactly one step at one step.
    """
    return k - max(0, math.ceil(age_s / dt_s - 1e-5))


def delay_steps(
    bound_ms: float, measured_s: float | None, dt_s: float, *, measured_slack_s: float = 0.0
) -> int:
    r"""Planning delay, steps: :math:`\lceil \max(\tau^{cfg}, \hat\tau - s)/\Delta t \rceil \ge 1`.

    ``measured_slack_s`` (:math:`s`) is the known upward bias of the measurement
    (see :attr:`gcs.live.config.RunnerConfig.measured_delay_slack_ms`); 0 keeps the raw estimate.
    """
    measured = 0.0 if measured_s is None else max(0.0, measured_s - measured_slack_s)
    worst_s = max(bound_ms * 1e-3, measured)
    return max(1, math.ceil(worst_s / dt_s - 1e-5))


def forward_filled(hist: dict[int, np.ndarray], last_step: int) -> np.ndarray:
    """Positions at every step from the oldest kept to ``last_step`` (gaps: the previous one)."""
    first = min(hist)
    out = np.empty((last_step - first + 1, 3))
    prev = hist[first]
    for i, s in enumerate(range(first, last_step + 1)):
        prev = hist.get(s, prev)
        out[i] = prev
    return out
