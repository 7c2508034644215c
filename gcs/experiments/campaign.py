r"""Monte Carlo safety campaign: many short offline avoidance missions, optionally on Dask.

Each mission is one random *encounter*: the controlled drone flies from its
start to a goal ``D`` metres away (random heading), and an intruder is placed
so that, flying its behaviour (``line``, ``waypoints``, ``circle`` or
``random``, :class:`vehicle_sim.intruder.IntruderBehaviour`), it reaches the
middle of the controlled drone's route about when the drone does. The control
loop is :meth:`gcs.core.mission.MissionCore.step` (thesis Algorithm 5), as in
:func:`gcs.experiments.loop.run_loop`, with the link made harder:

* delays of 1 to 4 steps each way, drawn per mission (ARCHITECTURE.md "Time": the
  thesis' delays); *jitter*: with probability ``jitter_p`` a datagram takes
  one extra step; the GCS plans with the upper bounds ``tau + 1``;
* downlink *loss*: a measurement (own or intruder, independently) is dropped
  with probability ``loss_p``; the GCS keeps the newest one it has, with its
  older step, and predicts from there (the sets grow with its age);
* uplink jitter: a setpoint sent at step ``k`` arrives at ``k + tau_u`` or
  ``k + tau_u + 1`` and is flown from its arrival, as the simulator's endpoint
  applies SET_POSITION_TARGET_LOCAL_NED on receipt (the newest-sent one that
  has arrived wins; an older one arriving later is ignored).

Plant: the simulator's physics in-process, as the live simulator wires it
(:mod:`vehicle_sim.runner`): the controlled drone is a
:class:`vehicle_sim.autopilot.Autopilot` in GUIDED on the 6-DOF plant of
:mod:`vehicle_sim.physics` / :mod:`vehicle_sim.airframe`; it receives the
position/velocity/acceleration setpoint :meth:`MissionCore.step` returns and
its position/velocity/attitude/rate cascade flies it. The GCS side mirrors the
live runner (:mod:`gcs.live.runner`): the MPC model is its default, the double
integrator; the own measurement is position and velocity (plus attitude for
the 12-state model) of the true body at the measured step, on the step grid.
The intruder flies the continuous-time bounded-acceleration guidance of
:mod:`vehicle_sim.intruder` on a kinematic double integrator (5 ms substeps,
as :func:`gcs.experiments.scenarios.fly_intruder`), the case the sound disturbance set of
:func:`gcs.core.disturbance.sound_acceleration_disturbance` is built for.

Physics rate: :data:`PHYSICS_RATE_HZ` = 200 Hz instead of the live 400 Hz.
Measured: the same 10 Hz setpoint stream (random bang-bang accelerations,
20 seeds, 8 s) flown at 200 Hz ends within 5.5 mm of the 400 Hz flight
(100 Hz: 17 mm), against a tracking error of the stream itself of 0.15 m;
closed loop, the first 30 missions of seed 0 (intruders 1-3.5 m/s) differ in
minimum separation by a median 4 mm (at most 0.12 m, where one MPC status
flipped and the loop took another path), no collision at either rate. An
autopilot tick costs the same at any rate (``delaygcs bench sim``, ``us_per_tick``),
so 200 Hz halves the plant's share.

Measured per mission: collision (centre distance below
:data:`gcs.experiments.loop.COLLISION_DISTANCE_M` on a 5 ms grid), containment (the true
intruder position inside every predicted set at its target step, thesis
Eq. 2.6 sets), MPC statuses (infeasible stops), minimum separation, solve
times, and whether it was an encounter (the intruder came within
:data:`ENCOUNTER_DISTANCE_M` of the straight route).

Envelope (measured on this plant, seed 0, missions 0-199, intruder cruise
1-3.5 m/s, i.e. up to faster than the drone's 3 m/s per axis; collisions):

==========================  ===========  ============
setpoint sent               brake only   escape
==========================  ===========  ============
plan index 1 (one ahead)    12           2
plan index 0 (effect step)  13           0
==========================  ===========  ============

"brake only" is the old fallback (the drone stops in the intruder's path once
the MPC turns infeasible), "escape" the closed-form escape of
:meth:`gcs.core.mpc.LinearMPC.fallback_plan`; :meth:`MissionCore.step` now sends
the plan at the effect step. The default range is therefore 1-3.5 m/s (3.5-5
m/s, the same 200 missions: no collision either). On 1000 missions (seed 0)
one collided (#761, a circling intruder at 2.3 m/s, 0.08 m): the MPC turned
infeasible 1.5 s before the closest approach, braking was the best of the
candidates by their worst margin for six steps, and the circling intruder
came to where the drone was stopping -- the escape is ranked on the predicted
sets over the 0.9 s horizon only (a coasting look-ahead beyond it was tried and
traded this collision for another one).

Sans-I/O: :func:`draw_mission` and :func:`run_mission` take a seed and return
values. :func:`run_campaign` distributes them on Dask (imported there only: it
is an optional dependency, extra ``campaign``); :func:`write_report` writes the
Markdown/JSON report and the plots.
"""

from __future__ import annotations

