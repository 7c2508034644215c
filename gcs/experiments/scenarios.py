"""The thesis experiments, run offline: no sockets, no clocks, seeded randomness.

* :func:`run_prediction` -- thesis Figs. 2.2 and 2.3: one intruder predicted
  from its initial condition only (Eq. 2.2) and from delayed state
  measurements (Alg. 1, Eq. 2.6).
* :func:`run_avoidance` and :func:`run_tracking` -- thesis §3.3.1 and §3.3.2
  (Algorithm 5 closed loops, in :mod:`gcs.experiments.loop`).

The intruder flies the continuous-time bounded-acceleration path of
:class:`vehicle_sim.intruder.IntruderGuidance` on a kinematic double
integrator, sub-stepped within every control step so that its acceleration
changes inside a step -- the case the sound disturbance set is built for.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from gcs import thesis
from gcs.core.disturbance import sound_acceleration_disturbance
from gcs.core.models import POS, double_integrator3
from gcs.core.prediction import DelayedStatePredictor, InitialConditionPredictor
from gcs.core.sets import Ellipsoid


@dataclass(frozen=True, kw_only=True)
class IntruderFlight:
    """A sampled intruder flight on the control grid.

    Attributes
    ----------
    t_s : ndarray, shape (k + 1,)
        Grid times, s.
    state : ndarray, shape (k + 1, 6)
        ``[pos_ned_m, vel_ned_m_s]`` at the grid times.
    """

    t_s: np.ndarray
    state: np.ndarray


def fly_intruder(
    *,
    steps: int,
    dt_s: float,
    substeps: int = 20,
    behaviour: object | None = None,
    start_pos_ned_m: tuple[float, float, float] = thesis.INTRUDER_START_NED_M,
    rng: np.random.Generator,
) -> IntruderFlight:
    """Fly the intruder guidance for ``steps`` control steps, ``substeps`` per step.

    Parameters
    ----------
    steps : int
        Number of control steps.
    dt_s : float
        Control step, s.
    substeps : int
        Integration sub-steps per control step (the acceleration changes at each).
    behaviour : vehicle_sim.intruder.IntruderBehaviour, optional
        The path; the thesis path by default.
    rng : numpy.random.Generator
        Randomness of random paths.
    """
    from vehicle_sim.intruder import IntruderBehaviour, IntruderGuidance, fly_kinematic

    beh = behaviour if behaviour is not None else IntruderBehaviour()
    if not isinstance(beh, IntruderBehaviour):
        raise ValueError("behaviour must be a vehicle_sim.intruder.IntruderBehaviour")
    start = np.asarray(start_pos_ned_m, dtype=float)
    guidance = IntruderGuidance(beh, start, rng)
    t, pos, vel, _ = fly_kinematic(guidance, start, steps * dt_s, dt_s / substeps)
    idx = np.arange(steps + 1) * substeps
    return IntruderFlight(t_s=t[idx], state=np.hstack([pos[idx], vel[idx]]))


def accel_shape_m2_s4(max_acc_h_m_s2: float, max_acc_v_m_s2: float) -> np.ndarray:
    """Shape ``Qa = diag(a_h^2, a_h^2, a_v^2)`` of the intruder's acceleration bound, (m/s^2)^2.

    The contract of :mod:`vehicle_sim.intruder`:
    ``(|a_ne|/a_h)^2 + (a_d/a_v)^2 <= 1``.
    """
    return np.diag([max_acc_h_m_s2**2, max_acc_h_m_s2**2, max_acc_v_m_s2**2])


@dataclass(frozen=True, kw_only=True)
class PredictionConfig:
    """Settings of the Fig. 2.2 / 2.3 scenario (defaults: :mod:`gcs.thesis`)."""

    delay_steps: int = 4
    """Downlink delay tau, steps (Fig. 2.3 uses 4)."""
    steps: int = 20
    """Length of the run, steps."""
    dt_s: float = thesis.DT_S
    """Control step, s."""
    max_acc_h_m_s2: float = thesis.INTRUDER_MAX_ACC_H_M_S2
    """Intruder's horizontal acceleration bound, m/s^2."""
    max_acc_v_m_s2: float = thesis.INTRUDER_MAX_ACC_V_M_S2
    """Intruder's vertical acceleration bound, m/s^2."""
    seed: int = 0
    """Seed of the run's generator."""

    def __post_init__(self) -> None:
        if self.delay_steps < 0 or self.steps < 1:
            raise ValueError("PredictionConfig: delay_steps must be >= 0 and steps >= 1")
        if not (math.isfinite(self.dt_s) and self.dt_s > 0):
            raise ValueError(f"PredictionConfig.dt_s must be > 0, got {self.dt_s!r}")


@dataclass(frozen=True, kw_only=True)
class PredictedPosition:
    """One step of the prediction scenario: both estimators' position sets and their sizes."""

    step: int
    t_s: float
    true_pos_ned_m: np.ndarray
    initial_condition: Ellipsoid
    delayed_state: Ellipsoid
    ic_area_m2: float
    ds_area_m2: float
    ic_volume_m3: float
    ds_volume_m3: float


