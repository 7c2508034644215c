r"""Offline closed loops of thesis §3.3 (Algorithm 5) with delays as step queues.

No sockets: the loop is :func:`gcs.experiments.closed_loop.fly_offline`; the
controlled drone is simulated by its own linear model (:class:`ModelPlant`, the
MPC's, so a plan is followed exactly), the intruder by the continuous-time
bounded-acceleration flight of :func:`gcs.experiments.scenarios.fly_intruder`, the downlink
delay by handing the GCS the states of step ``k - tau_d`` and the uplink delay
by applying the command sent at step ``k - tau_u`` at step ``k``
(:meth:`gcs.experiments.closed_loop.LinkSchedule.fixed`).

The controlled drone starts hovering at its start position; before its first
command arrives it keeps hovering (zero input deviation), as the thesis'
assumption 3 ("UAVc starts moving after receiving the first command").

Several intruders (:func:`run_multi`): one measurement, predictor
and half-space row per intruder per horizon step in the same MPC
(``MissionConfig(n_intruders=K)``), in the built-in geometry of
:func:`vehicle_sim.scenarios.multi_intruder_specs`.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np

from gcs import thesis
from gcs.core.mission import (
    MissionConfig,
    MissionCore,
    MissionKind,
    StepOutput,
)
from gcs.core.models import POS
from gcs.core.mpc import MPCStatus
from gcs.experiments.closed_loop import (
    NOISE_STREAM,
    LinkSchedule,
    flown_noise_m,
    fly_offline,
    with_position_noise,
)
from gcs.experiments.scenarios import IntruderFlight, fly_intruder
from gcs.experiments.tally import StepTally
from gcs.live.outcome import violation_of
from vehicle_sim.intruder import IntruderBehaviour
from vehicle_sim.scenarios import (
    TRACKING_BEHAVIOUR_WAYPOINTS,
    TRACKING_CRUISE_M_S,
    TRACKING_START_GAP_M,
    IntruderSpec,
    multi_intruder_specs,
)

COLLISION_DISTANCE_M = thesis.COLLISION_DISTANCE_M
"""Centre-to-centre distance below which two of our airframes touch, m
(:data:`gcs.thesis.COLLISION_DISTANCE_M`)."""

WALL_CLOCK_METRICS: tuple[str, ...] = ("solve_ms_median", "solve_ms_p99", "over_time_limit_steps")
"""Metrics of :func:`run_loop` that are measured on the machine's clock, not results of the
run: every other metric is the same run after run on the same machine and lock."""


def offline_mission_config(config: MissionConfig) -> MissionConfig:
    """``config`` with no wall-clock limit on the MPC's solves.

    Offline no solve is cut by the clock (a step that a live runner would cut is
    counted in ``over_time_limit_steps`` instead), so a loaded machine cannot change
    an offline result.
    """
    return replace(config, mpc=replace(config.mpc_config(), time_limit_s=None))


@dataclass(frozen=True, kw_only=True)
class LoopConfig:
    """One offline closed-loop run: the mission (kind, model, estimator, delays as its
    planning bounds, which offline are also the delays flown) and what the loop adds."""

    mission: MissionConfig = field(default_factory=MissionConfig)
    """The mission; its ``n_intruders`` is set from the intruders flown, its wall-clock
    limit removed (:func:`offline_mission_config`)."""
    seed: int = 0
    max_steps: int = 700
    """Avoidance: give up after this many steps (70 s at 0.1 s)."""
    tracking_steps: int = 250
    """Tracking: length of the run, steps."""
    snapshot_every: int = 10
    """Keep a snapshot of sets and half-spaces every this many steps (plots)."""
    intruder_head_start_s: float = thesis.INTRUDER_HEAD_START_S
    """How long the intruder has been flying when the mission starts, s."""
    intruder: IntruderBehaviour | None = None
    """The intruder's path (a :class:`vehicle_sim.intruder.IntruderBehaviour`);
    default: the thesis path (avoidance) or :data:`TRACKING_BEHAVIOUR_WAYPOINTS`."""
    intruders: tuple[IntruderSpec, ...] | None = None
    """Several intruders (avoidance only; overrides ``intruder``), e.g.
    :func:`multi_intruder_specs`; the MPC is sized for ``len(intruders)``."""
    measurement_noise_m: float | None = None
    """Radius of the noise ball the intruders' positions are measured through, m
    (:func:`gcs.experiments.closed_loop.with_position_noise`); default the mission's
    ``position_noise_m`` with the delayed-output estimator (the bound it assumes is the
    noise flown) and 0 with the others (they assume exact states)."""

    @property
    def noise_m(self) -> float:
        """The measurement noise flown, m (see ``measurement_noise_m``)."""
        if self.measurement_noise_m is not None:
            return self.measurement_noise_m
        return flown_noise_m(self.mission)

    def __post_init__(self) -> None:
        if self.measurement_noise_m is not None and not (
            0.0 <= self.measurement_noise_m < float("inf")
        ):
            raise ValueError("LoopConfig.measurement_noise_m must be finite and >= 0")
        if self.intruders is not None:
            if not self.intruders:
                raise ValueError("LoopConfig.intruders must not be empty")
            if self.mission.kind != "avoidance":
                raise ValueError("LoopConfig.intruders: several intruders need kind='avoidance'")
            sysids = [i.sysid for i in self.intruders]
            if len(set(sysids)) != len(sysids):
                raise ValueError(f"LoopConfig.intruders: duplicate sysids {sysids}")


@dataclass(frozen=True, kw_only=True)
class LoopResult:
    """Metrics and trajectories of one run (:mod:`gcs.experiments.report` draws it)."""

    config: LoopConfig
    metrics: dict[str, Any]
    own_pos_ned_m: np.ndarray
    intruder_pos_ned_m: np.ndarray
    goal_ned_m: np.ndarray
    snapshots: tuple[dict[str, Any], ...] = field(default_factory=tuple)
    intruders_pos_ned_m: dict[int, np.ndarray] = field(default_factory=dict)
    """Every intruder's true path by sysid, (steps + 1, 3) each (``intruder_pos_ned_m``
    is the first's)."""


