"""MPC solve times: our persistent Clarabel solver and our DAQP path against cvxpy and OSQP.

A closed loop (plant = the model) of ``steps`` steps flies the controlled drone
back and forth between two points while an elongated intruder ellipsoid sweeps
across the path, so the half-space (tangent rule, :mod:`gcs.core.safety`) is active
during every encounter. The sequence of QP instances (x0, reference, half-space)
is recorded once, then the SAME sequence is solved by

* ``persistent``: :class:`gcs.core.mpc.AvoidanceMPC` (one Clarabel solver, ``update``);
* ``daqp``: the same controller with ``solver="daqp"`` (DAQP warm-started on the fully
  condensed form, :mod:`gcs.core.mpc.dense`; Clarabel for what it does not solve);
  ``daqp_shifted`` with the working set shifted by one plan step
  (``daqp_warm_start="shifted"``);
* ``cvxpy_clarabel``: cvxpy with DPP parameters (x0, reference, half-space
  normals and offsets) -> Clarabel, same tolerances;
* ``osqp_warm``: OSQP (default tolerances 1e-3) on the identical QP
  (:meth:`gcs.core.mpc.LinearMPC.qp_data`: partially condensed, without the yaw chain the
  controller solves on its own, so its first-input error is over thrust and the roll
  and pitch torques), warm-started, updating q, l, u and the half-space values of A each
  step;

and each first input is compared with a tight reference (:data:`TIGHT`). The persistent
solver and the DAQP path run three passes each, before, between and after the other
methods, pooled (1500 solves each). ``median_vs_persistent`` is a row's median over the
persistent row's, ``speedup_vs_cvxpy`` the cvxpy row's median over the row's: both from
the same run. Times
are wall-clock per step (update + solve); ``cpu_median_ms`` is the same step's thread
CPU time (the machine is shared: wall-clock p99 includes preemption by other processes,
CPU time does not). ``ms_per_iter`` is the median of wall time / iterations. A second
table splits Clarabel's cost into a fixed part and a marginal cost per interior-point
iteration (one KKT factorisation and its solves), measured by solving the same
instances with 2 and 6 iterations.

Run: ``python -m bench.bench_mpc`` or ``delaygcs bench mpc``.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import replace
from typing import Any

import numpy as np

from gcs.console import emit_table
from gcs.core.mpc import AvoidanceMPC, MPCConfig
from gcs.core.safety import HalfSpaces, halfspaces

Instance = tuple[np.ndarray, np.ndarray, HalfSpaces]

TIGHT: dict[str, Any] = {
    "tol_gap_abs": 1e-11,
    "tol_feas": 1e-11,
    "tol_gap_rel": 1e-13,
    "condense_block_steps": 1000,
    "iterative_refinement": True,
    "equilibrate_enable": True,
    "max_step_fraction": 0.99,
}
"""The reference solve: Clarabel at gap and feasibility tolerances 1e-11 (relative gap
1e-13; at 1e-12 / 1e-14 one step of the N = 30 sequence ended AlmostSolved, 8e-5 off),
with Ruiz equilibration, iterative refinement and its default step fraction, on the
fully condensed form (block >= N: inputs only, no equality rows for the KKT
regularisation to perturb). With far goals the relative gap decides when Clarabel stops (at
1e-8 the first thrust was still 4e-4 N off), and where nearly dependent rows are active
together the first input moves by 3e-4 when a row moves by 1e-9 (N = 15, the intruder at
the route): the earlier sparse reference (1e-8 / 1e-10, no refinement) was 4e-5 to 1e-4
from this one there. DAQP and this reference agree to 3e-8 on the sequences of every
horizon 1-30 (tests/gcs/core/test_mpc_daqp.py)."""

TARGETS = {
    "persistent": {"median_ms": 0.5, "p99_ms": 1.5, "speedup_vs_cvxpy": 7.0, "max_du0": 1e-3},
    "daqp": {"median_ms": 0.35, "p99_ms": 1.0, "speedup_vs_cvxpy": 15.0, "max_du0": 1e-5},
}
"""Targets per method on the 12-state model, N = 20 (issue 3: persistent Clarabel; issue 19:
the DAQP path)."""


def record_sequence(cfg: MPCConfig, steps: int) -> list[Instance]:
    """Closed loop with the persistent controller; returns the QP instances it solved."""
    ctrl = AvoidanceMPC(cfg)
    n_h, dt = cfg.horizon_steps, cfg.dt_s
    ends = (np.array([0.0, 0.0, -10.0]), np.array([20.0, 0.0, -10.0]))
    goal_i = 1
    x = np.zeros(ctrl.nx)
    x[:3] = ends[0]
    p_bar = np.tile(x[:3], (n_h, 1))
    # intruder: ellipsoid (semi-axes 2.5, 1, 1 m, long axis along east) sweeping east-west
    shape = np.diag([1.0, 6.25, 1.0])
    shapes = np.tile(shape, (n_h, 1, 1))
    out: list[Instance] = []
    for k in range(steps):
        if np.linalg.norm(x[:3] - ends[goal_i]) < 0.5:
            goal_i = 1 - goal_i
        x_ref = ctrl.state_reference(ends[goal_i])
        t = (k + np.arange(1, n_h + 1)) * dt
        centers = np.stack(
            [np.full(n_h, 10.0), 7.0 * np.sin(2 * np.pi * t / 9.0), np.full(n_h, -10.0)], axis=1
        )

        def exact(a: np.ndarray, centers: np.ndarray = centers) -> np.ndarray:
            quad = np.einsum("ni,ij,nj->n", a, shape, a)
            return np.einsum("ni,ni->n", a, centers) + np.sqrt(quad)

        hs = halfspaces(p_bar, centers, shapes, exact, 0.6)
        res = ctrl.solve(x, x_ref, [hs])
        out.append((x.copy(), x_ref.copy(), hs))
        x = ctrl.A @ x + ctrl.B @ res.u0
        p_bar = np.vstack([res.plan_states[2:, :3], res.plan_states[-1:, :3]])
    return out


Run = tuple[list[float], list[float], list[int], np.ndarray, int]
"""Wall times (s), CPU times (s), iterations, first inputs (steps, nu), steps not solved."""


def _stats(method: str, cfg: MPCConfig, run: Run, u0_ref: np.ndarray) -> dict[str, Any]:
    times_s, cpu_s, iters, u0, not_solved = run
    ms = 1e3 * np.asarray(times_s)
    its = np.maximum(np.asarray(iters, dtype=float), 1.0)
    return {
        "method": method,
        "model": cfg.model,
        "N": cfg.horizon_steps,
        "median_ms": float(np.median(ms)),
        "p99_ms": float(np.percentile(ms, 99)),
        "max_ms": float(np.max(ms)),
        "cpu_median_ms": float(np.median(1e3 * np.asarray(cpu_s))),
        "cpu_p99_ms": float(np.percentile(1e3 * np.asarray(cpu_s), 99)),
        "iterations": float(np.median(iters)),
        "iter_p99": float(np.percentile(iters, 99)),
        "ms_per_iter": float(np.median(ms / its)),
        "max_du0": float(np.nanmax(np.abs(u0 - u0_ref))),
        "not_solved": int(not_solved),
    }


def _run_controller(cfg: MPCConfig, seq: list[Instance]) -> Run:
    ctrl = AvoidanceMPC(cfg)
    times, cpu, iters, u0s, bad = [], [], [], [], 0
    for x0, x_ref, hs in seq:
        t0, c0 = time.perf_counter(), time.thread_time()
        res = ctrl.solve(x0, x_ref, [hs])
        cpu.append(time.thread_time() - c0)
        times.append(time.perf_counter() - t0)
        iters.append(res.iterations)
        u0s.append(res.u0)
        bad += int(not res.status.ok)
    assert ctrl.solver_constructions == 1
    return times, cpu, iters, np.array(u0s), bad


def clarabel_cost_model(cfg: MPCConfig, seq: list[Instance]) -> dict[str, Any]:
    """Fixed and per-iteration cost of one persistent solve (thread CPU time, ms).

    Every instance is solved with ``max_iter`` 2 and 6 (status MaxIterations);
    per iteration = (t6 - t2) / 4 is the marginal cost of one interior-point
    iteration (KKT refactorisation, its solves and the vector work);
    fixed = t2 - 2 per iteration is everything else (staging, update, Clarabel's
    start, the result and -- only because these runs stop early -- the fallback
    plan, which a solved step does not build). Medians over the sequence.
    """
    med = {}
    for n_it in (2, 6):
        ctrl = AvoidanceMPC(replace(cfg, max_iter=n_it, time_limit_s=10.0))
        cpu = []
        for x0, x_ref, hs in seq:
            c0 = time.thread_time()
            ctrl.solve(x0, x_ref, [hs])
            cpu.append(time.thread_time() - c0)
        med[n_it] = 1e3 * float(np.median(cpu))
    per_iter = (med[6] - med[2]) / 4.0
    return {
        "model": cfg.model,
        "N": cfg.horizon_steps,
        "variables": ctrl.n_var,
        "rows": ctrl.n_con,
        "per_iter_ms": per_iter,
        "fixed_incl_fallback_ms": med[2] - 2.0 * per_iter,
    }


def _run_cvxpy(cfg: MPCConfig, seq: list[Instance]) -> Run:
    import cvxpy as cp

    ctrl = AvoidanceMPC(cfg)  # only for A, B, Q, R, Q_N and the bounds
    n_h, nx, nu = cfg.horizon_steps, ctrl.nx, ctrl.nu
    x0_p = cp.Parameter(nx)
    xr_p = cp.Parameter((n_h + 1, nx))
    a_p = cp.Parameter((n_h, 3))
    b_p = cp.Parameter(n_h)
    x = cp.Variable((n_h + 1, nx))
    u = cp.Variable((n_h, nu))
    x_lo, x_hi, u_lo, u_hi = cfg.bounds()
    bounded = np.flatnonzero(x_hi > 0)
    sq = np.sqrt(np.diag(ctrl.Q))
    sr = np.sqrt(np.diag(ctrl.R))
    l_n = np.linalg.cholesky(ctrl.Q_N).T
    cost = cp.sum_squares(cp.multiply(sq[None, :], x[:n_h] - xr_p[:n_h]))
    cost += cp.sum_squares(cp.multiply(sr[None, :], u))
    cost += cp.sum_squares(l_n @ (x[n_h] - xr_p[n_h]))
    cons = [
        x[0] == x0_p,
        x[1:] == x[:-1] @ ctrl.A.T + u @ ctrl.B.T,
        u <= u_hi[None, :],
        u >= u_lo[None, :],
        x[1:, bounded] <= x_hi[bounded][None, :],
        x[1:, bounded] >= x_lo[bounded][None, :],
        cp.sum(cp.multiply(a_p, x[1:, :3]), axis=1) >= b_p,
    ]
    prob = cp.Problem(cp.Minimize(cost), cons)
    assert prob.is_dpp()
    opts = {
        "tol_gap_abs": cfg.tol_gap_abs,
        "tol_gap_rel": cfg.tol_gap_rel,
        "tol_feas": cfg.tol_feas,
        "max_iter": cfg.max_iter,
    }
    times, cpu, iters, u0s, bad = [], [], [], [], 0
    for x0, x_ref, hs in seq:
        x0_p.value, xr_p.value = x0, x_ref
        a_p.value, b_p.value = hs.normals, hs.offsets
        t0, c0 = time.perf_counter(), time.thread_time()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            prob.solve(solver=cp.CLARABEL, **opts)
        cpu.append(time.thread_time() - c0)
        times.append(time.perf_counter() - t0)
        iters.append(int(prob.solver_stats.num_iters or 0))
        ok = prob.status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE)
        bad += int(not ok)
        u0s.append(np.asarray(u.value)[0] if ok else np.zeros(nu))
    return times, cpu, iters, np.array(u0s), bad


def _run_osqp(cfg: MPCConfig, seq: list[Instance]) -> Run:
    import osqp

    ctrl = AvoidanceMPC(cfg)
    data = [ctrl.qp_data(x0, x_ref, [hs]) for x0, x_ref, hs in seq]  # staged beforehand
    first = data[0]
    n_eq, m = first.n_eq, first.b.shape[0]

    def bounds(b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        lo = np.full(m, -np.inf)
        lo[:n_eq] = b[:n_eq]
        return lo, b

    lo0, hi0 = bounds(first.b)
    solver = osqp.OSQP()
    # OSQP's default tolerances (1e-3); 1e-4 took ~200 iterations a step on this sequence
    solver.setup(first.p_upper, first.q, first.a, lo0, hi0, verbose=False, warm_starting=True)
    idx = first.halfspace_data_index
    times, cpu, iters, u0s, bad = [], [], [], [], 0
    nu = ctrl.nu
    for d in data:
        lo, hi = bounds(d.b)
        t0, c0 = time.perf_counter(), time.thread_time()
        solver.update(q=d.q, l=lo, u=hi, Ax=d.a.data[idx], Ax_idx=idx)
        res = solver.solve()
        cpu.append(time.thread_time() - c0)
        times.append(time.perf_counter() - t0)
        iters.append(int(res.info.iter))
        ok = res.info.status_val == 1  # OSQP_SOLVED
        bad += int(not ok)
        u0 = np.full(nu, np.nan)  # the free chains' inputs are not in the QP (not compared)
        if ok:
            u0[d.input_index] = np.asarray(res.x)[d.u_offset : d.u_offset + d.input_index.size]
        else:
            u0[d.input_index] = 0.0
        u0s.append(u0)
    return times, cpu, iters, np.array(u0s), bad


def _pooled(runs: list[Run]) -> Run:
    """The passes of one method as one run."""
    return (
        [t for r in runs for t in r[0]],
        [t for r in runs for t in r[1]],
        [i for r in runs for i in r[2]],
        np.concatenate([r[3] for r in runs]),
        sum(r[4] for r in runs),
    )


def rows_for(
    cfg: MPCConfig, steps: int, cost_model: list[dict[str, Any]] | None = None
) -> list[dict[str, Any]]:
    """All methods on one recorded sequence of ``cfg``'s problem.

    When ``cost_model`` is a list, :func:`clarabel_cost_model` of the sequence is
    appended to it.
    """
    seq = record_sequence(cfg, steps)
    tight = replace(cfg, max_iter=300, time_limit_s=10.0, **TIGHT)
    u0_ref = _run_controller(tight, seq)[3]
    # our passes (0.1-0.6 s each) are spread before, between and after the others (seconds
    # each) and pooled, so a burst of load on this shared machine cannot land on one alone;
    # iterations and first inputs are the same in every pass
    ours: dict[str, tuple[MPCConfig, list[Run]]] = {
        "persistent": (cfg, []),
        "daqp": (replace(cfg, solver="daqp"), []),
        "daqp_shifted": (replace(cfg, solver="daqp", daqp_warm_start="shifted"), []),
    }

    def our_passes() -> None:
        for method_cfg, runs in ours.values():
            runs.append(_run_controller(method_cfg, seq))

    our_passes()
    cvx = _run_cvxpy(cfg, seq)
    our_passes()
    osq = _run_osqp(cfg, seq)
    our_passes()
    rows = []
    for method, (method_cfg, runs) in ours.items():
        row = _stats(method, method_cfg, _pooled(runs), np.concatenate([u0_ref] * len(runs)))
        row["not_solved"] //= len(runs)
        rows.append(row)
    rows += [_stats("cvxpy_clarabel", cfg, cvx, u0_ref), _stats("osqp_warm", cfg, osq, u0_ref)]
    cvx_median = rows[3]["median_ms"]
    for row in rows:
        row["median_vs_persistent"] = row["median_ms"] / rows[0]["median_ms"]
        row["speedup_vs_cvxpy"] = cvx_median / row["median_ms"]
    if cost_model is not None:
        cost_model.append(clarabel_cost_model(cfg, seq))
    return rows


def rows_mpc(steps: int = 500) -> list[dict[str, Any]]:
    """Benchmark rows: 12-state N = 10, 20, 30 and the double integrator N = 20.

    Each row: ``method``, ``model``, ``N``, ``median_ms``, ``p99_ms``, ``max_ms``
    (wall clock), ``cpu_median_ms``, ``cpu_p99_ms`` (thread CPU time),
    ``iterations`` (median), ``iter_p99``, ``ms_per_iter`` (median wall / iterations),
    ``max_du0`` (max |u0 - u0_tight|, model units), ``not_solved`` (steps the
    method did not solve).
    """
    rows: list[dict[str, Any]] = []
    for model, n_h in (
        ("quadrotor12", 20),
        ("quadrotor12", 10),
        ("quadrotor12", 30),
        ("double_integrator3", 20),
    ):
        cfg = MPCConfig(model=model, horizon_steps=n_h)  # type: ignore[arg-type]
        rows += rows_for(cfg, steps)
    return rows


def target_rows(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Pass/fail of the persistent solver and the DAQP path against :data:`TARGETS`
    (12-state, N = 20; the speed-up against the cvxpy row of the same run)."""
    sel = {r["method"]: r for r in rows if r["model"] == "quadrotor12" and r["N"] == 20}
    out = []
    for method, targets in TARGETS.items():
        row = sel[method]
        for key, target in targets.items():
            value = row[key]
            at_least = key == "speedup_vs_cvxpy"
            ok = value >= target if at_least else value <= target
            out.append(
                {
                    "method": method,
                    "target": key,
                    "value": value,
                    "goal": f"{'>=' if at_least else '<='} {target:g}",
                    "pass": "PASS" if ok else "FAIL",
                }
            )
    return out