import json
import math
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from gcs import thesis
from gcs.core.mission import MissionConfig, MissionCore, StepOutput
from gcs.core.models import ATT, POS, VEL
from gcs.core.mpc import LIVE_TIME_LIMIT_S
from gcs.experiments.closed_loop import (
    NOISE_STREAM,
    LinkSchedule,
    flown_noise_m,
    fly_offline,
    with_position_noise,
)
from gcs.experiments.loop import COLLISION_DISTANCE_M, offline_mission_config
from gcs.experiments.tally import StepTally
from gcs.live.config import LIVE_MODEL
from vehicle_sim.airframe import Airframe
from vehicle_sim.autopilot import Autopilot, AutopilotConfig, FlightMode, PositionTarget
from vehicle_sim.intruder import IntruderBehaviour, IntruderGuidance, fly_kinematic

if TYPE_CHECKING:
    from vehicle_sim.physics import BodyState

BehaviourKind = Literal["line", "waypoints", "circle", "random"]
BEHAVIOURS: tuple[BehaviourKind, ...] = ("line", "waypoints", "circle", "random")

ENCOUNTER_DISTANCE_M = 3.0
"""A mission is an encounter when the intruder passes within this distance of the
straight route start -> goal while the mission runs, m (our choice: 5x the safety radius)."""

INTRUDER_HEAD_START_S = 2.0
"""The intruder has been flying this long when a campaign mission starts, s."""

_NOMINAL_SPEED_M_S = 0.8 * thesis.CONTROLLED_MAX_SPEED_M_S
"""Speed used to time the encounter (the drone cruises a little below its cap), m/s."""

_INTRUDER_ACC_M_S2 = 0.75 * thesis.INTRUDER_MAX_ACC_H_M_S2
"""Intruder's acceleration while speeding up (the guidance's margin 0.75 times the bound)."""

_INTRUDER_SUBSTEPS = 20
"""Intruder integration substeps per control step (5 ms, as
:func:`gcs.experiments.scenarios.fly_intruder`)."""

PHYSICS_RATE_HZ = 200.0
"""Default physics rate of the campaign's 6-DOF plant, Hz (the live simulator runs 400 Hz;
see the module notes for the check that 200 Hz flies the same missions)."""

HORIZON_STEPS = 15
"""The campaign's MPC horizon, steps: 1.5 s, the time to stop from the speed cap
(3 m/s at 2 m/s^2), so a braking plan fits inside it. The campaign's intruders reach
3.5 m/s, so head-on encounters close at up to ~7.7 m/s; with the thesis' 9 steps
(0.9 s) the MPC first sees such an encounter when it can no longer sidestep it: on
seed 0, 1000 missions, 1 collided at 9 steps (mission 761, 0.08 m, a circling intruder
met head-on), none at 15 (mission 761: 1.26 m)."""

CAMPAIGN_MISSION = MissionConfig(kind="avoidance", model=LIVE_MODEL, horizon_steps=HORIZON_STEPS)
"""What every campaign mission shares: avoidance with the live runner's MPC model (the one
that matches a vehicle tracking position/velocity/acceleration setpoints,
:data:`gcs.live.config.LIVE_MODEL`) and the stopping-time horizon :data:`HORIZON_STEPS`;
the thesis' bounds and safety radius."""


@dataclass(frozen=True, kw_only=True)
class CampaignConfig:
    """What a campaign draws its missions from."""

    missions: int = 200
    """Number of missions."""
    seed: int = 0
    """Campaign seed; mission ``i`` uses ``np.random.default_rng([seed, i])``."""
    steps: int = 80
    """Steps per mission (8 s at 0.1 s): long enough to pass the encounter."""
    delay_steps: tuple[int, int] = (1, 4)
    """Inclusive range of the uplink and downlink delays, steps (thesis: 1..4)."""
    jitter_p_max: float = 0.3
    """Per-mission jitter probability is drawn from U(0, jitter_p_max)."""
    loss_p_max: float = 0.3
    """Per-mission downlink loss probability is drawn from U(0, loss_p_max)."""
    route_m: tuple[float, float] = (14.0, 20.0)
    """Range of the start-goal distance, m."""
    intruder_cruise_m_s: tuple[float, float] = (1.0, 3.5)
    """Range of the intruder's cruise speed, m/s: up to faster than the controlled
    drone's cap (:data:`gcs.thesis.CONTROLLED_MAX_SPEED_M_S`, 3 m/s per axis); the
    circle behaviour caps it by its centripetal limit (see the module notes)."""
    behaviours: tuple[BehaviourKind, ...] = BEHAVIOURS
    """Intruder behaviours, drawn uniformly."""
    mission: MissionConfig = field(default_factory=lambda: CAMPAIGN_MISSION)
    """What every mission shares (:data:`CAMPAIGN_MISSION`); each mission draws its goal
    and delays on top."""
    physics_rate_hz: float = PHYSICS_RATE_HZ
    """Rate of the simulated 6-DOF plant and its autopilot, Hz."""
    keep_trajectories: bool = True
    """Return trajectories with each outcome (for the worst-case plot)."""

    def __post_init__(self) -> None:
        if self.missions < 1 or self.steps < 10:
            raise ValueError("CampaignConfig: missions must be >= 1 and steps >= 10")
        lo, hi = self.delay_steps
        if not 0 <= lo <= hi:
            raise ValueError(f"CampaignConfig.delay_steps must be 0 <= lo <= hi, got {lo, hi}")
        for name in ("jitter_p_max", "loss_p_max"):
            v = getattr(self, name)
            if not 0.0 <= v < 1.0:
                raise ValueError(f"CampaignConfig.{name} must be in [0, 1), got {v!r}")
        for name in ("route_m", "intruder_cruise_m_s"):
            lo_f, hi_f = getattr(self, name)
            if not (math.isfinite(lo_f) and math.isfinite(hi_f) and 0 < lo_f <= hi_f):
                raise ValueError(f"CampaignConfig.{name} must be 0 < lo <= hi")
        if not self.behaviours or any(b not in BEHAVIOURS for b in self.behaviours):
            raise ValueError(f"CampaignConfig.behaviours must be a subset of {BEHAVIOURS}")
        m = self.mission
        if m.kind != "avoidance" or m.mpc is not None:
            raise ValueError("CampaignConfig.mission must be an avoidance mission without mpc")
        if m.model not in ("quadrotor12", "double_integrator3"):
            raise ValueError(f"CampaignConfig.mission.model is unknown: {m.model!r}")
        if not (isinstance(m.horizon_steps, int) and 1 <= m.horizon_steps <= 60):
            raise ValueError(
                f"CampaignConfig.mission.horizon_steps must be in 1..60, got {m.horizon_steps!r}"
            )
        if not (math.isfinite(self.physics_rate_hz) and self.physics_rate_hz > 0):
            raise ValueError("CampaignConfig.physics_rate_hz must be finite and > 0")
        _sampling(thesis.DT_S, 1.0 / self.physics_rate_hz)  # a tick that fits the grids


