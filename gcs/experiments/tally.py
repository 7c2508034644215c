"""What the offline closed loops count at every mission step, written once.

The offline scenarios (:mod:`gcs.experiments.loop`) and the campaign
(:mod:`gcs.experiments.campaign`) fly :meth:`gcs.core.mission.MissionCore.step`
with the intruders' true paths known; :class:`StepTally` counts, per step, the
solve time and status, whether each predicted set holds the intruder's true
position at the instant it predicts (containment), and whether each intruder's
half-space bound the plan.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import numpy as np

from gcs.core.mission import StepOutput
from gcs.core.models import POS
from gcs.core.mpc import LIVE_TIME_LIMIT_S, MPCStatus

ACTIVE_MARGIN_M = 1e-3
"""A half-space counts as active (the intruder constrained the plan) when some planned
position is within this distance of it, m; the solver leaves active rows within about
1e-6 m (:attr:`gcs.core.mpc.MPCConfig.tol_feas`)."""

TruthPositions = Callable[[int, np.ndarray], np.ndarray]
"""``truth(sysid, steps)``: an intruder's true positions (n, 3) at grid steps (n,)."""


def contained(
    centers: np.ndarray, shapes: np.ndarray, truth: np.ndarray, tol: float = 1e-9
) -> np.ndarray:
    r"""Whether ``truth[i]`` lies in ``E(centers[i], shapes[i])``: ``d^T Q^{-1} d <= 1``.

    Batched. Shapes are positive definite here (the position block of the sound
    one-step disturbance, ARCHITECTURE.md "Reachable sets", is full rank); solved,
    not inverted. The same test as :meth:`gcs.core.sets.Ellipsoid.contains` for such
    shapes.
    """
    d = truth - centers
    sol = np.linalg.solve(shapes, d[..., None])[..., 0]
    return np.asarray(np.einsum("ij,ij->i", d, sol) <= 1.0 + tol)


@dataclass
class StepTally:
    """Per-step counts of one offline mission (module docstring)."""

    sysids: tuple[int, ...]
    solve_ms: list[float] = field(default_factory=list)
    statuses: list[MPCStatus] = field(default_factory=list)
    contained: dict[int, int] = field(default_factory=dict)
    checked: dict[int, int] = field(default_factory=dict)
    constrained: dict[int, int] = field(default_factory=dict)
    estimator_resets: int = 0
    """Delayed-output filters started again from a measurement outside their set
    (:class:`gcs.core.mission.EstimatorReset`; none while the noise stays in its bound)."""
    solver_fallbacks: int = 0
    """Steps DAQP did not solve, solved again by Clarabel
    (:attr:`gcs.core.mpc.MPCResult.solver_fallback`; only with ``solver="daqp"``)."""
    steps_by_solver: dict[str, int] = field(default_factory=dict)
    """Steps by the QP solver whose verdict flew (:attr:`gcs.core.mpc.MPCResult.solver`)."""

    @classmethod
    def of(cls, sysids: Iterable[int]) -> StepTally:
        """An empty tally for these intruders."""
        ids = tuple(sysids)
        zero = dict.fromkeys(ids, 0)
        return cls(sysids=ids, contained=dict(zero), checked=dict(zero), constrained=dict(zero))

    def count(self, out: StepOutput, truth: TruthPositions) -> None:
        """Count one step's solve, its predicted sets against the truth and its half-spaces."""
        self.solve_ms.append(1e3 * out.result.solve_time_s)
        self.statuses.append(out.result.status)
        self.estimator_resets += len(out.estimator_resets)
        self.solver_fallbacks += out.result.solver_fallback is not None
        by = self.steps_by_solver
        by[out.result.solver] = by.get(out.result.solver, 0) + 1
        for sets in out.intruder_sets:
            sid = sets.sysid
            inside = contained(sets.centers_ned_m, sets.shapes_m2, truth(sid, sets.target_steps))
            self.checked[sid] += inside.shape[0]
            self.contained[sid] += int(inside.sum())
        if out.result.status.ok:
            # half-space row j bounds the plan's position j + 1 (plan index 0 is x0)
            plan_pos = out.result.plan_states[1:, POS]
            for sid, hs in zip(self.sysids, out.halfspaces, strict=True):
                self.constrained[sid] += bool(hs.margins(plan_pos).min() <= ACTIVE_MARGIN_M)

    def containment_rate(self, sysid: int | None = None) -> float:
        """Fraction of predicted sets that held the truth (of one intruder, or all)."""
        ids = self.sysids if sysid is None else (sysid,)
        n = sum(self.checked[s] for s in ids)
        return sum(self.contained[s] for s in ids) / n if n else 1.0

    @property
    def not_ok(self) -> int:
        """Steps without the optimiser's plan."""
        return sum(1 for s in self.statuses if not s.ok)

    def solve_figures(self) -> dict[str, float | int]:
        """Median and p99 solve time, ms, and the steps over the live time limit (wall
        clock: :data:`gcs.experiments.loop.WALL_CLOCK_METRICS`)."""
        solve = np.array(self.solve_ms)
        return {
            "solve_ms_median": float(np.median(solve)),
            "solve_ms_p99": float(np.percentile(solve, 99)),
            "over_time_limit_steps": int(np.count_nonzero(solve > 1e3 * LIVE_TIME_LIMIT_S)),
        }
