"""Random instances of problem 3.10 for the MPC tests: a moving drone, a goal, and planes
between them that the unconstrained plan would cross."""

from __future__ import annotations

import numpy as np

from gcs.core.mpc import LinearMPC
from gcs.core.safety import HalfSpaces


def moving_state(
    rng: np.random.Generator,
    nx: int,
    *,
    pos_m: float,
    vel_m_s: float,
    tilt_rad: float,
    rate_rad_s: float,
    yaw: bool = True,
) -> np.ndarray:
    """A state within ``pos_m`` of the origin and moving at up to ``vel_m_s`` per axis; the
    quadrotor (``nx == 12``) also tilted by up to ``tilt_rad`` in roll, pitch and (with
    ``yaw``) yaw, and rotating at up to ``rate_rad_s`` about each axis."""
    x = np.zeros(nx)
    x[:3] = rng.uniform(-pos_m, pos_m, 3)
    x[3:6] = rng.uniform(-vel_m_s, vel_m_s, 3)
    if nx == 12:
        n_att = 3 if yaw else 2
        x[6 : 6 + n_att] = rng.uniform(-tilt_rad, tilt_rad, n_att)
        x[9:12] = rng.uniform(-rate_rad_s, rate_rad_s, 3)
    return x


def random_instance(
    rng: np.random.Generator, ctrl: LinearMPC, n_hs: int
) -> tuple[np.ndarray, np.ndarray, list[HalfSpaces]]:
    """x_0 (near the origin, moving up to 1 m/s per axis; the quadrotor slightly tilted and
    rotating), the state reference of a goal 5-15 m away, and ``n_hs`` planes between the
    two, facing the drone, 0.2-1.5 m ahead of it."""
    n_h = ctrl.config.horizon_steps
    x0 = moving_state(rng, ctrl.nx, pos_m=5.0, vel_m_s=1.0, tilt_rad=0.1, rate_rad_s=0.3)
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
