"""The 6-DOF plant: equilibrium, free fall, linearisation, motors, ground contact."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcs.core.models import QuadrotorParams, quadrotor12, quadrotor12_continuous
from vehicle_sim.airframe import PITCH_SIGNS, ROLL_SIGNS, YAW_SIGNS, Airframe
from vehicle_sim.physics import (
    BodyState,
    body_floats,
    body_state,
    euler_zyx_to_quat,
    ground_state,
    hover_state,
    quat_to_euler_zyx,
    step_body,
)

AF = Airframe()
P = AF.params


def _state(**kw: object) -> BodyState:
    base: dict[str, object] = {
        "pos_ned_m": np.array([0.0, 0.0, -100.0]),
        "vel_ned_m_s": np.zeros(3),
        "acc_ned_m_s2": np.zeros(3),
        "quat_wxyz": np.array([1.0, 0.0, 0.0, 0.0]),
        "rates_frd_rad_s": np.zeros(3),
        "motor_thrust_n": np.zeros(4),
    }
    base.update(kw)
    return BodyState(**base)  # type: ignore[arg-type]


def _motors(total_n: float, tau_frd_nm: np.ndarray, airframe: Airframe) -> np.ndarray:
    """Inverse X allocation (the signs of vehicle_sim.airframe), for the tests' own inputs."""
    ell = airframe.arm_xy_m
    k = airframe.params.yaw_torque_per_thrust_m
    return (
        total_n / 4.0
        + np.array(ROLL_SIGNS) * tau_frd_nm[0] / (4 * ell)
        + np.array(PITCH_SIGNS) * tau_frd_nm[1] / (4 * ell)
        + np.array(YAW_SIGNS) * tau_frd_nm[2] / (4 * k)
    )


def _fly(state: BodyState, cmd: np.ndarray, n: int, airframe: Airframe = AF) -> BodyState:
    for _ in range(n):
        state = step_body(state, cmd, airframe.dt_s, airframe)
    return state


@pytest.mark.parametrize("yaw_rad", [0.0, 1.2, -2.5])
def test_hover_equilibrium_holds_for_10_s(yaw_rad: float) -> None:
    start = np.array([3.0, -4.0, -10.0])
    s = _fly(hover_state(start, AF, yaw_rad), np.full(4, P.hover_thrust_n / 4), 4000)
    assert np.max(np.abs(s.pos_ned_m - start)) < 1e-6
    assert np.max(np.abs(s.vel_ned_m_s)) < 1e-6
    assert abs(s.euler_rad[2] - yaw_rad) < 1e-9


@pytest.mark.parametrize("vel0", [(0.0, 0.0, 0.0), (2.0, -1.0, -3.0)])
def test_free_fall_matches_the_analytic_linear_drag_solution(
    vel0: tuple[float, float, float],
) -> None:
    # m v' = m g e_d - c v  =>  v(t) = v_inf + (v0 - v_inf) e^{-kt}, k = c/m, v_inf = g/k e_d
    v0 = np.array(vel0)
    s = _state(vel_ned_m_s=v0)
    n = 1200  # 3 s
    s = _fly(s, np.zeros(4), n)
    t = n * AF.dt_s
    k = P.drag_coeff_kg_s / P.mass_kg
    v_inf = np.array([0.0, 0.0, P.gravity_m_s2 / k])
    e = math.exp(-k * t)
    v = v_inf + (v0 - v_inf) * e
    x = np.array([0.0, 0.0, -100.0]) + v_inf * t + (v0 - v_inf) * (1 - e) / k
    np.testing.assert_allclose(s.vel_ned_m_s, v, atol=1e-9)
    np.testing.assert_allclose(s.pos_ned_m, x, atol=1e-9)
    # the drag effect is real: the drag-free g t^2 / 2 is far off
    assert abs(s.pos_ned_m[2] + 100.0 - 0.5 * P.gravity_m_s2 * t**2) > 1.0
    np.testing.assert_allclose(s.acc_ned_m_s2, -k * v + [0, 0, P.gravity_m_s2], atol=2e-3)


