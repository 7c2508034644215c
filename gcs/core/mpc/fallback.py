r"""Brake, hold and escape plans: what an MPC step returns when it has no optimal plan."""

from __future__ import annotations

import numpy as np

from gcs.core.models import POS, VEL, double_integrator3
from gcs.core.mpc.config import MPCConfig
from gcs.validation import as_finite_array

ESCAPE_HEADINGS = 16
"""Evenly spaced horizontal headings of the escape candidates (:meth:`FallbackPlanner.escape`)."""
ESCAPE_QUANTUM_M = 0.01
"""Resolution of the leximin ranking of escape candidates, m."""


def bounded_toward(
    vel_target: np.ndarray, vel: np.ndarray, dt_s: float, u_max: np.ndarray
) -> np.ndarray:
    """Inputs (C, 3) ``(v* - v) / dt`` scaled (direction kept) into the box ``|u_i| <= u_max_i``."""
    u = (vel_target - vel) / dt_s
    over = np.max(np.abs(u) / u_max, axis=1, keepdims=True)
    return np.asarray(u / np.maximum(over, 1.0))


def set_margins(
    pos: np.ndarray, centers: np.ndarray, shapes: np.ndarray, radius_m: float
) -> np.ndarray:
    r"""Margins (C, K N) of positions (C, N, 3) to the sets ``E(c, Q)`` (K, N, ...) grown by r.

    :math:`\lVert p - c\rVert - \sqrt{u^\top Q u} - r`, :math:`u = (p - c)/\lVert p - c\rVert`:
    the gap to the support plane :math:`u^\top x \le u^\top c + \sqrt{u^\top Q u}` of the
    ellipsoid facing ``p`` (negative inside it).
    """
    d = pos[:, None, :, :] - centers[None]  # (C, K, N, 3)
    dist = np.linalg.norm(d, axis=-1)
    u = d / np.maximum(dist, 1e-12)[..., None]
    u[dist < 1e-12] = np.array([1.0, 0.0, 0.0])
    spread = np.sqrt(np.maximum(np.einsum("cknd,knde,ckne->ckn", u, shapes, u), 0.0))
    return np.asarray((dist - spread - radius_m).reshape(pos.shape[0], -1))


def leximin(rows: np.ndarray, quantum: float) -> int:
    """Index of the row (C, M) whose sorted values are lexicographically largest.

    Values are compared at ``quantum`` resolution; a full tie goes to the lowest index.
    """
    keys = np.floor(np.sort(rows, axis=1) / quantum)
    order = np.lexsort((-np.arange(rows.shape[0]), *keys.T[::-1]))
    return int(order[-1])


