r"""The control loop of thesis Algorithm 5 as one step function, shared by every runner.

At GCS step :math:`k` (time :math:`k\,\Delta t`) the newest own measurement is
from step :math:`k - \tau_d` and a command sent now takes effect at
:math:`k + \tau_u`. One call of :meth:`MissionCore.step`:

1. predicts the own state to :math:`k + \tau_u` through the commands already
   in flight (:mod:`gcs.core.compensation`, ARCHITECTURE.md "Delay compensation");
2. predicts each intruder's reachable set at the plan instants
   :math:`k + \tau_u + j`, :math:`j = 1..N`, from its newest measurement
   (``StatePrediction`` of Alg. 5: :class:`gcs.core.prediction.DelayedStatePredictor`,
   Alg. 1; or the output filter of Alg. 2; or the initial condition, Eq. 2.2);
3. builds one safety half-space per intruder per step around the previous
   plan (``SafetyConstraints``, :func:`gcs.core.safety.halfspaces`, offsets from the
   *exact* support);
4. solves the avoidance or tracking MPC (``MPC_AvoidanceorTracking``,
   problem 3.10) on its one persistent Clarabel solver;
5. returns the command for :math:`k + \tau_u`, the setpoint, and a snapshot of
   everything for logs and the API. If the MPC is not solved the result's
   fallback is returned with the reason: the brake/hold (the thesis' "stop")
   when it keeps out of this step's predicted intruder sets, else the escape
   manoeuvre of :meth:`gcs.core.mpc.LinearMPC.fallback_plan` that maximises the
   margin to the nearest of them -- without breaking the loop. The setpoint is
   the plan at the effect step.

The core has no sockets, clocks or threads: steps are integers on the
``dt_s`` grid and the caller supplies measurements with the step they were
taken at. The MPC solver is the only state that persists between calls
(besides the previous plan and the output filter), kept in the
:class:`MissionCore` object.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Sequence
from dataclasses import dataclass, replace
from functools import cached_property
from typing import Literal

import numpy as np

from gcs import thesis
from gcs.core.compensation import CommandHistory, SentCommand, predict_own_state
from gcs.core.disturbance import sound_acceleration_disturbance, sound_input_disturbance
from gcs.core.models import (
    ATT,
    POS,
    RATES,
    VEL,
    double_integrator3,
    quadrotor12,
    quadrotor12_continuous,
)
from gcs.core.mpc import (
    AvoidanceMPC,
    ModelName,
    MPCConfig,
    MPCResult,
    MPCStatus,
    Setpoint,
    SolverName,
    TerminalSet,
    TrackingMPC,
)
from gcs.core.prediction import (
    DelayedOutputPredictor,
    DelayedStatePredictor,
    InitialConditionPredictor,
    OutputFilterState,
)
from gcs.core.safety import (
    ExactSupport,
    HalfSpaces,
    Method,
    embed_position_directions,
    halfspaces,
    split_halfspaces,
)
from gcs.core.sets import Ellipsoid, EmptyIntersectionError
from gcs.validation import require_positive

MissionKind = Literal["avoidance", "tracking"]
Estimator = Literal["delayed_state", "delayed_output", "initial_condition"]

IntruderModel = Literal["double_integrator", "quadrotor12"]
INTRUDER_MODELS: tuple[IntruderModel, ...] = ("double_integrator", "quadrotor12")
"""How intruders are predicted (:attr:`MissionConfig.intruder_model`)."""

DEFAULT_POSITION_NOISE_M = 0.05
"""The delayed-output estimator's noise bound when none is given, m."""