@dataclass(frozen=True, kw_only=True)
class MissionSpec:
    """One drawn mission: link, geometry and intruder behaviour (all plain values)."""

    index: int
    seed: int
    steps: int
    uplink_steps: int
    downlink_steps: int
    jitter_p: float
    loss_p: float
    behaviour: BehaviourKind
    own_start_ned_m: tuple[float, float, float]
    goal_ned_m: tuple[float, float, float]
    intruder_start_ned_m: tuple[float, float, float]
    intruder_cruise_m_s: float
    waypoints_ned_m: tuple[tuple[float, float, float], ...] = ()
    circle_center_ned_m: tuple[float, float, float] = (0.0, 0.0, -thesis.ALTITUDE_M)
    circle_radius_m: float = 10.0
    random_radius_m: float = 6.0
    mission: MissionConfig = field(default_factory=lambda: CAMPAIGN_MISSION)
    """The campaign's shared mission (:attr:`CampaignConfig.mission`)."""
    physics_rate_hz: float = PHYSICS_RATE_HZ

    def as_json(self) -> dict[str, Any]:
        """The drawn values by name, and the shared mission's ``model``, ``horizon_steps``,
        ``estimator``, ``position_noise_m``, ``terminal``, ``intruder_model`` and ``solver``
        (the keys of ``worst_mission`` in ``campaign.json``)."""
        out = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "mission"}
        physics = out.pop("physics_rate_hz")
        return out | {
            "model": self.mission.model,
            "physics_rate_hz": physics,
            "horizon_steps": self.mission.horizon_steps,
            "estimator": self.mission.estimator,
            "position_noise_m": self.mission.position_noise_m,
            "terminal": self.mission.terminal,
            "intruder_model": self.mission.intruder_model,
            "solver": self.mission.solver,
        }


@dataclass(frozen=True, kw_only=True)
class MissionOutcome:
    """What one mission measured (plain values, cheap to ship between processes)."""

    spec: MissionSpec
    collision: bool
    min_separation_m: float
    contained: int
    checked: int
    stops: int
    """Steps whose MPC was not solved (the fallback brake or escape plan was flown)."""
    statuses: dict[str, int]
    solve_ms: tuple[float, ...]
    goal_reached: bool
    encounter: bool
    route_miss_m: float
    """Closest distance of the intruder to the straight route during the mission, m."""
    steps_run: int
    estimator_resets: int = 0
    """Delayed-output filters started again from a measurement outside their set."""
    solver_fallbacks: int = 0
    """Steps DAQP left to Clarabel (``solver="daqp"``, :attr:`StepTally.solver_fallbacks`)."""
    own_pos_ned_m: np.ndarray | None = None
    intruder_pos_ned_m: np.ndarray | None = None

    @property
    def containment_rate(self) -> float:
        """Fraction of predicted sets that held the true intruder position."""
        return self.contained / self.checked if self.checked else 1.0


def _tup(v: np.ndarray) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))


