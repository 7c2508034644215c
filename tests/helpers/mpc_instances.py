"""Random instances of problem 3.10 for the MPC tests: a moving drone, a goal, and planes
between them that the unconstrained plan would cross."""

from __future__ import annotations

import numpy as np

from gcs.core.mpc import LinearMPC
from gcs.core.safety import HalfSpaces


def random_instance(
    rng: np.random.Generator, ctrl: LinearMPC, n_hs: int
) -> tuple[np.ndarray, np.ndarray, list[HalfSpaces]]:
    """x_0 (near the origin, moving up to 1 m/s per axis; the quadrotor slightly tilted and
    rotating), the state reference of a goal 5-15 m away, and ``n_hs`` planes between the
    two, facing the drone, 0.2-1.5 m ahead of it."""
    n_h, nx = ctrl.config.horizon_steps, ctrl.nx
    x0 = np.zeros(nx)
    x0[:3] = rng.uniform(-5, 5, 3)
    x0[3:6] = rng.uniform(-1, 1, 3)
    if nx == 12:
        x0[6:9] = rng.uniform(-0.1, 0.1, 3)
        x0[9:12] = rng.uniform(-0.3, 0.3, 3)
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    goal = x0[:3] + rng.uniform(5, 15) * direction
    x_ref = ctrl.state_reference(goal)
    hs = []
    for _ in range(n_hs):
        # a plane between the drone and its goal (normal facing the drone): active
        a = -direction + 0.4 * rng.normal(size=3)
        a /= np.linalg.norm(a)
        gap = a @ x0[:3] - a @ goal
        s = rng.uniform(0.2, min(1.5, 0.2 + max(gap, 0.0) * 0.5))
        offsets = a @ x0[:3] - s + rng.uniform(-0.2, 0.0, n_h)
        hs.append(HalfSpaces(normals=np.tile(a, (n_h, 1)), offsets=offsets))
    return x0, x_ref, hs