@dataclass(frozen=True, kw_only=True)
class MissionConfig:
    """What a mission is: kind, models, horizon, estimator, safety radius, delay bounds.

    Defaults are the thesis experiment of :mod:`gcs.thesis` (Table 3.1 goal,
    horizon 9).
    """

    kind: MissionKind = "avoidance"
    """``"avoidance"`` (Alg. 3) or ``"tracking"`` (Alg. 4)."""
    model: ModelName = "quadrotor12"
    """The controlled drone's MPC model."""
    estimator: Estimator = "delayed_state"
    """How intruder sets are predicted: Alg. 1, Alg. 2 or Eq. 2.2."""
    dt_s: float = thesis.DT_S
    """Control period, s."""
    horizon_steps: int = thesis.HORIZON_STEPS
    """MPC horizon N, steps."""
    safety_radius_m: float = thesis.SAFETY_RADIUS_M
    """Radius the intruder sets are grown by, m."""
    goal_ned_m: tuple[float, float, float] = thesis.GOAL_NED_M
    """Avoidance: terminal position, NED m."""
    goal_tolerance_m: float = 0.5
    """Avoidance: distance to the goal that counts as reached, m."""
    uplink_steps: int = 1
    """Planning bound on the uplink delay, steps."""
    downlink_steps: int = 1
    """Planning bound on the downlink delay, steps (used when a measurement's step is unknown)."""
    intruder_model: IntruderModel = "double_integrator"
    """The intruder's model: ``"double_integrator"`` (bounded acceleration, the bounds
    below; any airframe that keeps to them) or ``"quadrotor12"`` (thesis Eq. 3.16: the
    linearised quadrotor of :func:`gcs.core.models.quadrotor12`, our airframe, its thrust
    and torque deviations bounded as ours are; its unmeasured tilt and body rates within
    our boxes). Both are sound for inputs that vary within a step
    (:func:`gcs.core.disturbance.sound_input_disturbance`); the quadrotor's sets grow far
    faster (ARCHITECTURE.md, "Reachable sets")."""
    intruder_max_acc_h_m_s2: float = thesis.INTRUDER_MAX_ACC_H_M_S2
    """Intruder's horizontal acceleration bound, m/s^2."""
    intruder_max_acc_v_m_s2: float = thesis.INTRUDER_MAX_ACC_V_M_S2
    """Intruder's vertical acceleration bound, m/s^2."""
    position_noise_m: float = DEFAULT_POSITION_NOISE_M
    """Delayed-output estimator: radius of the position-noise ball V, m (the simulator's
    ``SIM_POS_NOISE`` draws uniformly in a ball of its radius, :mod:`vehicle_sim.noise`)."""
    n_intruders: int = 1
    """K: intruders the MPC's half-space rows are sized for."""
    halfspace_method: Method | None = None
    """Normal rule; default tangent for avoidance, behind for tracking."""
    tracking_lag_steps: int | None = None
    """Tracking: the reference at plan step j is the intruder's measured position
    this many steps earlier; default ``uplink + downlink + N`` (every reference
    point already measured)."""
    altitude_weight: float = 50.0
    """Weight on the down position error in the MPC cost (the others are 1): the
    thesis' experiments are planar, so the drone holds its altitude firmly and
    avoids in the horizontal plane."""
    terminal: TerminalSet = "none"
    """The MPC's terminal set (:attr:`gcs.core.mpc.MPCConfig.terminal`): ``"none"`` or
    ``"stop"``."""
    solver: SolverName = "clarabel"
    """The MPC's QP solver (:attr:`gcs.core.mpc.MPCConfig.solver`): ``"clarabel"`` or
    ``"daqp"`` (Clarabel solves again whatever DAQP does not)."""
    mpc: MPCConfig | None = None
    """Full MPC settings; default derived from the fields above."""

    def __post_init__(self) -> None:
        if self.kind not in ("avoidance", "tracking"):
            raise ValueError(f"MissionConfig.kind must be avoidance or tracking, got {self.kind!r}")
        if self.estimator not in ("delayed_state", "delayed_output", "initial_condition"):
            raise ValueError(f"MissionConfig.estimator is unknown: {self.estimator!r}")
        if self.intruder_model not in INTRUDER_MODELS:
            raise ValueError(f"MissionConfig.intruder_model is unknown: {self.intruder_model!r}")
        require_positive(
            self,
            (
                "dt_s",
                "safety_radius_m",
                "goal_tolerance_m",
                "intruder_max_acc_h_m_s2",
                "intruder_max_acc_v_m_s2",
                "position_noise_m",
                "altitude_weight",
            ),
        )
        for name in ("horizon_steps", "n_intruders"):
            if getattr(self, name) < 1:
                raise ValueError(f"MissionConfig.{name} must be >= 1")
        for name in ("uplink_steps", "downlink_steps"):
            if getattr(self, name) < 0:
                raise ValueError(f"MissionConfig.{name} must be >= 0")
        if len(self.goal_ned_m) != 3 or not all(math.isfinite(v) for v in self.goal_ned_m):
            raise ValueError("MissionConfig.goal_ned_m must be three finite numbers")
        mpc = self.mpc
        if mpc is not None:
            # one source of N, dt and the model: the MPC settings must say the same
            disagree = [
                f"{name} {getattr(mpc, name)!r} (mission: {getattr(self, name)!r})"
                for name in ("model", "dt_s", "horizon_steps", "terminal", "solver")
                if getattr(mpc, name) != getattr(self, name)
            ]
            if mpc.n_intruders < self.n_intruders:
                disagree.append(f"n_intruders {mpc.n_intruders} (mission: {self.n_intruders})")
            if disagree:
                raise ValueError(
                    "MissionConfig.mpc disagrees with the mission: " + "; ".join(disagree)
                )

    @property
    def stopping_steps(self) -> int:
        """Steps the controlled drone needs to stop from its speed cap at its acceleration
        bound, ``ceil(v_max / a_max / dt)`` (15 at 3 m/s, 2 m/s^2, 0.1 s): a horizon this long
        holds a whole braking plan, so the MPC sees an encounter while it can still stop
        short of it (the campaign's finding, :data:`gcs.experiments.campaign.HORIZON_STEPS`)."""
        mpc = self.mpc_config()
        return math.ceil(mpc.max_speed_m_s / mpc.max_acc_m_s2 / self.dt_s - 1e-9)

    def mpc_config(self) -> MPCConfig:
        """The MPC settings: ``mpc`` if given, else derived from this config."""
        if self.mpc is not None:
            return self.mpc
        base = MPCConfig(
            model=self.model,
            dt_s=self.dt_s,
            horizon_steps=self.horizon_steps,
            n_intruders=self.n_intruders,
            terminal=self.terminal,
            solver=self.solver,
        )
        q_diag = np.array(base.weights()[0], dtype=float)
        q_diag[2] = self.altitude_weight
        return replace(base, state_weights=tuple(float(v) for v in q_diag))

    @property
    def estimator_line(self) -> str:
        """The estimator in force in words (what ``run``, ``scenario`` and the demo print)."""
        if self.estimator == "delayed_output":
            return (
                "estimator delayed_output (Algorithm 2: delayed position measurements, noise "
                f"within {self.position_noise_m:g} m)"
            )
        if self.estimator == "delayed_state":
            return "estimator delayed_state (Algorithm 1: delayed exact states)"
        return "estimator initial_condition (Eq. 2.2: from the first state only)"

    @property
    def method(self) -> Method:
        """The half-space normal rule in force."""
        if self.halfspace_method is not None:
            return self.halfspace_method
        return "behind" if self.kind == "tracking" else "tangent"

    @property
    def lag_steps(self) -> int:
        """Tracking lag in steps (see ``tracking_lag_steps``)."""
        if self.tracking_lag_steps is not None:
            return self.tracking_lag_steps
        return self.uplink_steps + self.downlink_steps + self.horizon_steps


