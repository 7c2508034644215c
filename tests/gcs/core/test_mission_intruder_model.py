"""The intruder model as a mission option (issue 18 point 5): ``intruder_model="quadrotor12"``
predicts an intruder as the thesis' linearised quadrotor (Eq. 3.16) with our airframe's
input bounds and its unmeasured tilt and rates anywhere within our boxes. The sets a
mission plans with hold every continuous-time trajectory of such an intruder; and they are
so large that the thesis avoidance finds no plan: the drone holds, safely."""

from __future__ import annotations

import numpy as np
import pytest

from gcs.core.mission import IntruderMeasurement, MissionConfig, MissionCore
from gcs.core.models import quadrotor12_continuous
from gcs.experiments.loop import run_avoidance
from tests.helpers.quadrotor_flights import STEPS, fly, input_shape, inputs


@pytest.mark.parametrize("estimator", ["delayed_state", "initial_condition"])
def test_the_sets_hold_a_quadrotor_intruder_whose_tilt_is_not_measured(estimator: str) -> None:
    rng = np.random.default_rng(316)
    core = MissionCore(
        MissionConfig(intruder_model="quadrotor12", estimator=estimator, horizon_steps=STEPS)
    )
    a_c, b_c = quadrotor12_continuous()
    for _ in range(4):
        # tilt and rates somewhere in the boxes; the GCS measures position and velocity
        x0 = np.zeros(12)
        x0[:3] = rng.uniform(-10.0, 10.0, 3)
        x0[3:6] = rng.uniform(-2.0, 2.0, 3)
        x0[6:8] = rng.uniform(-0.35, 0.35, 2)
        x0[9:12] = rng.uniform(-3.0, 3.0, 3)
        u, _, _ = inputs(rng, input_shape(), a_c, b_c)
        truth = fly(x0, u, a_c, b_c)  # (trajectories, STEPS + 1, 12)
        core._tracks.clear()
        meas = IntruderMeasurement(sysid=2, state=x0[:6].copy(), step=0)
        centers, shapes, support = core.intruder_sets(meas, np.arange(1, STEPS + 1))
        for j in range(STEPS):
            d = truth[:, j + 1, :3] - centers[j]
            inside = np.einsum("ti,ti->t", d, np.linalg.solve(shapes[j], d.T).T)
            assert inside.max() <= 1.0 + 1e-7, (j, inside.max())
        # the half-spaces' offsets (exact supports) bound the truth too
        normals = np.tile([0.6, 0.8, 0.0], (STEPS, 1))
        rho = support(normals)
        reach = np.einsum("tji,ji->tj", truth[:, 1:, :3], normals)
        assert np.all(reach <= rho[None, :] + 1e-9 * (1.0 + np.abs(rho)))


def test_output_measurements_of_a_tilted_quadrotor_are_held_from_the_first_set() -> None:
    """Algorithm 2 with the quadrotor model: the first set combines the noise ball around
    the measured position with the unmeasured tilt box; an intruder at the edge of both
    (noise on the ball, tilt and rates at 0.97 of their limits) is inside, and so are its
    continuous-time flights."""
    rng = np.random.default_rng(2316)
    noise = 0.2
    core = MissionCore(
        MissionConfig(
            intruder_model="quadrotor12",
            estimator="delayed_output",
            position_noise_m=noise,
            horizon_steps=STEPS,
        )
    )
    a_c, b_c = quadrotor12_continuous()
    x0 = np.zeros(12)
    x0[:3] = (3.0, -2.0, -10.0)
    x0[6:8] = 0.97 * 0.35
    x0[9:11] = 0.97 * 3.0
    z = x0[:6].copy()
    z[:3] += noise * np.array([1.0, 0.0, 0.0])  # the measurement at the noise ball's edge
    # the filter's X0 from that one measurement holds the true state, tilt and rates too
    assert core._output_x0(z).contains(x0)
    u, _, _ = inputs(rng, input_shape(), a_c, b_c)
    truth = fly(x0, u, a_c, b_c)
    meas = IntruderMeasurement(sysid=2, state=z, step=0)
    centers, shapes, _ = core.intruder_sets(meas, np.arange(1, STEPS + 1))
    for j in range(STEPS):
        d = truth[:, j + 1, :3] - centers[j]
        inside = np.einsum("ti,ti->t", d, np.linalg.solve(shapes[j], d.T).T)
        assert inside.max() <= 1.0 + 1e-7, (j, inside.max())


def test_the_thesis_avoidance_with_it_finds_no_plan_and_holds() -> None:
    m = run_avoidance(1, 1, intruder_model="quadrotor12", max_steps=60).metrics
    assert m["intruder_model"] == "quadrotor12"
    assert m["infeasible_steps"] == m["steps"]  # every step flew the fallback
    assert m["path_length_m"] < 0.5  # it holds at its start
    assert m["collision"] is False and m["containment_rate"] == 1.0


def test_the_model_is_validated() -> None:
    with pytest.raises(ValueError, match="intruder_model"):
        MissionConfig(intruder_model="point_mass")  # type: ignore[arg-type]
    assert MissionConfig().intruder_model == "double_integrator"  # the default stays
