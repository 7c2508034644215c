r"""Avoidance and tracking MPC (thesis problem 3.10) on one persistent Clarabel solver.

The problem solved every control step (thesis Eqs. 3.5-3.10, ARCHITECTURE.md "MPC"):

.. math::

    \min_{x, u}\ \sum_{i=0}^{N-1} (x_i - x^r_i)^\top Q (x_i - x^r_i)
        + (u_i - u^r_i)^\top R (u_i - u^r_i)
        + (x_N - x^r_N)^\top Q_N (x_N - x^r_N)                 \quad (3.9)

    \text{s.t.}\ x_0 = \hat x_0, \quad x_{i+1} = A x_i + B u_i \quad (3.5),
    \quad \underline x \le x_i \le \overline x\ (i = 1..N),
    \quad \underline u \le u_i \le \overline u\ (i = 0..N-1) \quad (3.6),
    \quad a_{j,k}^\top p_j \ge b_{j,k}\ (j = 1..N,\ k = 1..K)

with :math:`p_j` the position block of :math:`x_j` and the half-spaces of
:mod:`gcs.core.safety` (thesis Algorithms 3-5, :math:`h_k`). The terminal weight
:math:`Q_N` defaults to the solution of the discrete algebraic Riccati equation
for :math:`(A, B, Q, R)`, the infinite-horizon cost-to-go of the unconstrained
LQR (Rawlings, Mayne & Diehl 2017, §2.5); the thesis leaves :math:`Q_N` open.

Form: partial condensing (Axehill 2015, "Controlling the level of sparsity in MPC",
Systems & Control Letters 76; Frison et al. 2016). The horizon is cut into blocks of
:attr:`MPCConfig.condense_block_steps` = M steps. Inside a block the dynamics (3.5) are
substituted, so each state is an affine expression :math:`x_j = E_j z + F_j \hat x_0`;
the states at the block boundaries stay variables, and their dynamics become equality
rows. The variables are, for M = 4,
:math:`z = [u_0..u_3, x_4, u_4..u_7, x_8, \dots, u_{N-1}]`; M = 1 is the sparse form
(every state a variable), M >= N full condensing (inputs only). :math:`x_0` is data, never
a variable: it enters the right-hand sides (:math:`F_j \hat x_0`) and :math:`q`. Clarabel
solves :math:`\min \tfrac12 z^\top P z + q^\top z` s.t. :math:`A z + s = b`,
:math:`s \in \mathcal K`, with :math:`P = \sigma(\sum_j E_j^\top Q_j E_j + \sum_i
G_i^\top R G_i)` and :math:`q = \sigma(\sum_j E_j^\top Q_j (F_j \hat x_0 - x^r_j) - \sum_i
G_i^\top R u^r_i)` (:math:`G_i` picks :math:`u_i` from z, :math:`\sigma` =
:attr:`MPCConfig.cost_scale`): (3.9) times :math:`\sigma` minus a constant, the same
minimiser. Cones: one zero cone for the boundary dynamics, one non-negative cone for the
boxes (two rows per *bounded* quantity: inputs, speed, tilt, body rates; position and yaw
are free and have no rows at all; input rows implied by the rate boxes are left out, see
``LinearMPC._implied_inputs``) and the :math:`N K` half-space rows
:math:`-a^\top E^p_j z + s = -b + a^\top F^p_j \hat x_0`. With the hover model the
axes decouple (x: north, pitch, pitch rate, pitch torque; y; z: down, thrust; yaw), so a
block's expressions stay sparse. The yaw chain touches no half-space and nothing else,
so it is solved exactly on its own (``_FreeChainQP``: closed form, or non-negative least
squares when its bounds bind) and is not in the conic QP at all. For the 12-state model
at N = 20 the QP has 100 variables and 384 rows, against 320 and 740 in the sparse form
with every chain in it. Clarabel's time per iteration
grows with the size and fill of its KKT system (0.06 ms at N = 20 here, against 0.08 ms
for the sparse form of the same problem), so fewer rows and variables is the main lever
besides fewer iterations.

Persistence. The solver is built once, with the full sparsity pattern, in
the constructor (``presolve_enable = False``, ``input_sparse_dropzeros =
False``, every bound finite, every half-space coefficient a structural
nonzero). Each :meth:`LinearMPC.solve` writes only :math:`x_0`, the reference
(:math:`q`), the half-space coefficients (at precomputed positions of the CSC
data array) and offsets (:math:`b`) into preallocated arrays and calls
``solver.update(q=..., A=..., b=...)`` then ``solver.solve()``. Clarabel is an
interior-point method and has no warm start; what persistence saves is the
setup, equilibration and symbolic factorisation.

Status. Every call returns an :class:`MPCResult`. Only ``SOLVED`` (and
``ALMOST_SOLVED``, Clarabel's "reduced tolerances met", accepted only when the
returned plan satisfies every constraint to :attr:`MPCConfig.accept_violation`)
carry the optimiser's plan. Anything else -- infeasible, time or iteration
limit, numerical trouble, or the tracking controller's "stop" -- carries a
freshly computed braking/hold plan (thesis Algorithms 3-4 print "stop"), with
``fallback=True`` and a reason; never an exception, never a stale plan.
"""

from __future__ import annotations

import enum
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import clarabel
import numpy as np
import scipy.linalg
import scipy.optimize
import scipy.sparse as sp
import scipy.sparse.csgraph

from gcs import thesis
from gcs.core.models import (
    POS,
    RATES,
    VEL,
    QuadrotorParams,
    double_integrator3,
    double_integrator3_continuous,
    quadrotor12,
    quadrotor12_continuous,
)
from gcs.core.safety import HalfSpaces
from gcs.validation import as_finite_array

_log = logging.getLogger(__name__)

ModelName = Literal["quadrotor12", "double_integrator3"]

_INACTIVE_NORMAL = np.full(3, 1.0 / np.sqrt(3.0))
"""Normal written into unused half-space rows: all coefficients non-zero."""

_ESCAPE_HEADINGS = 16
"""Evenly spaced horizontal headings among the escape candidates (``fallback_plan``)."""
_ESCAPE_QUANTUM_M = 0.01
"""Resolution of the leximin ranking of escape candidates, m."""


def _bounded_toward(
    vel_target: np.ndarray, vel: np.ndarray, dt_s: float, u_max: np.ndarray
) -> np.ndarray:
    """Inputs (C, 3) ``(v* - v) / dt`` scaled (direction kept) into the box ``|u_i| <= u_max_i``."""
    u = (vel_target - vel) / dt_s
    over = np.max(np.abs(u) / u_max, axis=1, keepdims=True)
    return np.asarray(u / np.maximum(over, 1.0))


def _set_margins(
    pos: np.ndarray, centers: np.ndarray, shapes: np.ndarray, radius_m: float
) -> np.ndarray:
    r"""Margins (C, K N) of positions (C, N, 3) to the sets ``E(c, Q)`` (K, N, ...) grown by r.

    :math:`\lVert p - c\rVert - \sqrt{u^\top Q u} - r`, :math:`u = (p - c)/\lVert p - c\rVert`:
    the gap to the support plane :math:`u^\top x \le u^\top c + \sqrt{u^\top Q u}` of the
    ellipsoid facing ``p`` (negative inside it).
    """
    d = pos[:, None, :, :] - centers[None]  # (C, K, N, 3)
    dist = np.linalg.norm(d, axis=-1)
    u = d / np.maximum(dist, 1e-12)[..., None]
    u[dist < 1e-12] = np.array([1.0, 0.0, 0.0])
    spread = np.sqrt(np.maximum(np.einsum("cknd,knde,ckne->ckn", u, shapes, u), 0.0))
    return np.asarray((dist - spread - radius_m).reshape(pos.shape[0], -1))


def _leximin(rows: np.ndarray, quantum: float) -> int:
    """Index of the row (C, M) whose sorted values are lexicographically largest.

    Values are compared at ``quantum`` resolution; a full tie goes to the lowest index.
    """
    keys = np.floor(np.sort(rows, axis=1) / quantum)
    order = np.lexsort((-np.arange(rows.shape[0]), *keys.T[::-1]))
    return int(order[-1])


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