def draw_mission(index: int, config: CampaignConfig) -> MissionSpec:
    """Draw mission ``index`` of a campaign (deterministic in ``config.seed`` and ``index``).

    The encounter is timed so that the intruder, starting from rest
    :data:`INTRUDER_HEAD_START_S` before the mission, reaches the route's
    midpoint when the drone would at :data:`_NOMINAL_SPEED_M_S`, give or take
    a random 1 s: distance flown from rest at acceleration ``a`` up to cruise
    ``c`` in time ``T`` is ``c T - c^2 / (2 a)`` (for ``T >= c / a``).
    """
    cfg = config
    rng = np.random.default_rng([cfg.seed, index])
    lo, hi = cfg.delay_steps
    up, down = (int(x) for x in rng.integers(lo, hi + 1, size=2))
    jitter_p = float(rng.uniform(0.0, cfg.jitter_p_max))
    loss_p = float(rng.uniform(0.0, cfg.loss_p_max))
    behaviour = cfg.behaviours[int(rng.integers(len(cfg.behaviours)))]
    alt = -thesis.ALTITUDE_M
    heading = float(rng.uniform(0.0, 2.0 * math.pi))
    u = np.array([math.cos(heading), math.sin(heading), 0.0])
    route = float(rng.uniform(*cfg.route_m))
    start = np.array([0.0, 0.0, alt])
    goal = start + route * u
    mid = start + 0.5 * route * u
    cruise = float(rng.uniform(*cfg.intruder_cruise_m_s))
    t_mid = (up + 1) * thesis.DT_S + 0.5 * route / _NOMINAL_SPEED_M_S
    t_fly = INTRUDER_HEAD_START_S + t_mid + float(rng.uniform(-1.0, 1.0))
    flown = cruise * t_fly - cruise**2 / (2.0 * _INTRUDER_ACC_M_S2)
    crossing = float(rng.uniform(math.radians(30.0), math.radians(150.0)))
    crossing *= 1.0 if rng.random() < 0.5 else -1.0
    c, s = math.cos(crossing), math.sin(crossing)
    w = np.array([c * u[0] - s * u[1], s * u[0] + c * u[1], 0.0])
    # the route's midpoint, missed by up to a safety radius so not every pass is head-on
    aim = mid + float(rng.uniform(-1.0, 1.0)) * thesis.SAFETY_RADIUS_M * np.array([-u[1], u[0], 0])
    intr_start = aim - flown * w
    waypoints: tuple[tuple[float, float, float], ...] = (_tup(aim + 40.0 * w),)
    center = _tup(mid)
    radius = 10.0
    rand_radius = 6.0
    if behaviour == "waypoints":
        turn = float(rng.uniform(-0.8, 0.8))
        ct, st = math.cos(turn), math.sin(turn)
        w2 = np.array([ct * w[0] - st * w[1], st * w[0] + ct * w[1], 0.0])
        waypoints = (_tup(aim), _tup(aim + 40.0 * w2))
    elif behaviour == "circle":
        # the circle stays >= 45 % of the half route away from start and goal: an intruder
        # circling through the start would hit the drone before its first command arrives
        radius = float(rng.uniform(3.0, max(3.0, 0.55 * 0.5 * route)))
        phase = float(rng.uniform(0.0, 2.0 * math.pi))
        intr_start = mid + radius * np.array([math.cos(phase), math.sin(phase), 0.0])
    elif behaviour == "random":
        rand_radius = float(rng.uniform(4.0, 8.0))
        intr_start = mid + np.append(rng.uniform(-2.0, 2.0, size=2), 0.0)
    return MissionSpec(
        index=index,
        seed=int(rng.integers(2**31)),
        steps=cfg.steps,
        uplink_steps=up,
        downlink_steps=down,
        jitter_p=jitter_p,
        loss_p=loss_p,
        behaviour=behaviour,
        own_start_ned_m=_tup(start),
        goal_ned_m=_tup(goal),
        intruder_start_ned_m=_tup(intr_start),
        intruder_cruise_m_s=cruise,
        waypoints_ned_m=waypoints,
        circle_center_ned_m=center,
        circle_radius_m=radius,
        random_radius_m=rand_radius,
        mission=cfg.mission,
        physics_rate_hz=cfg.physics_rate_hz,
    )


def _behaviour(spec: MissionSpec) -> IntruderBehaviour:
    kw: dict[str, Any] = {"kind": spec.behaviour, "cruise_m_s": spec.intruder_cruise_m_s}
    if spec.behaviour in ("line", "waypoints"):
        kw["waypoints_ned_m"] = spec.waypoints_ned_m
    elif spec.behaviour == "circle":
        kw |= {"center_ned_m": spec.circle_center_ned_m, "radius_m": spec.circle_radius_m}
    else:
        kw |= {"random_radius_m": spec.random_radius_m, "random_alt_band_m": 1.0}
    return IntruderBehaviour(**kw)


def _arrival_steps(n: int, delay: int, jitter_p: float, rng: np.random.Generator) -> np.ndarray:
    """Step at which the datagram of each step arrives: ``k + delay (+ 1 with jitter_p)``."""
    return np.arange(n) + delay + (rng.random(n) < jitter_p).astype(int)


def _newest_available(arrive: np.ndarray, lost: np.ndarray, n_gcs: int) -> np.ndarray:
    """For each GCS step k, the newest measured step that has arrived by k (-1: none).

    ``arrive[m]`` is when the measurement of step m arrives, ``lost[m]`` whether it is dropped.
    """
    newest = np.full(n_gcs, -1, dtype=int)
    ok = np.flatnonzero(~lost)
    arr = arrive[ok]
    inside = arr < n_gcs
    np.maximum.at(newest, arr[inside], ok[inside])
    return np.maximum.accumulate(newest)


def _route_miss_m(start: np.ndarray, goal: np.ndarray, pts: np.ndarray) -> float:
    """Smallest distance of the points (n, 3) to the segment start-goal, m."""
    seg = goal - start
    t = np.clip((pts - start) @ seg / float(seg @ seg), 0.0, 1.0)
    return float(np.linalg.norm(pts - (start + t[:, None] * seg), axis=1).min())