def _linearise(airframe: Airframe, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Central finite differences of one step about hover, in quadrotor12's coordinates."""
    p = airframe.params
    home = np.array([0.0, 0.0, -10.0])

    def f(x: np.ndarray, u: np.ndarray) -> np.ndarray:
        m = _motors(p.hover_thrust_n + u[0], u[1:], airframe)
        s = BodyState(
            pos_ned_m=x[0:3] + home,
            vel_ned_m_s=x[3:6],
            acc_ned_m_s2=np.zeros(3),
            quat_wxyz=euler_zyx_to_quat(*x[6:9]),
            rates_frd_rad_s=x[9:12],
            motor_thrust_n=m,
        )
        s2 = step_body(s, m, dt_s, airframe)
        euler = quat_to_euler_zyx(s2.quat_wxyz)
        return np.concatenate([s2.pos_ned_m - home, s2.vel_ned_m_s, euler, s2.rates_frd_rad_s])

    h = 1e-6
    x0, u0 = np.zeros(12), np.zeros(4)
    jx = np.column_stack([(f(x0 + h * e, u0) - f(x0 - h * e, u0)) / (2 * h) for e in np.eye(12)])
    ju = np.column_stack([(f(x0, u0 + h * e) - f(x0, u0 - h * e)) / (2 * h) for e in np.eye(4)])
    return jx, ju


def test_quadrotor12_is_the_hover_linearisation_of_the_plant() -> None:
    # quadrotor12 leaves drag out and has no motor lag: compare on that airframe
    params = QuadrotorParams(drag_coeff_kg_s=0.0, motor_time_constant_s=0.0)
    af = Airframe(params=params)
    a_c, b_c = quadrotor12_continuous(params)
    errs = []
    for dt in (1e-3, 1e-4):
        jx, ju = _linearise(af, dt)
        a_d, _ = quadrotor12(dt, params)
        # translational and rotational blocks of the one-step map, to O(dt^2)
        np.testing.assert_allclose(jx, a_d, atol=10 * P.gravity_m_s2 * dt**2)
        err_a = np.max(np.abs((jx - np.eye(12)) / dt - a_c))
        err_b = np.max(np.abs(ju / dt - b_c)) / np.max(np.abs(b_c))
        assert err_a < 1.1 * P.gravity_m_s2 * dt
        assert err_b < 1.1 * dt
        errs.append((err_a, err_b))
    # first-order consistency: the error falls with dt
    assert errs[1][0] < 0.2 * errs[0][0] and errs[1][1] < 0.2 * errs[0][1]


def test_linearisation_with_drag_adds_minus_c_over_m_on_velocity() -> None:
    af = Airframe(params=QuadrotorParams(motor_time_constant_s=0.0))
    dt = 1e-4
    jx, _ = _linearise(af, dt)
    block = (jx[3:6, 3:6] - np.eye(3)) / dt
    k = af.params.drag_coeff_kg_s / af.params.mass_kg
    np.testing.assert_allclose(block, -k * np.eye(3), atol=1e-3)


def test_motor_lag_is_first_order_and_thrust_is_saturated() -> None:
    tmax = P.max_thrust_per_motor_n
    cmd = np.array([1.0, 10.0 * tmax, -5.0, 0.5])
    n = round(P.motor_time_constant_s / AF.dt_s)  # one time constant
    s = _fly(_state(), cmd, n)
    target = np.clip(cmd, 0.0, tmax)
    np.testing.assert_allclose(s.motor_thrust_n, target * (1 - math.exp(-1.0)), rtol=1e-9)
    s = _fly(s, cmd, 400)
    np.testing.assert_allclose(s.motor_thrust_n, target, atol=1e-9)
    assert s.motor_thrust_n.max() <= tmax


@pytest.mark.parametrize(
    ("axis", "sign"),
    [(0, 1.0), (0, -1.0), (1, 1.0), (1, -1.0), (2, 1.0), (2, -1.0)],
)
def test_torque_signs_follow_frd(axis: int, sign: float) -> None:
    af = Airframe(params=QuadrotorParams(motor_time_constant_s=0.0))
    tau = np.zeros(3)
    tau[axis] = sign * 1e-3
    m = _motors(af.params.hover_thrust_n, tau, af)
    s = _fly(hover_state(np.array([0.0, 0.0, -50.0]), af), m, 40, af)
    inertia = np.array([af.params.ixx_kg_m2, af.params.iyy_kg_m2, af.params.izz_kg_m2])
    expected_rate = tau / inertia * 40 * af.dt_s
    np.testing.assert_allclose(s.rates_frd_rad_s, expected_rate, rtol=1e-6, atol=1e-12)
    assert np.sign(s.euler_rad[axis]) == sign


def test_ground_contact_no_penetration_and_sits_still() -> None:
    s = _state(
        pos_ned_m=np.array([1.0, 2.0, -1.0]),
        vel_ned_m_s=np.array([0.5, 0.0, 0.0]),
        quat_wxyz=euler_zyx_to_quat(0.2, -0.1, 0.7),
        rates_frd_rad_s=np.array([0.3, 0.0, 0.0]),
    )
    max_d = -np.inf
    for _ in range(800):
        s = step_body(s, np.zeros(4), AF.dt_s, AF)
        max_d = max(max_d, float(s.pos_ned_m[2]))
    assert max_d <= 0.0
    assert s.on_ground
    np.testing.assert_array_equal(s.vel_ned_m_s, 0.0)
    np.testing.assert_array_equal(s.rates_frd_rad_s, 0.0)
    roll, pitch, yaw = s.euler_rad
    assert roll == 0.0 and pitch == 0.0
    assert yaw == pytest.approx(0.7, abs=0.05)
    # resting: idle thrust below weight keeps it there, more than weight lifts it
    still = _fly(s, np.full(4, 0.2 * P.hover_thrust_n / 4), 400)
    np.testing.assert_array_equal(still.pos_ned_m, s.pos_ned_m)
    lifted = _fly(s, np.full(4, 1.5 * P.hover_thrust_n / 4), 400)
    assert not lifted.on_ground and lifted.pos_ned_m[2] < -0.1


def test_ground_state_is_at_rest() -> None:
    s = _fly(ground_state(np.array([5.0, 6.0])), np.zeros(4), 100)
    assert s.on_ground
    np.testing.assert_array_equal(s.pos_ned_m, [5.0, 6.0, 0.0])


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("pos_ned_m", np.zeros(2)),
        ("vel_ned_m_s", np.array([0.0, np.nan, 0.0])),
        ("quat_wxyz", np.array([1.0, 0.1, 0.0, 0.0])),
        ("motor_thrust_n", np.array([1.0, -1.0, 1.0, 1.0])),
        ("pos_ned_m", np.array([0.0, 0.0, 0.5])),
    ],
)
def test_body_state_rejects_bad_values(field: str, value: np.ndarray) -> None:
    with pytest.raises(ValueError, match=field):
        _state(**{field: value})