class FallbackPlanner:
    """The plans a controller falls back to when the optimiser's is not available.

    Parameters
    ----------
    config : MPCConfig
    a, b : ndarray
        The discrete model, (nx, nx) and (nx, nu).
    lqr_gain : ndarray, shape (nu, nx)
        The LQR gain of (A, B, Q, R): the quadrotor's hold and escape tracking.
    """

    def __init__(
        self, config: MPCConfig, a: np.ndarray, b: np.ndarray, lqr_gain: np.ndarray
    ) -> None:
        self.config = config
        self.A, self.B = a, b
        self.nx, self.nu = b.shape
        _, _, self.u_lo, self.u_hi = config.bounds()
        self._lqr_gain = lqr_gain

    def brake(self, x0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        r"""The brake/hold plan from ``x0`` (thesis Algorithms 3-4, "stop").

        * double integrator: per axis, decelerate at ``max_acc_m_s2`` until the
          velocity is zero, then hold (``u = clip(-v / dt, -a_max, a_max)``: the
          exact minimum-time brake of the ZOH double integrator);
        * quadrotor: hold the braking point ``p + v |v| / (2 a_b)`` (per axis,
          ``a_b = g tan(max_tilt)``), level attitude, current yaw, with the LQR
          gain of (A, B, Q, R) and inputs clipped to their box; the setpoint sent
          is that hold position with zero velocity -- the onboard position loop
          brakes (PX4/ArduPilot "hold").

        Parameters
        ----------
        x0 : ndarray, shape (nx,)

        Returns
        -------
        states : ndarray, shape (N + 1, nx)
        inputs : ndarray, shape (N, nu)
        """
        states, inputs = self._rollouts(self._checked_x0(x0), np.zeros((1, 3)))
        return states[0], inputs[0]

    def escape(
        self,
        x0: np.ndarray,
        set_centers_ned_m: np.ndarray,
        set_shapes_m2: np.ndarray,
        radius_m: float,
    ) -> tuple[np.ndarray, np.ndarray]:
        r"""The brake when it keeps out of the intruders' predicted sets, else the escape.

        With the intruders' predicted position sets :math:`E(c_{k,j}, Q_{k,j})` at
        the plan steps (grown by ``radius_m``), the brake (:meth:`brake`) is kept when it
        stays out of all of them (see below); otherwise -- braking would stop in the
        predicted sets, as when a crossing intruder is faster than the brake clears its
        path -- the plan is the *escape* that maximises the separation from the nearest
        predicted set over the horizon, in closed form over a finite family of
        bang-bang manoeuvres: fly to the velocity :math:`v^* = v_{max} d` at the
        input bound, :math:`u = (v^* - v)/\Delta t` scaled into the input box with
        its direction kept (quadrotor: the LQR tracking that double integrator's
        path at ``a_b``), for the horizontal unit directions :math:`d` of 16 evenly
        spaced headings and away from every predicted centre. A candidate's
        margin at plan step j to set k is the distance from its position to the
        set along the line to the centre, :math:`\lVert p_j - c\rVert -
        \sqrt{u^\top Q u} - r` with :math:`u = (p_j - c)/\lVert p_j - c\rVert` (the
        gap between :math:`p_j` and the support plane of the set facing it, a
        lower bound on the true distance). The brake is kept when all its
        margins are >= 0; otherwise candidates, the brake included, are ranked
        leximin on their margins (the worst first, then the next, at 1 cm
        resolution). This is the thesis' "stop" extended by the standard escape
        manoeuvre of collision avoidance -- leave the predicted conflict region
        at the highest admissible speed, i.e. pick a velocity outside the velocity
        obstacle (Fiorini & Shiller 1998, "Motion planning in dynamic environments
        using velocity obstacles", IJRR 17(7)) -- and needs no second solver (one
        Clarabel solver per controller).

        Parameters
        ----------
        x0 : ndarray, shape (nx,)
        set_centers_ned_m : ndarray, shape (K, N, 3)
            Centres of the intruders' predicted position sets at plan steps 1..N.
        set_shapes_m2 : ndarray, shape (K, N, 3, 3)
            Their shape matrices (``E(c, Q) = {p : (p - c)^T Q^{-1} (p - c) <= 1}``).
        radius_m : float
            Safety radius the sets are grown by, m.

        Returns
        -------
        states : ndarray, shape (N + 1, nx)
        inputs : ndarray, shape (N, nu)
        """
        x0 = self._checked_x0(x0)
        n_h = self.config.horizon_steps
        centers = as_finite_array(set_centers_ned_m, "set_centers_ned_m", ndim=3)
        shapes = as_finite_array(set_shapes_m2, "set_shapes_m2", ndim=4)
        k = centers.shape[0]
        if centers.shape != (k, n_h, 3) or shapes.shape != (k, n_h, 3, 3):
            raise ValueError(
                f"intruder sets must have shapes (K, {n_h}, 3) and (K, {n_h}, 3, 3), "
                f"got {centers.shape} and {shapes.shape}"
            )
        if k == 0:
            return self.brake(x0)
        ang = np.arange(ESCAPE_HEADINGS) * (2.0 * np.pi / ESCAPE_HEADINGS)
        away = x0[POS] - centers.reshape(-1, 3)
        away[:, 2] = 0.0
        norm = np.linalg.norm(away, axis=1)
        dirs = np.concatenate(
            [
                np.stack([np.cos(ang), np.sin(ang), np.zeros_like(ang)], axis=1),
                away[norm > 1e-6] / norm[norm > 1e-6, None],
            ]
        )
        targets = np.vstack([np.zeros(3), self.config.max_speed_m_s * dirs])
        states, inputs = self._rollouts(x0, targets)
        margins = set_margins(states[:, 1:, POS], centers, shapes, float(radius_m))
        best = 0 if np.all(margins[0] >= 0.0) else leximin(margins, ESCAPE_QUANTUM_M)
        if best == 0:  # braking keeps out of every set (or is the best): the thesis' stop
            return self.brake(x0)  # the very plan of a set-free call, bit for bit
        return states[best], inputs[best]

    def _checked_x0(self, x0: np.ndarray) -> np.ndarray:
        x0 = as_finite_array(x0, "x0", ndim=1)
        if x0.shape != (self.nx,):
            raise ValueError(f"x0 must have shape ({self.nx},), got {x0.shape}")
        return x0

    def _rollouts(self, x0: np.ndarray, vel_targets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Fallback plans from ``x0`` towards each velocity target (C, 3), all at once.

        Candidate 0 is the brake (per-axis clipped inputs; for the quadrotor the
        braking-point hold), the others fly to their target at the input bound
        with the direction of the velocity error kept. Returns states
        (C, N + 1, nx) and inputs (C, N, nu).
        """
        n_h, nx, nu, cfg = self.config.horizon_steps, self.nx, self.nu, self.config
        c = vel_targets.shape[0]
        states = np.empty((c, n_h + 1, nx))
        inputs = np.empty((c, n_h, nu))
        states[:, 0] = x0
        if cfg.model == "double_integrator3":
            for i in range(n_h):
                u = bounded_toward(vel_targets, states[:, i, VEL], cfg.dt_s, self.u_hi)
                u[0] = np.clip(-states[0, i, VEL] / cfg.dt_s, self.u_lo, self.u_hi)
                inputs[:, i] = u
                states[:, i + 1] = states[:, i] @ self.A.T + u @ self.B.T
            return states, inputs
        a_brake = cfg.params.gravity_m_s2 * np.tan(cfg.max_tilt_rad)
        refs = np.zeros((c, n_h + 1, nx))
        vel = x0[VEL]
        refs[0, :, POS] = x0[POS] + vel * np.abs(vel) / (2.0 * a_brake)
        refs[:, :, 8] = x0[8]
        if c > 1:
            # escapes: the LQR follows the double integrator's path at a_brake
            a_di, b_di = double_integrator3(cfg.dt_s)
            pv = np.empty((c - 1, n_h + 1, 6))
            pv[:, 0] = np.concatenate([x0[POS], x0[VEL]])
            a_box = np.full(3, a_brake)
            for i in range(n_h):
                u = bounded_toward(vel_targets[1:], pv[:, i, 3:], cfg.dt_s, a_box)
                pv[:, i + 1] = pv[:, i] @ a_di.T + u @ b_di.T
            refs[1:, :, POS] = pv[:, :, :3]
            refs[1:, :, VEL] = pv[:, :, 3:]
        for i in range(n_h):
            u = np.clip(-(states[:, i] - refs[:, i]) @ self._lqr_gain.T, self.u_lo, self.u_hi)
            inputs[:, i] = u
            states[:, i + 1] = states[:, i] @ self.A.T + u @ self.B.T
        return states, inputs