@dataclass
class ModelPlant:
    """The controlled drone as the MPC's own linear model ``x+ = A x + B u`` (a plan is
    followed exactly); it hovers (zero input deviation) until its first command
    arrives, thesis assumption 3. Sums the control effort ``sum u^T u dt``."""

    a: np.ndarray
    b: np.ndarray
    x: np.ndarray
    u_now: np.ndarray
    dt_s: float
    effort: float = 0.0

    @classmethod
    def hovering(cls, core: MissionCore, pos_ned_m: np.ndarray) -> ModelPlant:
        """At rest at ``pos_ned_m``."""
        x = np.zeros(core.nx)
        x[POS] = pos_ned_m
        return cls(a=core.a, b=core.b, x=x, u_now=np.zeros(core.mpc.nu), dt_s=core.config.dt_s)

    def measure(self) -> np.ndarray:
        """The state, measured exactly."""
        return self.x

    def command(self, out: StepOutput) -> None:
        """Fly the input deviation ``out.u`` from now on."""
        self.u_now = out.u

    def fly_step(self) -> None:
        """One step of the model."""
        self.effort += float(self.u_now @ self.u_now) * self.dt_s
        self.x = self.a @ self.x + self.b @ self.u_now


def run_loop(config: LoopConfig) -> LoopResult:
    """Run one avoidance or tracking mission offline and measure it.

    Returns
    -------
    LoopResult
        ``metrics`` holds the keys ``delaygcs scenario`` prints (:mod:`gcs.cli.scenario`); with
        several intruders also ``n_intruders`` and ``intruders`` (per sysid:
        ``min_separation_m``, ``containment_rate``, ``collision`` and
        ``constrained_steps``, the steps at which that intruder's half-space was
        active in the plan, :data:`gcs.experiments.tally.ACTIVE_MARGIN_M`).
    """
    cfg = config
    specs = _intruder_specs(cfg)
    mission_cfg = offline_mission_config(replace(cfg.mission, n_intruders=len(specs)))
    u_steps, d_steps = mission_cfg.uplink_steps, mission_cfg.downlink_steps
    core = MissionCore(mission_cfg)
    n_h = mission_cfg.horizon_steps
    total = cfg.max_steps if cfg.mission.kind == "avoidance" else cfg.tracking_steps
    flights = _fly_intruders(cfg, specs, mission_cfg, total + u_steps + n_h + 2)
    plant = ModelPlant.hovering(core, _own_start(cfg))
    snapshots: list[dict[str, Any]] = []

    def snapshot(k: int, out: StepOutput) -> None:
        if k % cfg.snapshot_every == 0:
            snapshots.append(_snapshot(k, out, n_h))

    truth = {sid: f.state for sid, f in flights.items()}
    # the noise from its own stream: the intruders fly the same paths with and without it
    noise_rng = np.random.default_rng([cfg.seed, NOISE_STREAM])
    run = fly_offline(
        core,
        plant,
        LinkSchedule.fixed(total, u_steps, d_steps, tuple(flights)),
        truth,
        steps=total,
        stop_at_goal=cfg.mission.kind == "avoidance",
        on_step=snapshot,
        intruder_measured=with_position_noise(truth, cfg.noise_m, noise_rng)
        if cfg.noise_m > 0
        else None,
    )
    own_pos = run.measured[:, POS]
    intr_paths = {sid: f.state[: run.steps_run + 1, :3] for sid, f in flights.items()}
    metrics = _metrics(cfg, mission_cfg, run.tally, own_pos, intr_paths, run.reached_step)
    metrics["control_effort"] = plant.effort
    return LoopResult(
        config=cfg,
        metrics=metrics,
        own_pos_ned_m=own_pos,
        intruder_pos_ned_m=intr_paths[specs[0].sysid],
        goal_ned_m=np.asarray(mission_cfg.goal_ned_m, dtype=float),
        snapshots=tuple(snapshots),
        intruders_pos_ned_m=intr_paths,
    )