def _own_state(body: BodyState, nx: int) -> np.ndarray:
    """The own measurement the live runner builds from telemetry (``gcs.live.runner``).

    Position and velocity (LOCAL_POSITION_NED); for the 12-state model also the
    attitude (ATTITUDE) with the body rates set to zero, as the runner does.
    """
    x = np.zeros(nx)
    x[POS], x[VEL] = body.pos_ned_m, body.vel_ned_m_s
    if nx >= 12:
        x[ATT] = body.euler_rad
    return x


@dataclass
class _AutopilotPlant:
    """The simulator's autopilot in GUIDED on its 6-DOF plant; keeps the true position
    every ``sample_ticks`` physics ticks for the separation."""

    pilot: Autopilot
    nx: int
    ticks: int
    sample_ticks: int
    fine_pos_ned_m: list[tuple[float, float, float]]

    def measure(self) -> np.ndarray:
        """What the live runner measures of it (:func:`_own_state`)."""
        return _own_state(self.pilot.body, self.nx)

    def command(self, out: StepOutput) -> None:
        """The setpoint arrives: SET_POSITION_TARGET_LOCAL_NED, applied on receipt."""
        sp = out.setpoint
        self.pilot.set_position_target(
            PositionTarget(
                pos_ned_m=sp.pos_ned_m, vel_ned_m_s=sp.vel_ned_m_s, acc_ned_m_s2=sp.acc_ned_m_s2
            )
        )

    def fly_step(self) -> None:
        """``ticks`` physics ticks."""
        for t in range(1, self.ticks + 1):
            self.pilot.step()
            if t % self.sample_ticks == 0:
                bf = self.pilot.body_floats
                self.fine_pos_ned_m.append((bf.pn, bf.pe, bf.pd))


def run_mission(spec: MissionSpec, *, keep_trajectories: bool = True) -> MissionOutcome:
    """Fly one campaign mission offline (no sockets, no clocks) and measure it.

    The loop (:func:`gcs.experiments.closed_loop.fly_offline`) per GCS step ``k``
    (time ``k dt``): take the newest own and intruder measurements that have arrived
    (:func:`_newest_available`), call :meth:`MissionCore.step`, send its setpoint;
    then the simulator's :class:`vehicle_sim.autopilot.Autopilot` (GUIDED) receives
    the newest-sent setpoint that has arrived and flies ``dt / tick`` physics ticks of
    the 6-DOF plant (:mod:`vehicle_sim.physics`). The minimum separation is taken every
    5 ms (the coarser of the physics tick and the intruder's substep, see
    :func:`_sampling`), not only at the control steps.
    """
    rng = np.random.default_rng(spec.seed)
    tau_u_max = spec.uplink_steps + (1 if spec.jitter_p > 0 else 0)
    tau_d_max = spec.downlink_steps + (1 if spec.jitter_p > 0 else 0)
    # offline there is no control deadline: a wall-clock limit would make the outcome
    # depend on the machine's load; the solve-time distribution shows what it would cut
    mcfg = offline_mission_config(
        replace(
            spec.mission,
            uplink_steps=tau_u_max,
            downlink_steps=tau_d_max,
            goal_ned_m=spec.goal_ned_m,
        )
    )
    core = MissionCore(mcfg)
    n = spec.steps
    airframe = Airframe(physics_rate_hz=spec.physics_rate_hz)
    ticks, sample_ticks, intr_every = _sampling(mcfg.dt_s, airframe.dt_s)
    # the draws in this order: intruder path, downlink arrivals and losses, uplink arrivals
    intr, intr_fine = _intruder_truth(spec, mcfg, rng, n + tau_u_max + mcfg.horizon_steps + 2)
    intr_fine = intr_fine[::intr_every]
    own_newest, intr_newest, up_arrive = _link_draws(spec, rng)
    # the controlled drone: the simulator's autopilot in GUIDED, hovering at the start
    pilot = Autopilot(
        AutopilotConfig(role="controlled", start_in_air=True),
        airframe,
        np.asarray(spec.own_start_ned_m, dtype=float),
        rng,
    )
    pilot.set_mode(FlightMode.GUIDED)
    plant = _AutopilotPlant(
        pilot=pilot,
        nx=core.nx,
        ticks=ticks,
        sample_ticks=sample_ticks,
        fine_pos_ned_m=[pilot.body_floats[:3]],
    )
    link = LinkSchedule(
        own_newest=own_newest,
        intruder_newest={2: intr_newest},
        uplink_arrive=up_arrive,
        uplink_bound_steps=tau_u_max,
    )
    measured = None
    noise_m = flown_noise_m(mcfg)
    if noise_m > 0:
        # Algorithm 2 measures positions through noise of the bound it assumes, drawn from
        # a stream of its own: the paths and the link are the same draws as without it
        noise_rng = np.random.default_rng([spec.seed, NOISE_STREAM])
        measured = with_position_noise({2: intr}, noise_m, noise_rng)
    run = fly_offline(
        core, plant, link, {2: intr}, steps=n, stop_at_goal=True, intruder_measured=measured
    )
    fine = np.array(plant.fine_pos_ned_m)
    sep = np.linalg.norm(fine - intr_fine[: fine.shape[0]], axis=1)
    own_pos = run.measured[:, POS]
    intr_pos = intr[: run.steps_run + 1, :3]
    return _outcome(
        spec,
        run.tally,
        float(sep.min()),
        run.reached_step is not None,
        run.steps_run,
        own_pos,
        intr_pos,
        keep_trajectories,
    )


