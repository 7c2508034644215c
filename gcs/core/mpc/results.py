"""What one MPC step returns: its status, the plan, a setpoint, and the QP for cross-checks."""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp


class MPCStatus(enum.Enum):
    """Outcome of one MPC step (mapped from Clarabel's ``SolverStatus``)."""

    SOLVED = "solved"
    """Clarabel ``Solved``: the plan is the optimiser's."""
    ALMOST_SOLVED = "almost_solved"
    """Clarabel ``AlmostSolved`` (reduced tolerances) and the plan checked feasible."""
    INFEASIBLE = "infeasible"
    """``PrimalInfeasible`` / ``AlmostPrimalInfeasible``: no safe plan exists."""
    UNBOUNDED = "unbounded"
    """``DualInfeasible`` / ``AlmostDualInfeasible`` (cannot happen with R > 0)."""
    TIME_LIMIT = "time_limit"
    """``MaxTime``: :attr:`MPCConfig.time_limit_s` exceeded."""
    MAX_ITER = "max_iter"
    """``MaxIterations``: :attr:`MPCConfig.max_iter` reached."""
    NUMERICAL_ERROR = "numerical_error"
    """``NumericalError``, ``InsufficientProgress``, an unchecked ``AlmostSolved``, other."""
    STOP = "stop"
    """Tracking only: the plan would touch the intruder's set (thesis §3.3.2 "stop")."""

    @property
    def ok(self) -> bool:
        """True when the plan is the optimiser's (SOLVED or ALMOST_SOLVED)."""
        return self in (MPCStatus.SOLVED, MPCStatus.ALMOST_SOLVED)


CLARABEL_STATUS: dict[str, MPCStatus] = {
    "Solved": MPCStatus.SOLVED,
    "AlmostSolved": MPCStatus.ALMOST_SOLVED,
    "PrimalInfeasible": MPCStatus.INFEASIBLE,
    "AlmostPrimalInfeasible": MPCStatus.INFEASIBLE,
    "DualInfeasible": MPCStatus.UNBOUNDED,
    "AlmostDualInfeasible": MPCStatus.UNBOUNDED,
    "MaxTime": MPCStatus.TIME_LIMIT,
    "MaxIterations": MPCStatus.MAX_ITER,
    "NumericalError": MPCStatus.NUMERICAL_ERROR,
    "InsufficientProgress": MPCStatus.NUMERICAL_ERROR,
}
"""Clarabel's status names -> ours (anything else is a numerical error)."""


@dataclass(frozen=True, kw_only=True)
class MPCResult:
    """Outcome of one MPC step.

    Attributes
    ----------
    status : MPCStatus
    plan_states : ndarray, shape (N + 1, nx)
        Planned states x_0..x_N (the optimiser's, or the fallback's when ``fallback``).
    plan_inputs : ndarray, shape (N, nu)
        Planned inputs u_0..u_{N-1}.
    u0 : ndarray, shape (nu,)
        The input to apply now (thesis Eq. 3.12), ``plan_inputs[0]``.
    iterations : int
        Interior-point iterations.
    solve_time_s : float
        Clarabel's solve time, s.
    reason : str
        Why the plan is what it is (solver status, "stop", ...).
    fallback : bool
        True when the plan is the braking/hold fallback rather than the optimiser's.
    solver_fallback : str or None
        With :attr:`gcs.core.mpc.MPCConfig.solver` ``"daqp"``: why DAQP's answer was not
        taken (its exit status, e.g. ``"infeasible"``), when Clarabel solved the step
        again; None when the configured solver's answer stands.
    solver : str
        The QP solver whose verdict this is: ``"daqp"`` when DAQP's plan flies (or a
        decoupled chain made its step unsolvable), ``"clarabel"`` otherwise.
    """

    status: MPCStatus
    plan_states: np.ndarray
    plan_inputs: np.ndarray
    u0: np.ndarray
    iterations: int
    solve_time_s: float
    reason: str
    fallback: bool
    solver_fallback: str | None = None
    solver: str = "clarabel"

    def __post_init__(self) -> None:
        for name in ("plan_states", "plan_inputs", "u0"):
            arr = np.array(getattr(self, name), dtype=float)
            arr.flags.writeable = False
            object.__setattr__(self, name, arr)
        if self.plan_states.shape[0] != self.plan_inputs.shape[0] + 1:
            raise ValueError("MPCResult: plan_states must have one row more than plan_inputs")
        if self.fallback == self.status.ok:
            raise ValueError("MPCResult: fallback must be set exactly when the status is not ok")

    @classmethod
    def from_plan(
        cls,
        status: MPCStatus,
        states: np.ndarray,
        inputs: np.ndarray,
        iterations: int,
        solve_time_s: float,
        reason: str,
        solver_fallback: str | None = None,
        solver: str = "clarabel",
    ) -> MPCResult:
        """The result whose plan is ``(states, inputs)``: ``u0 = inputs[0]``, and
        ``fallback`` set exactly when ``status`` is not ok (the plan is then the fallback's).

        Parameters
        ----------
        status : MPCStatus
        states : ndarray, shape (N + 1, nx)
        inputs : ndarray, shape (N, nu)
        iterations : int
        solve_time_s : float
        reason : str
        solver_fallback : str or None
        solver : str
        """
        return cls(
            status=status,
            plan_states=states,
            plan_inputs=inputs,
            u0=inputs[0],
            iterations=iterations,
            solve_time_s=solve_time_s,
            reason=reason,
            fallback=not status.ok,
            solver_fallback=solver_fallback,
            solver=solver,
        )


@dataclass(frozen=True, kw_only=True)
class Setpoint:
    """A SET_POSITION_TARGET_LOCAL_NED setpoint taken from a plan (NED, SI units)."""

    pos_ned_m: np.ndarray
    vel_ned_m_s: np.ndarray
    acc_ned_m_s2: np.ndarray
    yaw_rad: float | None


@dataclass(frozen=True, kw_only=True)
class QPData:
    """One step's conic QP: min 1/2 z'Pz + q'z, A z + s = b, s in {0}^n_eq x R_+^(m - n_eq)."""

    p_upper: sp.csc_matrix
    """Upper triangle of P, (n, n) (includes ``MPCConfig.cost_scale``, as does q)."""
    q: np.ndarray
    """(n,)"""
    a: sp.csc_matrix
    """(m, n), the current values."""
    b: np.ndarray
    """(m,)"""
    n_eq: int
    """Rows of the zero cone (the dynamics, x_0 substituted) come first."""
    halfspace_data_index: np.ndarray
    """Positions of the half-space coefficients in ``a.data`` (the only A values that change)."""
    u_offset: int
    """Index of u_0 in z (z = [u_0 .. u_{M-1}, x_M, ...], so 0)."""
    input_index: np.ndarray
    """The model inputs the QP's u_i hold, in order (the decoupled free chains' inputs,
    e.g. the quadrotor's yaw torque, are solved outside the QP and missing here)."""