def _own_start(cfg: LoopConfig) -> np.ndarray:
    """Where the controlled drone starts (tracking: behind the intruder's first leg)."""
    if cfg.mission.kind == "avoidance" or cfg.intruder is not None:
        return np.array(thesis.CONTROLLED_START_NED_M)
    intr_start = np.array(thesis.INTRUDER_START_NED_M)
    first_leg = np.array(TRACKING_BEHAVIOUR_WAYPOINTS[0]) - intr_start
    return intr_start - TRACKING_START_GAP_M * first_leg / np.linalg.norm(first_leg)


def _fly_intruders(
    cfg: LoopConfig, specs: tuple[IntruderSpec, ...], mission_cfg: MissionConfig, steps: int
) -> dict[int, IntruderFlight]:
    """Every intruder's continuous-time flight, from the mission's step 0 on ``steps`` steps
    (it has been flying ``intruder_head_start_s`` by then)."""
    rng = np.random.default_rng(cfg.seed)
    head = round(cfg.intruder_head_start_s / mission_cfg.dt_s)
    flights: dict[int, IntruderFlight] = {}
    for spec in specs:
        flown = fly_intruder(
            steps=head + steps,
            dt_s=mission_cfg.dt_s,
            behaviour=spec.behaviour,
            start_pos_ned_m=spec.start_pos_ned_m,
            rng=rng,
        )
        # the mission's step 0 is the intruder's step ``head``: it has been flying that long
        flights[spec.sysid] = IntruderFlight(
            t_s=flown.t_s[head:] - flown.t_s[head], state=flown.state[head:]
        )
    return flights