def _intruder_truth(
    spec: MissionSpec, mcfg: MissionConfig, rng: np.random.Generator, steps: int
) -> tuple[np.ndarray, np.ndarray]:
    """The intruder's true state at the control steps from the mission's step 0 (steps, 6)
    and its position at every 5 ms substep (the guidance on the kinematic double
    integrator, :func:`vehicle_sim.intruder.fly_kinematic`); it has been flying
    :data:`INTRUDER_HEAD_START_S` at step 0."""
    dt = mcfg.dt_s
    head = round(INTRUDER_HEAD_START_S / dt)
    start_i = np.asarray(spec.intruder_start_ned_m, dtype=float)
    guidance = IntruderGuidance(_behaviour(spec), start_i, rng)
    steps_i = head + steps
    _, ipos, ivel, _ = fly_kinematic(guidance, start_i, steps_i * dt, dt / _INTRUDER_SUBSTEPS)
    grid = np.arange(steps_i + 1) * _INTRUDER_SUBSTEPS
    intr = np.hstack([ipos[grid], ivel[grid]])[head:]
    return intr, ipos[head * _INTRUDER_SUBSTEPS :]


def _link_draws(
    spec: MissionSpec, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The newest own and intruder measurement available at each step (downlink delays,
    jitter, independent losses) and the uplink arrival step of each step's command."""
    n = spec.steps
    arrive = _arrival_steps(n, spec.downlink_steps, spec.jitter_p, rng)
    own_newest = _newest_available(arrive, rng.random(n) < spec.loss_p, n)
    intr_newest = _newest_available(arrive, rng.random(n) < spec.loss_p, n)
    up_arrive = _arrival_steps(n, spec.uplink_steps, spec.jitter_p, rng)
    return own_newest, intr_newest, up_arrive


def _outcome(
    spec: MissionSpec,
    tally: StepTally,
    min_sep: float,
    reached: bool,
    steps_run: int,
    own_pos: np.ndarray,
    intr_pos: np.ndarray,
    keep_trajectories: bool,
) -> MissionOutcome:
    miss = _route_miss_m(np.asarray(spec.own_start_ned_m), np.asarray(spec.goal_ned_m), intr_pos)
    return MissionOutcome(
        spec=spec,
        collision=bool(min_sep < COLLISION_DISTANCE_M),
        min_separation_m=min_sep,
        contained=tally.contained[2],
        checked=tally.checked[2],
        stops=tally.not_ok,
        statuses=dict(Counter(s.name for s in tally.statuses)),
        solve_ms=tuple(tally.solve_ms),
        goal_reached=reached,
        encounter=miss <= ENCOUNTER_DISTANCE_M,
        route_miss_m=miss,
        steps_run=steps_run,
        estimator_resets=tally.estimator_resets,
        solver_fallbacks=tally.solver_fallbacks,
        own_pos_ned_m=own_pos if keep_trajectories else None,
        intruder_pos_ned_m=intr_pos if keep_trajectories else None,
    )


def _sampling(dt_s: float, tick_s: float) -> tuple[int, int, int]:
    """(physics ticks per control step, ticks per separation sample, intruder substeps per
    separation sample): the separation grid is the coarser of the tick and the intruder's
    substep, and both must divide the control step."""
    ticks = round(dt_s / tick_s)
    sub_s = dt_s / _INTRUDER_SUBSTEPS
    if not math.isclose(ticks * tick_s, dt_s, rel_tol=1e-9) or (
        ticks % _INTRUDER_SUBSTEPS and _INTRUDER_SUBSTEPS % ticks
    ):
        raise ValueError(
            f"physics tick {tick_s:g} s must divide the control step {dt_s:g} s and be a "
            f"multiple or divisor of the intruder substep {sub_s:g} s"
        )
    if ticks >= _INTRUDER_SUBSTEPS:
        return ticks, ticks // _INTRUDER_SUBSTEPS, 1
    return ticks, 1, _INTRUDER_SUBSTEPS // ticks


def run_batch(indices: Sequence[int], config: CampaignConfig) -> list[MissionOutcome]:
    """Draw and run the missions ``indices`` of a campaign (one Dask task)."""
    return [
        run_mission(draw_mission(i, config), keep_trajectories=config.keep_trajectories)
        for i in indices
    ]


# --------------------------------------------------------------------------- summary
def _quantiles(x: np.ndarray) -> dict[str, float | None]:
    if x.size == 0:
        return {"min": None, "p50": None, "p90": None, "p99": None, "max": None}
    q = np.percentile(x, [0, 50, 90, 99, 100])
    return {k: float(v) for k, v in zip(("min", "p50", "p90", "p99", "max"), q, strict=True)}


def summarise(
    outcomes: Sequence[MissionOutcome], *, elapsed_s: float, workers: int
) -> dict[str, Any]:
    """The campaign's figures: collisions, containment, stops, distributions, throughput."""
    n = len(outcomes)
    sep = np.array([o.min_separation_m for o in outcomes])
    solve = np.concatenate([np.asarray(o.solve_ms) for o in outcomes]) if n else np.zeros(0)
    checked = sum(o.checked for o in outcomes)
    contained = sum(o.contained for o in outcomes)
    statuses: dict[str, int] = {}
    for o in outcomes:
        for s, v in o.statuses.items():
            statuses[s] = statuses.get(s, 0) + v
    worst = min(outcomes, key=lambda o: o.min_separation_m) if n else None
    by_behaviour = {b: sum(1 for o in outcomes if o.spec.behaviour == b) for b in BEHAVIOURS}
    return {
        "missions": n,
        "workers": workers,
        "elapsed_s": elapsed_s,
        "missions_per_minute": 60.0 * n / elapsed_s if elapsed_s > 0 else None,
        "collisions": sum(o.collision for o in outcomes),
        "below_safety_radius": int(np.count_nonzero(sep < thesis.SAFETY_RADIUS_M)),
        "containment_rate": contained / checked if checked else 1.0,
        "sets_checked": checked,
        "missions_fully_contained": sum(o.contained == o.checked for o in outcomes),
        "infeasible_stops": sum(o.stops for o in outcomes),
        "estimator_resets": sum(o.estimator_resets for o in outcomes),
        "solver_fallbacks": sum(o.solver_fallbacks for o in outcomes),
        "missions_with_stops": sum(o.stops > 0 for o in outcomes),
        "mpc_statuses": statuses,
        "encounters": sum(o.encounter for o in outcomes),
        "goal_reached": sum(o.goal_reached for o in outcomes),
        "control_steps": int(solve.size),
        "min_separation_m": _quantiles(sep),
        "solve_ms": _quantiles(solve),
        "over_time_limit_steps": int(np.count_nonzero(solve > 1e3 * LIVE_TIME_LIMIT_S)),
        "collision_distance_m": COLLISION_DISTANCE_M,
        "safety_radius_m": thesis.SAFETY_RADIUS_M,
        "behaviours": by_behaviour,
        "worst_mission": None if worst is None else worst.spec.as_json(),
        "worst_min_separation_m": None if worst is None else worst.min_separation_m,
    }


# --------------------------------------------------------------------------- Dask
def run_campaign(
    config: CampaignConfig,
    *,
    workers: int = 2,
    scheduler: str | None = None,
    batch_size: int = 5,
    progress: Callable[[int, int, float], None] | None = None,
) -> tuple[list[MissionOutcome], dict[str, Any]]:
    """Run a campaign on Dask distributed; return the outcomes (by index) and the summary.

    Parameters
    ----------
    config : CampaignConfig
    workers : int
        Local worker processes (one thread each) of a ``LocalCluster``, when no scheduler.
    scheduler : str, optional
        Address of a running scheduler (``tcp://HOST:8786``): use its workers instead.
    batch_size : int
        Missions per Dask task (amortises the per-task overhead).
    progress : callable(done, total, elapsed_s), optional
        Called after every finished task.
    """
    from dask.distributed import Client, LocalCluster, as_completed

    if workers < 1 or batch_size < 1:
        raise ValueError("workers and batch_size must be >= 1")
    cluster = None
    if scheduler is None:
        cluster = LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            dashboard_address=":0",  # a free port on 127.0.0.1, never a fixed one
            host="127.0.0.1",
        )
        client = Client(cluster)
    else:
        client = Client(scheduler)
    try:
        n_workers = len(client.scheduler_info().get("workers", {})) or workers
        indices = list(range(config.missions))
        batches = [indices[i : i + batch_size] for i in range(0, len(indices), batch_size)]
        t0 = time.perf_counter()
        futures = [client.submit(run_batch, b, config, pure=False) for b in batches]
        outcomes: list[MissionOutcome] = []
        for fut in as_completed(futures):
            outcomes += fut.result()
            if progress is not None:
                progress(len(outcomes), config.missions, time.perf_counter() - t0)
        elapsed = time.perf_counter() - t0
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    outcomes.sort(key=lambda o: o.spec.index)
    summary = summarise(outcomes, elapsed_s=elapsed, workers=n_workers)
    summary["seed"] = config.seed
    summary["steps_per_mission"] = config.steps
    summary["plant"] = f"vehicle_sim 6-DOF + autopilot at {config.physics_rate_hz:g} Hz"
    summary["horizon_steps"] = config.mission.horizon_steps
    summary["mpc_model"] = config.mission.model
    summary["terminal"] = config.mission.terminal
    summary["solver"] = config.mission.solver
    summary["intruder_model"] = config.mission.intruder_model
    summary["estimator"] = config.mission.estimator
    summary["measurement_noise_m"] = flown_noise_m(config.mission)
    summary["intruder_cruise_m_s"] = list(config.intruder_cruise_m_s)
    return outcomes, summary


