"""The MPC's terminal set (issue 18 point 4, thesis Eq. 3.7 ``M_N x_N <= V_N``):
``terminal="stop"`` ends every plan the solver returns at rest and level (yaw free);
when no plan can end there the step is not solved and the fresh fallback flies."""

from __future__ import annotations

import numpy as np
import pytest

from gcs.core.mission import MissionConfig
from gcs.core.mpc import AvoidanceMPC, MPCConfig, MPCStatus, TrackingMPC
from gcs.core.safety import HalfSpaces
from tests.helpers.mpc_instances import moving_state

MODELS = ("quadrotor12", "double_integrator3")


def _moving(nx: int, rng: np.random.Generator) -> np.ndarray:
    """A state flying at up to 2.5 m/s per axis, anywhere within 20 m; the quadrotor also
    tilted and rotating (yaw rate too)."""
    return moving_state(rng, nx, pos_m=20.0, vel_m_s=2.5, tilt_rad=0.2, rate_rad_s=1.0, yaw=False)


@pytest.mark.parametrize("model", MODELS)
def test_every_solved_plan_ends_in_the_stop_set(model: str) -> None:
    rng = np.random.default_rng(18)
    stop = AvoidanceMPC(MPCConfig(model=model, horizon_steps=20, terminal="stop"))
    none = AvoidanceMPC(MPCConfig(model=model, horizon_steps=20))
    idx = stop.config.stop_states
    free_ends = []
    for _ in range(20):
        x0 = _moving(stop.nx, rng)
        x_ref = stop.state_reference(rng.uniform(-40.0, 40.0, 3))
        res = stop.solve(x0, x_ref, [])
        assert res.status is MPCStatus.SOLVED
        x_n = res.plan_states[-1]
        assert np.abs(x_n[idx]).max() <= 1e-6, x_n[idx]
        # the plan stays in the state boxes on its way there (the bounded states)
        x_lo, x_hi, _, _ = stop.config.bounds()
        boxed = x_hi > x_lo
        plan = res.plan_states[1:, boxed]
        assert np.all(plan <= x_hi[boxed] + 1e-6) and np.all(plan >= x_lo[boxed] - 1e-6)
        free_ends.append(np.abs(none.solve(x0, x_ref, []).plan_states[-1][idx]).max())
    assert max(free_ends) > 0.5  # without it the plans end moving: the rows bite
    assert stop.solver_constructions == 1


@pytest.mark.parametrize("model", MODELS)
def test_no_plan_can_stop_within_a_short_horizon_so_the_fallback_flies(model: str) -> None:
    """At the 3 m/s cap the drone needs 15 steps to stop (MissionConfig.stopping_steps);
    in 5 it cannot: the QP is infeasible, and what flies is the braking fallback from x_0."""
    ctrl = AvoidanceMPC(MPCConfig(model=model, horizon_steps=5, terminal="stop"))
    x0 = np.zeros(ctrl.nx)
    x0[3] = 3.0
    res = ctrl.solve(x0, ctrl.state_reference(np.array([50.0, 0.0, 0.0])), [])
    assert not res.status.ok and res.fallback
    _, inputs = ctrl.fallback_plan(x0)
    np.testing.assert_array_equal(res.u0, inputs[0])
    # slow enough, the same horizon holds a stop
    x0[3] = 0.3
    assert ctrl.solve(x0, ctrl.state_reference(np.array([50.0, 0.0, 0.0])), []).status.ok


def test_tracking_plans_end_at_rest_too() -> None:
    ctrl = TrackingMPC(MPCConfig(model="double_integrator3", horizon_steps=20, terminal="stop"))
    x0 = np.array([0.0, 0.0, -10.0, 2.0, 0.0, 0.0])
    ref = np.tile([30.0, 0.0, -10.0], (21, 1))
    behind = HalfSpaces(normals=np.tile([-1.0, 0.0, 0.0], (20, 1)), offsets=np.full(20, -25.0))
    res = ctrl.solve(x0, ref, [behind])
    assert res.status.ok
    assert np.abs(res.plan_states[-1][3:6]).max() <= 1e-6


def test_the_mission_carries_the_terminal_set_to_its_mpc() -> None:
    assert MissionConfig(terminal="stop").mpc_config().terminal == "stop"
    assert MissionConfig().mpc_config().terminal == "none"  # the default stays
    with pytest.raises(ValueError, match="terminal"):
        MissionConfig(terminal="stop", mpc=MPCConfig(horizon_steps=9))
    with pytest.raises(ValueError, match="terminal"):
        MPCConfig(terminal="rest")  # type: ignore[arg-type]
