"""The onboard autopilot: step response, modes, commands, failsafes and timeouts."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from vehicle_sim.airframe import Airframe
from vehicle_sim.autopilot import (
    FAILSAFE_GCS_HEARTBEAT,
    FAILSAFE_SETPOINT_TIMEOUT,
    Autopilot,
    AutopilotConfig,
    CommandResult,
    FlightMode,
    LandedState,
    PositionTarget,
)
from vehicle_sim.control_math import govern_collective
from vehicle_sim.intruder import IntruderBehaviour, acceleration_bound_ratio
from vehicle_sim.physics import BodyState, body_floats, euler_zyx_to_quat, step_body

AF = Airframe()
DT = AF.dt_s
ALT = np.array([0.0, 0.0, -10.0])


def _air(config: AutopilotConfig | None = None, start: np.ndarray = ALT) -> Autopilot:
    cfg = config if config is not None else AutopilotConfig(start_in_air=True)
    return Autopilot(cfg, AF, start, np.random.default_rng(1))


def _ground(config: AutopilotConfig | None = None) -> Autopilot:
    cfg = config if config is not None else AutopilotConfig()
    return Autopilot(cfg, AF, np.array([2.0, 3.0, 0.0]), np.random.default_rng(1))


def _k(ap: Autopilot) -> int:
    """Ticks done so far."""
    return round(ap.time_s / DT)


def _run(ap: Autopilot, seconds: float, each: Callable[[Autopilot], None] | None = None) -> None:
    for _ in range(round(seconds / DT)):
        if each is not None:
            each(ap)
        ap.step()


def _run_until(ap: Autopilot, cond: Callable[[Autopilot], bool], max_s: float) -> float:
    for _ in range(round(max_s / DT)):
        ap.step()
        if cond(ap):
            return ap.time_s
    raise AssertionError(f"condition not met within {max_s} s (mode {ap.mode})")


def test_time_advances_only_by_step() -> None:
    ap = _air()
    assert ap.time_s == 0.0
    ap.hold()
    ap.gcs_heartbeat()
    assert ap.time_s == 0.0
    _run(ap, 1.0)
    assert ap.time_s == pytest.approx(1.0, abs=1e-12)


def test_body_and_body_floats_are_the_same_state_every_tick() -> None:
    ap = _air()
    ap.set_mode(FlightMode.GUIDED)
    ap.set_position_target(PositionTarget(pos_ned_m=ALT + np.array([3.0, -2.0, 1.0])))
    for _ in range(round(2.0 / DT)):
        before = ap.body
        ap.step()
        now = ap.body
        assert now is not before and ap.body is now  # a new state per tick, built once
        assert body_floats(now) == ap.body_floats
    with pytest.raises(AttributeError):
        ap.body_floats = body_floats(before)  # type: ignore[misc]


# Acceptance 1: a 5 m position step in GUIDED. Stated: the 2 % band (0.1 m) is
# entered for good within 2.5 s horizontally (4 s vertically, where the climb rate
# is capped at max_speed_v_m_s = 2 m/s), overshoot < 10 %, the tilt never exceeds
# the limit.


@pytest.mark.parametrize(
    ("step_ned_m", "settle_limit_s"),
    [
        ((5.0, 0.0, 0.0), 2.5),
        ((0.0, -5.0, 0.0), 2.5),
        ((3.0, 4.0, 0.0), 2.5),
        ((0.0, 0.0, -5.0), 4.0),
        ((0.0, 0.0, 5.0), 4.0),
    ],
)
def test_position_step_settles_without_overshoot_within_tilt_limit(
    step_ned_m: tuple[float, float, float], settle_limit_s: float
) -> None:
    ap = _air()
    assert ap.set_mode(FlightMode.GUIDED) is CommandResult.ACCEPTED
    goal = ALT + np.array(step_ned_m)
    target = PositionTarget(pos_ned_m=goal)
    n = round(6.0 / DT)
    pos = np.empty((n, 3))
    tilt = np.empty(n)
    for i in range(n):
        if i % 20 == 0:  # a 20 Hz stream
            ap.set_position_target(target)
        ap.step()
        pos[i] = ap.body.pos_ned_m
        tilt[i] = ap.body.tilt_rad
    t = DT * np.arange(1, n + 1)
    direction = np.array(step_ned_m) / 5.0
    progress = (pos - ALT) @ direction  # along the step, m
    err = np.linalg.norm(pos - goal, axis=1)
    outside = np.nonzero(err > 0.02 * 5.0)[0]
    settle_s = t[outside[-1]] if outside.size else 0.0
    overshoot = (progress.max() - 5.0) / 5.0
    assert settle_s < settle_limit_s, settle_s
    assert overshoot < 0.10, overshoot
    assert tilt.max() <= AF.tilt_limit_rad
    assert ap.mode is FlightMode.GUIDED and ap.failsafe is None


def test_velocity_only_target_is_followed_and_position_is_not_held() -> None:
    ap = _air()
    ap.set_mode(FlightMode.GUIDED)
    vel = np.array([2.0, -1.0, -0.5])
    target = PositionTarget(vel_ned_m_s=vel)
    _run(ap, 4.0, lambda a: a.set_position_target(target) if _k(a) % 20 == 0 else None)
    np.testing.assert_allclose(ap.body.vel_ned_m_s, vel, atol=0.05)
    p0 = ap.body.pos_ned_m.copy()
    _run(ap, 1.0, lambda a: a.set_position_target(target) if _k(a) % 20 == 0 else None)
    np.testing.assert_allclose(ap.body.pos_ned_m - p0, vel * 1.0, atol=0.05)
    assert ap.current_target.pos_ned_m is None


def test_acceleration_feed_forward_is_applied() -> None:
    ap = _air()
    ap.set_mode(FlightMode.GUIDED)
    target = PositionTarget(acc_ned_m_s2=np.array([1.0, 0.0, 0.0]))
    _run(ap, 2.0, lambda a: a.set_position_target(target) if _k(a) % 20 == 0 else None)
    assert ap.body.acc_ned_m_s2[0] == pytest.approx(1.0, abs=0.1)
    assert ap.body.vel_ned_m_s[0] == pytest.approx(1.8, abs=0.3)


@pytest.mark.parametrize("yaw_rad", [1.0, -2.0, math.pi - 0.05])
def test_yaw_target_is_followed(yaw_rad: float) -> None:
    ap = _air()
    ap.set_mode(FlightMode.GUIDED)
    target = PositionTarget(pos_ned_m=ALT, yaw_rad=yaw_rad)
    _run(ap, 4.0, lambda a: a.set_position_target(target) if _k(a) % 20 == 0 else None)
    assert abs(math.remainder(ap.yaw_rad - yaw_rad, math.tau)) < 0.02
    assert np.linalg.norm(ap.body.pos_ned_m - ALT) < 0.05


def test_yaw_rate_target_turns_at_that_rate() -> None:
    ap = _air()
    ap.set_mode(FlightMode.GUIDED)
    target = PositionTarget(pos_ned_m=ALT, yaw_rate_rad_s=0.5)
    _run(ap, 2.0, lambda a: a.set_position_target(target) if _k(a) % 20 == 0 else None)
    y0 = ap.yaw_rad
    _run(ap, 1.0, lambda a: a.set_position_target(target) if _k(a) % 20 == 0 else None)
    assert math.remainder(ap.yaw_rad - y0, math.tau) == pytest.approx(0.5, abs=0.02)


def test_takeoff_reaches_altitude_then_holds() -> None:
    ap = _ground()
    assert ap.landed_state is LandedState.ON_GROUND
    assert ap.takeoff(5.0) is CommandResult.DENIED  # not armed
    assert ap.arm() is CommandResult.ACCEPTED
    assert ap.takeoff(5.0) is CommandResult.ACCEPTED
    ap.step()
    assert ap.landed_state in (LandedState.TAKEOFF, LandedState.ON_GROUND)
    _run(ap, 0.5)
    assert ap.landed_state is LandedState.TAKEOFF
    t_done = _run_until(ap, lambda a: a.mode is FlightMode.HOLD, 10.0)
    assert t_done < 6.0
    assert ap.landed_state is LandedState.IN_AIR
    _run(ap, 2.0)
    np.testing.assert_allclose(ap.body.pos_ned_m, [2.0, 3.0, -5.0], atol=0.1)


def test_land_descends_and_disarms_on_touchdown() -> None:
    ap = _air(start=np.array([1.0, 1.0, -3.0]))
    assert ap.land() is CommandResult.ACCEPTED
    assert ap.landed_state is LandedState.LANDING
    _run(ap, 2.0)
    assert ap.body.vel_ned_m_s[2] == pytest.approx(AF.land_speed_m_s, abs=0.05)
    _run_until(ap, lambda a: not a.armed, 10.0)
    assert ap.mode is FlightMode.STANDBY
    assert ap.landed_state is LandedState.ON_GROUND
    np.testing.assert_allclose(ap.body.pos_ned_m, [1.0, 1.0, 0.0], atol=0.1)
    _run(ap, 1.0)
    assert ap.body.pos_ned_m[2] == 0.0 and ap.body.on_ground


def test_arm_and_disarm_rules() -> None:
    ap = _air()
    assert ap.armed
    assert ap.disarm() is CommandResult.DENIED  # in the air
    assert ap.armed
    assert ap.disarm(force=True) is CommandResult.ACCEPTED
    assert not ap.armed
    assert ap.arm() is CommandResult.DENIED  # falling, not on the ground
    _run_until(ap, lambda a: a.body.on_ground, 5.0)
    assert ap.arm() is CommandResult.ACCEPTED
    assert ap.disarm() is CommandResult.ACCEPTED  # on the ground


@pytest.mark.parametrize(
    ("setup", "command", "expected"),
    [
        ("ground", lambda a: a.set_mode(FlightMode.AUTO), CommandResult.DENIED),
        ("air", lambda a: a.set_mode(FlightMode.AUTO), CommandResult.UNSUPPORTED),
        ("air", lambda a: a.set_mode(FlightMode.STANDBY), CommandResult.DENIED),
        ("ground", lambda a: a.land(), CommandResult.DENIED),
        ("ground", lambda a: a.hold(), CommandResult.DENIED),
        (
            "ground",
            lambda a: a.reposition(np.array([1.0, 0.0, -5.0])),
            CommandResult.TEMPORARILY_REJECTED,
        ),
        ("air", lambda a: a.reposition(np.array([1.0, 0.0, 5.0])), CommandResult.DENIED),
        ("air", lambda a: a.reposition(np.array([1.0, 0.0, -5.0])), CommandResult.ACCEPTED),
        ("air", lambda a: a.takeoff(-3.0), CommandResult.DENIED),
        ("air", lambda a: a.set_mode(FlightMode.BRAKE), CommandResult.ACCEPTED),
        ("intruder", lambda a: a.set_mode(FlightMode.GUIDED), CommandResult.UNSUPPORTED),
        ("intruder", lambda a: a.reposition(np.array([1.0, 0.0, -5.0])), CommandResult.DENIED),
    ],
)
def test_command_results(
    setup: str, command: Callable[[Autopilot], CommandResult], expected: CommandResult
) -> None:
    if setup == "ground":
        ap = _ground()
    elif setup == "air":
        ap = _air()
    else:
        ap = _air(AutopilotConfig(role="intruder", start_in_air=True))
    assert command(ap) is expected


def test_reposition_goes_there_and_holds_without_setpoint_timeout() -> None:
    ap = _air()
    goal = np.array([4.0, -2.0, -8.0])
    assert ap.reposition(goal) is CommandResult.ACCEPTED
    assert ap.mode is FlightMode.GUIDED
    _run(ap, 6.0)
    assert ap.mode is FlightMode.GUIDED  # one command, not a stream: no timeout
    np.testing.assert_allclose(ap.body.pos_ned_m, goal, atol=0.05)
    target_pos = ap.current_target.pos_ned_m
    assert target_pos is not None
    np.testing.assert_allclose(target_pos, goal)


def test_brake_stops_then_holds_where_stopped() -> None:
    ap = _air()
    ap.set_mode(FlightMode.GUIDED)
    target = PositionTarget(vel_ned_m_s=np.array([4.0, 0.0, 0.0]))
    _run(ap, 3.0, lambda a: a.set_position_target(target) if _k(a) % 20 == 0 else None)
    assert ap.set_mode(FlightMode.BRAKE) is CommandResult.ACCEPTED
    t0 = ap.time_s
    t_stop = _run_until(ap, lambda a: float(np.linalg.norm(a.body.vel_ned_m_s)) < 0.2, 3.0)
    assert t_stop - t0 < 1.5
    p_stop = ap.body.pos_ned_m.copy()
    _run(ap, 3.0)
    assert ap.mode is FlightMode.BRAKE
    assert np.linalg.norm(ap.body.pos_ned_m - p_stop) < 0.3


# Acceptance 7 (autopilot part): timeouts at their configured instants, within one tick.


@pytest.mark.parametrize("timeout_s", [1.0, 3.0])
def test_setpoint_timeout_switches_to_hold_at_the_configured_instant(timeout_s: float) -> None:
    ap = _air(AutopilotConfig(start_in_air=True, setpoint_timeout_s=timeout_s))
    ap.set_mode(FlightMode.GUIDED)
    target = PositionTarget(vel_ned_m_s=np.array([1.0, 0.0, 0.0]))
    _run(ap, 2.0, lambda a: a.set_position_target(target) if _k(a) % 20 == 0 else None)
    t_last = ap.last_setpoint_time_s
    assert t_last is not None and ap.mode is FlightMode.GUIDED
    t_hold = _run_until(ap, lambda a: a.mode is not FlightMode.GUIDED, timeout_s + 1.0)
    assert ap.mode is FlightMode.HOLD
    assert ap.failsafe == FAILSAFE_SETPOINT_TIMEOUT
    assert abs(t_hold - (t_last + timeout_s)) <= DT + 1e-9
    p_hold = ap.current_target.pos_ned_m
    assert p_hold is not None
    np.testing.assert_allclose(p_hold, ap.body.pos_ned_m, atol=1e-9)
    _run(ap, 4.0)
    assert ap.mode is FlightMode.HOLD
    assert np.linalg.norm(ap.body.pos_ned_m - p_hold) < 0.5
    assert float(np.linalg.norm(ap.body.vel_ned_m_s)) < 0.05


@pytest.mark.parametrize(("hb_timeout_s", "land_after_s"), [(3.0, 5.0), (1.5, 2.0)])
def test_heartbeat_loss_holds_then_lands_at_the_configured_instants(
    hb_timeout_s: float, land_after_s: float
) -> None:
    cfg = AutopilotConfig(
        start_in_air=True, gcs_heartbeat_timeout_s=hb_timeout_s, failsafe_land_after_s=land_after_s
    )
    ap = _air(cfg)
    ap.reposition(np.array([3.0, 0.0, -10.0]))
    _run(ap, 2.0, lambda a: a.gcs_heartbeat() if _k(a) % 400 == 0 else None)  # 1 Hz
    t_hb = ap.last_gcs_heartbeat_time_s
    assert t_hb is not None and ap.mode is FlightMode.GUIDED
    t_hold = _run_until(ap, lambda a: a.mode is not FlightMode.GUIDED, hb_timeout_s + 1.0)
    assert ap.mode is FlightMode.HOLD and ap.failsafe == FAILSAFE_GCS_HEARTBEAT
    assert abs(t_hold - (t_hb + hb_timeout_s)) <= DT + 1e-9
    t_land = _run_until(ap, lambda a: a.mode is not FlightMode.HOLD, land_after_s + 1.0)
    assert ap.mode is FlightMode.LAND
    assert abs(t_land - (t_hold + land_after_s)) <= DT + 1e-9
    assert ap.landed_state is LandedState.LANDING


def test_heartbeat_return_clears_the_failsafe_before_land() -> None:
    ap = _air(AutopilotConfig(start_in_air=True))
    ap.gcs_heartbeat()
    _run_until(ap, lambda a: a.failsafe == FAILSAFE_GCS_HEARTBEAT, 4.0)
    _run(ap, 1.0)
    ap.gcs_heartbeat()
    assert ap.failsafe is None
    _run(ap, 2.5, lambda a: a.gcs_heartbeat() if _k(a) % 400 == 0 else None)
    assert ap.mode is FlightMode.HOLD


@pytest.mark.parametrize(("require", "fires"), [(True, False), (False, True)])
def test_heartbeat_failsafe_only_after_a_first_heartbeat_when_required(
    require: bool, fires: bool
) -> None:
    ap = _air(AutopilotConfig(start_in_air=True, require_gcs_heartbeat=require))
    ap.reposition(np.array([0.0, 0.0, -10.0]))
    _run(ap, 3.5)
    assert (ap.failsafe == FAILSAFE_GCS_HEARTBEAT) is fires
    assert (ap.mode is FlightMode.HOLD) is fires


def test_guided_target_before_mode_switch_is_used_when_recent() -> None:
    ap = _air()
    goal = np.array([2.0, 0.0, -10.0])
    ap.set_position_target(PositionTarget(pos_ned_m=goal))
    assert ap.mode is FlightMode.HOLD  # not applied outside GUIDED
    assert ap.set_mode(FlightMode.GUIDED) is CommandResult.ACCEPTED
    target_pos = ap.current_target.pos_ned_m
    assert target_pos is not None
    np.testing.assert_allclose(target_pos, goal)


def test_intruder_ignores_gcs_setpoints() -> None:
    beh = IntruderBehaviour(kind="random", seed=5)
    cfg = AutopilotConfig(role="intruder", start_in_air=True, intruder=beh)
    a = Autopilot(cfg, AF, np.array([0.0, 8.0, -10.0]), np.random.default_rng(2))
    b = Autopilot(cfg, AF, np.array([0.0, 8.0, -10.0]), np.random.default_rng(2))
    assert a.mode is FlightMode.AUTO and a.armed
    push = PositionTarget(pos_ned_m=np.array([-50.0, 0.0, -3.0]))
    for i in range(2000):
        if i % 20 == 0:
            a.set_position_target(push)
        a.step()
        b.step()
    np.testing.assert_array_equal(a.body.pos_ned_m, b.body.pos_ned_m)
    assert a.ignored_setpoints == 100
    assert a.mode is FlightMode.AUTO and a.failsafe is None


def test_intruder_on_the_ground_takes_off_into_auto() -> None:
    cfg = AutopilotConfig(role="intruder", takeoff_alt_m=4.0)
    ap = Autopilot(cfg, AF, np.array([0.0, 8.0, 0.0]), np.random.default_rng(0))
    assert ap.mode is FlightMode.STANDBY and not ap.armed
    ap.arm()
    ap.takeoff(None)
    _run_until(ap, lambda a: a.mode is FlightMode.AUTO, 8.0)
    assert ap.body.pos_ned_m[2] == pytest.approx(-4.0, abs=0.25)


def test_battery_drains_only_when_armed() -> None:
    ap = _ground()
    _run(ap, 1.0)
    assert ap.battery_remaining_pct == 100.0
    ap2 = _air()
    _run(ap2, 12.0)
    # hover endurance 1200 s: 12 s of hover is 1 %
    assert ap2.battery_remaining_pct == pytest.approx(99.0, abs=0.05)


def test_position_target_validation() -> None:
    with pytest.raises(ValueError, match="pos_ned_m"):
        PositionTarget(pos_ned_m=np.zeros(2))
    with pytest.raises(ValueError, match="yaw_rad"):
        PositionTarget(yaw_rad=math.nan)
    with pytest.raises(ValueError, match="role"):
        AutopilotConfig(role="pilot")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="setpoint_timeout_s"):
        AutopilotConfig(setpoint_timeout_s=0.0)


def test_thrust_governor_keeps_the_next_tick_inside_the_contract() -> None:
    # random attitudes, speeds and thrusts; the governor's collective, split evenly on
    # the motors, is stepped through the real plant and its true acceleration checked
    rng = np.random.default_rng(42)
    ah, av, rho = 2.0, 1.0, 0.97
    hover = AF.params.hover_thrust_n
    violations_without = 0
    checked = 0
    for _ in range(300):
        euler = rng.uniform([-0.12, -0.12, -3.0], [0.12, 0.12, 3.0])
        q = euler_zyx_to_quat(*euler)
        vel = rng.uniform(-3.0, 3.0, 3)
        rates = rng.uniform(-0.3, 0.3, 3)
        rates[2] = 0.0
        now = hover * rng.uniform(0.8, 1.2)
        want = hover * rng.uniform(0.3, 1.7)
        state = BodyState(
            pos_ned_m=np.array([0.0, 0.0, -20.0]),
            vel_ned_m_s=vel,
            acc_ned_m_s2=np.zeros(3),
            quat_wxyz=q,
            rates_frd_rad_s=rates,
            motor_thrust_n=np.full(4, now / 4),
        )
        cmd = govern_collective(
            want, now, tuple(vel), tuple(q), (rates[0], rates[1]), AF, ah, av, rho
        )
        after = step_body(state, np.full(4, cmd / 4), DT, AF)
        raw = step_body(state, np.full(4, want / 4), DT, AF)
        r_raw = float(acceleration_bound_ratio(raw.acc_ned_m_s2, ah, av))
        violations_without += r_raw > 1.0
        # the best any collective can do this tick (a grid through the real plant)
        grid = np.linspace(0.0, 2.0 * hover, 161)
        accs = np.array([step_body(state, np.full(4, t / 4), DT, AF).acc_ned_m_s2 for t in grid])
        best = float(acceleration_bound_ratio(accs, ah, av).min())
        r = float(acceleration_bound_ratio(after.acc_ned_m_s2, ah, av))
        assert r <= max(rho, best) + 5e-3, (r, best, euler, vel, rates)
        if best < rho - 0.01:
            checked += 1
        if r_raw <= rho - 5e-3:
            assert cmd == want  # leaves admissible commands alone
    assert violations_without > 50 and checked > 100


def test_ardupilot_order_guided_then_arm_then_takeoff_stays_guided() -> None:
    """ArduCopter semantics: mode GUIDED on the ground, arm, takeoff, and GUIDED after it."""
    import numpy as np

    from vehicle_sim.airframe import Airframe
    from vehicle_sim.autopilot import Autopilot, AutopilotConfig, CommandResult, FlightMode

    ap = Autopilot(
        AutopilotConfig(guided_on_ground=True), Airframe(), np.zeros(3), np.random.default_rng(0)
    )
    assert ap.set_mode(FlightMode.GUIDED) is CommandResult.ACCEPTED
    assert ap.arm() is CommandResult.ACCEPTED
    assert ap.mode is FlightMode.GUIDED
    assert ap.takeoff(5.0) is CommandResult.ACCEPTED
    for _ in range(int(12 * ap.airframe.physics_rate_hz)):
        ap.step()
    assert abs(float(ap.body.pos_ned_m[2]) + 5.0) < 0.3
    assert ap.mode is FlightMode.GUIDED


def test_px4_semantics_refuse_guided_while_disarmed() -> None:
    import numpy as np

    from vehicle_sim.airframe import Airframe
    from vehicle_sim.autopilot import Autopilot, AutopilotConfig, CommandResult, FlightMode

    ap = Autopilot(AutopilotConfig(), Airframe(), np.zeros(3), np.random.default_rng(0))
    assert ap.set_mode(FlightMode.GUIDED) is CommandResult.DENIED


def _fly_leg(rate_hz: float, seconds: float = 6.0) -> np.ndarray:
    """Positions at 0.1 s of the autopilot on the 6-DOF plant at ``rate_hz``, flying a
    moving target (2 m/s north for 3 s, then 2 m/s east) with velocity feed-forward."""
    pilot = Autopilot(
        AutopilotConfig(start_in_air=True),
        Airframe(physics_rate_hz=rate_hz),
        ALT.copy(),
        np.random.default_rng(0),
    )
    pilot.set_mode(FlightMode.GUIDED)
    ticks = round(0.1 * rate_hz)
    out = []
    for k in range(round(seconds / 0.1)):
        t = 0.1 * k
        north, east = 2.0 * min(t, 3.0), 2.0 * max(t - 3.0, 0.0)
        vel = np.array([2.0, 0.0, 0.0]) if t < 3.0 else np.array([0.0, 2.0, 0.0])
        pilot.set_position_target(
            PositionTarget(pos_ned_m=np.array([north, east, ALT[2]]), vel_ned_m_s=vel)
        )
        for _ in range(ticks):
            pilot.step()
        out.append(pilot.body.pos_ned_m.copy())
    return np.array(out)


def test_the_plant_converges_at_first_order_in_its_rate() -> None:
    # the tick is semi-implicit with controls held over it (module vehicle_sim.physics): a
    # first-order method, so halving the tick halves the path's difference to the limit.
    # Richardson: the path at 200 Hz is within 2 |p200 - p400| of the continuous one.
    paths = {hz: _fly_leg(hz) for hz in (200.0, 400.0, 800.0)}
    d_200 = float(np.abs(paths[200.0] - paths[400.0]).max())
    d_400 = float(np.abs(paths[400.0] - paths[800.0]).max())
    assert d_200 > 0.0
    assert 1.8 <= d_200 / d_400 <= 2.2, (d_200, d_400)