@dataclass(frozen=True, kw_only=True)
class PredictionResult:
    """What :func:`run_prediction` computed; :mod:`gcs.experiments.report` draws and writes it."""

    config: PredictionConfig
    records: tuple[PredictedPosition, ...] = field(default_factory=tuple)

    def table(self) -> list[dict[str, float | int]]:
        """Per-step rows: ``step``, ``t_s``, areas (n-e projection, m^2) and volumes (m^3)."""
        return [
            {
                "step": r.step,
                "t_s": r.t_s,
                "ic_area_m2": r.ic_area_m2,
                "ds_area_m2": r.ds_area_m2,
                "ic_volume_m3": r.ic_volume_m3,
                "ds_volume_m3": r.ds_volume_m3,
            }
            for r in self.records
        ]


def run_prediction(config: PredictionConfig | None = None) -> PredictionResult:
    r"""Thesis Figs. 2.2 and 2.3: initial-condition versus delayed-state prediction.

    At step :math:`k` the initial-condition estimator knows only :math:`x_0`
    (Eq. 2.2: :math:`\hat X_k = A^k x_0 \oplus \bigoplus_{i<k} A^i W`); the
    delayed-state estimator knows :math:`x_{k-\tau}` (Alg. 1, Eq. 2.6:
    :math:`\hat X_k = A^{\tau} x_{k-\tau} \oplus \bigoplus_{i<\tau} A^i W`, or
    Eq. 2.3 from :math:`x_0` while :math:`k \le \tau`). W is the sound set of
    :func:`gcs.core.disturbance.sound_acceleration_disturbance`. The delayed-state
    sets stop growing after :math:`\tau` steps; the initial-condition ones keep
    growing.
    """
    cfg = config if config is not None else PredictionConfig()
    rng = np.random.default_rng(cfg.seed)
    flight = fly_intruder(steps=cfg.steps, dt_s=cfg.dt_s, rng=rng)
    a, _ = double_integrator3(cfg.dt_s)
    w = sound_acceleration_disturbance(
        accel_shape_m2_s4(cfg.max_acc_h_m_s2, cfg.max_acc_v_m_s2), cfg.dt_s
    )
    ic = InitialConditionPredictor(a, None, w)
    ds = DelayedStatePredictor(a, None, w)
    x0 = flight.state[0]
    ic_sets = ic.predict(Ellipsoid(center=x0, shape=np.zeros((6, 6))), cfg.steps)
    pos_idx = list(range(POS.start, POS.stop))
    records = []
    for k in range(1, cfg.steps + 1):
        meas_step = max(k - cfg.delay_steps, 0)
        n = k - meas_step
        ds_set = ds.predict(flight.state[meas_step], n)[-1] if n > 0 else None
        ic_pos = ic_sets[k - 1].project(pos_idx)
        ds_pos = (
            ds_set.project(pos_idx)
            if ds_set is not None
            else Ellipsoid(center=flight.state[k, :3], shape=np.zeros((3, 3)))
        )
        records.append(
            PredictedPosition(
                step=k,
                t_s=float(flight.t_s[k]),
                true_pos_ned_m=flight.state[k, :3].copy(),
                initial_condition=ic_pos,
                delayed_state=ds_pos,
                ic_area_m2=ic_pos.project([0, 1]).volume(),
                ds_area_m2=ds_pos.project([0, 1]).volume(),
                ic_volume_m3=ic_pos.volume(),
                ds_volume_m3=ds_pos.volume(),
            )
        )
    return PredictionResult(config=cfg, records=tuple(records))


@dataclass(frozen=True, kw_only=True)
class OutputPredictionConfig:
    """Settings of the output-measurement counterpart of Fig. 2.3 (Algorithm 2)."""

    prediction: PredictionConfig = field(default_factory=lambda: PredictionConfig(steps=30))
    """Delay, length, step, the intruder's bounds and the seed (path: ``seed``; noise:
    ``[seed, NOISE_STREAM]``), as for Figs. 2.2/2.3."""
    position_noise_m: float = 0.05
    """Radius of the noise ball the positions are measured through, and the filter's
    bound, m (:data:`gcs.core.mission.DEFAULT_POSITION_NOISE_M`)."""

    def __post_init__(self) -> None:
        v = self.position_noise_m
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"OutputPredictionConfig.position_noise_m must be > 0, got {v!r}")


