r"""The MPC controllers: one persistent Clarabel solver each, and with
``MPCConfig.solver = "daqp"`` a warm-started DAQP workspace in front of it (package
docstring)."""

from __future__ import annotations

import dataclasses
import functools
import logging
import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass

import clarabel
import numpy as np
import scipy.linalg

from gcs.core.models import POS, VEL
from gcs.core.mpc.config import MPCConfig
from gcs.core.mpc.dense import DenseQP
from gcs.core.mpc.fallback import FallbackPlanner
from gcs.core.mpc.form import CondensedQP, broadcast
from gcs.core.mpc.free_chain import FreeChainQP, free_chains
from gcs.core.mpc.results import CLARABEL_STATUS, MPCResult, MPCStatus, QPData, Setpoint
from gcs.core.safety import HalfSpaces
from gcs.validation import as_finite_array

_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class _Built:
    """What a controller of one :class:`MPCConfig` is built from, computed once per process
    (:func:`_built`): the model, weights, LQR, the decoupled chains and pristine forms,
    which every controller copies (:meth:`CondensedQP.copy`, :meth:`DenseQP.copy`)."""

    a: np.ndarray
    b: np.ndarray
    q: np.ndarray
    r: np.ndarray
    q_n: np.ndarray
    lqr_gain: np.ndarray
    free: list[tuple[np.ndarray, np.ndarray]]
    qp_inputs: np.ndarray
    form: CondensedQP
    dense: DenseQP | None


@functools.lru_cache(maxsize=16)
def _built(cfg: MPCConfig) -> _Built:
    """The parts of a controller of ``cfg`` that do not change as it solves (a campaign
    builds thousands of equal controllers; each took milliseconds to build)."""
    a, b = cfg.system()
    nx = a.shape[0]
    q_diag, r_diag = cfg.weights()
    q, r = np.diag(q_diag), np.diag(r_diag)
    # LQR gain and cost-to-go, once: terminal weight and fallback feedback.
    p_are = scipy.linalg.solve_discrete_are(a, b, q + 1e-9 * np.eye(nx), r)
    p_are = 0.5 * (p_are + p_are.T)
    q_n_full = np.diag(cfg.terminal_weights) if cfg.terminal_weights is not None else p_are
    # Q_N in the QP: the DARE of decoupled axis chains is block-diagonal; its
    # cross-chain entries are rounding (< 1e-14 of the largest) and would only add
    # structural non-zeros, so entries below 1e-12 of the largest are zero
    q_n = q_n_full.copy()
    q_n[np.abs(q_n) < 1e-12 * np.abs(q_n).max()] = 0.0
    s_mat = r + b.T @ p_are @ b
    lqr_gain = scipy.linalg.solve(s_mat, b.T @ p_are @ a, assume_a="pos")
    free = free_chains(a, b, q + np.abs(q_n), r) if cfg.split_free_chains else []
    split_s = np.concatenate([st for st, _ in free]) if free else np.zeros(0, int)
    split_u = np.concatenate([u for _, u in free]) if free else np.zeros(0, int)
    qp_inputs = np.setdiff1d(np.arange(b.shape[1]), split_u)
    qp_states = np.setdiff1d(np.arange(nx), split_s)
    for arr in (a, b, q, r, q_n_full, lqr_gain, qp_inputs):
        arr.flags.writeable = False  # shared by every controller of cfg
    form_args = (a, b, q, r, q_n, qp_states, qp_inputs)
    dense = None
    if cfg.solver == "daqp":
        full = dataclasses.replace(cfg, condense_block_steps=cfg.horizon_steps)
        dense = DenseQP(CondensedQP(full, *form_args))
    return _Built(
        a=a,
        b=b,
        q=q,
        r=r,
        q_n=q_n_full,
        lqr_gain=lqr_gain,
        free=free,
        qp_inputs=qp_inputs,
        form=CondensedQP(cfg, *form_args),
        dense=dense,
    )


