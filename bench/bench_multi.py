"""Ten intruders at once: MPC step, prediction + half-spaces, full mission step.

A closed loop of :class:`gcs.core.mission.MissionCore` (12-state quadrotor model,
N = 20, ``n_intruders`` = 10, delays of one step each way) flies the thesis
route (:mod:`gcs.thesis`) past ten intruders that come in from
:data:`APPROACH_M` off the route and hold :data:`HOLD_OFFSET_M` beside it, at
evenly spaced points and on alternating sides, so the controlled drone weaves
between them and several half-space rows are active at once. Each step is
timed three ways:

* ``mission_step``: the whole :meth:`MissionCore.step` (own-state delay
  compensation, ten predictions, ten half-space sets, one MPC solve, setpoint);
* ``prediction_halfspaces``: the ten intruders' delayed-state predictions
  (display sets and the exact support function, Alg. 1 / Eq. 2.6) and their
  tangent half-spaces for the same step, computed again on their own, on the
  batched path :meth:`MissionCore.step` uses (all K x N rows in one pass,
  :meth:`gcs.core.mission.MissionCore.delayed_state_sets`);
* ``prediction_halfspaces_per_intruder``: the same with one
  :meth:`~gcs.core.mission.MissionCore.intruder_sets` + :func:`gcs.core.safety.halfspaces`
  call per intruder (the path before batching, for comparison);
* ``mpc_solve``: the recorded QP instances (x0, reference, ten half-space sets)
  solved again in sequence by a fresh persistent :class:`gcs.core.mpc.AvoidanceMPC`.

The loop is flown once per QP solver (``clarabel``, then ``daqp``: issue 19), each timed
the same way; ``p99_vs_clarabel`` is a row's p99 over the Clarabel row's of the same
measurement, same run. Wall-clock per step (the machine is shared: p99 includes preemption
by other processes); ``cpu_p99_ms`` is the same step's thread CPU time.

Run: ``python -m bench.bench_multi``.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from bench.cli import table_main
from gcs import thesis
from gcs.core.compensation import CommandHistory, SentCommand
from gcs.core.mission import IntruderMeasurement, MissionConfig, MissionCore, OwnMeasurement
from gcs.core.models import POS
from gcs.core.mpc import AvoidanceMPC, MPCStatus, SolverName
from gcs.core.safety import HalfSpaces, halfspaces
from gcs.experiments.scenarios import fly_intruder

N_INTRUDERS = 10
"""Intruders of the benchmark (the issue's K)."""

HORIZON_STEPS = 20
"""MPC horizon N of the benchmark, steps."""

HOLD_OFFSET_M = 2.5
"""How far beside the route each intruder holds, m."""

APPROACH_M = 10.0
"""How far off the route each intruder starts, m."""

TARGETS_MS = {
    "clarabel": {
        "mpc_solve": 3.0,
        "prediction_halfspaces": 1.0,
        "prediction_halfspaces_per_intruder": 1.0,
        "mission_step": 5.0,
    },
    "daqp": {
        "mpc_solve": 1.5,
        "prediction_halfspaces": 1.0,
        "prediction_halfspaces_per_intruder": 1.0,
        "mission_step": 3.0,
    },
}
"""p99 targets of the ten-intruder benchmark per solver, ms (issue 19 for DAQP's)."""

SOLVERS = ("clarabel", "daqp")
"""The QP solvers the loop is flown with, in order."""


def _route_point(fraction: float, side_m: float) -> np.ndarray:
    start = np.array(thesis.CONTROLLED_START_NED_M)
    along = np.array(thesis.GOAL_NED_M) - start
    perp = np.array([-along[1], along[0], 0.0]) / float(np.linalg.norm(along[:2]))
    return start + fraction * along + side_m * perp


def intruder_flights(steps: int, dt_s: float, seed: int = 0) -> list[np.ndarray]:
    """The ten intruders' sampled states, (steps + 1, 6) each, from mission step 0."""
    from vehicle_sim.intruder import IntruderBehaviour

    rng = np.random.default_rng(seed)
    out = []
    for i in range(N_INTRUDERS):
        side = 1.0 if i % 2 == 0 else -1.0
        frac = (i + 1) / (N_INTRUDERS + 1)
        hold = _route_point(frac, side * HOLD_OFFSET_M)
        start = _route_point(frac, side * APPROACH_M)
        hold_ned = (float(hold[0]), float(hold[1]), float(hold[2]))
        beh = IntruderBehaviour(waypoints_ned_m=(hold_ned,), cruise_m_s=1.5)
        flight = fly_intruder(
            steps=steps,
            dt_s=dt_s,
            behaviour=beh,
            start_pos_ned_m=(float(start[0]), float(start[1]), float(start[2])),
            rng=rng,
        )
        out.append(flight.state)
    return out


def _predict_and_cut(
    core: MissionCore,
    meas: list[IntruderMeasurement],
    effect: int,
    p_bar: np.ndarray,
    x0: np.ndarray,
) -> list[HalfSpaces]:
    """What MissionCore.step does before the solve: all K x N rows in one pass (batched)."""
    target_steps = effect + 1 + np.arange(core.config.horizon_steps)
    return core._batched_halfspaces(meas, target_steps, p_bar, x0)[1]


def _predict_and_cut_each(
    core: MissionCore, meas: list[IntruderMeasurement], effect: int, p_bar: np.ndarray
) -> list[HalfSpaces]:
    """The per-intruder path (``MissionCore.batched = False``): sets, then half-spaces."""
    cfg = core.config
    target_steps = effect + 1 + np.arange(cfg.horizon_steps)
    out = []
    for m in meas:
        centers, shapes, support = core.intruder_sets(m, target_steps)
        out.append(halfspaces(p_bar, centers, shapes, support, cfg.safety_radius_m, cfg.method))
    return out


def run_multi_loop(max_steps: int = 400, solver: SolverName = "clarabel") -> dict[str, Any]:
    """The closed loop on ``solver``; returns per-step wall/CPU times (s) of the four
    measurements."""
    cfg = MissionConfig(horizon_steps=HORIZON_STEPS, n_intruders=N_INTRUDERS, solver=solver)
    core = MissionCore(cfg)
    n_h, tau = cfg.horizon_steps, 1
    flights = intruder_flights(max_steps + n_h + tau + 2, cfg.dt_s)
    x = np.zeros((max_steps + 1, core.nx))
    x[0, POS] = thesis.CONTROLLED_START_NED_M
    history = CommandHistory()
    sent: dict[int, np.ndarray] = {}
    step_wall, step_cpu, pred_wall, pred_cpu = [], [], [], []
    each_wall: list[float] = []
    each_cpu: list[float] = []
    instances: list[tuple[np.ndarray, list[HalfSpaces]]] = []
    statuses: list[MPCStatus] = []
    min_sep = np.inf
    k = 0
    for k in range(max_steps):
        ms = max(k - tau, 0)
        own = OwnMeasurement(state=x[ms], step=ms)
        meas = [
            IntruderMeasurement(sysid=2 + i, state=f[ms], step=ms) for i, f in enumerate(flights)
        ]
        # the p_bar MissionCore.step will use (the previous plan shifted), for the side timing
        prev = core._prev_plan_pos
        p_bar = (
            np.repeat(x[ms, None, POS], n_h, axis=0)
            if prev is None
            else np.vstack([prev[2:], prev[-1:]])[:n_h]
        )
        t0, c0 = time.perf_counter(), time.thread_time()
        _predict_and_cut(core, meas, k + tau, p_bar, x[ms])
        pred_cpu.append(time.thread_time() - c0)
        pred_wall.append(time.perf_counter() - t0)
        t0, c0 = time.perf_counter(), time.thread_time()
        _predict_and_cut_each(core, meas, k + tau, p_bar)
        each_cpu.append(time.thread_time() - c0)
        each_wall.append(time.perf_counter() - t0)
        t0, c0 = time.perf_counter(), time.thread_time()
        out = core.step(k, own, meas, history, tau)
        step_cpu.append(time.thread_time() - c0)
        step_wall.append(time.perf_counter() - t0)
        instances.append((out.own_predicted, list(out.halfspaces)))
        statuses.append(out.result.status)
        history = history.append(SentCommand(send_step=k, u=out.u)).prune(ms, tau)
        sent[k] = out.u
        u_now = sent.get(k - tau, np.zeros(core.mpc.nu))
        x[k + 1] = core.a @ x[k] + core.b @ u_now
        seps = [float(np.linalg.norm(x[k + 1, POS] - f[k + 1, :3])) for f in flights]
        min_sep = min(min_sep, *seps)
        if np.linalg.norm(x[k + 1, POS] - np.asarray(cfg.goal_ned_m)) <= cfg.goal_tolerance_m:
            break
    # the same QP instances again, on a fresh persistent solver: the solve alone
    mpc = AvoidanceMPC(cfg.mpc_config())
    x_ref = mpc.state_reference(np.asarray(cfg.goal_ned_m))
    solve_wall, solve_cpu = [], []
    for x0, hs in instances:
        t0, c0 = time.perf_counter(), time.thread_time()
        mpc.solve(x0, x_ref, hs)
        solve_cpu.append(time.thread_time() - c0)
        solve_wall.append(time.perf_counter() - t0)
    not_ok = sum(1 for s in statuses if not s.ok)
    return {
        "steps": k + 1,
        "goal_reached": k + 1 < max_steps,
        "min_separation_m": min_sep,
        "not_solved": not_ok,
        "times": {
            "mpc_solve": (solve_wall, solve_cpu),
            "prediction_halfspaces": (pred_wall, pred_cpu),
            "prediction_halfspaces_per_intruder": (each_wall, each_cpu),
            "mission_step": (step_wall, step_cpu),
        },
    }


def rows_multi(max_steps: int = 400) -> list[dict[str, Any]]:
    """One row per solver and measurement: p50/p99/max wall ms, CPU p50/p99 ms, the p99
    against Clarabel's, target and verdict."""
    rows = []
    clarabel_p99: dict[str, float] = {}
    for solver in SOLVERS:
        rows += _rows_of(solver, run_multi_loop(max_steps, solver), clarabel_p99)
    return rows


def _rows_of(
    solver: SolverName, run: dict[str, Any], clarabel_p99: dict[str, float]
) -> list[dict[str, Any]]:
    rows = []
    for name, (wall, cpu) in run["times"].items():
        w, c = 1e3 * np.asarray(wall), 1e3 * np.asarray(cpu)
        p99 = float(np.percentile(w, 99))
        clarabel_p99.setdefault(name, p99)
        target = TARGETS_MS[solver][name]
        rows.append(
            {
                "solver": solver,
                "measure": name,
                "intruders": N_INTRUDERS,
                "N": HORIZON_STEPS,
                "steps": run["steps"],
                "p50_ms": float(np.median(w)),
                "p99_ms": p99,
                "max_ms": float(w.max()),
                "cpu_p50_ms": float(np.median(c)),
                "cpu_p99_ms": float(np.percentile(c, 99)),
                "p99_vs_clarabel": p99 / clarabel_p99[name],
                "target_p99_ms": target,
                "pass": "PASS" if p99 <= target else "FAIL",
                "goal_reached": run["goal_reached"],
                "not_solved": run["not_solved"],
                "min_separation_m": run["min_separation_m"],
            }
        )
    return rows


main = table_main(rows_multi, f"{N_INTRUDERS} intruders, quadrotor12, N = {HORIZON_STEPS}")
"""Print the table."""


if __name__ == "__main__":
    raise SystemExit(main())