@dataclass(frozen=True, kw_only=True)
class OutputPredictedPosition:
    """One step of the output-measurement scenario (:func:`run_output_prediction`)."""

    step: int
    t_s: float
    true_pos_ned_m: np.ndarray
    measured_pos_ned_m: np.ndarray
    """:math:`z_k`: the true position plus noise within the ball."""
    with_update: Ellipsoid
    r""":math:`S_{k|k-\tau}`: the filter's :math:`S_{k-\tau|k-\tau}` predicted tau steps."""
    without_update: Ellipsoid
    r""":math:`S_{k|0}`: :math:`X_0` predicted k steps, no measurement after the first."""
    estimate: Ellipsoid
    r""":math:`S_{k-\tau|k-\tau}`: the filter's newest estimate (its position)."""

    def areas_m2(self) -> dict[str, float]:
        """North-east areas of the three sets, m^2."""
        return {
            "with_update_area_m2": self.with_update.project([0, 1]).volume(),
            "without_update_area_m2": self.without_update.project([0, 1]).volume(),
            "estimate_area_m2": self.estimate.project([0, 1]).volume(),
        }


@dataclass(frozen=True, kw_only=True)
class OutputPredictionResult:
    """What :func:`run_output_prediction` computed (:mod:`gcs.experiments.report` draws it)."""

    config: OutputPredictionConfig
    records: tuple[OutputPredictedPosition, ...] = field(default_factory=tuple)

    def table(self) -> list[dict[str, float | int | bool]]:
        """Per step: ``step``, ``t_s``, the three areas (m^2) and whether the predicted sets
        hold the true position (``with_update_contains``, ``without_update_contains``)."""
        return [
            {
                "step": r.step,
                "t_s": r.t_s,
                **r.areas_m2(),
                "with_update_contains": bool(r.with_update.contains(r.true_pos_ned_m)),
                "without_update_contains": bool(r.without_update.contains(r.true_pos_ned_m)),
            }
            for r in self.records
        ]


def run_output_prediction(config: OutputPredictionConfig | None = None) -> OutputPredictionResult:
    r"""Fig. 2.3 for output measurements: Algorithm 2 with and without its measurement update.

    The intruder (the thesis path, from rest) is measured as :math:`z_k = p_k + v_k`,
    :math:`v_k` uniform in the ball of radius ``r`` (:func:`vehicle_sim.noise.uniform_in_ball`).
    The set-membership filter (thesis Eq. 2.10, :class:`gcs.core.prediction.
    DelayedOutputPredictor`) starts from :math:`X_0` around :math:`z_0` at rest
    (:func:`gcs.core.mission.output_initial_set`). At step :math:`k` the GCS has
    :math:`z_0 .. z_{k-\tau}`; the set it plans with is :math:`S_{k|k-\tau} = A^\tau
    S_{k-\tau|k-\tau} \oplus \bigoplus_{i<\tau} A^i W` (Eqs. 2.11-2.12). Without the
    measurement update it would be :math:`S_{k|0}`, which keeps growing; with it the set
    settles at a size fixed by the noise bound and the delay.
    """
    from gcs.core.mission import output_initial_set
    from gcs.core.prediction import DelayedOutputPredictor
    from gcs.experiments.closed_loop import NOISE_STREAM
    from vehicle_sim.noise import uniform_in_ball

    cfg = config if config is not None else OutputPredictionConfig()
    pc = cfg.prediction
    flight = fly_intruder(steps=pc.steps, dt_s=pc.dt_s, rng=np.random.default_rng(pc.seed))
    noise_rng = np.random.default_rng([pc.seed, NOISE_STREAM])
    z = flight.state[:, :3] + uniform_in_ball(noise_rng, cfg.position_noise_m, pc.steps + 1)
    a, _ = double_integrator3(pc.dt_s)
    w = sound_acceleration_disturbance(
        accel_shape_m2_s4(pc.max_acc_h_m_s2, pc.max_acc_v_m_s2), pc.dt_s
    )
    h = np.hstack([np.eye(3), np.zeros((3, 3))])
    v = Ellipsoid(center=np.zeros(3), shape=cfg.position_noise_m**2 * np.eye(3))
    x0 = output_initial_set(np.concatenate([z[0], np.zeros(3)]), cfg.position_noise_m)
    pred = DelayedOutputPredictor(a, None, w, h, v, x0)
    # S_{m|m} for m = 0 .. steps: one update per measurement
    estimates = [pred.initial_state()]
    for m in range(1, pc.steps + 1):
        estimates.append(pred.update(estimates[-1], z[m]))
    open_loop = pred.predict(x0, pc.steps)
    pos = list(range(POS.start, POS.stop))
    records = []
    for k in range(1, pc.steps + 1):
        m = max(k - pc.delay_steps, 0)
        s_m = estimates[m].estimate
        with_update = pred.predict(s_m, k - m)[-1] if k > m else s_m
        records.append(
            OutputPredictedPosition(
                step=k,
                t_s=float(flight.t_s[k]),
                true_pos_ned_m=flight.state[k, :3].copy(),
                measured_pos_ned_m=z[k].copy(),
                with_update=with_update.project(pos),
                without_update=open_loop[k - 1].project(pos),
                estimate=s_m.project(pos),
            )
        )
    return OutputPredictionResult(config=cfg, records=tuple(records))