def output_initial_set(x0: np.ndarray, position_noise_m: float) -> Ellipsoid:
    """:math:`X_0` of a delayed-output filter (thesis Alg. 2) from one measurement.

    Its position within the noise ball of radius ``r`` about the measured one (the
    ellipsoid ``3 r^2`` per axis holds the box, so the ball), its velocity within what
    the cruise allows (:data:`gcs.thesis.INTRUDER_CRUISE_M_S` twice, at least 2 m/s, per
    axis: a generous but finite prior about the measured velocity).

    Parameters
    ----------
    x0 : ndarray, shape (6,)
        ``[pos_ned_m, vel_ned_m_s]`` as measured.
    position_noise_m : float
        ``r``, m.
    """
    speed = 2.0 * max(thesis.INTRUDER_CRUISE_M_S, 1.0)
    shape = np.diag([3 * position_noise_m**2] * 3 + [3 * speed**2] * 3)
    return Ellipsoid(center=np.asarray(x0[:6], dtype=float), shape=shape)


@dataclass(frozen=True, kw_only=True)
class OwnMeasurement:
    """The controlled drone's newest state as the GCS has it.

    Attributes
    ----------
    state : ndarray, shape (nx,)
        Full model state (12 for the quadrotor model, 6 for the double integrator).
    step : int
        Grid step at which the vehicle measured it.
    """

    state: np.ndarray
    step: int


@dataclass(frozen=True, kw_only=True)
class IntruderMeasurement:
    """An intruder's newest measurement.

    Attributes
    ----------
    sysid : int
        Who it is (MAVLink system id or an ADS-B key).
    state : ndarray, shape (6,)
        ``[pos_ned_m, vel_ned_m_s]`` (delayed-state estimator); for the
        delayed-output estimator only the position is used, as ``z``.
    step : int
        Grid step at which it was measured.
    history_pos_ned_m : ndarray, shape (h, 3)
        Measured positions at steps ``step - h + 1 .. step`` (tracking references).
    """

    sysid: int
    state: np.ndarray
    step: int
    history_pos_ned_m: np.ndarray | None = None


@dataclass(frozen=True, kw_only=True)
class PredictedSet:
    """One intruder's predicted position set at one plan instant (for logs and the API)."""

    sysid: int
    plan_index: int
    target_step: int
    center_ned_m: np.ndarray
    shape_m2: np.ndarray


@dataclass(frozen=True, kw_only=True)
class IntruderSets:
    """One intruder's predicted position sets at the N plan instants, stacked (what the
    offline tallies check against the truth without N :class:`PredictedSet` objects)."""

    sysid: int
    target_steps: np.ndarray
    """GCS steps of the plan instants 1..N, shape (N,)."""
    centers_ned_m: np.ndarray
    """Centres, NED m, shape (N, 3)."""
    shapes_m2: np.ndarray
    """Shape matrices, m^2, shape (N, 3, 3)."""


@dataclass(frozen=True, kw_only=True, slots=True)
class EstimatorReset:
    r"""A delayed-output filter that found a measurement outside its predicted set.

    The measurement cut of Eqs. 2.8-2.12 is empty when :math:`z_k` is not in
    :math:`H\,S_{k|k-1} \oplus V`: the noise was larger than ``position_noise_m``, the
    vehicle left the model's bounds, or the report is forged or mistimed. The filter is
    then started again from that measurement alone (position within the noise ball,
    velocity within the prior), which is sound for it; nothing is raised.
    """

    sysid: int
    step: int
    """The measurement's grid step."""
    gap_m: float
    """Distance from the measured position to the previous estimate's centre, m: how far
    the report was from what the filter believed."""