def test_body_state_arrays_are_read_only_and_step_is_pure() -> None:
    s = hover_state(np.array([0.0, 0.0, -5.0]), AF)
    with pytest.raises(ValueError):
        s.pos_ned_m[0] = 1.0
    before = s.pos_ned_m.copy()
    s2 = step_body(s, np.zeros(4), AF.dt_s, AF)
    np.testing.assert_array_equal(s.pos_ned_m, before)
    assert s2 is not s
    with pytest.raises(ValueError):
        s2.vel_ned_m_s[0] = 1.0


@pytest.mark.parametrize(
    ("cmd", "dt"),
    [
        (np.array([1.0, 1.0, 1.0]), 0.0025),
        (np.array([1.0, np.inf, 1, 1]), 0.0025),
        (np.ones(4), 0.0),
    ],
)
def test_step_body_rejects_bad_inputs(cmd: np.ndarray, dt: float) -> None:
    with pytest.raises(ValueError):
        step_body(hover_state(np.array([0.0, 0.0, -5.0]), AF), cmd, dt, AF)


def test_plain_float_states_are_valid_body_states_and_round_trip() -> None:
    # body_state skips BodyState's checks: what the step produces must pass them anyway,
    # in flight, at saturation and on the ground, and the floats must survive the round trip
    rng = np.random.default_rng(11)
    s = hover_state(np.array([0.0, 0.0, -0.3]), AF)
    fields = ("pos_ned_m", "vel_ned_m_s", "acc_ned_m_s2", "quat_wxyz", "rates_frd_rad_s")
    landed = False
    for _ in range(3000):
        cmd = rng.uniform(-0.2, 1.2, 4) * P.max_thrust_per_motor_n
        s = step_body(s, cmd, AF.dt_s, AF)
        checked = BodyState(
            **{f: getattr(s, f) for f in fields},
            motor_thrust_n=s.motor_thrust_n,
            on_ground=s.on_ground,
        )
        again = body_state(body_floats(checked))
        for f in (*fields, "motor_thrust_n"):
            np.testing.assert_array_equal(getattr(again, f), getattr(s, f))
            assert not getattr(again, f).flags.writeable
        assert again.on_ground == s.on_ground
        landed |= s.on_ground
    assert landed


def test_euler_quaternion_round_trip() -> None:
    rng = np.random.default_rng(7)
    for roll, pitch, yaw in rng.uniform([-3, -1.5, -3], [3, 1.5, 3], size=(50, 3)):
        q = euler_zyx_to_quat(roll, pitch, yaw)
        assert np.linalg.norm(q) == pytest.approx(1.0)
        np.testing.assert_allclose(quat_to_euler_zyx(q), (roll, pitch, yaw), atol=1e-9)