# --------------------------------------------------------------------------- report
def write_report(
    outcomes: Sequence[MissionOutcome], summary: dict[str, Any], out_dir: Path
) -> dict[str, Path]:
    """Write ``campaign.json``, ``campaign.md`` and the plots into ``out_dir``.

    Returns the written paths by name (``json``, ``markdown``, ``histograms``, ``worst``).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {
        "json": out_dir / "campaign.json",
        "markdown": out_dir / "campaign.md",
        "histograms": out_dir / "campaign_histograms.png",
        "worst": out_dir / "campaign_worst.png",
    }
    sep = np.array([o.min_separation_m for o in outcomes])
    solve = np.concatenate([np.asarray(o.solve_ms) for o in outcomes])
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    axes[0].hist(sep, bins=40, color="tab:blue")
    axes[0].axvline(COLLISION_DISTANCE_M, color="tab:red", label="collision distance")
    axes[0].axvline(thesis.SAFETY_RADIUS_M, color="tab:orange", ls="--", label="safety radius")
    axes[0].set(xlabel="minimum separation per mission (m)", ylabel="missions")
    axes[0].legend()
    axes[1].hist(solve, bins=60, color="tab:green", log=True)
    axes[1].set(xlabel="MPC solve time per step (ms)", ylabel="control steps (log)")
    fig.suptitle(f"Monte Carlo campaign: {len(outcomes)} missions")
    fig.tight_layout()
    fig.savefig(paths["histograms"], dpi=110)
    plt.close(fig)
    worst = min(outcomes, key=lambda o: o.min_separation_m)
    fig, ax = plt.subplots(figsize=(6, 6))
    if worst.own_pos_ned_m is not None and worst.intruder_pos_ned_m is not None:
        own, intr = worst.own_pos_ned_m, worst.intruder_pos_ned_m
        ax.plot(own[:, 1], own[:, 0], "-", color="tab:blue", label="controlled")
        ax.plot(intr[:, 1], intr[:, 0], "-", color="tab:red", label="intruder")
        i = int(np.argmin(np.linalg.norm(own - intr, axis=1)))
        ax.plot([own[i, 1], intr[i, 1]], [own[i, 0], intr[i, 0]], "k:", label="closest")
        g = worst.spec.goal_ned_m
        ax.plot(g[1], g[0], "*", color="tab:blue", ms=12, label="goal")
        ax.set_aspect("equal")
    s = worst.spec
    ax.set(
        xlabel="east (m)",
        ylabel="north (m)",
        title=f"worst case #{s.index}: {worst.min_separation_m:.2f} m, {s.behaviour}, "
        f"tau_u={s.uplink_steps} tau_d={s.downlink_steps}",
    )
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    fig.savefig(paths["worst"], dpi=110)
    plt.close(fig)
    missions = [
        {
            "index": o.spec.index,
            "behaviour": o.spec.behaviour,
            "uplink_steps": o.spec.uplink_steps,
            "downlink_steps": o.spec.downlink_steps,
            "jitter_p": o.spec.jitter_p,
            "loss_p": o.spec.loss_p,
            "collision": o.collision,
            "min_separation_m": o.min_separation_m,
            "containment_rate": o.containment_rate,
            "stops": o.stops,
            "encounter": o.encounter,
            "goal_reached": o.goal_reached,
            "steps": o.steps_run,
        }
        for o in outcomes
    ]
    paths["json"].write_text(json.dumps({"summary": summary, "missions": missions}, indent=1))
    paths["markdown"].write_text(_markdown(summary, paths))
    return paths


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return "-" if v is None else str(v)


def _markdown(summary: dict[str, Any], paths: dict[str, Path]) -> str:
    s = summary
    rows = [
        ("missions", s["missions"]),
        ("workers", s["workers"]),
        ("elapsed (s)", s["elapsed_s"]),
        ("throughput (missions/min)", s["missions_per_minute"]),
        ("collisions", s["collisions"]),
        ("containment rate", s["containment_rate"]),
        ("predicted sets checked", s["sets_checked"]),
        ("infeasible stops (steps)", s["infeasible_stops"]),
        ("missions with a stop", s["missions_with_stops"]),
        ("encounters (intruder within 3 m of the route)", s["encounters"]),
        ("goal reached", s["goal_reached"]),
        ("estimator", s.get("estimator", "delayed_state")),
        ("MPC terminal set", s.get("terminal", "none")),
        ("QP solver", s.get("solver", "clarabel")),
        ("steps DAQP left to Clarabel", s.get("solver_fallbacks", 0)),
        ("intruder position noise (m, uniform in a ball)", s.get("measurement_noise_m", 0.0)),
    ]
    lines = [
        "# Monte Carlo safety campaign",
        "",
        "Offline closed-loop avoidance missions (thesis Algorithm 5,",
        "`gcs.core.mission.MissionCore`) flown by the simulator's autopilot on its 6-DOF plant",
        "(in-process, no sockets), over random delays (1-4 steps each way), jitter, downlink",
        "loss, intruder behaviours and speeds (up to faster than the drone) and encounter",
        "geometries; see `gcs/experiments/campaign.py`.",
        "",
        "| figure | value |",
        "|---|---|",
        *(f"| {k} | {_fmt(v)} |" for k, v in rows),
        "",
        "| distribution | min | p50 | p90 | p99 | max |",
        "|---|---|---|---|---|---|",
    ]
    for name, key in (("min separation (m)", "min_separation_m"), ("solve time (ms)", "solve_ms")):
        q = s[key]
        lines.append(
            f"| {name} | "
            + " | ".join(_fmt(q[c]) for c in ("min", "p50", "p90", "p99", "max"))
            + " |"
        )
    lines += [
        "",
        f"MPC statuses: {s['mpc_statuses']}; behaviours: {s['behaviours']}.",
        "",
        f"![histograms]({paths['histograms'].name})",
        "",
        f"![worst case]({paths['worst'].name})",
        "",
    ]
    return "\n".join(lines)


__all__ = [
    "BEHAVIOURS",
    "CampaignConfig",
    "MissionOutcome",
    "MissionSpec",
    "draw_mission",
    "run_batch",
    "run_campaign",
    "run_mission",
    "summarise",
    "write_report",
]