class LinearMPC:
    """Problem 3.10 on one persistent Clarabel solver; base of the avoidance/tracking MPCs.

    Parameters
    ----------
    config : MPCConfig, optional

    Attributes
    ----------
    form : CondensedQP
        The conic QP it solves.
    n_var, n_con : int
        Variables and rows of the conic QP.
    implied_input_rows : ndarray of int
        Inputs whose bound rows the rate boxes imply (:class:`CondensedQP`).
    solver_constructions : int
        How many ``clarabel.DefaultSolver`` this controller built (1 after construction,
        and it stays 1).
    dense : DenseQP or None
        With ``MPCConfig.solver = "daqp"``: the fully condensed QP and its DAQP workspace.
    solver_fallbacks : int
        Steps DAQP did not solve to optimality, solved again by Clarabel.
    solver_fallback_reasons : Counter
        Those steps by DAQP's reason.
    """

    total_solver_constructions: int = 0
    """Solvers built by all controllers in this process (diagnostic)."""

    def __init__(self, config: MPCConfig | None = None) -> None:
        cfg = config if config is not None else MPCConfig()
        self.config = cfg
        built = _built(cfg)
        self.A, self.B = built.a, built.b
        self.nx, self.nu = cfg.dims
        self.Q, self.R, self.Q_N = built.q, built.r, built.q_n
        self._lqr_gain = built.lqr_gain
        self.x_lo, self.x_hi, self.u_lo, self.u_hi = cfg.bounds()
        self._free = [
            FreeChainQP(self, states, inputs, cfg.box_envelope(states))
            for states, inputs in built.free
        ]
        self._qp_inputs = built.qp_inputs
        self.form = built.form.copy()
        self.dense = None if built.dense is None else built.dense.copy()
        self.solver_fallbacks = 0
        self.solver_fallback_reasons: Counter[str] = Counter()
        self.n_var, self.n_con = self.form.n_var, self.form.n_con
        self.implied_input_rows = self.form.implied_input_rows
        self._fallback = FallbackPlanner(cfg, self.A, self.B, self._lqr_gain)
        self.solver_constructions = 0
        self._solver = self._make_solver()

    # ----------------------------------------------------------------- construction
    def _settings(self, time_limit_s: float | None = None) -> clarabel.DefaultSettings:
        """Clarabel's settings from the config; ``time_limit_s`` overrides its limit."""
        cfg = self.config
        s = clarabel.DefaultSettings()
        s.verbose = False
        s.presolve_enable = False
        s.input_sparse_dropzeros = False
        s.chordal_decomposition_enable = False
        s.max_iter = cfg.max_iter
        s.max_step_fraction = cfg.max_step_fraction
        limit = cfg.time_limit_s if time_limit_s is None else time_limit_s
        s.time_limit = math.inf if limit is None else limit
        s.tol_gap_abs = cfg.tol_gap_abs
        s.tol_gap_rel = cfg.tol_gap_rel
        s.tol_feas = cfg.tol_feas
        s.tol_infeas_abs = cfg.tol_infeas
        s.tol_infeas_rel = cfg.tol_infeas
        s.equilibrate_enable = cfg.equilibrate_enable
        s.max_threads = 1
        s.iterative_refinement_enable = cfg.iterative_refinement
        return s

    def _make_solver(self) -> clarabel.DefaultSolver:
        p_mat, q, a_mat, b = self.form.solver_data()
        solver = clarabel.DefaultSolver(p_mat, q, a_mat, b, self.form.cones, self._settings())
        if not solver.is_data_update_allowed():
            raise RuntimeError("Clarabel refuses data updates with these settings")
        self.solver_constructions += 1
        LinearMPC.total_solver_constructions += 1
        return solver

    # ------------------------------------------------------------------------ solve
    @property
    def horizon_steps(self) -> int:
        """N, steps."""
        return self.config.horizon_steps

    def _solve(
        self,
        x0: np.ndarray,
        x_ref: np.ndarray,
        u_ref: np.ndarray | None,
        halfspaces: Sequence[HalfSpaces | None],
    ) -> MPCResult:
        """One step of problem 3.10 on the configured solver (``MPCConfig.solver``)."""
        if self.dense is None:
            return self._solve_clarabel(*self.form.stage(x0, x_ref, u_ref, halfspaces))
        return self._solve_daqp(self.dense, x0, x_ref, u_ref, halfspaces)

    def _solve_daqp(
        self,
        dense: DenseQP,
        x0: np.ndarray,
        x_ref: np.ndarray,
        u_ref: np.ndarray | None,
        halfspaces: Sequence[HalfSpaces | None],
    ) -> MPCResult:
        """DAQP on the fully condensed form; any answer but an optimal one that meets the
        staged rows is solved again by the persistent Clarabel solver (counted, logged)."""
        x0, x_ref, u_ref = dense.stage(x0, x_ref, u_ref, halfspaces)
        out = dense.solve()
        why = out.reason
        if out.optimal:
            viol = dense.form.max_violation(out.z)
            if viol <= self.config.accept_violation:
                for chain in self._free:
                    chain.stage(x0, x_ref, u_ref)
                return self._result(
                    dense.form,
                    MPCStatus.SOLVED,
                    "daqp",
                    "optimal",
                    out.z,
                    x0,
                    out.iterations,
                    out.solve_time_s,
                )
            why = f"optimal with a row violated by {viol:.3g}"
        self.solver_fallbacks += 1
        self.solver_fallback_reasons[why] += 1
        _log.info("DAQP did not solve the step (%s): Clarabel solves it again", why)
        limit = self.config.time_limit_s
        if limit is not None:
            # one budget per step: Clarabel gets what DAQP left of it (none after DAQP's own
            # time limit: Clarabel stops at once, MaxTime, and the fallback flies)
            left = max(limit - out.solve_time_s, 1e-9)
            self._solver.update(settings=self._settings(left))
        res = self._solve_clarabel(*self.form.stage(x0, x_ref, u_ref, halfspaces))
        return dataclasses.replace(
            res,
            reason=f"daqp: {why}; {res.reason}",
            solve_time_s=res.solve_time_s + out.solve_time_s,
            solver_fallback=why,
        )

    def _solve_clarabel(
        self, x0: np.ndarray, x_ref: np.ndarray, u_ref: np.ndarray | None
    ) -> MPCResult:
        """Solve the step :meth:`CondensedQP.stage` staged, from the x0, x_ref and u_ref it
        returned (checked and broadcast), which the decoupled chains are staged from."""
        for chain in self._free:
            chain.stage(x0, x_ref, u_ref)
        self._solver.update(**self.form.update_args())
        sol = self._solver.solve()
        name = str(sol.status)
        status = CLARABEL_STATUS.get(name, MPCStatus.NUMERICAL_ERROR)
        z = np.asarray(sol.x, dtype=float) if status.ok else None
        return self._result(
            self.form, status, "clarabel", name, z, x0, int(sol.iterations), float(sol.solve_time)
        )

    def _result(
        self,
        form: CondensedQP,
        status: MPCStatus,
        solver: str,
        name: str,
        z: np.ndarray | None,
        x0: np.ndarray,
        iterations: int,
        solve_time: float,
    ) -> MPCResult:
        """The result of a solve with ``status`` and minimiser ``z`` of ``form``: its plan
        with the decoupled chains', when they are solvable and an ``ALMOST_SOLVED`` plan
        meets every row; else the braking/hold fallback."""
        if status.ok and z is not None:
            states, inputs = form.plan(z, x0)
            for chain in self._free:
                if not chain.solve(states, inputs):
                    status = MPCStatus.INFEASIBLE
                    name = f"decoupled chain {chain.states.tolist()} infeasible"
                    break
            if status is MPCStatus.ALMOST_SOLVED:
                viol = form.max_violation(z)
                if not viol <= self.config.accept_violation:
                    status = MPCStatus.NUMERICAL_ERROR
                    name = f"AlmostSolved with constraint violation {viol:.3g}"
            if status.ok:
                return MPCResult.from_plan(
                    status,
                    states,
                    inputs,
                    iterations,
                    solve_time,
                    f"{solver}: {name}",
                    solver=solver,
                )
        _log.info("MPC not solved (%s): braking/hold fallback", name)
        return self._fallback_result(
            x0, status, f"{solver}: {name}", iterations, solve_time, solver=solver
        )

    def qp_data(
        self,
        x0: np.ndarray,
        x_ref: np.ndarray,
        halfspaces: Sequence[HalfSpaces | None] = (),
        u_ref: np.ndarray | None = None,
    ) -> QPData:
        """The conic QP a solve with these arguments would pass to Clarabel, without solving.

        For benchmarks and cross-checks against other solvers (same P, q, A, b). The
        decoupled free chains (``MPCConfig.split_free_chains``) are not part of it.
        """
        self.form.stage(x0, x_ref, u_ref, halfspaces)
        return self.form.qp_data()

    # --------------------------------------------------------------------- fallback
    def fallback_plan(
        self,
        x0: np.ndarray,
        set_centers_ned_m: np.ndarray | None = None,
        set_shapes_m2: np.ndarray | None = None,
        radius_m: float = 0.0,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Brake/hold or escape plan from ``x0`` (whenever the optimiser's plan is not available).

        Without intruder sets :meth:`FallbackPlanner.brake`; with them
        :meth:`FallbackPlanner.escape` (the brake when it keeps out of them).

        Parameters
        ----------
        x0 : ndarray, shape (nx,)
        set_centers_ned_m, set_shapes_m2 : ndarray, shapes (K, N, 3) and (K, N, 3, 3), optional
            The intruders' predicted position sets at plan steps 1..N (centres, NED m, and
            shape matrices, m^2).
        radius_m : float
            Safety radius the sets are grown by, m (unused without sets).

        Returns
        -------
        states : ndarray, shape (N + 1, nx)
        inputs : ndarray, shape (N, nu)
        """
        if set_centers_ned_m is None or set_shapes_m2 is None:
            return self._fallback.brake(x0)
        return self._fallback.escape(x0, set_centers_ned_m, set_shapes_m2, radius_m)

    def _fallback_result(
        self,
        x0: np.ndarray,
        status: MPCStatus,
        reason: str,
        iterations: int,
        solve_time_s: float,
        solver_fallback: str | None = None,
        solver: str = "clarabel",
    ) -> MPCResult:
        states, inputs = self.fallback_plan(x0)
        return MPCResult.from_plan(
            status, states, inputs, iterations, solve_time_s, reason, solver_fallback, solver
        )

    def escape_fallback(
        self,
        result: MPCResult,
        set_centers_ned_m: np.ndarray,
        set_shapes_m2: np.ndarray,
        radius_m: float,
    ) -> MPCResult:
        """``result`` with its fallback plan weighed against the intruders' predicted sets.

        A solved result, or no sets, is returned as it is; a fallback result gets
        :meth:`fallback_plan` from its own ``x_0`` with the sets (the brake when it
        keeps out of them, else the escape), with the same status, iterations and
        solve time, and the choice appended to the reason.

        Parameters
        ----------
        result : MPCResult
        set_centers_ned_m : ndarray, shape (K, N, 3)
        set_shapes_m2 : ndarray, shape (K, N, 3, 3)
        radius_m : float
        """
        if not result.fallback or len(set_centers_ned_m) == 0:
            return result
        x0 = np.array(result.plan_states[0])
        states, inputs = self.fallback_plan(x0, set_centers_ned_m, set_shapes_m2, radius_m)
        what = "brake" if np.array_equal(inputs, result.plan_inputs) else "escape"
        return dataclasses.replace(
            result,
            plan_states=states,
            plan_inputs=inputs,
            u0=inputs[0],
            reason=f"{result.reason}; fallback: {what}",
        )

    # -------------------------------------------------------------------- setpoints
    def state_reference(
        self,
        pos_ned_m: np.ndarray,
        vel_ned_m_s: np.ndarray | None = None,
        yaw_rad: float = 0.0,
    ) -> np.ndarray:
        """A state reference (N + 1, nx) from positions (and velocities); the rest zero.

        Parameters
        ----------
        pos_ned_m : ndarray, shape (3,) or (N + 1, 3)
        vel_ned_m_s : ndarray, shape (3,) or (N + 1, 3), optional (default zero)
        yaw_rad : float
            Yaw reference (quad only), rad.
        """
        n1 = self.config.horizon_steps + 1
        ref = np.zeros((n1, self.nx))
        ref[:, POS] = broadcast(pos_ned_m, "pos_ned_m", (n1, 3))
        if vel_ned_m_s is not None:
            ref[:, VEL] = broadcast(vel_ned_m_s, "vel_ned_m_s", (n1, 3))
        if self.config.model == "quadrotor12":
            ref[:, 8] = float(yaw_rad)
        return ref

    def setpoint(self, result: MPCResult, index: int = 1) -> Setpoint:
        r"""Position, velocity and acceleration of a plan at ``index`` for SET_POSITION_TARGET.

        The acceleration is the model's: for the quadrotor the continuous linear
        model's velocity rows :math:`\dot v = A_c[3{:}6]\,x_i + B_c[3{:}6]\,u_i`
        (:func:`gcs.core.models.quadrotor12_continuous`: :math:`-g\theta, g\phi,
        -\Delta T / m`); for the double integrator :math:`u_i`. At ``index = N``
        the last input :math:`u_{N-1}` is used.

        Parameters
        ----------
        result : MPCResult
        index : int
            Plan index 0..N (default 1: the first planned state after ``x_0``).
        """
        n_h = result.plan_inputs.shape[0]
        if not 0 <= index <= n_h:
            raise ValueError(f"index must be in 0..{n_h}, got {index}")
        x = result.plan_states[index]
        u = result.plan_inputs[min(index, n_h - 1)]
        a_c, b_c = self._continuous
        acc = a_c[VEL] @ x + b_c[VEL] @ u
        yaw = float(x[8]) if self.config.model == "quadrotor12" else None
        return Setpoint(
            pos_ned_m=x[POS].copy(),
            vel_ned_m_s=x[VEL].copy(),
            acc_ned_m_s2=np.asarray(acc, dtype=float),
            yaw_rad=yaw,
        )

    @property
    def _continuous(self) -> tuple[np.ndarray, np.ndarray]:
        cached = getattr(self, "_cont_cache", None)
        if cached is None:
            cached = self.config.continuous_system()
            self._cont_cache = cached
        return cached


class AvoidanceMPC(LinearMPC):
    """Thesis Algorithm 3: drive to a terminal position while staying out of the intruder sets."""

    def solve(
        self,
        x0: np.ndarray,
        x_ref: np.ndarray,
        halfspaces: Sequence[HalfSpaces | None] = (),
        u_ref: np.ndarray | None = None,
    ) -> MPCResult:
        """One MPC step (problem 3.10).

        Parameters
        ----------
        x0 : ndarray, shape (nx,)
            Initial state (the own state predicted to when the command takes effect).
        x_ref : ndarray, shape (nx,) or (N + 1, nx)
            State reference, e.g. :meth:`state_reference` of the goal position.
        halfspaces : sequence of HalfSpaces (each N steps) or None, at most K
            One set per intruder; missing/None slots get harmless rows.
        u_ref : ndarray, shape (nu,) or (N, nu), optional
            Input reference (default zero: hover for the quad).

        Returns
        -------
        MPCResult
        """
        return self._solve(x0, x_ref, u_ref, halfspaces)


class TrackingMPC(LinearMPC):
    """Thesis Algorithm 4: follow the intruder's measured past positions, staying behind it.

    The reference positions are the intruder's measured (delayed) past positions;
    the velocity reference is their finite difference. The half-spaces (usually
    ``method="behind"`` or ``"tangent"`` of :func:`gcs.core.safety.halfspaces`) keep
    the drone behind the intruder's current predicted sets. When the problem is
    infeasible, or the plan's first position has half-space margin
    ``<= stop_margin_m`` (it would touch the set grown by the safety radius), the
    result is ``STOP`` with the braking fallback -- thesis §3.3.2, "stop".
    """

    def solve(
        self,
        x0: np.ndarray,
        reference_pos_ned_m: np.ndarray,
        halfspaces: Sequence[HalfSpaces | None] = (),
        yaw_rad: float = 0.0,
    ) -> MPCResult:
        """One tracking step.

        Parameters
        ----------
        x0 : ndarray, shape (nx,)
        reference_pos_ned_m : ndarray, shape (N + 1, 3)
            The intruder's measured past positions to follow, oldest first, NED m.
        halfspaces : sequence of HalfSpaces or None, at most K
        yaw_rad : float
            Yaw reference (quad), rad.
        """
        n1 = self.config.horizon_steps + 1
        ref_pos = as_finite_array(reference_pos_ned_m, "reference_pos_ned_m", ndim=2)
        if ref_pos.shape != (n1, 3):
            raise ValueError(f"reference_pos_ned_m must have shape ({n1}, 3), got {ref_pos.shape}")
        vel = np.gradient(ref_pos, self.config.dt_s, axis=0) if n1 > 1 else np.zeros((1, 3))
        x_ref = self.state_reference(ref_pos, vel, yaw_rad)
        result = self._solve(x0, x_ref, None, halfspaces)
        if result.status is MPCStatus.INFEASIBLE:
            return self._fallback_result(
                x0,
                MPCStatus.STOP,
                f"stop: no plan stays behind the intruder set ({result.reason})",
                result.iterations,
                result.solve_time_s,
                result.solver_fallback,
            )
        if result.status.ok:
            p1 = result.plan_states[1, POS]
            for kk, hs in enumerate(halfspaces):
                if hs is None:
                    continue
                margin = float(hs.normals[0] @ p1 - hs.offsets[0])
                if margin <= self.config.stop_margin_m:
                    return self._fallback_result(
                        x0,
                        MPCStatus.STOP,
                        f"stop: first planned position touches intruder {kk}'s set "
                        f"(margin {margin:.3g} m)",
                        result.iterations,
                        result.solve_time_s,
                        result.solver_fallback,
                    )
        return result
