r"""Offline closed loops of thesis §3.3 (Algorithm 5) with delays as step queues.

No sockets: the controlled drone is simulated by its own linear model (the
MPC's, so a plan is followed exactly), the intruder by the continuous-time
bounded-acceleration flight of :func:`gcs.scenarios.fly_intruder`, the downlink
delay by handing the GCS the states of step ``k - tau_d`` and the uplink delay
by applying the command sent at step ``k - tau_u`` at step ``k``.

The controlled drone starts hovering at its start position; before its first
command arrives it keeps hovering (zero input deviation), as the thesis'
assumption 3 ("UAVc starts moving after receiving the first command").

Several intruders (issue 9, :func:`run_multi`): one measurement, predictor
and half-space row per intruder per horizon step in the same MPC
(``MissionConfig(n_intruders=K)``). The built-in geometry,
:func:`multi_intruder_specs`, is the thesis route (Table 3.1, scaled) with

1. sysid 2, the thesis intruder: flies ahead along the route and holds
   :data:`gcs.thesis.INTRUDER_HOLD_OFFSET_M` beside its midpoint;
2. sysid 3, a crosser: starts :data:`MULTI_CROSS_OFFSET_M` to one side of the
   route's point at :data:`MULTI_CROSS_FRACTION` and flies straight across
   it to as far on the other side at :data:`MULTI_CROSS_SPEED_M_S`, timed to
   meet the controlled drone there;
3. sysid 4, a holder: comes in from :data:`MULTI_HOLD_APPROACH_M` off the
   other side and holds :data:`MULTI_HOLD_OFFSET_M` beside the route's point
   at :data:`MULTI_HOLD_FRACTION`.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np

from gcs import thesis
from gcs.compensation import CommandHistory, SentCommand
from gcs.mission import IntruderMeasurement, MissionConfig, MissionCore, OwnMeasurement
from gcs.models import POS
from gcs.mpc import LIVE_TIME_LIMIT_S
from gcs.scenarios import IntruderFlight, fly_intruder

COLLISION_DISTANCE_M = 0.45
"""Centre-to-centre distance below which two of our airframes touch, m
(two 0.225 m arms, :class:`gcs.models.QuadrotorParams`)."""

TRACKING_BEHAVIOUR_WAYPOINTS: tuple[tuple[float, float, float], ...] = (
    (-20.0, 8.0, -thesis.ALTITUDE_M),
    (-35.0, -5.0, -thesis.ALTITUDE_M),
    (-35.0, -25.0, -thesis.ALTITUDE_M),
)
"""Tracking scenario: the intruder's path after its start (our choice, an open S)."""

TRACKING_CRUISE_M_S = 2.0
"""Tracking scenario: the intruder's cruise speed, m/s (below the controlled drone's cap)."""

TRACKING_START_GAP_M = 3.0
"""Tracking scenario: how far behind the intruder's start the controlled drone starts, m."""

MULTI_CROSS_FRACTION = 0.25
"""Multi scenario: where along the route (0 start, 1 goal) the crosser crosses it."""

MULTI_CROSS_OFFSET_M = 21.0
"""Multi scenario: the crosser's start (and end) distance from the route, m."""

MULTI_CROSS_SPEED_M_S = 1.5
"""Multi scenario: the crosser's cruise speed, m/s (it reaches the route about
``offset / speed - head start`` = 6 s into the mission, as the controlled drone
gets there; they pass about 1.5 m apart with the 1-step delays)."""

MULTI_HOLD_FRACTION = 0.75
"""Multi scenario: where along the route the holder waits."""

MULTI_HOLD_OFFSET_M = 1.0
"""Multi scenario: how far beside the route the holder waits, m."""

MULTI_HOLD_APPROACH_M = 20.0
"""Multi scenario: how far off the route (on the crosser's end side) the holder starts, m."""