def _metrics(
    cfg: LoopConfig,
    mission_cfg: MissionConfig,
    tally: StepTally,
    own_pos: np.ndarray,
    intr_paths: dict[int, np.ndarray],
    reached_step: int | None,
) -> dict[str, Any]:
    """The run's metrics (:func:`run_loop`), but the control effort."""
    seps = {sid: np.linalg.norm(own_pos - p, axis=1) for sid, p in intr_paths.items()}
    min_sep = float(min(float(v.min()) for v in seps.values()))
    metrics: dict[str, Any] = {
        "kind": mission_cfg.kind,
        "uplink_steps": mission_cfg.uplink_steps,
        "downlink_steps": mission_cfg.downlink_steps,
        "model": mission_cfg.model,
        "estimator": mission_cfg.estimator,
        "measurement_noise_m": cfg.noise_m,
        "terminal": mission_cfg.terminal,
        "solver": mission_cfg.solver,
        "solver_fallbacks": tally.solver_fallbacks,
        "steps_by_solver": dict(tally.steps_by_solver),
        "intruder_model": mission_cfg.intruder_model,
        "estimator_resets": tally.estimator_resets,
        "collision": bool(min_sep < COLLISION_DISTANCE_M),
        "min_separation_m": min_sep,
        "safety_radius_m": mission_cfg.safety_radius_m,
        "violation": violation_of(min_sep, mission_cfg.safety_radius_m),
        "path_length_m": float(np.linalg.norm(np.diff(own_pos, axis=0), axis=1).sum()),
        "steps": own_pos.shape[0] - 1,
        "infeasible_steps": tally.not_ok,
        **tally.solve_figures(),
        "containment_rate": tally.containment_rate(),
    }
    if cfg.mission.kind == "avoidance":
        metrics["goal_reached"] = reached_step is not None
        metrics["time_to_goal_s"] = (
            reached_step * mission_cfg.dt_s if reached_step is not None else None
        )
    else:
        speeds = np.linalg.norm(np.diff(own_pos, axis=0), axis=1) / mission_cfg.dt_s
        metrics["mean_speed_m_s"] = float(speeds.mean())
        metrics["mean_gap_m"] = float(seps[tally.sysids[0]].mean())
        metrics["stops"] = sum(1 for s in tally.statuses if s is MPCStatus.STOP)
    if cfg.intruders is not None:
        metrics["n_intruders"] = len(intr_paths)
        metrics["intruders"] = [
            {
                "sysid": sid,
                "min_separation_m": float(seps[sid].min()),
                "collision": bool(float(seps[sid].min()) < COLLISION_DISTANCE_M),
                "containment_rate": tally.containment_rate(sid),
                "constrained_steps": tally.constrained[sid],
            }
            for sid in intr_paths
        ]
    return metrics


def _intruder_specs(cfg: LoopConfig) -> tuple[IntruderSpec, ...]:
    """The intruders of a run: ``cfg.intruders``, or the single one of the thesis runs."""

    if cfg.intruders is not None:
        return cfg.intruders
    if cfg.intruder is not None:
        behaviour = cfg.intruder
    elif cfg.mission.kind == "avoidance":
        behaviour = IntruderBehaviour()
    else:
        behaviour = IntruderBehaviour(
            waypoints_ned_m=TRACKING_BEHAVIOUR_WAYPOINTS, cruise_m_s=TRACKING_CRUISE_M_S
        )
    return (
        IntruderSpec(sysid=2, start_pos_ned_m=thesis.INTRUDER_START_NED_M, behaviour=behaviour),
    )


def _snapshot(k: int, out: StepOutput, n_h: int) -> dict[str, Any]:
    """What the plots keep of one step: sets (first/last and the whole horizon per
    intruder), half-spaces (row 0 per intruder, every row of the first) and the plan."""
    sets = out.predicted_sets
    by_sysid: dict[int, list[tuple[np.ndarray, np.ndarray]]] = {}
    for p in sets:
        by_sysid.setdefault(p.sysid, []).append((p.center_ned_m, p.shape_m2))
    return {
        "step": k,
        "sets": [(p.center_ned_m, p.shape_m2) for p in sets[:1]]
        + [(p.center_ned_m, p.shape_m2) for p in sets[-1:]],
        "horizon_sets": by_sysid,
        "halfspace": (out.halfspaces[0].normals[0], out.halfspaces[0].offsets[0])
        if out.halfspaces
        else None,
        "halfspaces": [(h.normals[0], h.offsets[0]) for h in out.halfspaces],
        "halfspace_rows": (out.halfspaces[0].normals, out.halfspaces[0].offsets)
        if out.halfspaces
        else None,
        "plan": np.array(out.result.plan_states[:, POS]),
    }