@dataclass(frozen=True, kw_only=True)
class StepOutput:
    """Everything one control step decided.

    Attributes
    ----------
    step : int
        GCS step k.
    effect_step : int
        k + tau_u: when the command takes effect; plan index 0.
    u : ndarray, shape (nu,)
        The input to apply from ``effect_step`` (the MPC's u0, or the fallback's).
    setpoint : Setpoint
        Position/velocity/acceleration for SET_POSITION_TARGET_LOCAL_NED.
    result : MPCResult
    own_predicted : ndarray, shape (nx,)
        Own state predicted to ``effect_step`` (the MPC's x0).
    intruder_sets : tuple of IntruderSets
        One per intruder: its predicted position sets at the plan instants.
    halfspaces : tuple of HalfSpaces
        One per intruder (N steps each).
    """

    step: int
    effect_step: int
    u: np.ndarray
    setpoint: Setpoint
    result: MPCResult
    own_predicted: np.ndarray
    intruder_sets: tuple[IntruderSets, ...]
    halfspaces: tuple[HalfSpaces, ...]
    goal_reached: bool = False
    estimator_resets: tuple[EstimatorReset, ...] = ()
    """Delayed-output filters re-initialised at this step (:class:`EstimatorReset`)."""

    @property
    def status(self) -> MPCStatus:
        """The MPC's status."""
        return self.result.status

    @cached_property
    def predicted_sets(self) -> tuple[PredictedSet, ...]:
        """:attr:`intruder_sets` one set at a time, intruder-major (logs and the API)."""
        return tuple(
            PredictedSet(
                sysid=s.sysid,
                plan_index=j + 1,
                target_step=int(s.target_steps[j]),
                center_ned_m=s.centers_ned_m[j],
                shape_m2=s.shapes_m2[j],
            )
            for s in self.intruder_sets
            for j in range(s.target_steps.shape[0])
        )


@dataclass
class _IntruderTrack:
    initial_state: np.ndarray | None = None
    filter_state: OutputFilterState | None = None
    filter_step: int = -1