MULTI_INTRUDER_SPEED_M_S = 2.0
"""Multi scenario: the holder's cruise speed, m/s."""

MAX_BUILTIN_INTRUDERS = 3
"""Intruders :func:`multi_intruder_specs` can place."""

ACTIVE_MARGIN_M = 1e-3
"""A half-space counts as active (the intruder constrained the plan) when some planned
position is within this distance of it, m; the solver leaves active rows within about
1e-6 m (:attr:`gcs.mpc.MPCConfig.tol_feas`)."""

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
class IntruderSpec:
    """One intruder of an offline run: who it is, where it starts and what it flies.

    Attributes
    ----------
    sysid : int
        Its key in the mission (measurements, predicted sets).
    start_pos_ned_m : tuple of 3 floats
        Where it is when it starts flying (``intruder_head_start_s`` before step 0), NED m.
    behaviour : vehicle_sim.intruder.IntruderBehaviour
        Its path.
    """

    sysid: int
    start_pos_ned_m: tuple[float, float, float]
    behaviour: Any


def _route_point(fraction: float, side_m: float) -> tuple[float, float, float]:
    """The point ``fraction`` along the thesis route, ``side_m`` to its left (NED m)."""
    start = np.array(thesis.CONTROLLED_START_NED_M)
    goal = np.array(thesis.GOAL_NED_M)
    along = goal - start
    length = float(np.linalg.norm(along[:2]))
    # unit vector perpendicular to the route in the horizontal plane (left of travel)
    perp = np.array([-along[1], along[0], 0.0]) / length
    p = start + fraction * along + side_m * perp
    return (float(p[0]), float(p[1]), float(p[2]))


def multi_intruder_specs(n: int) -> tuple[IntruderSpec, ...]:
    """The first ``n`` (1..3) intruders of the multi scenario (module notes)."""
    from vehicle_sim.intruder import IntruderBehaviour

    if not 1 <= n <= MAX_BUILTIN_INTRUDERS:
        raise ValueError(f"the built-in geometry has 1..{MAX_BUILTIN_INTRUDERS} intruders, got {n}")
    specs = [
        IntruderSpec(
            sysid=2, start_pos_ned_m=thesis.INTRUDER_START_NED_M, behaviour=IntruderBehaviour()
        ),
        IntruderSpec(
            sysid=3,
            start_pos_ned_m=_route_point(MULTI_CROSS_FRACTION, MULTI_CROSS_OFFSET_M),
            behaviour=IntruderBehaviour(
                waypoints_ned_m=(_route_point(MULTI_CROSS_FRACTION, -MULTI_CROSS_OFFSET_M),),
                cruise_m_s=MULTI_CROSS_SPEED_M_S,
            ),
        ),
        IntruderSpec(
            sysid=4,
            start_pos_ned_m=_route_point(MULTI_HOLD_FRACTION, -MULTI_HOLD_APPROACH_M),
            behaviour=IntruderBehaviour(
                waypoints_ned_m=(_route_point(MULTI_HOLD_FRACTION, -MULTI_HOLD_OFFSET_M),),
                cruise_m_s=MULTI_INTRUDER_SPEED_M_S,
            ),
        ),
    ]
    return tuple(specs[:n])


