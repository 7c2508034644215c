"""Configuration of one MPC controller: model, horizon, weights, bounds, solver settings."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from gcs import thesis
from gcs.core.models import (
    ATT,
    RATES,
    VEL,
    QuadrotorParams,
    double_integrator3,
    double_integrator3_continuous,
    quadrotor12,
    quadrotor12_continuous,
)
from gcs.validation import require_positive

ModelName = Literal["quadrotor12", "double_integrator3"]
TerminalSet = Literal["none", "stop"]
TERMINAL_SETS: tuple[TerminalSet, ...] = ("none", "stop")
"""The terminal sets :attr:`MPCConfig.terminal` takes."""
SolverName = Literal["clarabel", "daqp"]
SOLVERS: tuple[SolverName, ...] = ("clarabel", "daqp")
"""The QP solvers :attr:`MPCConfig.solver` takes."""
WarmStart = Literal["previous", "shifted"]
WARM_STARTS: tuple[WarmStart, ...] = ("previous", "shifted")
"""The DAQP warm starts :attr:`MPCConfig.daqp_warm_start` takes (:mod:`gcs.core.mpc.dense`)."""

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
    never active (``CondensedQP.inactive_offsets``, :mod:`gcs.core.mpc.form`)."""
    params: QuadrotorParams = field(default_factory=QuadrotorParams)
    """Airframe of the controlled quadrotor."""
    cost_scale: float = 0.3
    """Factor sigma on the whole cost passed to Clarabel (P -> sigma P, q -> sigma q: the
    same minimiser). Without equilibration it sets the balance between the cost and the
    constraint rows the interior-point method sees; the default had the fewest
    iterations on the sequences of bench/bench_mpc.py."""
    tol_gap_abs: float = 3e-7
    """Clarabel absolute duality-gap tolerance (on the sigma-scaled cost)."""
    tol_gap_rel: float = 2e-9
    """Clarabel relative duality-gap tolerance. With a far goal the cost is large and flat
    in the thrust, so this criterion decides when a solve stops; looser values leave the
    first thrust visibly off a tight solve (bench/bench_mpc.py prints the first-input
    error against its ``TIGHT`` reference; README "Measured")."""
    tol_feas: float = 3e-7
    """Clarabel primal/dual feasibility tolerance."""
    tol_infeas: float = 1e-8
    """Clarabel infeasibility-certificate tolerances (abs and rel)."""
    equilibrate_enable: bool = False
    """Clarabel Ruiz equilibration (computed once, on the construction data). Off: on the
    sequences of bench/bench_mpc.py it cost iterations for the same first-input error."""
    condense_block_steps: int | None = None
    """Block length M of the partial condensing (module docstring, "Form"): the states
    inside a block of M steps are eliminated, those at block boundaries stay variables.
    M = 1 is the sparse form, M >= N full condensing. Longer blocks have fewer variables
    but denser rows: every half-space row couples all inputs of its block, so the best M
    falls with the number of half-space rows. ``None`` (default): 4 for K <= 2
    intruders, 3 for K <= 5, else 2 (:attr:`block_steps`), the fastest on
    bench/bench_mpc.py (one intruder) and bench/bench_multi.py (ten)."""
    max_step_fraction: float = 0.999
    """Clarabel's fraction of the step to the cone boundary (its default 0.99); closer to
    1 saved iterations on the sequences of bench/bench_mpc.py, the first input unchanged."""
    split_free_chains: bool = True
    """Solve chains that nothing couples to the rest and no half-space sees (the hover
    quadrotor's yaw, yaw rate and yaw torque) exactly on their own -- closed form, or
    non-negative least squares when their bounds bind
    (:class:`gcs.core.mpc.free_chain.FreeChainQP`) -- instead of in the conic QP. The
    minimiser is the same and the QP smaller (the double integrator has no such chain)."""
    iterative_refinement: bool = False
    """Clarabel iterative refinement of the KKT solves: off by default; on this problem
    it cost solve time without changing the first input measurably."""
    max_iter: int = 50
    """Clarabel iteration limit."""
    terminal: TerminalSet = "none"
    r"""The terminal constraint :math:`x_N \in X_f` of problem 3.10 (thesis Eq. 3.7,
    :math:`M_N x_N \le V_N`): ``"none"`` (only the Riccati terminal cost) or ``"stop"``
    (:attr:`stop_states` zero at the end of the horizon: the drone at rest and level, not
    tilting, where its boxes allow; the set the braking fallback reaches, and one that
    zero input keeps the drone in, so a plan that ends there can always be extended).
    ``"stop"`` needs a horizon of at least the stopping time from the speed the drone
    flies at, or the QP is infeasible and the fallback flies."""
    solver: SolverName = "clarabel"
    """The QP solver of every step: ``"clarabel"`` (the default: the interior-point method on
    the partially condensed conic form, package docstring) or ``"daqp"`` (the dual
    active-set method on the fully condensed form, warm-started, :mod:`gcs.core.mpc.dense`).
    With ``"daqp"`` any step DAQP does not solve to optimality is solved again by the
    persistent Clarabel solver, which the controller keeps for that (counted,
    :attr:`LinearMPC.solver_fallbacks`, and logged with DAQP's reason); Clarabel's status
    then decides, as it does with ``"clarabel"``."""
    daqp_primal_tol: float = 1e-10
    """DAQP's primal feasibility tolerance. Its default 1e-6 let rows slip by 4e-7 and moved
    a torque by 1e-4 on the sequences of bench/bench_mpc.py; 1e-10 matches a tight Clarabel
    solve there."""
    daqp_iter_limit: int = 1000
    """DAQP's iteration limit (active-set changes); reaching it hands the step to Clarabel."""
    daqp_warm_start: WarmStart = "previous"
    """DAQP's starting working set: ``"previous"`` (the last solve's, as it stands) or
    ``"shifted"`` (moved one plan step earlier); :mod:`gcs.core.mpc.dense`."""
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
        if self.terminal not in TERMINAL_SETS:
            raise ValueError(f"MPCConfig.terminal must be none or stop, got {self.terminal!r}")
        if self.solver not in SOLVERS:
            raise ValueError(f"MPCConfig.solver must be clarabel or daqp, got {self.solver!r}")
        if self.daqp_warm_start not in WARM_STARTS:
            raise ValueError(
                "MPCConfig.daqp_warm_start must be previous or shifted, "
                f"got {self.daqp_warm_start!r}"
            )
        if not (isinstance(self.daqp_iter_limit, int) and self.daqp_iter_limit >= 1):
            raise ValueError(
                f"MPCConfig.daqp_iter_limit must be an int >= 1, got {self.daqp_iter_limit!r}"
            )
        if not (isinstance(self.max_iter, int) and self.max_iter >= 1):
            raise ValueError(f"MPCConfig.max_iter must be an int >= 1, got {self.max_iter!r}")
        block = self.condense_block_steps
        if block is not None and not (isinstance(block, int) and block >= 1):
            raise ValueError(
                "MPCConfig.condense_block_steps must be None or an int >= 1, "
                f"got {self.condense_block_steps!r}"
            )
        require_positive(
            self,
            (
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
                "daqp_primal_tol",
            ),
        )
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
    def stop_states(self) -> np.ndarray:
        """The states the ``"stop"`` terminal set holds at zero: velocity; for the quadrotor
        also roll, pitch and their rates. Yaw and its rate stay free: at hover they move no
        position, and the controller solves that chain outside the QP. Indices into the
        model state."""
        if self.model == "double_integrator3":
            return np.arange(VEL.start, VEL.stop)
        tilt = np.arange(ATT.start, ATT.start + 2)  # roll, pitch
        tilt_rates = np.arange(RATES.start, RATES.start + 2)  # p, q
        return np.concatenate([np.arange(VEL.start, VEL.stop), tilt, tilt_rates])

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
