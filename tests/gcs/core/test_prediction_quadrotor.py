"""The thesis' intruder model (Eq. 3.16) on the linearised quadrotor, its inputs as the
bounded disturbance (issue 18 point 5): :func:`gcs.core.prediction.sound_input_disturbance`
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
import scipy.linalg

from gcs.core.models import double_integrator3_continuous, quadrotor12, quadrotor12_continuous
from gcs.core.mpc import MPCConfig
from gcs.core.prediction import (
    DelayedStatePredictor,
    sound_acceleration_disturbance,
    sound_input_disturbance,
)

DT_S = 0.1
SUBSTEPS = 20
STEPS = 5
N_TRAJ = 2000


def _input_shape() -> np.ndarray:
    """The airframe's thrust and torque deviation box (the controlled drone's, as a known
    airframe of the intruder), in its outer ellipsoid ``4 diag(u_max^2)``."""
    _, _, u_lo, u_hi = MPCConfig().bounds()
    u_max = np.maximum(np.abs(u_lo), np.abs(u_hi))
    return 4.0 * np.diag(u_max**2)


@pytest.mark.parametrize("dt_s", [0.01, 0.1, 0.5])
def test_the_double_integrator_is_the_closed_form(dt_s: float) -> None:
    a_c, b_c = double_integrator3_continuous()
    qa = np.diag([4.0, 4.0, 1.0])
    got = sound_input_disturbance(a_c, b_c, qa, dt_s).shape
    want = sound_acceleration_disturbance(qa, dt_s).shape
    np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-15)


def _unit(rng: np.random.Generator, count: int, dim: int) -> np.ndarray:
    d = rng.normal(size=(count, dim))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def _inputs(
    rng: np.random.Generator, qu: np.ndarray, a_c: np.ndarray, b_c: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """u[t, k, s, :] in E(0, Qu): four families, a quarter each; for the support-optimal
    one also its direction (count, 12) and horizon (count,)."""
    chol = np.linalg.cholesky(qu)
    m = b_c.shape[1]
    family = np.arange(N_TRAJ) % 4
    u = np.empty((N_TRAJ, STEPS, SUBSTEPS, m))
    n0 = int(np.sum(family == 0))
    u[family == 0] = (_unit(rng, n0 * STEPS * SUBSTEPS, m) @ chol.T).reshape(n0, STEPS, SUBSTEPS, m)
    n1 = int(np.sum(family == 1))
    d1 = (_unit(rng, n1 * STEPS, m) @ chol.T).reshape(n1, STEPS, 1, m)
    sign = np.where(np.arange(SUBSTEPS) < SUBSTEPS // 2, 1.0, -1.0)[None, None, :, None]
    u[family == 1] = d1 * sign
    n2 = int(np.sum(family == 2))
    u[family == 2] = (_unit(rng, n2 * STEPS, m) @ chol.T).reshape(n2, STEPS, 1, m)
    # support-optimal for (l, n*): u(s) = Qu m(s) / sqrt(m' Qu m), m(s) = B' e^{A'(T - s)} l
    n3 = int(np.sum(family == 3))
    dirs3 = _unit(rng, n3, a_c.shape[0])
    horizon3 = rng.integers(1, STEPS + 1, size=n3)
    h = DT_S / SUBSTEPS
    s_mid = (np.arange(STEPS * SUBSTEPS) + 0.5) * h
    taus = np.arange(STEPS * SUBSTEPS) * h + 0.5 * h  # every T - s on the grid
    exps = np.stack([scipy.linalg.expm(a_c.T * tau) for tau in taus])
    u3 = np.zeros((n3, STEPS * SUBSTEPS, m))
    for i in range(n3):
        remaining = horizon3[i] * DT_S - s_mid
        live = remaining > 0
        idx = np.rint((remaining[live] - 0.5 * h) / h).astype(int)
        mvec = np.einsum("ij,tjk,k->ti", b_c.T, exps[idx], dirs3[i])
        qm = mvec @ qu
        norm = np.sqrt(np.einsum("ti,ti->t", qm, mvec))
        u3[i, live] = qm / np.maximum(norm, 1e-300)[:, None]
        u3[i, ~live] = u3[i, live][-1]
    u[family == 3] = u3.reshape(n3, STEPS, SUBSTEPS, m)
    dirs = np.zeros((N_TRAJ, a_c.shape[0]))
    horizon = np.full(N_TRAJ, -1)
    dirs[family == 3], horizon[family == 3] = dirs3, horizon3
    return u, dirs, horizon


def _fly(x0: np.ndarray, u: np.ndarray, a_c: np.ndarray, b_c: np.ndarray) -> np.ndarray:
    """Exact integration of x' = A_c x + B_c u, u constant on each sub-step: (count, STEPS+1, n)."""
    n, m = b_c.shape
    h = DT_S / SUBSTEPS
    block = np.zeros((n + m, n + m))
    block[:n, :n], block[:n, n:] = a_c, b_c
    e = scipy.linalg.expm(block * h)
    phi, gam = e[:n, :n], e[:n, n:]
    xs = np.empty((N_TRAJ, STEPS + 1, n))
    x = np.tile(x0, (N_TRAJ, 1))
    xs[:, 0] = x
    for k in range(STEPS):
        for s in range(SUBSTEPS):
            x = x @ phi.T + u[:, k, s] @ gam.T
        xs[:, k + 1] = x
    return xs


def test_continuous_input_trajectories_stay_in_the_quadrotor_sets() -> None:
    rng = np.random.default_rng(3016)
    a_c, b_c = quadrotor12_continuous()
    qu = _input_shape()
    a, _ = quadrotor12(DT_S)
    pred = DelayedStatePredictor(a, None, sound_input_disturbance(a_c, b_c, qu, DT_S))
    x0 = np.array([5.0, -3.0, -10.0, 1.5, -0.5, 0.2, 0.1, -0.05, 0.3, 0.4, -0.2, 0.1])
    u, ldirs_all, horizon = _inputs(rng, qu, a_c, b_c)
    xs = _fly(x0, u, a_c, b_c)
    dirs = _unit(np.random.default_rng(7), 256, 12)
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
