"""The intruder's guidance and its acceleration contract with the GCS (acceptance 2)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.thesis import (
    INTRUDER_MAX_ACC_H_M_S2,
    INTRUDER_MAX_ACC_V_M_S2,
    INTRUDER_START_NED_M,
    INTRUDER_WAYPOINTS_NED_M,
)
from vehicle_sim.airframe import Airframe
from vehicle_sim.autopilot import Autopilot, AutopilotConfig, FlightMode
from vehicle_sim.intruder import (
    IntruderBehaviour,
    IntruderGuidance,
    acceleration_bound_ratio,
    fly_kinematic,
)

AF = Airframe()
START = np.array(INTRUDER_START_NED_M)


def _fly_plant(beh: IntruderBehaviour, seconds: float) -> tuple[np.ndarray, np.ndarray, Autopilot]:
    """Fly the intruder in the 6-DOF plant; true acceleration and position at every tick."""
    cfg = AutopilotConfig(role="intruder", start_in_air=True, intruder=beh)
    ap = Autopilot(cfg, AF, START, np.random.default_rng(11))
    n = round(seconds * AF.physics_rate_hz)
    acc = np.empty((n, 3))
    pos = np.empty((n, 3))
    for i in range(n):
        ap.step()
        body = ap.body
        acc[i] = body.acc_ned_m_s2
        pos[i] = body.pos_ned_m
        assert ap.mode is FlightMode.AUTO
    return acc, pos, ap


def test_contract_holds_at_every_tick_over_a_5_minute_random_flight() -> None:
    beh = IntruderBehaviour(kind="random", seed=2024)
    acc, pos, _ = _fly_plant(beh, 300.0)  # 120 000 ticks
    ratio = acceleration_bound_ratio(acc, beh.max_acc_h_m_s2, beh.max_acc_v_m_s2)
    assert ratio.max() <= 1.0, ratio.max()
    # the flight exercises the bound (not a hover) and stays in its box
    assert ratio.max() > 0.6 and np.mean(ratio) > 0.2
    span = beh.random_radius_m + 10.0
    assert np.all(np.abs(pos[:, :2] - START[:2]) < span)
    assert np.all(pos[:, 2] < 0.0)


def test_contract_holds_along_the_thesis_waypoints_and_they_are_reached() -> None:
    beh = IntruderBehaviour()
    assert beh.waypoints_ned_m == INTRUDER_WAYPOINTS_NED_M
    assert (beh.max_acc_h_m_s2, beh.max_acc_v_m_s2) == (
        INTRUDER_MAX_ACC_H_M_S2,
        INTRUDER_MAX_ACC_V_M_S2,
    )
    acc, pos, ap = _fly_plant(beh, 55.0)
    ratio = acceleration_bound_ratio(acc, beh.max_acc_h_m_s2, beh.max_acc_v_m_s2)
    assert ratio.max() <= 1.0, ratio.max()
    # passes near every waypoint and stops at the last one
    for wp in INTRUDER_WAYPOINTS_NED_M[:-1]:
        assert np.min(np.linalg.norm(pos - np.array(wp), axis=1)) < beh.acceptance_radius_m + 0.5
    assert np.linalg.norm(pos[-1] - np.array(INTRUDER_WAYPOINTS_NED_M[-1])) < 0.3
    assert np.linalg.norm(ap.body.vel_ned_m_s) < 0.1


def test_contract_holds_for_near_step_commands_at_95_percent_of_the_bound() -> None:
    # the well-damped attitude loop follows even near-step commands without overshoot
    beh = IntruderBehaviour(kind="random", seed=7, margin=0.95, max_jerk_m_s3=50.0)
    acc, _, _ = _fly_plant(beh, 60.0)
    ratio = acceleration_bound_ratio(acc, beh.max_acc_h_m_s2, beh.max_acc_v_m_s2)
    assert ratio.max() <= 1.0, ratio.max()
    assert ratio.max() > 0.9


@settings(max_examples=30, deadline=None)
@given(
    kind=st.sampled_from(["waypoints", "line", "circle", "random"]),
    seed=st.integers(0, 2**31 - 1),
    loop=st.booleans(),
    margin=st.floats(0.3, 0.95),
    jerk=st.floats(0.2, 20.0),
    dt_s=st.sampled_from([0.0025, 0.02, 0.1]),
)
def test_commanded_acceleration_stays_in_the_margin_and_is_jerk_limited(
    kind: str, seed: int, loop: bool, margin: float, jerk: float, dt_s: float
) -> None:
    beh = IntruderBehaviour(
        kind=kind,  # type: ignore[arg-type]
        seed=seed,
        loop=loop,
        margin=margin,
        max_jerk_m_s3=jerk,
        radius_m=8.0,
    )
    g = IntruderGuidance(beh, START, np.random.default_rng(seed))
    _, _, _, acc = fly_kinematic(g, START, 20.0, dt_s)
    ratio = acceleration_bound_ratio(acc, beh.max_acc_h_m_s2, beh.max_acc_v_m_s2)
    assert ratio.max() <= margin * (1 + 1e-12)
    steps = np.linalg.norm(np.diff(np.vstack([np.zeros(3), acc]), axis=0), axis=1)
    assert steps.max() <= jerk * dt_s * (1 + 1e-9) + 1e-12


def test_kinematic_waypoint_flight_reaches_the_thesis_end_point() -> None:
    g = IntruderGuidance(IntruderBehaviour(), START, np.random.default_rng(0))
    _, pos, vel, _ = fly_kinematic(g, START, 60.0, 0.1)
    assert np.linalg.norm(pos[-1] - np.array(INTRUDER_WAYPOINTS_NED_M[-1])) < 0.3
    speed = np.linalg.norm(vel, axis=1)
    assert speed.max() <= IntruderBehaviour().cruise_m_s * 1.05


def test_kinematic_flight_integrates_its_accelerations_exactly() -> None:
    """The float loop of fly_kinematic is the exact ZOH double integrator of the
    accelerations it reports (p+ = p + v dt + a dt^2 / 2, v+ = v + a dt), from the start
    velocity given; a non-finite start is refused."""
    g = IntruderGuidance(IntruderBehaviour(kind="random"), START, np.random.default_rng(3))
    dt = 0.005
    v0 = np.array([0.5, -0.2, 0.1])
    _, pos, vel, acc = fly_kinematic(g, START, 5.0, dt, start_vel_ned_m_s=v0)
    np.testing.assert_array_equal(vel[0], v0)
    np.testing.assert_allclose(vel[1:], vel[:-1] + acc * dt, rtol=0, atol=1e-12)
    np.testing.assert_allclose(
        pos[1:], pos[:-1] + vel[:-1] * dt + 0.5 * dt**2 * acc, rtol=0, atol=1e-12
    )
    with pytest.raises(ValueError, match="start_vel"):
        fly_kinematic(g, START, 1.0, dt, start_vel_ned_m_s=np.array([np.nan, 0.0, 0.0]))


def test_circle_converges_to_its_radius_at_a_capped_speed() -> None:
    center = (5.0, 5.0, -12.0)
    beh = IntruderBehaviour(kind="circle", center_ned_m=center, radius_m=6.0, cruise_m_s=5.0)
    g = IntruderGuidance(beh, START, np.random.default_rng(0))
    _, pos, vel, _ = fly_kinematic(g, START, 90.0, 0.05)
    tail = slice(-400, None)
    rho = np.linalg.norm(pos[tail, :2] - np.array(center[:2]), axis=1)
    assert np.max(np.abs(rho - 6.0)) < 0.5
    assert np.max(np.abs(pos[tail, 2] - center[2])) < 0.2
    v_cap = math.sqrt(0.6 * beh.margin * beh.max_acc_h_m_s2 * 6.0)
    assert np.max(np.linalg.norm(vel[tail, :2], axis=1)) == pytest.approx(v_cap, rel=0.1)


def test_line_with_loop_shuttles_between_its_ends() -> None:
    end = (-20.0, 8.0, -10.0)
    beh = IntruderBehaviour(kind="line", waypoints_ned_m=(end,), loop=True)
    g = IntruderGuidance(beh, START, np.random.default_rng(0))
    _, pos, _, _ = fly_kinematic(g, START, 60.0, 0.1)
    d_end = np.linalg.norm(pos - np.array(end), axis=1)
    d_start = np.linalg.norm(pos - START, axis=1)
    arrive_end = int(np.argmax(d_end < 0.5))
    assert arrive_end > 0
    assert np.any(d_start[arrive_end:] < 0.5)  # and back again


def test_random_path_is_reproducible_by_seed() -> None:
    def path(seed: int, rng_seed: int) -> np.ndarray:
        beh = IntruderBehaviour(kind="random", seed=seed)
        g = IntruderGuidance(beh, START, np.random.default_rng(rng_seed))
        return fly_kinematic(g, START, 30.0, 0.1)[1]

    np.testing.assert_array_equal(path(3, 0), path(3, 99))
    assert np.max(np.abs(path(3, 0) - path(4, 0))) > 1.0


def test_random_path_without_seed_draws_from_the_given_generator() -> None:
    beh = IntruderBehaviour(kind="random")
    a = fly_kinematic(IntruderGuidance(beh, START, np.random.default_rng(1)), START, 20.0, 0.1)[1]
    b = fly_kinematic(IntruderGuidance(beh, START, np.random.default_rng(1)), START, 20.0, 0.1)[1]
    c = fly_kinematic(IntruderGuidance(beh, START, np.random.default_rng(2)), START, 20.0, 0.1)[1]
    np.testing.assert_array_equal(a, b)
    assert np.max(np.abs(a - c)) > 1.0


def test_time_must_not_go_backwards() -> None:
    g = IntruderGuidance(IntruderBehaviour(), START, np.random.default_rng(0))
    g.acceleration(1.0, START, np.zeros(3))
    with pytest.raises(ValueError, match="backwards"):
        g.acceleration(0.5, START, np.zeros(3))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"kind": "spiral"}, "kind"),
        ({"margin": 1.0}, "margin"),
        ({"max_acc_h_m_s2": 0.0}, "max_acc_h_m_s2"),
        ({"kind": "line", "waypoints_ned_m": ()}, "waypoint"),
        ({"waypoints_ned_m": ((0.0, 1.0),)}, "waypoints_ned_m"),
        ({"cruise_m_s": math.inf}, "cruise_m_s"),
    ],
)
def test_behaviour_validation(kwargs: dict[str, object], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        IntruderBehaviour(**kwargs)  # type: ignore[arg-type]


def test_bound_ratio_matches_the_ellipsoid_definition() -> None:
    rng = np.random.default_rng(5)
    a = rng.normal(size=(100, 3))
    qa = np.diag([2.0**2, 2.0**2, 1.0**2])
    expected = np.sqrt(np.einsum("ij,jk,ik->i", a, np.linalg.inv(qa), a))
    np.testing.assert_allclose(acceleration_bound_ratio(a, 2.0, 1.0), expected)
    assert IntruderBehaviour().qa_diag_m2_s4 == (4.0, 4.0, 1.0)