def _position_blocks(
    sets: Sequence[Ellipsoid], steps: np.ndarray, at_zero: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Position centres (N, 3) and shapes (N, 3, 3) of ``sets[steps - 1]``; step 0 is a point."""
    centers = np.empty((steps.shape[0], 3))
    shapes = np.zeros((steps.shape[0], 3, 3))
    for j, n in enumerate(steps):
        if n > 0:
            e = sets[n - 1]
            centers[j] = e.center[:3]
            shapes[j] = e.shape[:3, :3]
        else:
            centers[j] = np.asarray(at_zero)[:3]
    return centers, shapes


def intruder_prediction_model(
    cfg: MissionConfig,
) -> tuple[np.ndarray, Ellipsoid, np.ndarray | None]:
    r"""The intruder's discrete model ``x+ = A x + w``, its sound one-step set ``W`` and the
    shape of its unmeasured states (None: every state is measured).

    ``"double_integrator"``: :func:`gcs.core.models.double_integrator3` and
    :func:`gcs.core.disturbance.sound_acceleration_disturbance` of the acceleration bounds.
    ``"quadrotor12"`` (thesis Eq. 3.16): :func:`gcs.core.models.quadrotor12` and
    :func:`gcs.core.disturbance.sound_input_disturbance` of the thrust and torque box of
    :meth:`gcs.core.mpc.MPCConfig.bounds` (in its outer ellipsoid, 4 diag(u_max^2)); roll,
    pitch and the three body rates, which telemetry of an intruder does not give, lie in
    the box of the tilt and rate limits (outer ellipsoid 5 diag(b^2)); yaw moves no
    position in the hover linearisation and is left at 0.

    Returns
    -------
    a : ndarray, shape (n, n)
    w : Ellipsoid
        n-D.
    unmeasured_shape : ndarray, shape (n, n), or None
        Zero but on the unmeasured states.
    """
    if cfg.intruder_model == "double_integrator":
        a6, _ = double_integrator3(cfg.dt_s)
        qa = np.diag(
            [
                cfg.intruder_max_acc_h_m_s2**2,
                cfg.intruder_max_acc_h_m_s2**2,
                cfg.intruder_max_acc_v_m_s2**2,
            ]
        )
        return a6, sound_acceleration_disturbance(qa, cfg.dt_s), None
    airframe = MPCConfig(model="quadrotor12", dt_s=cfg.dt_s)
    a_c, b_c = quadrotor12_continuous(airframe.params)
    x_lo, x_hi, u_lo, u_hi = airframe.bounds()
    u_max = np.maximum(np.abs(u_lo), np.abs(u_hi))
    w = sound_input_disturbance(a_c, b_c, 4.0 * np.diag(u_max**2), cfg.dt_s)
    a12, _ = quadrotor12(cfg.dt_s, airframe.params)
    free = np.array([ATT.start, ATT.start + 1, *range(RATES.start, RATES.stop)])
    bound = np.maximum(np.abs(x_lo), np.abs(x_hi))[free]
    unmeasured = np.zeros((a12.shape[0], a12.shape[0]))
    unmeasured[np.ix_(free, free)] = free.size * np.diag(bound**2)
    return a12, w, unmeasured


def _position_eigh(shapes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``numpy.linalg.eigh`` of the symmetrised position blocks of state shapes (M, 6, 6), as
    :func:`gcs.core.safety.halfspaces` symmetrises and decomposes them."""
    q = shapes[:, :3, :3]
    return np.linalg.eigh(0.5 * (q + np.swapaxes(q, 1, 2)))


@dataclass(frozen=True)
class _Tables:
    """One snapshot of :class:`_DelayedStateTables`, rows n = 0 .. len - 1."""

    powers: np.ndarray
    """:math:`A^n`, shape (M, 6, 6)."""
    offsets: np.ndarray
    """Centre :math:`o_n` of the n-step set of x = 0, shape (M, 6)."""
    shapes: np.ndarray
    """Its min-trace shape :math:`Q_n` (n = 0: a point), shape (M, 6, 6)."""
    eigh: tuple[np.ndarray, np.ndarray]
    """:func:`_position_eigh` of ``shapes``."""


class _DelayedStateTables:
    """The parts of the delayed-state sets that do not depend on the measurement, for one
    intruder model (:meth:`MissionCore.delayed_state_sets`), shared by every
    :class:`MissionCore` of that model: a campaign builds thousands, and growing them
    took each a few milliseconds. Growth takes a lock and swaps in a whole new
    :class:`_Tables`; a reader works on the one snapshot it took."""

    def __init__(self, a: np.ndarray, w: Ellipsoid) -> None:
        self._pred = DelayedStatePredictor(a, None, w)
        self._lock = threading.Lock()
        zero = np.zeros((1, 6, 6))
        self._snap = _Tables(
            powers=np.eye(6)[None], offsets=np.zeros((1, 6)), shapes=zero, eigh=_position_eigh(zero)
        )

    def upto(self, n_max: int) -> _Tables:
        """A snapshot with at least ``n_max + 1`` rows (doubling, so growth is amortised)."""
        snap = self._snap
        if n_max < snap.powers.shape[0]:
            return snap
        with self._lock:
            snap = self._snap
            have = snap.powers.shape[0] - 1
            if n_max <= have:
                return snap
            n_new = max(n_max, 2 * have)
            c0, q0 = self._pred.predict_blocks(np.zeros(6), np.arange(1, n_new + 1))
            shapes = np.concatenate([np.zeros((1, 6, 6)), q0])
            snap = _Tables(
                powers=self._pred.powers(n_new),  # its cache: grown by swapping arrays
                offsets=np.concatenate([np.zeros((1, 6)), c0]),
                shapes=shapes,
                eigh=_position_eigh(shapes),
            )
            self._snap = snap
            return snap

    def spread_support(self, steps: np.ndarray, directions: np.ndarray) -> np.ndarray:
        r""":math:`\rho(l_j \mid X_{n_j}(0))`, the exact support of the ``n_j``-step set of
        x = 0, for steps the last :meth:`upto` covered (read-only on the predictor)."""
        return self._pred.support_many_at_zero(steps, directions)


_TABLES: dict[bytes, _DelayedStateTables] = {}
_TABLES_LOCK = threading.Lock()


def _shared_tables(a: np.ndarray, w: Ellipsoid) -> _DelayedStateTables:
    """The one :class:`_DelayedStateTables` of the model ``(a, w)`` in this process, keyed
    by the model's bytes (at most a few models: one per intruder model and rate)."""
    key = b"".join(np.ascontiguousarray(m, dtype=float).tobytes() for m in (a, w.center, w.shape))
    with _TABLES_LOCK:
        tables = _TABLES.get(key)
        if tables is None:
            if len(_TABLES) >= 32:  # bounded, should a caller sweep model parameters
                _TABLES.pop(next(iter(_TABLES)))
            tables = _TABLES[key] = _DelayedStateTables(a, w)
        return tables


class MissionCore:
    """Algorithm 5: the state that persists between control steps, and :meth:`step`.

    Parameters
    ----------
    config : MissionConfig
    """

    def __init__(self, config: MissionConfig | None = None) -> None:
        cfg = config if config is not None else MissionConfig()
        self.config = cfg
        mpc_cfg = cfg.mpc_config()
        self.mpc: AvoidanceMPC | TrackingMPC = (
            TrackingMPC(mpc_cfg) if cfg.kind == "tracking" else AvoidanceMPC(mpc_cfg)
        )
        self.a, self.b = self.mpc.A, self.mpc.B
        self.nx = self.mpc.nx
        a_i, w, self._unmeasured = intruder_prediction_model(cfg)
        self._a_intruder = a_i
        self._w = w
        self._ds_tables = _shared_tables(a_i, w) if a_i.shape[0] == 6 else None
        self._tracks: dict[int, _IntruderTrack] = {}
        self._outputs: dict[int, DelayedOutputPredictor] = {}
        self._resets: list[EstimatorReset] = []  # this step's (StepOutput.estimator_resets)
        self._prev_plan_pos: np.ndarray | None = None
        self._goal = np.asarray(cfg.goal_ned_m, dtype=float)
        self.batched = True
        """Delayed-state intruders in one pass over K x N rows (:meth:`delayed_state_sets`);
        False runs one :meth:`intruder_sets` + :func:`gcs.core.safety.halfspaces` per intruder
        (the same rows, for comparison)."""

    # ------------------------------------------------------------------ prediction
    def _track(self, meas: IntruderMeasurement) -> _IntruderTrack:
        track = self._tracks.get(meas.sysid)
        if track is None:
            track = _IntruderTrack(initial_state=np.array(meas.state, dtype=float))
            self._tracks[meas.sysid] = track
        return track

    def _output_x0(self, x0: np.ndarray) -> Ellipsoid:
        return self._lifted(output_initial_set(x0, self.config.position_noise_m))

    def _lifted(self, measured: Ellipsoid) -> Ellipsoid:
        r"""The intruder model's state set from a set of ``[pos, vel]``: for the quadrotor, its
        tilt and body rates (not measured) anywhere in :attr:`_unmeasured`.

        The product of two ellipsoids :math:`E(c_1, Q_1) \times E(c_2, Q_2)` lies in
        :math:`E((c_1, c_2), \mathrm{diag}(2 Q_1, 2 Q_2))` (the two gauges are each at most 1,
        so their halves sum to at most 1); a point measurement (:math:`Q_1 = 0`) needs no
        factor."""
        if self._unmeasured is None:
            return measured
        dim = self._a_intruder.shape[0]
        center = np.zeros(dim)
        center[:6] = measured.center
        both = bool(np.any(measured.shape != 0.0))
        shape = (2.0 if both else 1.0) * np.array(self._unmeasured)
        shape[:6, :6] = (2.0 if both else 1.0) * measured.shape
        return Ellipsoid(center=center, shape=shape)

    def _measured_set(self, state: np.ndarray) -> Ellipsoid:
        """The intruder model's state set when ``state`` (pos, vel) is exact."""
        return self._lifted(
            Ellipsoid(center=np.asarray(state[:6], dtype=float), shape=np.zeros((6, 6)))
        )

    def _output_predictor(self, sysid: int, x0: np.ndarray) -> DelayedOutputPredictor:
        pred = self._outputs.get(sysid)
        if pred is None:
            h = np.zeros((3, self._a_intruder.shape[0]))
            h[:, :3] = np.eye(3)
            r = self.config.position_noise_m
            v = Ellipsoid(center=np.zeros(3), shape=r**2 * np.eye(3))
            pred = DelayedOutputPredictor(
                self._a_intruder, None, self._w, h, v, self._output_x0(x0)
            )
            self._outputs[sysid] = pred
        return pred

    def intruder_sets(
        self, meas: IntruderMeasurement, target_steps: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, ExactSupport]:
        """Displayed position sets at ``target_steps`` and an exact-support callable.

        The position projection of ``E(c, Q)`` is ``E(c[:3], Q[:3, :3])``
        (the affine map onto the position coordinates).

        Returns
        -------
        centers_ned_m : ndarray, shape (N, 3)
        shapes_m2 : ndarray, shape (N, 3, 3)
        exact_support : callable normals (N, 3) -> (N,)
        """
        cfg = self.config
        track = self._track(meas)
        n_max = int(target_steps.max())
        dim = self._a_intruder.shape[0]
        if cfg.estimator == "delayed_state" and self._unmeasured is not None:
            # a set, not a point: the quadrotor's tilt and rates are not measured
            x_set = self._measured_set(meas.state)
            steps_q = target_steps - meas.step
            if np.any(steps_q < 0):
                raise ValueError("an intruder measurement is newer than the plan instants")
            full_q = self._ic.predict(x_set, int(steps_q.max()))
            centers, shapes = _position_blocks(full_q, steps_q, x_set.center)

            def support_q(normals: np.ndarray) -> np.ndarray:
                return self._ic.support_many(
                    x_set, steps_q, embed_position_directions(normals, dim)
                )

            return centers, shapes, support_q
        if cfg.estimator == "delayed_state":
            steps = target_steps - meas.step
            if np.any(steps < 0):
                raise ValueError("an intruder measurement is newer than the plan instants")
            c6, q6 = self._ds.predict_blocks(meas.state, np.maximum(steps, 1))
            centers, shapes = c6[:, :3].copy(), q6[:, :3, :3].copy()
            at_meas = steps == 0  # a plan instant at the measurement itself: a point
            centers[at_meas] = meas.state[:3]
            shapes[at_meas] = 0.0

            def support(normals: np.ndarray) -> np.ndarray:
                return self._ds.support_many(
                    meas.state, steps, embed_position_directions(normals, 6)
                )

            return centers, shapes, support
        if cfg.estimator == "initial_condition":
            assert track.initial_state is not None
            x0_set = self._measured_set(track.initial_state)
            full = self._ic.predict(x0_set, n_max)
            centers, shapes = _position_blocks(full, target_steps, x0_set.center)

            def support_ic(normals: np.ndarray) -> np.ndarray:
                return self._ic.support_many(
                    x0_set, target_steps, embed_position_directions(normals, dim)
                )

            return centers, shapes, support_ic
        # delayed output: advance the filter to the measurement's step, one update per step
        pred = self._output_predictor(meas.sysid, meas.state)
        if track.filter_state is None:
            track.filter_state = pred.initial_state()
            track.filter_step = meas.step
        while track.filter_step < meas.step:
            z = meas.state[:3] if track.filter_step + 1 == meas.step else None
            prior = track.filter_state
            try:
                track.filter_state = pred.update(prior, z)
            except EmptyIntersectionError:  # z outside the predicted set: start from z
                gap = float(np.linalg.norm(meas.state[:3] - prior.estimate.center[:3]))
                self._resets.append(EstimatorReset(sysid=meas.sysid, step=meas.step, gap_m=gap))
                track.filter_state = OutputFilterState(
                    estimate=self._output_x0(meas.state), step=prior.step + 1
                )
            track.filter_step += 1
        fstate = track.filter_state
        steps = target_steps - track.filter_step
        full_o = pred.predict(fstate, int(steps.max()))
        centers, shapes = _position_blocks(full_o, steps, fstate.estimate.center)

        def support_o(normals: np.ndarray) -> np.ndarray:
            return pred.support_many(fstate, steps, embed_position_directions(normals, dim))

        return centers, shapes, support_o

    @cached_property
    def _ds(self) -> DelayedStatePredictor:
        """The delayed-state predictor of :meth:`intruder_sets` (one intruder at a time)."""
        return DelayedStatePredictor(self._a_intruder, None, self._w)

    @cached_property
    def _ic(self) -> InitialConditionPredictor:
        """The initial-condition predictor (also the quadrotor's unmeasured-state sets)."""
        return InitialConditionPredictor(self._a_intruder, None, self._w)

    def delayed_state_sets(
        self, intruders: Sequence[IntruderMeasurement], target_steps: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, ExactSupport, tuple[np.ndarray, np.ndarray]]:
        r"""All K intruders' delayed-state position sets at once (Alg. 1 / Eq. 2.6, batched).

        Every delayed-state intruder shares one model, so the set ``n`` steps after
        a measurement ``x`` is :math:`E(A^n x + o_n, Q_n)` with the offset
        :math:`o_n = \sum_{i<n} A^i G w_c` and the shape :math:`Q_n` (min-trace
        sums) independent of ``x``: both are one table, shared by every core of the
        model (:class:`_DelayedStateTables`), and the K x N centres are one ``einsum``.
        The exact support (Le Guernic & Girard 2009) splits the same way,
        :math:`\rho(l) = l^T A^n x + \rho(l \mid X_n(0))`: one
        :meth:`gcs.core.prediction.DelayedStatePredictor.support_many_at_zero` call over
        all K x N rows, plus the point term.

        Parameters
        ----------
        intruders : sequence of IntruderMeasurement, length K
        target_steps : ndarray of int, shape (N,)

        Returns
        -------
        centers_ned_m : ndarray, shape (K, N, 3)
        shapes_m2 : ndarray, shape (K, N, 3, 3)
        steps : ndarray of int, shape (K, N)
            Steps after each measurement.
        exact_support : callable normals (K N, 3) -> (K N,)
            Rows ordered intruder-major (row ``i N + j``: intruder i, plan step j).
        shapes_eigh : (ndarray (K N, 3), ndarray (K N, 3, 3))
            ``numpy.linalg.eigh`` of the symmetrised position shapes, rows as
            ``exact_support``'s (from the table: one decomposition per step count).
        """
        x = np.array([m.state for m in intruders], dtype=float).reshape(-1, 6)
        meas_steps = np.array([m.step for m in intruders], dtype=np.intp)
        steps = target_steps[None, :] - meas_steps[:, None]
        if np.any(steps < 0):
            raise ValueError("an intruder measurement is newer than the plan instants")
        if self._ds_tables is None:
            raise ValueError("delayed_state_sets needs the 6-state (double integrator) intruder")
        shared = self._ds_tables
        tab = shared.upto(int(steps.max()) if steps.size else 0)
        a_n = tab.powers[steps]  # (K, N, 6, 6)
        c6 = np.einsum("knij,kj->kni", a_n, x) + tab.offsets[steps]
        centers = c6[:, :, :3]
        shapes = tab.shapes[steps][:, :, :3, :3]
        flat_steps = steps.reshape(-1)
        point = a_n.reshape(-1, 6, 6)[:, :3, :] @ x.repeat(steps.shape[1], axis=0)[:, :, None]
        point_pos = point[:, :, 0]  # (K N, 3): position part of A^n x

        def support(normals: np.ndarray) -> np.ndarray:
            dist = shared.spread_support(flat_steps, embed_position_directions(normals, 6))
            return np.asarray(dist + np.einsum("ij,ij->i", normals, point_pos))

        lam, vec = tab.eigh
        return centers, shapes, steps, support, (lam[flat_steps], vec[flat_steps])

    def _batched_halfspaces(
        self,
        intruders: Sequence[IntruderMeasurement],
        target_steps: np.ndarray,
        p_bar: np.ndarray,
        x0: np.ndarray,
    ) -> tuple[list[tuple[np.ndarray, np.ndarray]], list[HalfSpaces]]:
        """Sets and half-spaces of every delayed-state intruder in one pass over K x N rows.

        The same rows as one :func:`gcs.core.safety.halfspaces` call per intruder: the
        normal rules and the exact support are row-wise, so stacking the K
        intruders' N rows changes nothing but the number of calls.
        """
        cfg = self.config
        n_h = target_steps.shape[0]
        k = len(intruders)
        centers, shapes, _, support, eig = self.delayed_state_sets(intruders, target_steps)
        travel: np.ndarray | None = None
        if cfg.method == "behind":
            rows = []
            for meas in intruders:
                t = np.asarray(meas.state[VEL], dtype=float)
                if float(np.linalg.norm(t)) < 1e-6:
                    t = np.asarray(x0[POS] - meas.state[POS])
                    t = -t if float(np.linalg.norm(t)) > 0 else np.array([1.0, 0, 0])
                rows.append(np.broadcast_to(t, (n_h, 3)))
            travel = np.concatenate(rows)
        hs_all = halfspaces(
            np.tile(p_bar, (k, 1)),
            centers.reshape(-1, 3),
            shapes.reshape(-1, 3, 3),
            support,
            cfg.safety_radius_m,
            cfg.method,
            travel_ned=travel,
            shapes_eigh=eig,
        )
        sets = [(centers[i], shapes[i]) for i in range(k)]
        return sets, list(split_halfspaces(hs_all, k))

    # ------------------------------------------------------------------------ step
    def step(
        self,
        k: int,
        own: OwnMeasurement,
        intruders: Sequence[IntruderMeasurement],
        commands_in_flight: Sequence[SentCommand] | CommandHistory,
        uplink_steps: int | None = None,
    ) -> StepOutput:
        """One pass of Algorithm 5 at GCS step ``k``.

        Parameters
        ----------
        k : int
            Current GCS step.
        own : OwnMeasurement
            Newest own measurement (its step is ``k - tau_d``).
        intruders : sequence of IntruderMeasurement
            Newest measurement of each intruder (at most ``n_intruders``).
        commands_in_flight : sequence of SentCommand
            Commands sent so far whose effect may still matter (send step and input).
        uplink_steps : int, optional
            Planning bound on the uplink delay for this step (default the config's).

        Returns
        -------
        StepOutput
        """
        cfg = self.config
        n_h = cfg.horizon_steps
        tau_u = cfg.uplink_steps if uplink_steps is None else int(uplink_steps)
        if len(intruders) > cfg.n_intruders:
            raise ValueError(
                f"{len(intruders)} intruders but the MPC is sized for {cfg.n_intruders}"
            )
        effect = k + tau_u
        self._resets = []
        x0 = predict_own_state(
            self.a, self.b, own.state, own.step, commands_in_flight, tau_u, effect
        )
        target_steps = effect + 1 + np.arange(n_h)
        if self._prev_plan_pos is None:
            p_bar = np.repeat(x0[None, POS], n_h, axis=0)
        else:
            prev = self._prev_plan_pos
            p_bar = np.vstack([prev[2:], prev[-1:]])[:n_h]
        hs_list: list[HalfSpaces] = []
        sets: list[tuple[np.ndarray, np.ndarray]] = []
        if (
            cfg.estimator == "delayed_state"
            and self._unmeasured is None
            and self.batched
            and intruders
        ):
            sets, hs_list = self._batched_halfspaces(intruders, target_steps, p_bar, x0)
        else:
            for meas in intruders:
                centers, shapes, support = self.intruder_sets(meas, target_steps)
                travel = meas.state[VEL] if cfg.method == "behind" else None
                if travel is not None and float(np.linalg.norm(travel)) < 1e-6:
                    travel = np.asarray(x0[POS] - meas.state[POS])  # no motion: our side
                    travel = -travel if float(np.linalg.norm(travel)) > 0 else np.array([1.0, 0, 0])
                hs_list.append(
                    halfspaces(
                        p_bar,
                        centers,
                        shapes,
                        support,
                        cfg.safety_radius_m,
                        cfg.method,
                        travel_ned=travel,
                    )
                )
                sets.append((centers, shapes))
        intruder_sets = tuple(
            IntruderSets(sysid=meas.sysid, target_steps=target_steps, centers_ned_m=c, shapes_m2=q)
            for meas, (c, q) in zip(intruders, sets, strict=True)
        )
        if isinstance(self.mpc, TrackingMPC):
            ref = self._tracking_reference(intruders, effect, x0)
            result = self.mpc.solve(x0, ref, hs_list)
        else:
            x_ref = self.mpc.state_reference(self._goal)
            result = self.mpc.solve(x0, x_ref, hs_list)
        if result.fallback and sets:
            # not solved: brake if that keeps out of the predicted sets, else escape them
            result = self.mpc.escape_fallback(
                result,
                np.array([c for c, _ in sets]),
                np.array([q for _, q in sets]),
                cfg.safety_radius_m,
            )
        self._prev_plan_pos = np.array(result.plan_states[:, POS])
        # the plan at the effect step (x_0, u_0): the vehicle applies the setpoint on arrival,
        # at or before k + tau_u; plan index 1 made it lead the plan by one to two steps
        # (0.3-0.9 m at 3-4 m/s, more than the safety radius; measured in gcs.experiments.campaign)
        setpoint = self.mpc.setpoint(result, 0)
        reached = cfg.kind == "avoidance" and bool(
            np.linalg.norm(own.state[POS] - self._goal) <= cfg.goal_tolerance_m
        )
        return StepOutput(
            step=k,
            effect_step=effect,
            u=np.array(result.u0),
            setpoint=setpoint,
            result=result,
            own_predicted=x0,
            intruder_sets=intruder_sets,
            halfspaces=tuple(hs_list),
            goal_reached=reached,
            estimator_resets=tuple(self._resets),
        )

    def _tracking_reference(
        self, intruders: Sequence[IntruderMeasurement], effect: int, x0: np.ndarray
    ) -> np.ndarray:
        """Reference positions: the intruder's measured past positions, lagged (Alg. 4)."""
        n1 = self.config.horizon_steps + 1
        if not intruders or intruders[0].history_pos_ned_m is None:
            return np.repeat(x0[None, POS], n1, axis=0)
        meas = intruders[0]
        hist = np.asarray(meas.history_pos_ned_m, dtype=float)
        first_step = meas.step - hist.shape[0] + 1
        want = effect + np.arange(n1) - self.config.lag_steps
        idx = np.clip(want - first_step, 0, hist.shape[0] - 1)
        ref = hist[idx]
        # before the intruder's history reaches back that far, hold where we are
        early = want < first_step
        ref[early] = x0[POS]
        return ref
