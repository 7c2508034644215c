"""The thesis' intruder model (Eq. 3.16) on the linearised quadrotor, its inputs as the
bounded disturbance (issue 18 point 5): :func:`gcs.core.disturbance.sound_input_disturbance`
is sound in the same continuous-time sense as the double integrator's set -- every
trajectory of the continuous-time model under inputs that change within a step stays in
the predicted sets -- and it is the double integrator's closed form for that model.

The same Monte Carlo as ``test_prediction.py``: adversarial input families (a fresh
boundary point every sub-step, bang-bang, constant, support-optimal), integrated exactly
over 20 sub-steps per step.
"""

from __future__ import annotations

import numpy as np
import pytest

from gcs.core.disturbance import sound_acceleration_disturbance, sound_input_disturbance
from gcs.core.models import double_integrator3_continuous, quadrotor12, quadrotor12_continuous
from gcs.core.prediction import DelayedStatePredictor
from tests.helpers.quadrotor_flights import DT_S, STEPS, fly, input_shape, inputs, unit


@pytest.mark.parametrize("dt_s", [0.01, 0.1, 0.5])
def test_the_double_integrator_is_the_closed_form(dt_s: float) -> None:
    a_c, b_c = double_integrator3_continuous()
    qa = np.diag([4.0, 4.0, 1.0])
    got = sound_input_disturbance(a_c, b_c, qa, dt_s).shape
    want = sound_acceleration_disturbance(qa, dt_s).shape
    np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-15)


def test_continuous_input_trajectories_stay_in_the_quadrotor_sets() -> None:
    rng = np.random.default_rng(3016)
    a_c, b_c = quadrotor12_continuous()
    qu = input_shape()
    a, _ = quadrotor12(DT_S)
    pred = DelayedStatePredictor(a, None, sound_input_disturbance(a_c, b_c, qu, DT_S))
    x0 = np.array([5.0, -3.0, -10.0, 1.5, -0.5, 0.2, 0.1, -0.05, 0.3, 0.4, -0.2, 0.1])
    u, ldirs_all, horizon = inputs(rng, qu, a_c, b_c)
    xs = fly(x0, u, a_c, b_c)
    dirs = unit(np.random.default_rng(7), 256, 12)
    sets = pred.predict(x0, STEPS)
    for n in range(1, STEPS + 1):
        rho = np.asarray(pred.support(x0, n, dirs))
        excess = xs[:, n] @ dirs.T - rho[None, :]
        assert excess.max() <= 1e-9 * (1.0 + np.abs(rho).max()), f"step {n}: {excess.max()}"
        assert np.all(sets[n - 1].contains(xs[:, n], tol=1e-7)), f"step {n}: ellipsoid"
    # the support-optimal trajectories, each in its own direction at its own horizon: inside,
    # and near the boundary (the set is not grossly conservative)
    own = horizon > 0
    steps, ldirs = horizon[own], ldirs_all[own]
    rho_own = pred.support_many(x0, steps, ldirs)
    reached = np.einsum("ti,ti->t", xs[own, steps], ldirs)
    assert np.all(reached <= rho_own + 1e-9 * (1.0 + np.abs(rho_own)))
    powers = np.stack([np.linalg.matrix_power(a, n) for n in range(STEPS + 1)])
    centre = np.einsum("ti,tij,j->t", ldirs, powers[steps], x0)
    ratio = (reached - centre) / (rho_own - centre)
    assert ratio.min() > 0.8, ratio.min()
    assert np.median(ratio) > 0.95, np.median(ratio)
