"""Continuous-time flights of the linearised quadrotor under bounded inputs that change
within a step, for the Monte Carlo tests of its sound sets (thesis Eq. 3.16 with the input
as the disturbance): four input families, integrated exactly over ``SUBSTEPS`` sub-steps."""

from __future__ import annotations

import numpy as np
import scipy.linalg

from gcs.core.mpc import MPCConfig

DT_S = 0.1
SUBSTEPS = 20
STEPS = 5
N_TRAJ = 2000


def input_shape() -> np.ndarray:
    """The airframe's thrust and torque deviation box (the controlled drone's, as a known
    airframe of the intruder), in its outer ellipsoid ``4 diag(u_max^2)``."""
    _, _, u_lo, u_hi = MPCConfig().bounds()
    u_max = np.maximum(np.abs(u_lo), np.abs(u_hi))
    return 4.0 * np.diag(u_max**2)


def unit(rng: np.random.Generator, count: int, dim: int) -> np.ndarray:
    d = rng.normal(size=(count, dim))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def inputs(
    rng: np.random.Generator, qu: np.ndarray, a_c: np.ndarray, b_c: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """u[t, k, s, :] in E(0, Qu): four families, a quarter each; for the support-optimal
    one also its direction (count, 12) and horizon (count,)."""
    chol = np.linalg.cholesky(qu)
    m = b_c.shape[1]
    family = np.arange(N_TRAJ) % 4
    u = np.empty((N_TRAJ, STEPS, SUBSTEPS, m))
    n0 = int(np.sum(family == 0))
    u[family == 0] = (unit(rng, n0 * STEPS * SUBSTEPS, m) @ chol.T).reshape(n0, STEPS, SUBSTEPS, m)
    n1 = int(np.sum(family == 1))
    d1 = (unit(rng, n1 * STEPS, m) @ chol.T).reshape(n1, STEPS, 1, m)
    sign = np.where(np.arange(SUBSTEPS) < SUBSTEPS // 2, 1.0, -1.0)[None, None, :, None]
    u[family == 1] = d1 * sign
    n2 = int(np.sum(family == 2))
    u[family == 2] = (unit(rng, n2 * STEPS, m) @ chol.T).reshape(n2, STEPS, 1, m)
    # support-optimal for (l, n*): u(s) = Qu m(s) / sqrt(m' Qu m), m(s) = B' e^{A'(T - s)} l
    n3 = int(np.sum(family == 3))
    dirs3 = unit(rng, n3, a_c.shape[0])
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


def fly(x0: np.ndarray, u: np.ndarray, a_c: np.ndarray, b_c: np.ndarray) -> np.ndarray:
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