@dataclass(frozen=True, kw_only=True)
class LoopConfig:
    """One offline closed-loop run."""

    kind: Literal["avoidance", "tracking"] = "avoidance"
    uplink_steps: int = 1
    downlink_steps: int = 1
    model: Literal["quadrotor12", "double_integrator3"] = "quadrotor12"
    estimator: Literal["delayed_state", "delayed_output", "initial_condition"] = "delayed_state"
    seed: int = 0
    max_steps: int = 700
    """Avoidance: give up after this many steps (70 s at 0.1 s)."""
    tracking_steps: int = 250
    """Tracking: length of the run, steps."""
    snapshot_every: int = 10
    """Keep a snapshot of sets and half-spaces every this many steps (plots)."""
    intruder_head_start_s: float = thesis.INTRUDER_HEAD_START_S
    """How long the intruder has been flying when the mission starts, s."""
    intruder: Any = None
    """The intruder's path (a :class:`vehicle_sim.intruder.IntruderBehaviour`);
    default: the thesis path (avoidance) or :data:`TRACKING_BEHAVIOUR_WAYPOINTS`."""
    intruders: tuple[IntruderSpec, ...] | None = None
    """Several intruders (avoidance only; overrides ``intruder``), e.g.
    :func:`multi_intruder_specs`; the MPC is sized for ``len(intruders)``."""

    def __post_init__(self) -> None:
        if self.uplink_steps < 0 or self.downlink_steps < 0:
            raise ValueError("LoopConfig: delays must be >= 0 steps")
        if self.intruders is not None:
            if not self.intruders:
                raise ValueError("LoopConfig.intruders must not be empty")
            if self.kind != "avoidance":
                raise ValueError("LoopConfig.intruders: several intruders need kind='avoidance'")
            sysids = [i.sysid for i in self.intruders]
            if len(set(sysids)) != len(sysids):
                raise ValueError(f"LoopConfig.intruders: duplicate sysids {sysids}")


@dataclass(frozen=True, kw_only=True)
class LoopResult:
    """Metrics and trajectories of one run (:mod:`gcs.report` draws it)."""

    config: LoopConfig
    metrics: dict[str, Any]
    own_pos_ned_m: np.ndarray
    intruder_pos_ned_m: np.ndarray
    goal_ned_m: np.ndarray
    snapshots: tuple[dict[str, Any], ...] = field(default_factory=tuple)
    intruders_pos_ned_m: dict[int, np.ndarray] = field(default_factory=dict)
    """Every intruder's true path by sysid, (steps + 1, 3) each (``intruder_pos_ned_m``
    is the first's)."""


def _initial_state(nx: int, pos: np.ndarray) -> np.ndarray:
    x = np.zeros(nx)
    x[POS] = pos
    return x