def _run_thesis_kind(
    kind: MissionKind, uplink_steps: int, downlink_steps: int, **kw: Any
) -> LoopResult:
    """The thesis mission of ``kind`` with these delays (both the planning bounds and the
    delays flown offline); ``kw``: :class:`MissionConfig` fields (``model``, ``estimator``,
    ``position_noise_m`` -- with ``delayed_output`` also the noise flown --, ``terminal``,
    ``intruder_model``, ...) and the other :class:`LoopConfig` fields."""
    mission_keys = {f.name for f in fields(MissionConfig)}
    mission = MissionConfig(
        kind=kind,
        uplink_steps=uplink_steps,
        downlink_steps=downlink_steps,
        **{k: v for k, v in kw.items() if k in mission_keys},
    )
    loop_kw = {k: v for k, v in kw.items() if k not in mission_keys}
    return run_loop(LoopConfig(mission=mission, **loop_kw))


def run_multi(
    n_intruders: int = 3, uplink_steps: int = 1, downlink_steps: int = 1, **kw: Any
) -> LoopResult:
    """Avoidance with ``n_intruders`` (1..3) intruders of :func:`multi_intruder_specs`;
    ``kw`` as :func:`run_avoidance`."""
    intruders = multi_intruder_specs(n_intruders)
    return _run_thesis_kind("avoidance", uplink_steps, downlink_steps, intruders=intruders, **kw)


def run_avoidance(uplink_steps: int, downlink_steps: int, **kw: Any) -> LoopResult:
    """Thesis §3.3.1 with the Table 3.1 geometry (:mod:`gcs.thesis`); ``kw``: ``model``,
    ``estimator``, ``position_noise_m``, ``terminal`` and the other :class:`LoopConfig`
    fields."""
    return _run_thesis_kind("avoidance", uplink_steps, downlink_steps, **kw)


def run_tracking(uplink_steps: int, downlink_steps: int, **kw: Any) -> LoopResult:
    """Thesis §3.3.2: follow the intruder's measured past positions, stay behind its set;
    ``kw`` as :func:`run_avoidance`."""
    return _run_thesis_kind("tracking", uplink_steps, downlink_steps, **kw)


THESIS_AVOIDANCE_DELAYS = (1, 2, 3, 4)
THESIS_TRACKING_DELAYS = ((1, 1), (2, 2), (3, 1))


def run_thesis(seed: int = 0, **kw: Any) -> tuple[list[LoopResult], list[LoopResult]]:
    """All thesis experiments: avoidance for delays 1-4 (both ways), tracking for the pairs of
    :data:`THESIS_TRACKING_DELAYS` and (1, 1) again with the other MPC model (the thesis'
    second (1, 1) run, Fig. 3.9, "a different control system"); ``kw``: ``model``,
    ``estimator``, ``position_noise_m``, ``terminal`` and the other fields of
    :func:`run_avoidance`."""
    avoid = [run_avoidance(d, d, seed=seed, **kw) for d in THESIS_AVOIDANCE_DELAYS]
    track = [run_tracking(u, d, seed=seed, **kw) for u, d in THESIS_TRACKING_DELAYS]
    # the thesis flies (1, 1) twice, Fig. 3.9 with another control system: the other model
    model = kw.get("model", "quadrotor12")
    other = "double_integrator3" if model == "quadrotor12" else "quadrotor12"
    track.append(run_tracking(1, 1, seed=seed, **(kw | {"model": other})))
    return avoid, track


def summary_row(result: LoopResult) -> dict[str, Any]:
    """One line of the thesis table for a run."""
    m = result.metrics
    row = {
        "kind": m["kind"],
        "tau_u": m["uplink_steps"],
        "tau_d": m["downlink_steps"],
        "model": m["model"],
        "collision": m["collision"],
        "min_sep_m": m["min_separation_m"],
        "violation": m["violation"],
    }
    if m["kind"] == "avoidance":
        row |= {
            "goal": m["goal_reached"],
            "path_m": m["path_length_m"],
            "time_s": m["time_to_goal_s"],
        }
    else:
        row |= {
            "mean_speed_m_s": m["mean_speed_m_s"],
            "mean_gap_m": m["mean_gap_m"],
            "stops": m["stops"],
        }
    row |= {
        "infeasible": m["infeasible_steps"],
        "contain": m["containment_rate"],
        "solve_p99_ms": m["solve_ms_p99"],
    }
    return row
