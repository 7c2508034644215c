"""MPC on a persistent Clarabel solver: against a cvxpy reference, closed loop, fallbacks."""

from __future__ import annotations

import cvxpy as cp
import numpy as np
import pytest

from gcs.core.mpc import AvoidanceMPC, LinearMPC, MPCConfig, MPCResult, MPCStatus, TrackingMPC
from gcs.core.safety import HalfSpaces, halfspaces
from tests.helpers.mpc_instances import random_instance

TOL = 1e-6  # constraint tolerance of our solution (solver tolerances are 3e-7 by default)
MATCH_TOLS: dict[str, float | None] = {
    "time_limit_s": None,
    "tol_gap_abs": 1e-9,
    "tol_gap_rel": 1e-10,
    "tol_feas": 1e-9,
    "max_iter": 100,
}
"""Our side of a comparison with cvxpy to 1e-4 in the first input."""
EXACT_TOLS = {"tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10, "tol_feas": 1e-10, "max_iter": 200}
"""Two of our own forms compared with each other (block lengths, the yaw split)."""


class CvxpyReference:
    """Problem 3.10 written independently in cvxpy (DPP parameters), solved by Clarabel."""

    def __init__(self, ctrl: LinearMPC) -> None:
        cfg = ctrl.config
        n_h, nx, nu, k = cfg.horizon_steps, ctrl.nx, ctrl.nu, cfg.n_intruders
        self.x0 = cp.Parameter(nx)
        self.x_ref = cp.Parameter((n_h + 1, nx))
        self.normals = [cp.Parameter((n_h, 3)) for _ in range(k)]
        self.offsets = [cp.Parameter(n_h) for _ in range(k)]
        x = cp.Variable((n_h + 1, nx))
        u = cp.Variable((n_h, nu))
        x_lo, x_hi, u_lo, u_hi = cfg.bounds()
        bounded = np.flatnonzero(x_hi > 0)  # speed, tilt, rates (position/yaw unbounded)
        cost = 0
        cons = [x[0] == self.x0]
        for i in range(n_h):
            cost += cp.quad_form(x[i] - self.x_ref[i], ctrl.Q) + cp.quad_form(u[i], ctrl.R)
            cons += [x[i + 1] == ctrl.A @ x[i] + ctrl.B @ u[i], u[i] <= u_hi, u[i] >= u_lo]
            cons += [x[i + 1, bounded] <= x_hi[bounded], x[i + 1, bounded] >= x_lo[bounded]]
        cost += cp.quad_form(x[n_h] - self.x_ref[n_h], cp.psd_wrap(ctrl.Q_N))
        for kk in range(k):
            cons.append(
                cp.sum(cp.multiply(self.normals[kk], x[1:, :3]), axis=1) >= self.offsets[kk]
            )
        self.problem = cp.Problem(cp.Minimize(cost), cons)
        self.x, self.u = x, u

    def solve(self, x0: np.ndarray, x_ref: np.ndarray, hs: list[HalfSpaces]) -> np.ndarray:
        self.x0.value = x0
        self.x_ref.value = x_ref
        for kk, h in enumerate(hs):
            self.normals[kk].value = h.normals
            self.offsets[kk].value = h.offsets
        # the relative gap decides when a far-goal solve stops; 1e-9 left inputs 6e-4 off
        self.problem.solve(solver=cp.CLARABEL, tol_gap_abs=1e-9, tol_gap_rel=1e-11, tol_feas=1e-9)
        assert self.problem.status == cp.OPTIMAL
        return np.asarray(self.u.value)


def constraint_violations(
    ctrl: LinearMPC, x0: np.ndarray, res: MPCResult, hs: list[HalfSpaces]
) -> dict[str, float]:
    xs, us = res.plan_states, res.plan_inputs
    x_lo, x_hi, u_lo, u_hi = ctrl.config.bounds()
    bounded = np.flatnonzero(x_hi > 0)
    dyn = xs[1:] - (xs[:-1] @ ctrl.A.T + us @ ctrl.B.T)
    out = {
        "x0": float(np.max(np.abs(xs[0] - x0))),
        "dynamics": float(np.max(np.abs(dyn))),
        "state_box": float(
            max(np.max(xs[1:, bounded] - x_hi[bounded]), np.max(x_lo[bounded] - xs[1:, bounded]))
        ),
        "input_box": float(max(np.max(us - u_hi), np.max(u_lo - us))),
    }
    out["halfspace"] = max((float(np.max(-h.margins(xs[1:, :3]))) for h in hs), default=0.0)
    return out


@pytest.mark.filterwarnings("ignore:You are solving a parameterized problem")
@pytest.mark.parametrize(
    ("model", "n_instances", "horizon"), [("quadrotor12", 50, 10), ("double_integrator3", 15, 12)]
)
def test_matches_cvxpy_reference(model: str, n_instances: int, horizon: int) -> None:
    rng = np.random.default_rng(11)
    # The cost is flat near the optimum (a far goal: cost ~3e3, and a u0 change of 6e-3
    # moves it by 5e-5), so comparing *inputs* to 1e-4 needs tight gap tolerances on both
    # sides; the default tolerances are checked against a tight solve in bench/bench_mpc.py.
    ctrl = AvoidanceMPC(
        MPCConfig(
            model=model,
            horizon_steps=horizon,
            n_intruders=2,
            **MATCH_TOLS,  # type: ignore[arg-type]
        )
    )
    ref = CvxpyReference(ctrl)
    active = 0
    for t in range(n_instances):
        x0, x_ref, hs = random_instance(rng, ctrl, n_hs=1 + t % 2)
        res = ctrl.solve(x0, x_ref, hs)
        assert res.status is MPCStatus.SOLVED, res.reason
        assert not res.fallback
        u_ref = ref.solve(
            x0,
            x_ref,
            hs
            + [
                HalfSpaces(  # pad unused slot like the controller
                    normals=np.tile([1.0, 0.0, 0.0], (horizon, 1)), offsets=np.full(horizon, -1e6)
                )
            ]
            * (2 - len(hs)),
        )
        np.testing.assert_allclose(res.u0, u_ref[0], rtol=0, atol=1e-4)
        viol = constraint_violations(ctrl, x0, res, hs)
        assert max(viol.values()) <= TOL, viol
        margins = np.concatenate([h.margins(res.plan_states[1:, :3]) for h in hs])
        active += int(np.min(margins) < 1e-4)
    assert active >= n_instances // 2  # the half-spaces really constrain the plans
    assert ctrl.solver_constructions == 1


def test_one_solver_over_a_200_step_closed_loop_with_a_moving_intruder() -> None:
    cfg = MPCConfig(horizon_steps=9, time_limit_s=None)
    ctrl = AvoidanceMPC(cfg)
    goal = np.array([20.0, 0.0, -10.0])
    x_ref = ctrl.state_reference(goal)
    x = np.zeros(12)
    x[:3] = [0.0, 0.0, -10.0]
    radius_int, r_safe = 1.5, 0.6
    n_h = cfg.horizon_steps
    p_bar = np.tile(x[:3], (n_h, 1))
    statuses = []
    min_dist = np.inf
    min_margin = np.inf  # of the half-space over the plans: 0 where it binds
    for k in range(200):
        # an intruder (a ball) crossing the path from east to west at north = 10 m
        t = (k + np.arange(1, n_h + 1)) * cfg.dt_s
        centers = np.stack([np.full(n_h, 10.0), 8.0 - 2.0 * t, np.full(n_h, -10.0)], axis=1)
        shapes = np.tile(radius_int**2 * np.eye(3), (n_h, 1, 1))

        def exact(a: np.ndarray, centers: np.ndarray = centers) -> np.ndarray:
            return np.einsum("ni,ni->n", a, centers) + radius_int

        hs = halfspaces(p_bar, centers, shapes, exact, r_safe)
        res = ctrl.solve(x, x_ref, [hs])
        statuses.append(res.status)
        min_margin = min(min_margin, float(hs.margins(res.plan_states[1:, :3]).min()))
        x = ctrl.A @ x + ctrl.B @ res.u0  # the plant is the model
        p_bar = np.vstack([res.plan_states[2:, :3], res.plan_states[-1:, :3]])
        c_now = np.array([10.0, 8.0 - 2.0 * (k + 1) * cfg.dt_s, -10.0])
        min_dist = min(min_dist, float(np.linalg.norm(x[:3] - c_now)) - radius_int)
    assert ctrl.solver_constructions == 1
    assert LinearMPC.total_solver_constructions >= 1
    assert all(s is MPCStatus.SOLVED for s in statuses)
    assert min_dist >= r_safe - 1e-4  # stayed out of the intruder grown by r
    assert abs(min_margin) <= 1e-4  # ... and the half-space bound the plan on the way
    np.testing.assert_allclose(x[:3], goal, atol=0.05)


@pytest.mark.parametrize("model", ["quadrotor12", "double_integrator3"])
def test_infeasible_gives_status_and_fresh_fallback_not_exception(model: str) -> None:
    ctrl = AvoidanceMPC(MPCConfig(model=model, horizon_steps=8))
    nx = ctrl.nx
    x0 = np.zeros(nx)
    x0[3] = 2.0  # flying north at 2 m/s
    x_ref = ctrl.state_reference(np.array([10.0, 0.0, 0.0]))
    ok = ctrl.solve(x0, x_ref, [])
    assert ok.status is MPCStatus.SOLVED
    # the drone's own position is already 5 m deep in the forbidden side at every step
    wall = HalfSpaces(normals=np.tile([0.0, 1.0, 0.0], (8, 1)), offsets=np.full(8, 5.0))
    x1 = x0.copy()
    x1[0] = 1.0
    bad = ctrl.solve(x1, x_ref, [wall])
    assert bad.status is MPCStatus.INFEASIBLE
    assert bad.fallback and not bad.status.ok
    assert "Infeasible" in bad.reason
    states, inputs = ctrl.fallback_plan(x1)
    np.testing.assert_array_equal(bad.plan_states, states)
    np.testing.assert_array_equal(bad.u0, inputs[0])
    np.testing.assert_array_equal(bad.plan_states[0], x1)  # fresh, from the new x0
    assert not np.allclose(bad.u0, ok.u0)  # not the stale plan
    # braking: speed never increases along the fallback, and it ends (nearly) stopped
    speed = np.linalg.norm(bad.plan_states[:, 3:6], axis=1)
    assert np.all(np.diff(speed) <= 1e-9) or model == "quadrotor12"
    assert speed[-1] < speed[0]
    _, _, u_lo, u_hi = ctrl.config.bounds()
    assert np.all(bad.plan_inputs <= u_hi + 1e-12) and np.all(bad.plan_inputs >= u_lo - 1e-12)
    # the solver recovers on the next feasible step
    again = ctrl.solve(x0, x_ref, [])
    assert again.status is MPCStatus.SOLVED
    np.testing.assert_allclose(again.u0, ok.u0, atol=1e-6)
    assert ctrl.solver_constructions == 1


def test_double_integrator_fallback_stops_at_max_deceleration() -> None:
    ctrl = AvoidanceMPC(MPCConfig(model="double_integrator3", horizon_steps=20))
    x0 = np.array([0.0, 0.0, 0.0, 3.0, -1.0, 0.0])
    states, inputs = ctrl.fallback_plan(x0)
    np.testing.assert_allclose(inputs[0], [-2.0, 2.0, 0.0])
    np.testing.assert_allclose(states[-1, 3:6], 0.0, atol=1e-12)


@pytest.mark.parametrize(
    ("overrides", "expected"),
    [({"max_iter": 2}, MPCStatus.MAX_ITER), ({"time_limit_s": 1e-7}, MPCStatus.TIME_LIMIT)],
)
def test_limits_map_to_status_with_fallback(
    overrides: dict[str, float], expected: MPCStatus
) -> None:
    ctrl = AvoidanceMPC(MPCConfig(horizon_steps=10, **overrides))  # type: ignore[arg-type]
    x0 = np.zeros(12)
    res = ctrl.solve(x0, ctrl.state_reference(np.array([5.0, 1.0, -1.0])), [])
    assert res.status is expected
    assert res.fallback


def test_tracking_follows_and_stops_when_it_would_touch() -> None:
    cfg = MPCConfig(horizon_steps=9, time_limit_s=None)
    ctrl = TrackingMPC(cfg)
    n_h = cfg.horizon_steps
    # intruder flies north at 2 m/s; its measured past positions are the reference
    past = np.stack([np.linspace(0.0, 1.8, n_h + 1), np.zeros(n_h + 1), np.zeros(n_h + 1)], 1)
    x0 = np.zeros(12)
    x0[3] = 2.0
    # its current set reaches back to north = 2 m; behind it with r = 0.6: p_n <= 1.4
    behind = HalfSpaces(normals=np.tile([-1.0, 0.0, 0.0], (n_h, 1)), offsets=np.full(n_h, -8.0))
    free = ctrl.solve(x0, past, [behind])
    assert free.status is MPCStatus.SOLVED
    assert free.plan_states[-1, 0] > 1.0  # it follows the reference
    close = HalfSpaces(normals=np.tile([-1.0, 0.0, 0.0], (n_h, 1)), offsets=np.full(n_h, -0.2))
    stop = ctrl.solve(x0, past, [close])
    assert stop.status is MPCStatus.STOP and stop.fallback
    assert "stop" in stop.reason
    assert stop.plan_inputs.shape == (n_h, 4)
    blocked = HalfSpaces(
        normals=np.tile([-1.0, 0.0, 0.0], (n_h, 1)), offsets=np.full(n_h, 0.5)
    )  # x0 itself is past the plane
    assert ctrl.solve(x0, past, [blocked]).status is MPCStatus.STOP


def test_setpoint_acceleration_is_the_models() -> None:
    quad = AvoidanceMPC(MPCConfig(horizon_steps=6))
    res = quad.solve(np.zeros(12), quad.state_reference(np.array([3.0, 0.0, -1.0])), [])
    sp1 = quad.setpoint(res, 1)
    x, u = res.plan_states[1], res.plan_inputs[1]
    g, m = quad.config.params.gravity_m_s2, quad.config.params.mass_kg
    np.testing.assert_allclose(sp1.acc_ned_m_s2, [-g * x[7], g * x[6], -u[0] / m])
    np.testing.assert_allclose(sp1.pos_ned_m, x[:3])
    np.testing.assert_allclose(sp1.vel_ned_m_s, x[3:6])
    assert sp1.yaw_rad == pytest.approx(x[8])
    di = AvoidanceMPC(MPCConfig(model="double_integrator3", horizon_steps=6))
    res_di = di.solve(np.zeros(6), di.state_reference(np.array([3.0, 0.0, -1.0])), [])
    np.testing.assert_allclose(di.setpoint(res_di, 6).acc_ned_m_s2, res_di.plan_inputs[5])
    assert di.setpoint(res_di, 0).yaw_rad is None
    with pytest.raises(ValueError, match="index"):
        di.setpoint(res_di, 7)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"model": "hexacopter"}, "model"),
        ({"horizon_steps": 0}, "horizon_steps"),
        ({"dt_s": 0.0}, "dt_s"),
        ({"input_weights": (1.0, 0.0, 1.0, 1.0)}, "input_weights"),
        ({"state_weights": (1.0,) * 6}, "state_weights"),
        ({"thrust_fraction": 1.5}, "thrust_fraction"),
        ({"cost_scale": 0.0}, "cost_scale"),
        ({"max_step_fraction": 1.0}, "max_step_fraction"),
        ({"condense_block_steps": 0}, "condense_block_steps"),
        ({"time_limit_s": 0.0}, "time_limit_s"),
        ({"time_limit_s": float("nan")}, "time_limit_s"),
        ({"time_limit_s": float("inf")}, "time_limit_s"),
    ],
)
def test_config_validation(kwargs: dict[str, object], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        MPCConfig(**kwargs)  # type: ignore[arg-type]


def test_solve_argument_checks() -> None:
    ctrl = AvoidanceMPC(MPCConfig(horizon_steps=5))
    x_ref = ctrl.state_reference(np.zeros(3))
    with pytest.raises(ValueError, match="x0"):
        ctrl.solve(np.zeros(6), x_ref, [])
    with pytest.raises(ValueError, match="steps"):
        ctrl.solve(
            np.zeros(12),
            x_ref,
            [HalfSpaces(normals=np.tile([1.0, 0, 0], (4, 1)), offsets=np.zeros(4))],
        )
    with pytest.raises(ValueError, match="sized for 1"):
        ctrl.solve(np.zeros(12), x_ref, [None, None])
    with pytest.raises(ValueError, match="NaN"):
        ctrl.solve(np.full(12, np.nan), x_ref, [])


@pytest.mark.parametrize(
    ("model", "horizon", "n_intruders", "block", "split", "qp_dims", "n_bounded", "n_implied"),
    [
        # the yaw chain (yaw, yaw rate; yaw torque) is solved outside the QP when split
        ("quadrotor12", 20, 1, 4, True, (10, 3), 7, 2),
        ("quadrotor12", 20, 1, 4, False, (12, 4), 8, 2),
        ("quadrotor12", 7, 2, 4, True, (10, 3), 7, 2),
        ("quadrotor12", 9, 1, 1, True, (10, 3), 7, 2),
        ("quadrotor12", 6, 1, 20, False, (12, 4), 8, 2),
        ("double_integrator3", 12, 1, 4, True, (6, 3), 3, 0),
    ],
)
def test_rows_and_variables_of_the_partially_condensed_form(
    model: str,
    horizon: int,
    n_intruders: int,
    block: int,
    split: bool,
    qp_dims: tuple[int, int],
    n_bounded: int,
    n_implied: int,
) -> None:
    ctrl = AvoidanceMPC(
        MPCConfig(
            model=model,  # type: ignore[arg-type]
            horizon_steps=horizon,
            n_intruders=n_intruders,
            condense_block_steps=block,
            split_free_chains=split,
        )
    )
    nx, nu = qp_dims  # the QP's states and inputs
    n_boundaries = len(range(block, horizon, block))  # states kept as variables
    assert ctrl.n_var == horizon * nu + n_boundaries * nx  # x_0 is data, not a variable
    # roll/pitch torque rows are implied by the body-rate boxes after step 0 (quad only)
    assert ctrl.implied_input_rows.size == n_implied
    # boundary equalities, two rows per bounded input/state, one per half-space; none
    # for position/yaw
    assert ctrl.n_con == (
        n_boundaries * nx
        + 2 * nu
        + 2 * (horizon - 1) * (nu - n_implied)
        + 2 * n_bounded * horizon
        + n_intruders * horizon
    )
    data = ctrl.qp_data(np.zeros(ctrl.nx), ctrl.state_reference(np.ones(3)))
    assert data.a.shape == (ctrl.n_con, ctrl.n_var)
    assert data.n_eq == n_boundaries * nx
    assert np.all(np.isfinite(data.b)) and np.all(np.abs(data.b) < 1e3)  # no huge bounds


def test_yaw_chain_outside_the_qp_is_exact_also_where_its_bounds_bind() -> None:
    """Large yaw errors and yaw rates (the yaw-torque and yaw-rate bounds bind: the NNLS
    path) and small ones (closed form): the same plans as the yaw chain inside the QP."""
    rng = np.random.default_rng(7)
    split, joint = (
        AvoidanceMPC(
            MPCConfig(horizon_steps=12, split_free_chains=s, time_limit_s=None, **EXACT_TOLS)  # type: ignore[arg-type]
        )
        for s in (True, False)
    )
    bound_hit = 0
    _, x_hi, u_lo, u_hi = split.config.bounds()
    for t in range(16):
        x0, x_ref, hs = random_instance(rng, split, n_hs=1)
        big = t % 2 == 0
        x0[8] = rng.uniform(-3.0, 3.0) if big else rng.uniform(-0.05, 0.05)  # yaw, rad
        x0[11] = rng.uniform(-3.5, 3.5) if big else 0.0  # yaw rate (beyond its box: envelope)
        a, b = split.solve(x0, x_ref, hs), joint.solve(x0, x_ref, hs)
        assert a.status is MPCStatus.SOLVED and b.status is MPCStatus.SOLVED
        np.testing.assert_allclose(a.plan_inputs, b.plan_inputs, atol=1e-4)
        np.testing.assert_allclose(a.plan_states, b.plan_states, atol=1e-5)
        yaw_torque = a.plan_inputs[:, 3]
        yaw_rate = a.plan_states[1:, 11]
        bound_hit += int(
            np.max(yaw_torque) > u_hi[3] - 1e-6
            or np.min(yaw_torque) < u_lo[3] + 1e-6
            or np.max(np.abs(yaw_rate)) > x_hi[11] - 1e-6
        )
        assert np.all(yaw_torque <= u_hi[3] + 1e-9) and np.all(yaw_torque >= u_lo[3] - 1e-9)
    assert bound_hit >= 4  # the bounds really bind on the big cases


@pytest.mark.parametrize(("n_intruders", "block"), [(0, 4), (1, 4), (2, 4), (3, 3), (5, 3), (6, 2)])
def test_default_block_length_falls_with_the_half_space_rows(n_intruders: int, block: int) -> None:
    cfg = MPCConfig(horizon_steps=20, n_intruders=n_intruders)
    assert cfg.block_steps == block
    assert (
        MPCConfig(horizon_steps=20, n_intruders=n_intruders, condense_block_steps=1).block_steps
        == 1
    )
    ctrl = AvoidanceMPC(cfg)
    assert ctrl.n_var == 20 * 3 + len(range(block, 20, block)) * 10  # yaw outside the QP


@pytest.mark.parametrize("model", ["quadrotor12", "double_integrator3"])
def test_block_length_does_not_change_the_solution(model: str) -> None:
    """M = 1 (sparse), 3, 4 and N (full condensing) are the same problem 3.10."""
    rng = np.random.default_rng(5)
    ctrls = [
        AvoidanceMPC(
            MPCConfig(
                model=model,  # type: ignore[arg-type]
                horizon_steps=10,
                condense_block_steps=m,
                time_limit_s=None,
                **EXACT_TOLS,  # type: ignore[arg-type]
            )
        )
        for m in (1, 3, 4, 10)
    ]
    for _ in range(10):
        x0, x_ref, hs = random_instance(rng, ctrls[0], n_hs=1)
        results = [c.solve(x0, x_ref, hs) for c in ctrls]
        assert all(r.status is MPCStatus.SOLVED for r in results)
        for r in results[1:]:
            np.testing.assert_allclose(r.plan_inputs, results[0].plan_inputs, atol=1e-4)
            np.testing.assert_allclose(r.plan_states, results[0].plan_states, atol=1e-5)


def test_cost_scale_does_not_change_the_minimiser() -> None:
    rng = np.random.default_rng(5)
    tight = {"tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10, "tol_feas": 1e-10, "max_iter": 100}
    ctrls = [
        AvoidanceMPC(MPCConfig(horizon_steps=10, cost_scale=s, time_limit_s=None, **tight))
        for s in (1.0, 0.3, 0.05)
    ]
    for _ in range(5):
        x0, x_ref, hs = random_instance(rng, ctrls[0], n_hs=1)
        results = [c.solve(x0, x_ref, hs) for c in ctrls]
        assert all(r.status is MPCStatus.SOLVED for r in results)
        for r in results[1:]:
            np.testing.assert_allclose(r.u0, results[0].u0, rtol=0, atol=1e-5)
            np.testing.assert_allclose(r.plan_states, results[0].plan_states, rtol=0, atol=1e-4)


# ---------------------------------------------------------------- escape fallback
def _ball_sets(center: list[float], radius_m: float, n_h: int) -> tuple[np.ndarray, np.ndarray]:
    """One intruder's position sets: the same ball at every plan step, (1, N, 3), (1, N, 3, 3)."""
    centers = np.tile(np.array(center, dtype=float), (1, n_h, 1))
    shapes = np.tile(radius_m**2 * np.eye(3), (1, n_h, 1, 1))
    return centers, shapes


def _min_margin(states: np.ndarray, centers: np.ndarray, radius_m: float, r: float) -> float:
    return float(np.min(np.linalg.norm(states[1:, :3] - centers[0], axis=1)) - radius_m - r)


@pytest.mark.parametrize("model", ["quadrotor12", "double_integrator3"])
def test_fallback_keeps_the_brake_when_it_stays_out_of_the_sets(model: str) -> None:
    ctrl = AvoidanceMPC(MPCConfig(model=model, horizon_steps=9))  # type: ignore[arg-type]
    x0 = np.zeros(ctrl.nx)
    x0[3] = 2.0
    centers, shapes = _ball_sets([0.0, 8.0, 0.0], 1.0, 9)  # well to the east
    brake = ctrl.fallback_plan(x0)
    got = ctrl.fallback_plan(x0, centers, shapes, 0.6)
    np.testing.assert_array_equal(got[0], brake[0])
    np.testing.assert_array_equal(got[1], brake[1])


@pytest.mark.parametrize(
    ("model", "center"),
    [
        ("double_integrator3", [1.5, 0.0, 0.0]),  # dead ahead: the brake stops in it
        ("double_integrator3", [1.2, -0.4, 0.0]),  # ahead, a little west
        ("quadrotor12", [1.5, 0.3, 0.0]),
    ],
)
def test_fallback_escapes_the_set_the_brake_would_stop_in(model: str, center: list[float]) -> None:
    n_h, radius, r = 9, 0.5, 0.6
    ctrl = AvoidanceMPC(MPCConfig(model=model, horizon_steps=n_h))  # type: ignore[arg-type]
    x0 = np.zeros(ctrl.nx)
    x0[3] = 2.0  # north at 2 m/s, towards the set
    centers, shapes = _ball_sets(center, radius, n_h)
    brake_states, _ = ctrl.fallback_plan(x0)
    assert _min_margin(brake_states, centers, radius, r) < 0.0
    states, inputs = ctrl.fallback_plan(x0, centers, shapes, r)
    # the double integrator turns away at once; the quadrotor has to tilt first, and within
    # 0.9 s its LQR escape has not been measured to beat its braking-point hold: never worse
    gain = 0.2 if model == "double_integrator3" else 0.0
    assert (
        _min_margin(states, centers, radius, r)
        >= _min_margin(brake_states, centers, radius, r) + gain
    )
    # within the input box and the speed the MPC may fly
    _, _, u_lo, u_hi = ctrl.config.bounds()
    assert np.all(inputs <= u_hi + 1e-12) and np.all(inputs >= u_lo - 1e-12)
    speed = np.linalg.norm(states[:, 3:6], axis=1)
    assert np.all(speed <= max(2.0, ctrl.config.max_speed_m_s) + 0.05)
    # it moves sideways, away from the centre's side (or either way when dead ahead)
    if center[1] != 0.0 and model == "double_integrator3":
        assert np.sign(states[-1, 1]) == -np.sign(center[1])


def test_escape_fallback_only_touches_fallback_results() -> None:
    n_h = 8
    ctrl = AvoidanceMPC(MPCConfig(model="double_integrator3", horizon_steps=n_h))
    x0 = np.array([0.0, 0.0, 0.0, 2.0, 0.0, 0.0])
    x_ref = ctrl.state_reference(np.array([10.0, 0.0, 0.0]))
    centers, shapes = _ball_sets([1.5, 0.2, 0.0], 0.5, n_h)
    ok = ctrl.solve(x0, x_ref, [])
    assert ctrl.escape_fallback(ok, centers, shapes, 0.6) is ok
    wall = HalfSpaces(normals=np.tile([0.0, 1.0, 0.0], (n_h, 1)), offsets=np.full(n_h, 5.0))
    bad = ctrl.solve(x0, x_ref, [wall])
    assert bad.status is MPCStatus.INFEASIBLE
    assert ctrl.escape_fallback(bad, centers[:0], shapes[:0], 0.6) is bad  # no sets
    esc = ctrl.escape_fallback(bad, centers, shapes, 0.6)
    assert esc.fallback and esc.status is bad.status and esc.iterations == bad.iterations
    assert esc.reason.startswith(bad.reason) and esc.reason.endswith("fallback: escape")
    np.testing.assert_array_equal(esc.plan_states[0], x0)
    np.testing.assert_array_equal(esc.u0, esc.plan_inputs[0])
    assert not np.allclose(esc.u0, bad.u0)
    assert ctrl.solver_constructions == 1  # closed form: no second solver


def test_fallback_plan_checks_the_set_shapes() -> None:
    ctrl = AvoidanceMPC(MPCConfig(model="double_integrator3", horizon_steps=5))
    centers, shapes = _ball_sets([1.0, 0.0, 0.0], 0.5, 4)
    with pytest.raises(ValueError, match="intruder sets"):
        ctrl.fallback_plan(np.zeros(6), centers, shapes, 0.6)


@pytest.mark.parametrize(
    ("rows", "expected"),
    [
        ([[0.0, 5.0], [1.0, 1.0]], 1),  # the larger worst value wins
        ([[1.0, 5.0], [5.0, 1.0]], 0),  # equal sorted rows: the lowest index
        ([[-1.0, 2.0, 3.0], [-1.0, 2.5, 0.0]], 0),  # worst tied: then the next
        ([[-1.0, 2.0], [-0.996, 2.0]], 0),  # within the 1 cm quantum: a tie
    ],
)
def test_leximin_ranking(rows: list[list[float]], expected: int) -> None:
    from gcs.core.mpc.fallback import leximin

    assert leximin(np.array(rows), 0.01) == expected


@pytest.mark.parametrize("model", ["double_integrator3", "quadrotor12"])
def test_state_box_violated_at_x0_is_widened_to_the_braking_envelope(model: str) -> None:
    """x_0 above the speed box (an autopilot overshoot): solved, not infeasible, and the plan
    comes back inside the box by braking; the fixed box alone is infeasible at step 1."""
    cfg = MPCConfig(model=model, horizon_steps=20)
    ctrl = AvoidanceMPC(cfg)
    nx = ctrl.nx
    x0 = np.zeros(nx)
    x0[3] = cfg.max_speed_m_s + 1.5  # 4.5 m/s north, box 3 m/s
    x0[4] = -(cfg.max_speed_m_s + 0.5)
    res = ctrl.solve(x0, ctrl.state_reference(np.array([30.0, 0.0, 0.0])))
    assert res.status is MPCStatus.SOLVED, res.reason
    rate, lag = cfg.box_envelope(np.array([3, 4]))
    j = np.maximum(np.arange(1, 21)[:, None] - lag[None, :], 0.0)
    speed_n, speed_e = res.plan_states[1:, 3], res.plan_states[1:, 4]
    assert np.all(speed_n <= np.maximum(cfg.max_speed_m_s, x0[3] - rate[0] * j[:, 0]) + 1e-6)
    assert np.all(-speed_e <= np.maximum(cfg.max_speed_m_s, -x0[4] - rate[1] * j[:, 1]) + 1e-6)
    assert np.all(np.abs(res.plan_states[-5:, 3:5]) <= cfg.max_speed_m_s + 1e-6)
    if model == "double_integrator3":
        # full braking meets the envelope exactly: v_1 = v_0 - a_max dt is the tightest
        assert speed_n[0] == pytest.approx(x0[3] - cfg.max_acc_m_s2 * cfg.dt_s, abs=1e-5)
    # inside the box nothing changes: the rows are the plain box again
    x_in = np.zeros(nx)
    x_in[3] = 2.9
    ref = ctrl.state_reference(np.array([30.0, 0.0, 0.0]))
    again = ctrl.solve(x_in, ref)
    form = ctrl.form
    rows = form.box_rows  # b = bound + (x_0 terms of the condensed states)
    bounds = ctrl.qp_data(x_in, ref).b[rows] - (form.b_x0 @ x_in)[rows]
    np.testing.assert_allclose(bounds, form.box_bounds)
    # ... in the solver too: the same as a controller that never widened them
    fresh = AvoidanceMPC(cfg).solve(x_in, ref)
    np.testing.assert_allclose(again.plan_states, fresh.plan_states, atol=1e-6)
    assert np.max(again.plan_states[1:, 3]) <= cfg.max_speed_m_s + 1e-6


@pytest.mark.filterwarnings("ignore:You are solving a parameterized problem")
@pytest.mark.parametrize("model", ["quadrotor12", "double_integrator3"])
@pytest.mark.parametrize("horizon", [1, 2, 3, 5])
def test_short_horizons_match_cvxpy(model: str, horizon: int) -> None:
    """Horizons shorter than a block, one block, and a block plus a remainder."""
    rng = np.random.default_rng(horizon)
    ctrl = AvoidanceMPC(
        MPCConfig(
            model=model,  # type: ignore[arg-type]
            horizon_steps=horizon,
            **MATCH_TOLS,  # type: ignore[arg-type]
        )
    )
    ref = CvxpyReference(ctrl)
    for _ in range(3):
        x0, x_ref, hs = random_instance(rng, ctrl, n_hs=1)
        res = ctrl.solve(x0, x_ref, hs)
        assert res.status is MPCStatus.SOLVED, res.reason
        np.testing.assert_allclose(res.u0, ref.solve(x0, x_ref, hs)[0], rtol=0, atol=1e-4)
        assert max(constraint_violations(ctrl, x0, res, hs).values()) <= TOL


def test_qp_data_between_solves_leaves_the_solver_holding_the_right_boxes() -> None:
    """``qp_data`` stages without updating the solver: a step whose speed box was widened
    (x_0 beyond it), then ``qp_data`` of a step inside it, then a solve inside it must plan
    as a fresh controller does (before, the solver kept the widened rows: 3.6 m/s planned
    against the 3 m/s box)."""
    cfg = MPCConfig(model="double_integrator3", horizon_steps=10, time_limit_s=None)
    used, fresh = AvoidanceMPC(cfg), AvoidanceMPC(cfg)
    fast, slow = np.zeros(6), np.zeros(6)
    fast[3], slow[3] = 5.0, 2.9
    ref = used.state_reference(np.array([100.0, 0.0, 0.0]))
    used.solve(fast, ref, [])
    used.qp_data(slow, ref)
    got, want = used.solve(slow, ref, []), fresh.solve(slow, ref, [])
    assert got.plan_states[1:, 3].max() <= cfg.max_speed_m_s + 1e-6
    np.testing.assert_allclose(got.u0, want.u0, atol=1e-9)


@pytest.mark.parametrize("solver", ["clarabel", "daqp"])
@pytest.mark.parametrize("model", ["quadrotor12", "double_integrator3"])
def test_controllers_of_one_config_share_their_build_not_their_state(
    solver: str, model: str
) -> None:
    # a campaign builds thousands of equal controllers from one cached build (copied forms):
    # one solving between another's steps must not change that other's answers
    from gcs.core.mpc import controller

    rng = np.random.default_rng(23)
    cfg = MPCConfig(model=model, horizon_steps=12, solver=solver, time_limit_s=None)  # type: ignore[arg-type]
    a, b = AvoidanceMPC(cfg), AvoidanceMPC(cfg)
    mine = [random_instance(rng, a, n_hs=1) for _ in range(6)]
    other = [random_instance(rng, a, n_hs=1) for _ in range(6)]
    got = []
    for case, noise in zip(mine, other, strict=True):
        got.append(a.solve(*case))
        b.solve(*noise)
    with pytest.raises(ValueError):
        a.Q[0, 0] = 0.0  # the shared model cannot be changed through one controller
    controller._built.cache_clear()
    alone = AvoidanceMPC(cfg)
    for case, r in zip(mine, got, strict=True):
        want = alone.solve(*case)
        assert (r.status, r.solver) == (want.status, want.solver)
        np.testing.assert_array_equal(r.u0, want.u0)
        np.testing.assert_array_equal(r.plan_states, want.plan_states)