def run_loop(config: LoopConfig) -> LoopResult:
    """Run one avoidance or tracking mission offline and measure it.

    Returns
    -------
    LoopResult
        ``metrics`` holds the keys the CLI prints (see :func:`run_cli`); with
        several intruders also ``n_intruders`` and ``intruders`` (per sysid:
        ``min_separation_m``, ``containment_rate``, ``collision`` and
        ``constrained_steps``, the steps at which that intruder's half-space was
        active in the plan, :data:`ACTIVE_MARGIN_M`).
    """
    from gcs.sets import Ellipsoid

    cfg = config
    u_steps, d_steps = cfg.uplink_steps, cfg.downlink_steps
    specs = _intruder_specs(cfg)
    mission_cfg = offline_mission_config(
        MissionConfig(
            kind=cfg.kind,
            model=cfg.model,
            estimator=cfg.estimator,
            uplink_steps=u_steps,
            downlink_steps=d_steps,
            n_intruders=len(specs),
        )
    )
    core = MissionCore(mission_cfg)
    n_h = mission_cfg.horizon_steps
    rng = np.random.default_rng(cfg.seed)
    total = cfg.max_steps if cfg.kind == "avoidance" else cfg.tracking_steps
    if cfg.kind == "avoidance" or cfg.intruder is not None:
        own_start = np.array(thesis.CONTROLLED_START_NED_M)
    else:
        intr_start = np.array(thesis.INTRUDER_START_NED_M)
        first_leg = np.array(TRACKING_BEHAVIOUR_WAYPOINTS[0]) - intr_start
        own_start = intr_start - TRACKING_START_GAP_M * first_leg / np.linalg.norm(first_leg)
    head = round(cfg.intruder_head_start_s / mission_cfg.dt_s)
    flights: dict[int, IntruderFlight] = {}
    for spec in specs:
        flown = fly_intruder(
            steps=head + total + u_steps + n_h + 2,
            dt_s=mission_cfg.dt_s,
            behaviour=spec.behaviour,
            start_pos_ned_m=spec.start_pos_ned_m,
            rng=rng,
        )
        # the mission's step 0 is the intruder's step ``head``: it has been flying that long
        flights[spec.sysid] = IntruderFlight(
            t_s=flown.t_s[head:] - flown.t_s[head], state=flown.state[head:]
        )
    nx, nu = core.nx, core.mpc.nu
    x_own = np.zeros((total + 1, nx))
    x_own[0] = _initial_state(nx, own_start)
    sent: dict[int, np.ndarray] = {}
    history = CommandHistory()
    solve_ms: list[float] = []
    statuses: list[str] = []
    contained = {s.sysid: 0 for s in specs}
    checked = {s.sysid: 0 for s in specs}
    constrained = {s.sysid: 0 for s in specs}
    snapshots: list[dict[str, Any]] = []
    reached_step: int | None = None
    effort = 0.0
    k = 0
    for k in range(total):
        ms = max(k - d_steps, 0)
        own = OwnMeasurement(state=x_own[ms], step=ms)
        meas = [
            IntruderMeasurement(
                sysid=sid, state=f.state[ms], step=ms, history_pos_ned_m=f.state[: ms + 1, :3]
            )
            for sid, f in flights.items()
        ]
        out = core.step(k, own, meas, history, u_steps)
        history = history.append(SentCommand(send_step=k, u=out.u)).prune(ms, u_steps)
        sent[k] = out.u
        solve_ms.append(1e3 * out.result.solve_time_s)
        statuses.append(out.result.status.name)
        for ps in out.predicted_sets:
            truth = flights[ps.sysid].state[ps.target_step, :3]
            checked[ps.sysid] += 1
            inside = Ellipsoid(center=ps.center_ned_m, shape=ps.shape_m2).contains(truth)
            contained[ps.sysid] += bool(inside)
        if out.result.status.ok:
            # half-space row j bounds the plan's position j + 1 (plan index 0 is x0)
            plan_pos = out.result.plan_states[1:, POS]
            for spec, hs in zip(specs, out.halfspaces, strict=True):
                constrained[spec.sysid] += bool(hs.margins(plan_pos).min() <= ACTIVE_MARGIN_M)
        if k % cfg.snapshot_every == 0:
            snapshots.append(_snapshot(k, out, n_h))
        u_now = sent.get(k - u_steps, np.zeros(nu))
        effort += float(u_now @ u_now) * mission_cfg.dt_s
        x_own[k + 1] = core.a @ x_own[k] + core.b @ u_now
        if cfg.kind == "avoidance" and reached_step is None:
            dist = float(np.linalg.norm(x_own[k + 1, POS] - core._goal))
            if dist <= mission_cfg.goal_tolerance_m:
                reached_step = k + 1
                break
    steps_run = k + 1
    own_pos = x_own[: steps_run + 1, POS]
    intr_paths = {sid: f.state[: steps_run + 1, :3] for sid, f in flights.items()}
    seps = {sid: np.linalg.norm(own_pos - p, axis=1) for sid, p in intr_paths.items()}
    first = specs[0].sysid
    sep = seps[first]
    min_sep = float(min(float(v.min()) for v in seps.values()))
    path = float(np.linalg.norm(np.diff(own_pos, axis=0), axis=1).sum())
    solve = np.array(solve_ms)
    not_ok = sum(1 for s in statuses if s not in ("SOLVED", "ALMOST_SOLVED"))
    n_checked = sum(checked.values())
    metrics: dict[str, Any] = {
        "kind": cfg.kind,
        "uplink_steps": u_steps,
        "downlink_steps": d_steps,
        "model": cfg.model,
        "estimator": cfg.estimator,
        "collision": bool(min_sep < COLLISION_DISTANCE_M),
        "min_separation_m": min_sep,
        "safety_radius_m": mission_cfg.safety_radius_m,
        "path_length_m": path,
        "steps": steps_run,
        "infeasible_steps": not_ok,
        "solve_ms_median": float(np.median(solve)),
        "solve_ms_p99": float(np.percentile(solve, 99)),
        "over_time_limit_steps": int(np.count_nonzero(solve > 1e3 * LIVE_TIME_LIMIT_S)),
        "containment_rate": sum(contained.values()) / n_checked if n_checked else 1.0,
        "control_effort": effort,
    }
    if cfg.kind == "avoidance":
        metrics["goal_reached"] = reached_step is not None
        metrics["time_to_goal_s"] = (
            reached_step * mission_cfg.dt_s if reached_step is not None else None
        )
    else:
        speeds = np.linalg.norm(np.diff(own_pos, axis=0), axis=1) / mission_cfg.dt_s
        metrics["mean_speed_m_s"] = float(speeds.mean())
        metrics["mean_gap_m"] = float(sep.mean())
        metrics["stops"] = sum(1 for s in statuses if s == "STOP")
    if cfg.intruders is not None:
        metrics["n_intruders"] = len(specs)
        metrics["intruders"] = [
            {
                "sysid": sid,
                "min_separation_m": float(seps[sid].min()),
                "collision": bool(float(seps[sid].min()) < COLLISION_DISTANCE_M),
                "containment_rate": contained[sid] / checked[sid] if checked[sid] else 1.0,
                "constrained_steps": constrained[sid],
            }
            for sid in flights
        ]
    return LoopResult(
        config=cfg,
        metrics=metrics,
        own_pos_ned_m=own_pos,
        intruder_pos_ned_m=intr_paths[first],
        goal_ned_m=core._goal.copy(),
        snapshots=tuple(snapshots),
        intruders_pos_ned_m=intr_paths,
    )


