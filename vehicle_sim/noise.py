r"""Bounded measurement noise: uniform in a ball, the noise model of the delayed-output
estimator.

Thesis §2.2.2 (Algorithm 2) measures an output :math:`z_k = H x_k + v_k` with
:math:`v_k \in V`, a ball of radius :math:`r` here; the simulator's ``SIM_POS_NOISE``
(:mod:`vehicle_sim.telemetry`) and the offline loops (:mod:`gcs.experiments.loop`,
:mod:`gcs.experiments.campaign`) draw :math:`v_k` uniformly in that ball, so the GCS's
``position_noise_m`` equal to the simulator's radius is the matching bound.
"""

from __future__ import annotations

import numpy as np


def uniform_in_ball(rng: np.random.Generator, radius_m: float, n: int) -> np.ndarray:
    r"""``n`` points uniform in the 3-D ball of radius ``radius_m`` about the origin.

    A direction uniform on the sphere (a normalised Gaussian) times the radius
    :math:`r\,u^{1/3}`, :math:`u \sim U[0, 1]`: the cube root makes the density uniform in
    the ball's volume. Per point the draws are three normals, then one uniform.

    Parameters
    ----------
    rng : numpy.random.Generator
    radius_m : float
        Ball radius, m (>= 0; 0 gives zeros).
    n : int
        Number of points.

    Returns
    -------
    ndarray, shape (n, 3)
        The offsets, m; every row has norm <= ``radius_m``.
    """
    out = np.zeros((n, 3))
    if radius_m <= 0:
        return out
    for i in range(n):
        d = rng.normal(size=3)
        d /= max(float(np.linalg.norm(d)), 1e-12)
        out[i] = d * radius_m * float(rng.random()) ** (1.0 / 3.0)
    return out