def terminal_rows(steps: int = 500) -> list[dict[str, Any]]:
    """The terminal set's cost (:attr:`gcs.core.mpc.MPCConfig.terminal`): the same recorded
    sequence (flown without it) solved by the persistent solver with ``terminal="none"``
    and ``"stop"``, in alternating passes (pooled, as :func:`rows_for`), per model at N = 20.

    Each row: ``model``, ``terminal``, ``median_ms``, ``p99_ms``, ``iterations``,
    ``not_solved`` (steps whose QP had no plan ending at rest: the fallback flew) and
    ``median_vs_none`` (median over the ``"none"`` row's median, same run).
    """
    rows: list[dict[str, Any]] = []
    for model in ("quadrotor12", "double_integrator3"):
        base = MPCConfig(model=model, horizon_steps=20)  # type: ignore[arg-type]
        seq = record_sequence(base, steps)
        runs: dict[str, list[Run]] = {"none": [], "stop": []}
        for _ in range(3):
            for terminal in runs:
                runs[terminal].append(_run_controller(replace(base, terminal=terminal), seq))
        none_median = None
        for terminal, passes in runs.items():
            ms = 1e3 * np.array([t for r in passes for t in r[0]])
            median = float(np.median(ms))
            none_median = median if none_median is None else none_median
            rows.append(
                {
                    "model": model,
                    "terminal": terminal,
                    "median_ms": median,
                    "p99_ms": float(np.percentile(ms, 99)),
                    "iterations": float(np.median([i for r in passes for i in r[2]])),
                    "not_solved": passes[0][4],
                    "median_vs_none": median / none_median,
                }
            )
    return rows


def main(steps: int = 500) -> int:
    """Print the benchmark table, the targets and Clarabel's cost per iteration."""
    rows = rows_mpc(steps)
    emit_table(rows, title=f"MPC solve times, {steps} closed-loop steps (ms)")
    emit_table(target_rows(rows), title="targets (quadrotor12, N = 20)")
    cost = [
        clarabel_cost_model(cfg, record_sequence(cfg, steps))
        for cfg in (MPCConfig(horizon_steps=10), MPCConfig(horizon_steps=20))
    ]
    emit_table(cost, title="persistent Clarabel: fixed and per-iteration CPU cost (ms)")
    emit_table(
        terminal_rows(steps), title="terminal set (thesis Eq. 3.7), N = 20: none against stop"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