def _intruder_specs(cfg: LoopConfig) -> tuple[IntruderSpec, ...]:
    """The intruders of a run: ``cfg.intruders``, or the single one of the thesis runs."""
    from vehicle_sim.intruder import IntruderBehaviour

    if cfg.intruders is not None:
        return cfg.intruders
    if cfg.intruder is not None:
        behaviour = cfg.intruder
    elif cfg.kind == "avoidance":
        behaviour = IntruderBehaviour()
    else:
        behaviour = IntruderBehaviour(
            waypoints_ned_m=TRACKING_BEHAVIOUR_WAYPOINTS, cruise_m_s=TRACKING_CRUISE_M_S
        )
    return (
        IntruderSpec(sysid=2, start_pos_ned_m=thesis.INTRUDER_START_NED_M, behaviour=behaviour),
    )


def _snapshot(k: int, out: Any, n_h: int) -> dict[str, Any]:
    """What the plots keep of one step: sets (first/last and the whole horizon per
    intruder), half-spaces and the plan."""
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
        "plan": np.array(out.result.plan_states[:, POS]),
    }


def run_multi(
    n_intruders: int = 3, uplink_steps: int = 1, downlink_steps: int = 1, **kw: Any
) -> LoopResult:
    """Avoidance with ``n_intruders`` (1..3) intruders of :func:`multi_intruder_specs`."""
    return run_loop(
        LoopConfig(
            kind="avoidance",
            uplink_steps=uplink_steps,
            downlink_steps=downlink_steps,
            intruders=multi_intruder_specs(n_intruders),
            **kw,
        )
    )


def run_avoidance(uplink_steps: int, downlink_steps: int, **kw: Any) -> LoopResult:
    """Thesis §3.3.1 with the Table 3.1 geometry (:mod:`gcs.thesis`)."""
    return run_loop(
        LoopConfig(kind="avoidance", uplink_steps=uplink_steps, downlink_steps=downlink_steps, **kw)
    )