_STATUS_MAP: dict[str, MPCStatus] = {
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


LIVE_TIME_LIMIT_S = 0.05
"""Default wall-clock limit of one solve, s: half the thesis' 0.1 s control period."""


@dataclass(frozen=True, kw_only=True)
class MPCConfig:
    """Configuration of one MPC controller (model, horizon, weights, bounds, solver).

    Weights are diagonals; ``None`` picks the model's documented default
    (:meth:`weights`). Bounds: per-axis speed, tilt (roll and pitch), body rate,
    input. Position and yaw are unbounded: they get no constraint rows at all
    (huge constant boxes cost the interior-point method ~8 extra iterations,
    never-active boxes relative to x_0 cost 8 rows per step, an eighth of the KKT
    system). No bound is infinite: Clarabel refuses data updates when presolve
    drops rows.
    """

    model: ModelName = "quadrotor12"
    """``"quadrotor12"`` (12 states, 4 inputs) or ``"double_integrator3"`` (6, 3)."""
    dt_s: float = thesis.DT_S
    """Control period, s."""
    horizon_steps: int = thesis.HORIZON_STEPS
    """Horizon N, steps (thesis Table 3.1: 9)."""
    n_intruders: int = 1
    """K: half-space rows per step reserved at construction."""
    state_weights: tuple[float, ...] | None = None
    """diag(Q). Default quad: pos 1, vel 0.2, roll/pitch 0.5, yaw 0.5, rates 0.05;
    DI: pos 1, vel 0.2."""
    input_weights: tuple[float, ...] | None = None
    """diag(R). Default quad: thrust 0.05 /N^2, torques 20 /(N m)^2; DI: 0.1 /(m/s^2)^2."""
    terminal_weights: tuple[float, ...] | None = None
    """diag(Q_N); ``None`` = DARE solution for (A, B, Q, R) (full matrix)."""
    max_speed_m_s: float = thesis.CONTROLLED_MAX_SPEED_M_S
    """Bound on |v_n|, |v_e|, |v_d|, m/s."""
    max_tilt_rad: float = 0.35
    """Bound on |roll|, |pitch|, rad (quad); keeps the small-angle model valid."""
    max_rate_rad_s: float = 3.0
    """Bound on |p|, |q|, |r|, rad/s (quad)."""
    max_acc_m_s2: float = 2.0
    """Bound on each acceleration input, m/s^2 (DI)."""
    thrust_fraction: float = 0.8
    """Fraction of the thrust-deviation range [-m g, 4 T_max - m g] the MPC may use (quad);
    the rest is left to the onboard attitude loop."""
    torque_fraction: float = 0.8
    """Fraction of the torque limits (roll/pitch l T_max, yaw 2 (b/k) T_max) usable (quad)."""
    reach_margin: float = 5.0
    """Margin, m, of the reach bound that places unused half-space rows where they are
    never active (see ``LinearMPC._inactive_offsets``)."""
    params: QuadrotorParams = field(default_factory=QuadrotorParams)
    """Airframe of the controlled quadrotor."""
    cost_scale: float = 0.3
    """Factor sigma on the whole cost passed to Clarabel (P -> sigma P, q -> sigma q: the
    same minimiser). Without equilibration it sets the balance between the cost and the
    constraint rows the interior-point method sees. Interior-point iterations on the
    benchmark sequences (bench/bench_mpc.py, 500 steps, the other defaults; mean / 99th
    percentile), sigma = 0.15, 0.2, 0.3, 0.5: quadrotor12 N = 20: 9.0 / 13, 8.9 / 14,
    8.8 / 14, 8.9 / 17; N = 10: 8.5 / 11, 8.5 / 11, 8.5 / 12, 8.6 / 15."""
    tol_gap_abs: float = 3e-7
    """Clarabel absolute duality-gap tolerance (on the sigma-scaled cost)."""
    tol_gap_rel: float = 2e-9
    """Clarabel relative duality-gap tolerance. With a far goal the cost is large and flat
    in the thrust, so this criterion decides when a solve stops. Largest first-input error
    against the benchmark's reference (bench/bench_mpc.py ``TIGHT``; quadrotor12, N = 20,
    500 steps) and mean iterations: 1e-6: 2.2e-3 N (7.4), 1e-7: 6.4e-4 (8.0), 1e-8: 1.5e-4
    (8.5), 2e-9: 1.1e-5 (8.8); at N = 10 and 30, 2e-9 gives 6e-6 and 2e-5. The error
    jumps with the sequence: another one had 2.4e-3 N at 2e-8, hence the margin."""
    tol_feas: float = 3e-7
    """Clarabel primal/dual feasibility tolerance."""
    tol_infeas: float = 1e-8
    """Clarabel infeasibility-certificate tolerances (abs and rel)."""
    equilibrate_enable: bool = False
    """Clarabel Ruiz equilibration (computed once, on the construction data). Off: on the
    benchmark sequences it cost 3 more iterations (quadrotor12 N = 20: median 11 against
    8 at tolerance 1e-7, mean 10.9 against 8.2) for the same first-input error."""
    condense_block_steps: int | None = None
    """Block length M of the partial condensing (module docstring, "Form"): the states
    inside a block of M steps are eliminated, those at block boundaries stay variables.
    M = 1 is the sparse form, M >= N full condensing. Longer blocks have fewer variables
    but denser rows: every half-space row couples all inputs of its block, so the best M
    falls with the number of half-space rows. ``None`` (default): 4 for K <= 2
    intruders, 3 for K <= 5, else 2 (:attr:`block_steps`). Measured (quadrotor12, N =
    20): one intruder, bench/bench_mpc.py's sequence, M = 1 0.88 ms median (thread CPU,
    best of 4 passes), 2: 0.68, 3: 0.64, 4: 0.65, 5: 0.67, 10: 0.74; ten intruders,
    bench/bench_multi.py's loop, M = 1 1.57-1.73 ms median, 2: 1.38-1.46, 4: 1.75-1.85."""
    max_step_fraction: float = 0.999
    """Clarabel's fraction of the step to the cone boundary (its default 0.99). On the
    benchmark sequences: quadrotor12 N = 20, mean iterations 9.1 -> 8.9 (median 9 -> 8),
    N = 10 8.9 -> 8.6, N = 30 9.5 -> 9.1, the first-input error unchanged (1e-5)."""
    split_free_chains: bool = True
    """Solve chains that nothing couples to the rest and no half-space sees (the hover
    quadrotor's yaw, yaw rate and yaw torque) exactly on their own -- closed form, or
    non-negative least squares when their bounds bind (``_FreeChainQP``) -- instead of in
    the conic QP. The minimiser is the same; the QP loses 28 of its 128 variables and 88
    of its 472 rows at N = 20 (quadrotor12; the double integrator has no such chain)."""
    iterative_refinement: bool = False
    """Clarabel iterative refinement of the KKT solves: off by default; it doubled the
    solve time on this problem without changing the first input by more than 1e-6."""
    max_iter: int = 50
    """Clarabel iteration limit."""
    time_limit_s: float | None = LIVE_TIME_LIMIT_S
    """Clarabel wall-clock limit per solve, s; ``None``: no limit. Live runners keep a limit
    (half the default control period), so a late solve falls back instead of missing the
    step; offline runs have none, so no wall clock can change their results
    (:func:`gcs.experiments.loop.offline_mission_config`)."""
    accept_violation: float = 1e-4
    """Largest constraint violation (scaled units of each row) for accepting AlmostSolved."""
    stop_margin_m: float = 1e-3
    """Tracking: a first-step half-space margin at or below this means "touch" -> STOP, m."""

    def __post_init__(self) -> None:
        if self.model not in ("quadrotor12", "double_integrator3"):
            raise ValueError(
                f"MPCConfig.model must be quadrotor12 or double_integrator3, got {self.model!r}"
            )
        if not (isinstance(self.horizon_steps, int) and self.horizon_steps >= 1):
            raise ValueError(
                f"MPCConfig.horizon_steps must be an int >= 1, got {self.horizon_steps!r}"
            )
        if not (isinstance(self.n_intruders, int) and self.n_intruders >= 0):
            raise ValueError(f"MPCConfig.n_intruders must be an int >= 0, got {self.n_intruders!r}")
        if not (isinstance(self.max_iter, int) and self.max_iter >= 1):
            raise ValueError(f"MPCConfig.max_iter must be an int >= 1, got {self.max_iter!r}")
        block = self.condense_block_steps
        if block is not None and not (isinstance(block, int) and block >= 1):
            raise ValueError(
                "MPCConfig.condense_block_steps must be None or an int >= 1, "
                f"got {self.condense_block_steps!r}"
            )
        for name in (
            "dt_s",
            "max_speed_m_s",
            "max_tilt_rad",
            "max_rate_rad_s",
            "max_acc_m_s2",
            "reach_margin",
            "cost_scale",
            "tol_gap_abs",
            "tol_gap_rel",
            "tol_feas",
            "tol_infeas",
            "accept_violation",
        ):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"MPCConfig.{name} must be finite and > 0, got {value!r}")
        limit = self.time_limit_s
        if limit is not None and not (math.isfinite(limit) and limit > 0):
            raise ValueError(
                f"MPCConfig.time_limit_s must be None or finite and > 0, got {limit!r}"
            )
        if not (0 < self.max_step_fraction < 1):
            raise ValueError(
                f"MPCConfig.max_step_fraction must be in (0, 1), got {self.max_step_fraction!r}"
            )
        for name in ("thrust_fraction", "torque_fraction"):
            value = getattr(self, name)
            if not (0 < value <= 1):
                raise ValueError(f"MPCConfig.{name} must be in (0, 1], got {value!r}")
        if not np.isfinite(self.stop_margin_m):
            raise ValueError("MPCConfig.stop_margin_m must be finite")
        nx, nu = self.dims
        for name, size in (("state_weights", nx), ("input_weights", nu), ("terminal_weights", nx)):
            value = getattr(self, name)
            if value is None:
                continue
            arr = np.asarray(value, dtype=float)
            if arr.shape != (size,) or not np.all(np.isfinite(arr)) or np.any(arr < 0):
                raise ValueError(f"MPCConfig.{name} must be {size} finite values >= 0")
        if self.input_weights is not None and np.any(np.asarray(self.input_weights) <= 0):
            raise ValueError("MPCConfig.input_weights must be > 0 (R positive definite, Eq. 3.9)")

    @property
    def block_steps(self) -> int:
        """The partial-condensing block length in force (:attr:`condense_block_steps`)."""
        if self.condense_block_steps is not None:
            return self.condense_block_steps
        return 4 if self.n_intruders <= 2 else 3 if self.n_intruders <= 5 else 2

    @property
    def dims(self) -> tuple[int, int]:
        """(nx, nu) of the model."""
        return (12, 4) if self.model == "quadrotor12" else (6, 3)

    def system(self) -> tuple[np.ndarray, np.ndarray]:
        """Discrete (A, B) of the model at ``dt_s`` (exact ZOH, :mod:`gcs.core.models`)."""
        if self.model == "quadrotor12":
            return quadrotor12(self.dt_s, self.params)
        return double_integrator3(self.dt_s)

    def continuous_system(self) -> tuple[np.ndarray, np.ndarray]:
        """Continuous (A_c, B_c) of the model, for accelerations of a plan."""
        if self.model == "quadrotor12":
            return quadrotor12_continuous(self.params)
        return double_integrator3_continuous()

    def weights(self) -> tuple[np.ndarray, np.ndarray]:
        """(diag Q, diag R) with the documented defaults filled in."""
        if self.model == "quadrotor12":
            q_def = [1.0] * 3 + [0.2] * 3 + [0.5] * 3 + [0.05] * 3
            r_def = [0.05, 20.0, 20.0, 20.0]
        else:
            q_def = [1.0] * 3 + [0.2] * 3
            r_def = [0.1] * 3
        q = np.asarray(self.state_weights if self.state_weights is not None else q_def, float)
        r = np.asarray(self.input_weights if self.input_weights is not None else r_def, float)
        return q, r

    def box_envelope(self, boxed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        r"""(r, l): the braking envelope of the bounded states ``boxed``.

        A state box that x_0 already violates (the vehicle overshot the speed bound,
        or a gust tilted it) makes problem 3.10 infeasible at step 1 whatever the
        inputs -- the fallback would fly instead of the optimiser (in the 6-DOF
        campaign, 74 % of the unsolved steps). For a state outside its box at x_0
        (on that side) the controller bounds it at step j by

        .. math:: \max\big(\bar x_i,\ x_{0,i} - r_i \max(0, j - l_i)\big)

        instead: a braking envelope that may hold :math:`x_0` for :math:`l_i` steps
        (the time to start braking) and then tightens by :math:`r_i` per step until
        it meets the box. It never exceeds :math:`x_0`, so replanning cannot ratchet
        the state further out; inside the box the rows are the plain box and the
        problem is unchanged.

        * double integrator, velocity: :math:`l = 0`, :math:`r = a_{max} dt` -- full
          braking meets the envelope exactly, so the boxes can always be met;
        * quadrotor, velocity: the drone must tilt back before it brakes: :math:`l = 1`,
          then half of full tilt's deceleration, :math:`r = g_0 \theta_{max} dt / 2`
          (hover linearisation, :math:`\dot v_n = -g_0\theta`); tilt: :math:`l = 1`,
          :math:`r = \omega_{max} dt / 2`; body rates: :math:`l = 0`,
          :math:`r = \tau_{max} dt / (2 I)`.
        """
        dt = self.dt_s
        nx, _ = self.dims
        rate, lag = np.zeros(nx), np.zeros(nx)
        if self.model == "double_integrator3":
            rate[VEL] = self.max_acc_m_s2 * dt
        else:
            p = self.params
            rate[VEL] = 0.5 * p.gravity_m_s2 * self.max_tilt_rad * dt
            rate[6:8] = 0.5 * self.max_rate_rad_s * dt
            lag[VEL] = lag[6:8] = 1.0
            _, _, u_lo, _ = self.bounds()
            inertia = np.array([p.ixx_kg_m2, p.iyy_kg_m2, p.izz_kg_m2])
            rate[RATES] = 0.5 * np.abs(u_lo[1:]) / inertia * dt
        return rate[boxed], lag[boxed]

    def bounds(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(x_lo, x_hi, u_lo, u_hi): state and input boxes.

        Entries of ``x_lo``/``x_hi`` for position and yaw are 0 here, meaning
        "unbounded": the controller makes rows only for states with
        ``x_hi > x_lo``.
        """
        nx, nu = self.dims
        x_hi = np.zeros(nx)
        x_hi[VEL] = self.max_speed_m_s
        if self.model == "quadrotor12":
            x_hi[6:8] = self.max_tilt_rad
            x_hi[RATES] = self.max_rate_rad_s
            p = self.params
            mg = p.hover_thrust_n
            t_max = p.max_thrust_per_motor_n
            u_lo = np.array(
                [
                    -self.thrust_fraction * mg,
                    -self.torque_fraction * p.arm_length_m * t_max,
                    -self.torque_fraction * p.arm_length_m * t_max,
                    -self.torque_fraction * 2.0 * p.yaw_torque_per_thrust_m * t_max,
                ]
            )
            u_hi = -u_lo
            u_hi[0] = self.thrust_fraction * (4.0 * t_max - mg)
        else:
            u_hi = np.full(nu, self.max_acc_m_s2)
            u_lo = -u_hi
        return -x_hi, x_hi, u_lo, u_hi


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
    """

    status: MPCStatus
    plan_states: np.ndarray
    plan_inputs: np.ndarray
    u0: np.ndarray
    iterations: int
    solve_time_s: float
    reason: str
    fallback: bool

    def __post_init__(self) -> None:
        for name in ("plan_states", "plan_inputs", "u0"):
            arr = np.array(getattr(self, name), dtype=float)
            arr.flags.writeable = False
            object.__setattr__(self, name, arr)
        if self.plan_states.shape[0] != self.plan_inputs.shape[0] + 1:
            raise ValueError("MPCResult: plan_states must have one row more than plan_inputs")
        if self.fallback == self.status.ok:
            raise ValueError("MPCResult: fallback must be set exactly when the status is not ok")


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


def _widened_bounds(
    x0_boxed: np.ndarray, hi: np.ndarray, lo: np.ndarray, decay: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Per-step (hi, -lo) bounds (N, nb) widened to the braking envelope.

    ``max(bound, x_0 - decay_j)`` where x_0 lies beyond the bound on that side, the plain
    bound elsewhere (:meth:`MPCConfig.box_envelope`); ``hi`` and ``lo`` are the plain upper
    bounds and negated lower bounds, broadcastable to ``decay`` (N, nb).
    """
    wide_hi = np.where(x0_boxed > hi, np.maximum(hi, x0_boxed - decay), hi)
    wide_lo = np.where(-x0_boxed > lo, np.maximum(lo, -x0_boxed - decay), lo)
    return wide_hi, wide_lo


def _free_chains(
    a_mat: np.ndarray, b_mat: np.ndarray, w_states: np.ndarray, r_mat: np.ndarray
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Groups of states and inputs that nothing couples to the rest and no half-space sees.

    Connected components of the graph with an edge wherever ``A``, ``B``, the state
    weights ``w_states`` (Q + |Q_N|) or ``R`` have a non-zero; a component without a
    position state and with at least one input is returned as (states, inputs). For the
    hover quadrotor that is the yaw chain (yaw, yaw rate; yaw torque).
    """
    nx, nu = b_mat.shape
    adj = np.zeros((nx + nu, nx + nu), dtype=bool)
    adj[:nx, :nx] = (a_mat != 0.0) | (w_states != 0.0)
    adj[:nx, nx:] = b_mat != 0.0
    adj[nx:, nx:] = r_mat != 0.0
    adj |= adj.T
    n_comp, labels = scipy.sparse.csgraph.connected_components(sp.csr_matrix(adj), directed=False)
    out = []
    pos = np.arange(nx)[POS]
    for c in range(n_comp):
        members = np.flatnonzero(labels == c)
        states, inputs = members[members < nx], members[members >= nx] - nx
        if inputs.size and states.size and not np.isin(states, pos).any():
            out.append((states, inputs))
    return out


class _FreeChainQP:
    r"""Exact solve of a decoupled chain of problem 3.10 outside the conic QP.

    A chain that neither the dynamics nor the cost nor any half-space couples to the
    other states (:func:`_free_chains`; the hover quadrotor's yaw) has a separate
    minimiser. Condensed over its own inputs :math:`\tau` it is

    .. math:: \min_\tau \tfrac12 \tau^\top H \tau + g^\top \tau
        \quad \text{s.t.}\ C\tau \le d

    (its share of Eq. 3.9 and of the boxes 3.6; H is positive definite as R is). The
    unconstrained minimiser :math:`\tau^* = -H^{-1} g` (one Cholesky solve) is the
    answer whenever it satisfies :math:`C\tau^* \le d`; otherwise the substitution
    :math:`\tau = \tau^* + L^{-\top} w` (:math:`H = L L^\top`) makes it the least-distance
    problem :math:`\min \|w\|` s.t. :math:`C L^{-\top} w \le d - C\tau^*`, solved exactly
    by non-negative least squares (Lawson & Hanson 1974, *Solving Least Squares
    Problems*, ch. 23, algorithm LDP; :func:`scipy.optimize.nnls`).
    """

    def __init__(
        self,
        ctrl: LinearMPC,
        states: np.ndarray,
        inputs: np.ndarray,
        envelope: tuple[np.ndarray, np.ndarray],
    ) -> None:
        cfg = ctrl.config
        n_h = cfg.horizon_steps
        self.states, self.inputs = states, inputs
        ns, ni = states.size, inputs.size
        a_s = ctrl.A[np.ix_(states, states)]
        b_s = ctrl.B[np.ix_(states, inputs)]
        nv = n_h * ni
        e_mat = np.zeros((n_h + 1, ns, nv))
        f_mat = np.zeros((n_h + 1, ns, ns))
        f_mat[0] = np.eye(ns)
        for t in range(n_h):
            e_mat[t + 1] = a_s @ e_mat[t]
            e_mat[t + 1][:, t * ni : (t + 1) * ni] += b_s
            f_mat[t + 1] = a_s @ f_mat[t]
        q_s = ctrl.Q[np.ix_(states, states)]
        qn_s = ctrl.Q_N[np.ix_(states, states)]
        r_s = ctrl.R[np.ix_(inputs, inputs)]
        hess = np.kron(np.eye(n_h), r_s)
        g_x = np.zeros((nv, ns))
        g_r = np.zeros((nv, n_h * ns))
        for j in range(1, n_h + 1):
            eq_j = e_mat[j].T @ (q_s if j < n_h else qn_s)
            hess += eq_j @ e_mat[j]
            g_x += eq_j @ f_mat[j]
            g_r[:, (j - 1) * ns : j * ns] = eq_j
        self._chol = scipy.linalg.cho_factor(0.5 * (hess + hess.T), lower=True)
        # tau* = -H^-1 g, g = G_x x_0 - G_r vec(x^r) - vec(R u^r): the solves done once
        self._k_x = scipy.linalg.cho_solve(self._chol, g_x)
        self._k_r = scipy.linalg.cho_solve(self._chol, g_r)
        self._k_u = scipy.linalg.cho_solve(self._chol, np.kron(np.eye(n_h), r_s))
        # rows: inputs (all steps), bounded states (steps 1..N)
        bounded = np.flatnonzero(ctrl.x_hi[states] > ctrl.x_lo[states])
        eye = np.eye(nv)
        c_rows = [eye, -eye]
        d_const = [np.tile(ctrl.u_hi[inputs], n_h), -np.tile(ctrl.u_lo[inputs], n_h)]
        d_x = [np.zeros((nv, ns)), np.zeros((nv, ns))]
        hi, lo = ctrl.x_hi[states][bounded], -ctrl.x_lo[states][bounded]
        for j in range(1, n_h + 1):
            c_rows += [e_mat[j][bounded], -e_mat[j][bounded]]
            d_const += [hi, lo]
            d_x += [-f_mat[j][bounded], f_mat[j][bounded]]
        self._c = np.vstack(c_rows)
        self._d_const = np.concatenate(d_const)
        self._d_x = np.vstack(d_x)
        self._n_in_rows = 2 * nv
        self._bounded, self._hi, self._lo = bounded, hi, lo
        rate, lag = envelope
        steps = np.arange(1, n_h + 1)[:, None]
        self._decay = rate[bounded][None, :] * np.maximum(steps - lag[bounded][None, :], 0.0)
        # LDP data: G = C L^-T (m, nv)
        self._g_ldp = scipy.linalg.solve_triangular(self._chol[0], self._c.T, lower=True).T
        self._e_all = e_mat.reshape((n_h + 1) * ns, nv)
        self._f_all = f_mat.reshape((n_h + 1) * ns, ns)
        self._n_h, self._ns, self._ni = n_h, ns, ni
        self._tau = np.zeros(nv)
        self._d = self._d_const.copy()
        self._x0 = np.zeros(ns)
        sel = np.eye(ns)[bounded]
        self._box_sel = np.vstack([sel, -sel])  # x_0 outside [lo, hi]: the envelope
        self._box_first = np.concatenate([hi, lo])

    def stage(self, x0: np.ndarray, x_ref: np.ndarray, u_ref: np.ndarray | None) -> None:
        """tau* and d for this step (x_0, the references; the braking envelope as in the QP)."""
        x0_s = x0[self.states]
        self._x0 = x0_s
        tau = self._k_r @ x_ref[1:, self.states].ravel() - self._k_x @ x0_s
        if u_ref is not None:
            tau += self._k_u @ u_ref[:, self.inputs].ravel()
        self._tau = tau
        d = self._d_const + self._d_x @ x0_s
        if (self._box_sel @ x0_s - self._box_first).max(initial=-1.0) > 0.0:
            xb = x0_s[self._bounded]
            n_h, nb, r0 = self._n_h, self._bounded.size, self._n_in_rows
            wide_hi, wide_lo = _widened_bounds(xb, self._hi, self._lo, self._decay)
            rows = d[r0:].reshape(n_h, 2, nb)
            rows[:, 0] += wide_hi - self._hi
            rows[:, 1] += wide_lo - self._lo
        self._d = d

    def solve(self, states: np.ndarray, inputs: np.ndarray) -> bool:
        """Write the chain's plan into ``states`` (N+1, nx) and ``inputs``; False if infeasible."""
        tau = self._tau
        slack = self._d - self._c @ tau
        if (slack + 1e-9 * (1.0 + np.abs(self._d))).min() < 0.0:
            # least distance: min |w| s.t. G w <= slack, as NNLS of [-G'; -slack'] u ~ e_n+1
            nv = tau.size
            e_mat = np.vstack([-self._g_ldp.T, -slack[None, :]])
            f_vec = np.zeros(nv + 1)
            f_vec[-1] = 1.0
            u, _ = scipy.optimize.nnls(e_mat, f_vec, maxiter=50 * e_mat.shape[1])
            resid = e_mat @ u - f_vec
            if abs(resid[-1]) < 1e-12:
                return False
            w = -resid[:nv] / resid[-1]
            tau = tau + scipy.linalg.solve_triangular(self._chol[0], w, lower=True, trans="T")
            if np.any(self._d - self._c @ tau < -1e-7 * (1.0 + np.abs(self._d))):
                return False
        ns = self._ns
        states[:, self.states] = (self._e_all @ tau + self._f_all @ self._x0).reshape(-1, ns)
        inputs[:, self.inputs] = tau.reshape(self._n_h, self._ni)
        return True


class LinearMPC:
    """Problem 3.10 on one persistent Clarabel solver; base of the avoidance/tracking MPCs.

    Parameters
    ----------
    config : MPCConfig, optional

    Attributes
    ----------
    solver_constructions : int
        How many ``clarabel.DefaultSolver`` this controller built (1 after construction,
        and it stays 1).
    """

    total_solver_constructions: int = 0
    """Solvers built by all controllers in this process (diagnostic)."""

    def __init__(self, config: MPCConfig | None = None) -> None:
        cfg = config if config is not None else MPCConfig()
        self.config = cfg
        self.A, self.B = cfg.system()
        self.nx, self.nu = cfg.dims
        n_h, k = cfg.horizon_steps, cfg.n_intruders
        q_diag, r_diag = cfg.weights()
        self.Q = np.diag(q_diag)
        self.R = np.diag(r_diag)
        # LQR gain and cost-to-go, once: terminal weight and fallback feedback.
        p_are = scipy.linalg.solve_discrete_are(
            self.A, self.B, self.Q + 1e-9 * np.eye(self.nx), self.R
        )
        p_are = 0.5 * (p_are + p_are.T)
        self.Q_N = np.diag(cfg.terminal_weights) if cfg.terminal_weights is not None else p_are
        # Q_N in the QP: the DARE of decoupled axis chains is block-diagonal; its
        # cross-chain entries are rounding (< 1e-14 of the largest) and would only add
        # structural non-zeros, so entries below 1e-12 of the largest are zero
        q_n = self.Q_N.copy()
        q_n[np.abs(q_n) < 1e-12 * np.abs(q_n).max()] = 0.0
        self._q_n_sparse = q_n
        s_mat = self.R + self.B.T @ p_are @ self.B
        self._lqr_gain = scipy.linalg.solve(s_mat, self.B.T @ p_are @ self.A, assume_a="pos")
        self.x_lo, self.x_hi, self.u_lo, self.u_hi = cfg.bounds()

        free = _free_chains(self.A, self.B, self.Q + np.abs(self._q_n_sparse), self.R)
        if not cfg.split_free_chains:
            free = []
        self._free = [
            _FreeChainQP(self, states, inputs, cfg.box_envelope(states)) for states, inputs in free
        ]
        split_s = np.concatenate([c.states for c in self._free]) if free else np.zeros(0, int)
        split_u = np.concatenate([c.inputs for c in self._free]) if free else np.zeros(0, int)
        self._qp_states = np.setdiff1d(np.arange(self.nx), split_s)
        self._qp_inputs = np.setdiff1d(np.arange(self.nu), split_u)
        self._build_problem(n_h, k)
        self.solver_constructions = 0
        self._solver = self._make_solver()

    # ----------------------------------------------------------------- construction
    def _build_problem(self, n_h: int, k: int) -> None:
        r"""The partially condensed QP (module docstring, "Form"), built once.

        Every state is an affine expression of the variables z and of x_0,
        :math:`x_j = E_j z + F_j x_0` (:math:`E_0 = 0, F_0 = I`): inside a block
        :math:`x_{j+1} = A x_j + B u_j` is substituted (Eq. 3.5), at a block boundary
        the state is a variable and the substituted expression becomes equality rows.
        """
        cfg = self.config
        nx = self.nx
        block = min(cfg.block_steps, n_h)
        steps = np.arange(n_h)
        boundaries = [j for j in range(block, n_h, block)]  # states x_j kept as variables
        # z = [u_0 .. u_{M-1}, x_M, u_M .. u_{2M-1}, x_{2M}, ..., u_{N-1}]
        u_cols = np.empty((n_h, self._qp_inputs.size), dtype=np.int64)
        x_var_cols: dict[int, np.ndarray] = {}
        col = 0
        qu, qs = self._qp_inputs, self._qp_states
        for t in range(n_h):
            u_cols[t] = col + np.arange(qu.size)
            col += qu.size
            if t + 1 in boundaries:
                x_var_cols[t + 1] = col + np.arange(qs.size)
                col += qs.size
        n_var = col
        self.n_var = n_var
        self._u_cols = u_cols
        # affine state expressions, and the boundary equalities they turn into
        e_mat = np.zeros((n_h + 1, nx, n_var))
        f_mat = np.zeros((n_h + 1, nx, nx))
        f_mat[0] = np.eye(nx)
        eq_a: list[np.ndarray] = []
        eq_w: list[np.ndarray] = []
        for t in range(n_h):
            e_next = self.A @ e_mat[t]
            e_next[:, u_cols[t]] += self.B[:, qu]
            f_next = self.A @ f_mat[t]
            if t + 1 in x_var_cols:
                sel = np.zeros((qs.size, n_var))
                sel[np.arange(qs.size), x_var_cols[t + 1]] = 1.0
                # x_j - (A x_{j-1} + B u_{j-1}) = (the x_0 part)
                eq_a.append(sel - e_next[qs])
                eq_w.append(f_next[qs])
                e_next[qs], f_next[qs] = sel, 0.0
            e_mat[t + 1], f_mat[t + 1] = e_next, f_next
        self._e_all = e_mat.reshape((n_h + 1) * nx, n_var)
        self._f_all = f_mat.reshape((n_h + 1) * nx, nx)

        # cost (Eq. 3.9 x 1/2, times sigma): P = sum_j E_j' Q_j E_j + sum_i G_i' R G_i;
        # q = H_x x_0 - H_r vec(x^r_1..x^r_N) - [R u^r_i at u_i's columns]
        sigma = cfg.cost_scale
        p_dense = np.zeros((n_var, n_var))
        h_x = np.zeros((n_var, nx))
        h_r = np.zeros((n_var, n_h * nx))
        # the QP's share of the cost: the decoupled free chains' rows and columns are out
        q_qp = np.zeros((nx, nx))
        q_qp[np.ix_(qs, qs)] = self.Q[np.ix_(qs, qs)]
        qn_qp = np.zeros((nx, nx))
        qn_qp[np.ix_(qs, qs)] = self._q_n_sparse[np.ix_(qs, qs)]
        r_qp = self.R[np.ix_(qu, qu)]
        self._r_qp = r_qp
        for j in range(1, n_h + 1):
            q_j = q_qp if j < n_h else qn_qp
            eq_j = e_mat[j].T @ q_j
            p_dense += eq_j @ e_mat[j]
            h_x += eq_j @ f_mat[j]
            h_r[:, (j - 1) * nx : j * nx] = eq_j
        for t in range(n_h):
            p_dense[np.ix_(u_cols[t], u_cols[t])] += r_qp
        p_dense = sigma * np.triu(p_dense)
        # exact zeros stay zeros (A, B, Q, R and the cleaned Q_N are chain-block-diagonal);
        # rounding residue below 1e-14 of the largest entry is dropped with them
        p_dense[np.abs(p_dense) <= 1e-14 * np.abs(p_dense).max()] = 0.0
        self._P = sp.csc_matrix(p_dense)
        self._q_x = sigma * h_x
        self._q_r = sigma * h_r

        # constraint rows: dense row blocks over z, constant part of b, x_0 part of b
        a_blocks: list[np.ndarray] = []
        b_const: list[np.ndarray] = []
        b_x0: list[np.ndarray] = []
        for a_eq, w_eq in zip(eq_a, eq_w, strict=True):  # zero cone: A_eq z = W x_0
            a_blocks.append(a_eq)
            b_const.append(np.zeros(qs.size))
            b_x0.append(w_eq)
        n_eq = qs.size * len(eq_a)
        # inputs (Eq. 3.6): u_i <= hi, -u_i <= -lo; rows implied by a bounded state
        # that integrates the input alone are left out (see _implied_inputs)
        implied = self._implied_inputs()
        self.implied_input_rows = implied
        for t in range(n_h):
            keep = np.arange(qu.size) if t == 0 else np.flatnonzero(~np.isin(qu, implied))
            g = np.zeros((keep.size, n_var))
            g[np.arange(keep.size), u_cols[t][keep]] = 1.0
            a_blocks += [g, -g]
            b_const += [self.u_hi[qu[keep]], -self.u_lo[qu[keep]]]
            b_x0 += [np.zeros((keep.size, nx))] * 2
        # states: x_j <= hi, -x_j <= -lo (j = 1..N) for the bounded states only (speed,
        # tilt, rates); position and yaw are free and need no rows
        boxed = np.intersect1d(np.flatnonzero(self.x_hi > self.x_lo), qs)
        r = sum(blk.shape[0] for blk in a_blocks)
        xbox_rows: list[np.ndarray] = []
        for j in range(1, n_h + 1):
            e_b, f_b = e_mat[j][boxed], f_mat[j][boxed]
            a_blocks += [e_b, -e_b]
            b_const += [self.x_hi[boxed], -self.x_lo[boxed]]
            b_x0 += [-f_b, f_b]
            xbox_rows.append(r + np.arange(2 * boxed.size))
            r += 2 * boxed.size
        # state-box rows (N, 2 nb): [x_hi rows, -x_lo rows] of step j = 1..N, whose
        # bounds _stage widens to the braking envelope when x_0 needs it
        self._boxed = boxed
        self._xbox_rows = np.array(xbox_rows, dtype=np.int64).reshape(n_h, 2 * boxed.size)
        rate, lag = cfg.box_envelope(boxed)
        self._box_decay = rate[None, :] * np.maximum((steps + 1)[:, None] - lag[None, :], 0.0)
        self._box_hi = np.tile(self.x_hi[boxed], (n_h, 1))
        self._box_lo = np.tile(-self.x_lo[boxed], (n_h, 1))
        self._box_plain = np.concatenate([self._box_hi, self._box_lo], axis=1)
        sel = np.eye(nx)[boxed]
        self._box_sel = np.vstack([sel, -sel])  # [x_b; -x_b] <= [hi; -lo] at step 1
        self._box_first = self._box_plain[0]
        # half-spaces -a' p_j <= -b + a' F_j^p x_0 (j = 1..N, K per step): coefficients
        # -a' E_j^p on every column E_j^p touches (structural, also where a has a zero)
        self._hs_row0 = r
        hs_pattern = [
            np.flatnonzero(np.any(e_mat[j][POS] != 0.0, axis=0)) for j in range(1, n_h + 1)
        ]
        a_dense = np.vstack([*a_blocks, np.zeros((n_h * k, n_var))])
        self.n_con = a_dense.shape[0]
        mask = a_dense != 0.0
        for j in range(n_h):
            for kk in range(k):
                mask[r + j * k + kk, hs_pattern[j]] = True
        rows, cols = np.nonzero(mask)
        a_mat = sp.csc_matrix((a_dense[rows, cols], (rows, cols)), shape=a_dense.shape)
        a_mat.sort_indices()
        # CSC positions of the half-space coefficients, with (step, slot) and E_j^p column
        hs_idx: list[int] = []
        hs_step: list[int] = []
        hs_slot: list[int] = []
        hs_e: list[np.ndarray] = []
        for j in range(n_h):
            for kk in range(k):
                row = r + j * k + kk
                for c in hs_pattern[j]:
                    start, stop = a_mat.indptr[c], a_mat.indptr[c + 1]
                    pos = start + int(np.searchsorted(a_mat.indices[start:stop], row))
                    if pos >= stop or a_mat.indices[pos] != row:
                        raise RuntimeError("half-space coefficient not found in the CSC pattern")
                    hs_idx.append(pos)
                    hs_step.append(j)
                    hs_slot.append(kk)
                    hs_e.append(e_mat[j + 1][POS, c])
        self._A = a_mat
        self._a_data = a_mat.data.copy()
        self._hs_idx = np.array(hs_idx, dtype=np.int64)
        self._hs_idx_list = self._hs_idx.tolist()
        self._hs_e = np.array(hs_e).reshape(-1, 3)
        self._hs_f = f_mat[1:, POS]  # (N, 3, nx)
        # both models' axes decouple, so every column of E_j^p moves one axis only and a
        # coefficient is a single product -a_d E_j[d, c] (flat index into the normals)
        if not np.all(np.count_nonzero(self._hs_e, axis=1) == 1):
            raise RuntimeError("a column of the condensed positions moves more than one axis")
        axis = np.argmax(self._hs_e != 0.0, axis=1)
        slots = np.array(hs_step, dtype=np.int64) * k + np.array(hs_slot, dtype=np.int64)
        self._hs_flat = slots * 3 + axis
        self._hs_coef = -self._hs_e[np.arange(axis.size), axis]
        self._normals = np.zeros((n_h, k, 3))
        self._offsets = np.zeros((n_h, k))
        self._b_const = np.concatenate([*b_const, np.zeros(n_h * k)])
        self._b_x0 = np.vstack([*b_x0, np.zeros((n_h * k, nx))])
        self._b = self._b_const.copy()
        self._n_eq = n_eq
        self._sqrt3_step_times = np.sqrt(3.0) * (steps + 1) * cfg.dt_s
        # entries of b a step changes (x_0 terms, half-space offsets; the state-box rows
        # as well while the braking envelope widens them, and once after)
        x0_rows = np.flatnonzero(np.any(self._b_x0 != 0.0, axis=1))
        self._b_upd_idx = np.union1d(x0_rows, np.arange(self._hs_row0, self.n_con))
        self._b_upd_box = np.union1d(self._b_upd_idx, self._xbox_rows.ravel())
        self._b_upd = self._b_upd_idx
        self._b_upd_lists = (self._b_upd_idx.tolist(), self._b_upd_box.tolist())
        self._box_widened = False
        self._q = np.zeros(n_var)
        self._b[self._hs_row0 :] = -np.repeat(self._inactive_offsets(np.zeros(nx)), k)
        self._a_data[self._hs_idx] = -np.einsum(
            "td,d->t", self._hs_e, _INACTIVE_NORMAL
        )  # the construction data: unused rows
        self._A.data[:] = self._a_data
        self._cones = [clarabel.NonnegativeConeT(self.n_con - n_eq)]
        if n_eq:
            self._cones.insert(0, clarabel.ZeroConeT(n_eq))

    def _implied_inputs(self) -> np.ndarray:
        r"""Inputs whose bound rows are implied at steps i >= 1 (indices into u).

        If a bounded state integrates input :math:`u_m` alone, :math:`x_{i+1,s} =
        x_{i,s} + \beta u_{i,m}` (row s of A is :math:`e_s^\top`, row s of B is
        :math:`\beta e_m^\top`), then the state boxes at steps i and i+1 give
        :math:`|u_{i,m}| \le (\overline x_s - \underline x_s)/|\beta|`; when that is
        within the input's bounds, the input rows of steps 1..N-1 can never bind and are
        left out (step 0's stay: :math:`x_0` is data, not boxed). Quadrotor, hover
        model: body rate :math:`\omega_{i+1} = \omega_i + (dt/I) \tau_i` exactly, so the
        roll and pitch torque rows (:math:`2 \omega_{max} I / dt` = 0.29 N m within
        0.41 N m) go; yaw's (0.53 N m, beyond its 0.14 N m) stay. The implication uses
        the plain boxes; the braking envelope (:meth:`MPCConfig.box_envelope`) widens a
        rate box only while :math:`|\omega_0| > \omega_{max}`, and by 4.25 rad/s less per
        step, so with the default airframe it still holds for :math:`|\omega_0| \le`
        9.7 rad/s (at 9 rad/s the problem is already infeasible: step 0's torque, whose
        rows stay, cannot brake the rate into its envelope).
        """
        boxed = self.x_hi > self.x_lo
        out: list[int] = []
        eye = np.eye(self.nx)
        for m in range(self.nu):
            for s in np.flatnonzero(boxed):
                b_row = self.B[s]
                if not np.array_equal(self.A[s], eye[s]) or np.count_nonzero(b_row) != 1:
                    continue
                if b_row[m] == 0.0:
                    continue
                reach = (self.x_hi[s] - self.x_lo[s]) / abs(b_row[m])
                if reach <= self.u_hi[m] and -reach >= self.u_lo[m]:
                    out.append(m)
                    break
        return np.array(out, dtype=np.int64)

    def _inactive_offsets(self, x0: np.ndarray) -> np.ndarray:
        """Offsets (N,) making an unused half-space row never active.

        With ``a = (1, 1, 1)/sqrt(3)`` and ``|p_j - p_0|_inf <= reach_j``, where
        ``reach_j = j dt max(v_max, |v_0|_inf) + reach_margin`` bounds the
        distance flown under the speed box (the margin covers the ZOH
        discretisation), ``a^T p_j >= a^T p_0 - sqrt(3) reach_j``; one metre
        lower is never active.
        """
        speed = max(self.config.max_speed_m_s, float(np.max(np.abs(x0[VEL]))))
        base = float(_INACTIVE_NORMAL @ x0[POS]) - np.sqrt(3.0) * self.config.reach_margin - 1.0
        return base - self._sqrt3_step_times * speed

    def _settings(self) -> clarabel.DefaultSettings:
        cfg = self.config
        s = clarabel.DefaultSettings()
        s.verbose = False
        s.presolve_enable = False
        s.input_sparse_dropzeros = False
        s.chordal_decomposition_enable = False
        s.max_iter = cfg.max_iter
        s.max_step_fraction = cfg.max_step_fraction
        s.time_limit = math.inf if cfg.time_limit_s is None else cfg.time_limit_s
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
        solver = clarabel.DefaultSolver(
            self._P, self._q, self._A, self._b, self._cones, self._settings()
        )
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

    def _solve_qp(
        self,
        x0: np.ndarray,
        x_ref: np.ndarray,
        u_ref: np.ndarray | None,
        halfspaces: Sequence[HalfSpaces | None],
    ) -> MPCResult:
        x0 = self._stage(x0, x_ref, u_ref, halfspaces)
        # Python lists: PyO3 takes them ~3x faster than numpy arrays (0.02 ms a step)
        b_idx = self._b_upd_lists[1] if self._b_upd is self._b_upd_box else self._b_upd_lists[0]
        self._solver.update(
            q=self._q.tolist(),
            A=(self._hs_idx_list, self._a_data[self._hs_idx].tolist()),
            b=(b_idx, self._b[self._b_upd].tolist()),
        )
        sol = self._solver.solve()
        n_h, nx = self.config.horizon_steps, self.nx
        name = str(sol.status)
        status = _STATUS_MAP.get(name, MPCStatus.NUMERICAL_ERROR)
        iterations = int(sol.iterations)
        solve_time = float(sol.solve_time)
        if status.ok:
            z = np.asarray(sol.x, dtype=float)
            states = (self._e_all @ z + self._f_all @ x0).reshape(n_h + 1, nx)
            states[0] = x0
            inputs = np.empty((n_h, self.nu))
            inputs[:, self._qp_inputs] = z[self._u_cols]
            for chain in self._free:
                if not chain.solve(states, inputs):
                    status = MPCStatus.INFEASIBLE
                    name = f"decoupled chain {chain.states.tolist()} infeasible"
                    break
            if status is MPCStatus.ALMOST_SOLVED:
                viol = self._max_violation(z)
                if not viol <= self.config.accept_violation:
                    status = MPCStatus.NUMERICAL_ERROR
                    name = f"AlmostSolved with constraint violation {viol:.3g}"
            if status.ok:
                return MPCResult(
                    status=status,
                    plan_states=states,
                    plan_inputs=inputs,
                    u0=inputs[0],
                    iterations=iterations,
                    solve_time_s=solve_time,
                    reason=f"clarabel: {name}",
                    fallback=False,
                )
        _log.info("MPC not solved (%s): braking/hold fallback", name)
        return self._fallback_result(x0, status, f"clarabel: {name}", iterations, solve_time)

    def _stage(
        self,
        x0: np.ndarray,
        x_ref: np.ndarray,
        u_ref: np.ndarray | None,
        halfspaces: Sequence[HalfSpaces | None],
    ) -> np.ndarray:
        """Validate one step's data and write it into the preallocated q, A data and b."""
        n_h, k, nx, nu = self.config.horizon_steps, self.config.n_intruders, self.nx, self.nu
        x0 = as_finite_array(x0, "x0", ndim=1)
        if x0.shape != (nx,):
            raise ValueError(f"x0 must have shape ({nx},), got {x0.shape}")
        x_ref = self._broadcast(x_ref, "x_ref", (n_h + 1, nx))
        if u_ref is not None:
            u_ref = self._broadcast(u_ref, "u_ref", (n_h, nu))
        if len(halfspaces) > k:
            raise ValueError(f"got {len(halfspaces)} half-space sets, controller sized for {k}")
        normals, offsets = self._normals, self._offsets
        unused = k - len(halfspaces)
        for kk, hs in enumerate(halfspaces):
            if hs is None:
                unused += 1
                continue
            if hs.n_steps != n_h:
                raise ValueError(f"half-spaces[{kk}] has {hs.n_steps} steps, horizon is {n_h}")
            normals[:, kk] = hs.normals
            offsets[:, kk] = hs.offsets
        if unused:
            inactive = self._inactive_offsets(x0)
            for kk in range(k):
                if kk >= len(halfspaces) or halfspaces[kk] is None:
                    normals[:, kk] = _INACTIVE_NORMAL
                    offsets[:, kk] = inactive
        b = self._b
        np.add(self._b_const, self._b_x0 @ x0, out=b)
        # state boxes, widened to the braking envelope where x_0 lies outside them
        # (MPCConfig.box_envelope): max(bound, x_0 - r max(0, j - l)) where x_0 is outside
        # only outside the box: one small product (x_0 inside is the common case)
        widen = bool((self._box_sel @ x0 - self._box_first).max() > 0.0)
        # the solver's copy of the box rows changes only when they are or were widened
        self._b_upd = self._b_upd_box if (widen or self._box_widened) else self._b_upd_idx
        self._box_widened = widen
        if widen:
            xb = x0[self._boxed]
            hi, lo = self._box_hi, self._box_lo
            dec = self._box_decay  # (N, nb)
            wide = np.concatenate(_widened_bounds(xb, hi[0], lo[0], dec), axis=1)
            b[self._xbox_rows] += wide - self._box_plain
        # half-spaces: -a' E_j^p z <= -b_j + a' F_j^p x_0
        p_free = (self._hs_f @ x0)[:, None, :]  # (N, 1, 3): F_j^p x_0
        b[self._hs_row0 :] = ((normals * p_free).sum(axis=2) - offsets).ravel()
        self._a_data[self._hs_idx] = normals.ravel().take(self._hs_flat) * self._hs_coef
        q = self._q
        np.subtract(self._q_x @ x0, self._q_r @ x_ref[1:].ravel(), out=q)
        if u_ref is not None:
            q[self._u_cols] -= self.config.cost_scale * (u_ref[:, self._qp_inputs] @ self._r_qp)
        for chain in self._free:
            chain.stage(x0, x_ref, u_ref)
        return x0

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
        self._stage(x0, x_ref, u_ref, halfspaces)
        a_cur = sp.csc_matrix(
            (self._a_data.copy(), self._A.indices.copy(), self._A.indptr.copy()),
            shape=self._A.shape,
        )
        return QPData(
            p_upper=self._P.copy(),
            q=self._q.copy(),
            a=a_cur,
            b=self._b.copy(),
            n_eq=self._n_eq,
            halfspace_data_index=self._hs_idx.copy(),
            u_offset=0,
            input_index=self._qp_inputs.copy(),
        )

    def _broadcast(self, value: np.ndarray, name: str, shape: tuple[int, int]) -> np.ndarray:
        arr = as_finite_array(value, name)
        if arr.shape == shape[1:]:
            return np.broadcast_to(arr, shape)
        if arr.shape != shape:
            raise ValueError(f"{name} must have shape {shape} or {shape[1:]}, got {arr.shape}")
        return arr

    def _max_violation(self, z: np.ndarray) -> float:
        a_cur = sp.csc_matrix((self._a_data, self._A.indices, self._A.indptr), shape=self._A.shape)
        resid = self._b - a_cur @ z  # = s: zero on equalities, >= 0 on inequalities
        n_eq = self._n_eq
        eq = float(np.max(np.abs(resid[:n_eq]))) if n_eq else 0.0
        return max(eq, max(0.0, -float(np.min(resid[n_eq:]))))

    # --------------------------------------------------------------------- fallback
    def fallback_plan(
        self,
        x0: np.ndarray,
        set_centers_ned_m: np.ndarray | None = None,
        set_shapes_m2: np.ndarray | None = None,
        radius_m: float = 0.0,
    ) -> tuple[np.ndarray, np.ndarray]:
        r"""Brake/hold or escape plan from ``x0`` (whenever the optimiser's plan is not available).

        Without intruder sets, the brake (thesis Algorithms 3-4, "stop"):

        * double integrator: per axis, decelerate at ``max_acc_m_s2`` until the
          velocity is zero, then hold (``u = clip(-v / dt, -a_max, a_max)``: the
          exact minimum-time brake of the ZOH double integrator);
        * quadrotor: hold the braking point ``p + v |v| / (2 a_b)`` (per axis,
          ``a_b = g tan(max_tilt)``), level attitude, current yaw, with the LQR
          gain of (A, B, Q, R) and inputs clipped to their box; the setpoint sent
          is that hold position with zero velocity -- the onboard position loop
          brakes (PX4/ArduPilot "hold").

        With the intruders' predicted position sets :math:`E(c_{k,j}, Q_{k,j})` at
        the plan steps (grown by ``radius_m``), the brake is kept when it stays out
        of all of them (see below); otherwise -- braking would stop in the predicted sets, as
        when a crossing intruder is faster than the brake clears its path -- the
        plan is the *escape* that maximises the separation from the nearest
        predicted set over the horizon, in closed form over a finite family of
        bang-bang manoeuvres: fly to the velocity :math:`v^* = v_{max} d` at the
        input bound, :math:`u = (v^* - v)/\Delta t` scaled into the input box with
        its direction kept (quadrotor: the LQR tracking that double integrator's
        path at ``a_b``), for the horizontal unit directions :math:`d` of 16 evenly
        spaced headings and away from every predicted centre. A candidate's
        margin at plan step j to set k is the distance from its position to the
        set along the line to the centre, :math:`\lVert p_j - c\rVert -
        \sqrt{u^\top Q u} - r` with :math:`u = (p_j - c)/\lVert p_j - c\rVert` (the
        gap between :math:`p_j` and the support plane of the set facing it, a
        lower bound on the true distance). The brake is kept when all its
        margins are >= 0; otherwise candidates, the brake included, are ranked
        leximin on their margins (the worst first, then the next, at 1 cm
        resolution). This is the thesis' "stop" extended by the standard escape
        manoeuvre of collision avoidance -- leave the predicted conflict region
        at the highest admissible speed, i.e. pick a velocity outside the velocity
        obstacle (Fiorini & Shiller 1998, "Motion planning in dynamic environments
        using velocity obstacles", IJRR 17(7)) -- and needs no second solver (one
        Clarabel solver per controller).

        Parameters
        ----------
        x0 : ndarray, shape (nx,)
        set_centers_ned_m : ndarray, shape (K, N, 3), optional
            Centres of the intruders' predicted position sets at plan steps 1..N.
        set_shapes_m2 : ndarray, shape (K, N, 3, 3), optional
            Their shape matrices (``E(c, Q) = {p : (p - c)^T Q^{-1} (p - c) <= 1}``).
        radius_m : float
            Safety radius the sets are grown by, m.

        Returns
        -------
        states : ndarray, shape (N + 1, nx)
        inputs : ndarray, shape (N, nu)
        """
        x0 = as_finite_array(x0, "x0", ndim=1)
        if x0.shape != (self.nx,):
            raise ValueError(f"x0 must have shape ({self.nx},), got {x0.shape}")
        n_h = self.config.horizon_steps
        if set_centers_ned_m is None or set_shapes_m2 is None:
            states, inputs = self._fallback_rollouts(x0, np.zeros((1, 3)))
            return states[0], inputs[0]
        centers = as_finite_array(set_centers_ned_m, "set_centers_ned_m", ndim=3)
        shapes = as_finite_array(set_shapes_m2, "set_shapes_m2", ndim=4)
        k = centers.shape[0]
        if centers.shape != (k, n_h, 3) or shapes.shape != (k, n_h, 3, 3):
            raise ValueError(
                f"intruder sets must have shapes (K, {n_h}, 3) and (K, {n_h}, 3, 3), "
                f"got {centers.shape} and {shapes.shape}"
            )
        if k == 0:
            return self.fallback_plan(x0)
        ang = np.arange(_ESCAPE_HEADINGS) * (2.0 * np.pi / _ESCAPE_HEADINGS)
        away = x0[POS] - centers.reshape(-1, 3)
        away[:, 2] = 0.0
        norm = np.linalg.norm(away, axis=1)
        dirs = np.concatenate(
            [
                np.stack([np.cos(ang), np.sin(ang), np.zeros_like(ang)], axis=1),
                away[norm > 1e-6] / norm[norm > 1e-6, None],
            ]
        )
        targets = np.vstack([np.zeros(3), self.config.max_speed_m_s * dirs])
        states, inputs = self._fallback_rollouts(x0, targets)
        margins = _set_margins(states[:, 1:, POS], centers, shapes, float(radius_m))
        best = 0 if np.all(margins[0] >= 0.0) else _leximin(margins, _ESCAPE_QUANTUM_M)
        if best == 0:  # braking keeps out of every set (or is the best): the thesis' stop
            return self.fallback_plan(x0)  # the very plan of a set-free call, bit for bit
        return states[best], inputs[best]

    def _fallback_rollouts(
        self, x0: np.ndarray, vel_targets: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Fallback plans from ``x0`` towards each velocity target (C, 3), all at once.

        Candidate 0 is the brake (per-axis clipped inputs; for the quadrotor the
        braking-point hold), the others fly to their target at the input bound
        with the direction of the velocity error kept. Returns states
        (C, N + 1, nx) and inputs (C, N, nu).
        """
        n_h, nx, nu, cfg = self.config.horizon_steps, self.nx, self.nu, self.config
        c = vel_targets.shape[0]
        states = np.empty((c, n_h + 1, nx))
        inputs = np.empty((c, n_h, nu))
        states[:, 0] = x0
        if cfg.model == "double_integrator3":
            for i in range(n_h):
                u = _bounded_toward(vel_targets, states[:, i, VEL], cfg.dt_s, self.u_hi)
                u[0] = np.clip(-states[0, i, VEL] / cfg.dt_s, self.u_lo, self.u_hi)
                inputs[:, i] = u
                states[:, i + 1] = states[:, i] @ self.A.T + u @ self.B.T
            return states, inputs
        a_brake = cfg.params.gravity_m_s2 * np.tan(cfg.max_tilt_rad)
        refs = np.zeros((c, n_h + 1, nx))
        vel = x0[VEL]
        refs[0, :, POS] = x0[POS] + vel * np.abs(vel) / (2.0 * a_brake)
        refs[:, :, 8] = x0[8]
        if c > 1:
            # escapes: the LQR follows the double integrator's path at a_brake
            a_di, b_di = double_integrator3(cfg.dt_s)
            pv = np.empty((c - 1, n_h + 1, 6))
            pv[:, 0] = np.concatenate([x0[POS], x0[VEL]])
            a_box = np.full(3, a_brake)
            for i in range(n_h):
                u = _bounded_toward(vel_targets[1:], pv[:, i, 3:], cfg.dt_s, a_box)
                pv[:, i + 1] = pv[:, i] @ a_di.T + u @ b_di.T
            refs[1:, :, POS] = pv[:, :, :3]
            refs[1:, :, VEL] = pv[:, :, 3:]
        for i in range(n_h):
            u = np.clip(-(states[:, i] - refs[:, i]) @ self._lqr_gain.T, self.u_lo, self.u_hi)
            inputs[:, i] = u
            states[:, i + 1] = states[:, i] @ self.A.T + u @ self.B.T
        return states, inputs

    def _fallback_result(
        self, x0: np.ndarray, status: MPCStatus, reason: str, iterations: int, solve_time_s: float
    ) -> MPCResult:
        states, inputs = self.fallback_plan(x0)
        return MPCResult(
            status=status,
            plan_states=states,
            plan_inputs=inputs,
            u0=inputs[0],
            iterations=iterations,
            solve_time_s=solve_time_s,
            reason=reason,
            fallback=True,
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
        return MPCResult(
            status=result.status,
            plan_states=states,
            plan_inputs=inputs,
            u0=inputs[0],
            iterations=result.iterations,
            solve_time_s=result.solve_time_s,
            reason=f"{result.reason}; fallback: {what}",
            fallback=True,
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
        ref[:, POS] = self._broadcast(pos_ned_m, "pos_ned_m", (n1, 3))
        if vel_ned_m_s is not None:
            ref[:, VEL] = self._broadcast(vel_ned_m_s, "vel_ned_m_s", (n1, 3))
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
        return self._solve_qp(x0, x_ref, u_ref, halfspaces)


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
        result = self._solve_qp(x0, x_ref, None, halfspaces)
        if result.status is MPCStatus.INFEASIBLE:
            return self._fallback_result(
                x0,
                MPCStatus.STOP,
                f"stop: no plan stays behind the intruder set ({result.reason})",
                result.iterations,
                result.solve_time_s,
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
                    )
        return result


__all__ = [
    "AvoidanceMPC",
    "LinearMPC",
    "MPCConfig",
    "MPCResult",
    "MPCStatus",
    "QPData",
    "Setpoint",
    "TrackingMPC",
]