def run_tracking(uplink_steps: int, downlink_steps: int, **kw: Any) -> LoopResult:
    """Thesis §3.3.2: follow the intruder's measured past positions, stay behind its set."""
    return run_loop(
        LoopConfig(kind="tracking", uplink_steps=uplink_steps, downlink_steps=downlink_steps, **kw)
    )


THESIS_AVOIDANCE_DELAYS = (1, 2, 3, 4)
THESIS_TRACKING_DELAYS = ((1, 1), (2, 2), (3, 1))


def run_thesis(seed: int = 0) -> tuple[list[LoopResult], list[LoopResult]]:
    """All thesis experiments: avoidance for delays 1-4 (both ways), tracking for three pairs."""
    avoid = [run_avoidance(d, d, seed=seed) for d in THESIS_AVOIDANCE_DELAYS]
    track = [run_tracking(u, d, seed=seed) for u, d in THESIS_TRACKING_DELAYS]
    return avoid, track


def run_cli(args: argparse.Namespace) -> int:
    """``delaygcs scenario avoidance|tracking|multi|thesis``."""
    from gcs import console, report

    if args.scenario == "multi" or (
        args.scenario == "avoidance" and getattr(args, "intruders", 1) > 1
    ):
        return _run_multi_cli(args)
    if args.scenario in ("avoidance", "tracking"):
        run = run_avoidance if args.scenario == "avoidance" else run_tracking
        result = run(args.uplink_steps, args.downlink_steps, seed=args.seed, model=args.model)
        out_dir: Path | None = args.out
        png = report.write_loop(result, out_dir) if out_dir is not None else None
        if args.json:
            metrics = dict(result.metrics)
            if png is not None:
                metrics["figure"] = str(png)
            console.emit_json(_finite(metrics))
        else:
            console.emit_table([result.metrics], title=f"{args.scenario} scenario")
            if png is not None:
                console.emit(f"figure written to {png}")
        return 0
    avoid, track = run_thesis(seed=args.seed)
    md = report.write_thesis(avoid, track, args.out)
    rows = [summary_row(r) for r in avoid + track]
    if args.json:
        console.emit_json({"rows": [_finite(r) for r in rows], "report": str(md)})
    else:
        console.emit_table(rows, title="Thesis experiments (offline, Algorithm 5)")
        console.emit(f"report written to {md}")
    return 0


def _run_multi_cli(args: argparse.Namespace) -> int:
    """``scenario multi`` / ``scenario avoidance --intruders K``: metrics, plot, set figure."""
    from gcs import console, report

    result = run_multi(
        args.intruders, args.uplink_steps, args.downlink_steps, seed=args.seed, model=args.model
    )
    out_dir: Path | None = args.out
    files: dict[str, str] = {}
    if out_dir is not None:
        files["figure"] = str(report.write_loop(result, out_dir))
        files["sets_figure"] = str(report.write_multi_prediction(result, out_dir))
    metrics = dict(result.metrics)
    if args.json:
        metrics["intruders"] = [_finite(r) for r in metrics["intruders"]]
        console.emit_json(_finite(metrics | files))
        return 0
    per_intruder = metrics.pop("intruders")
    console.emit_table([metrics], title=f"avoidance with {args.intruders} intruders")
    console.emit_table(per_intruder, title="per intruder")
    for name, path in files.items():
        console.emit(f"{name.replace('_', ' ')} written to {path}")
    return 0


def summary_row(result: LoopResult) -> dict[str, Any]:
    """One line of the thesis table for a run."""
    m = result.metrics
    row = {
        "kind": m["kind"],
        "tau_u": m["uplink_steps"],
        "tau_d": m["downlink_steps"],
        "collision": m["collision"],
        "min_sep_m": m["min_separation_m"],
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


def _finite(d: dict[str, Any]) -> dict[str, Any]:
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in d.items()}
