r"""The intruder's own guidance: scripted or random paths with a hard acceleration bound.

The GCS's reachable sets assume that the intruder's kinematic acceleration
stays in the ellipsoid :math:`E(0, Q_a)`, :math:`Q_a = \mathrm{diag}(a_h^2, a_h^2, a_v^2)`
(ARCHITECTURE.md, "Reachable sets"; the thesis' bounded disturbance set :math:`W`,
§2.1, Eq. 2.2), i.e.

.. math::

    \left(\frac{\lVert a_{ne} \rVert}{a_h}\right)^2 + \left(\frac{a_d}{a_v}\right)^2 \le 1 .

:class:`IntruderGuidance` produces a commanded kinematic acceleration that
always satisfies the tighter bound ``<= margin**2`` (default margin 0.75) and
is jerk-limited (:math:`\lVert \Delta a \rVert \le j_{max}\,\Delta t` between
calls), so the 6-DOF plant's attitude loop can follow it and the remaining
``1 - margin`` absorbs tracking transients and drag (the autopilot's thrust
governor, :mod:`vehicle_sim.autopilot`, enforces the full bound on the true
acceleration). Because the output is a plain acceleration, the same object
drives a kinematic double-integrator intruder in the offline scenarios
(:func:`fly_kinematic`).

The guidance is sans-I/O: time is an argument and randomness comes from a
``np.random.Generator``. It is stateful (it remembers its last output for the
jerk limit and its current waypoint), so call it with non-decreasing times.

Path kinds (all distances in local NED, metres):

``"waypoints"``
    Fly ``waypoints_ned_m`` in order at ``cruise_m_s``; stop at the last one,
    or with ``loop=True`` cycle start -> waypoints -> start ...
``"line"``
    Fly from the start to ``waypoints_ned_m[0]``; with ``loop=True`` shuttle
    back and forth between the two, braking at each end.
``"circle"``
    Circle ``center_ned_m`` (clockwise seen from above) at radius ``radius_m``
    and the centre's altitude; the speed is capped so the centripetal
    acceleration :math:`v^2/r` uses at most 60 % of the margin.
``"random"``
    Random waypoints drawn uniformly in a box of half-width
    ``random_radius_m`` around the start (``random_alt_band_m`` vertically,
    never lower than ``min_alt_m`` above ground), flown at a random speed in
    ``[0.3, 1] * cruise_m_s``, plus a random acceleration perturbation
    re-drawn every 1-4 s; the sum is clipped to the margin ellipsoid, so the
    bound is exercised near its edge. With ``seed`` set, draws come from
    ``np.random.default_rng(seed)``, otherwise from the generator passed in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from gcs.thesis import (
    INTRUDER_CRUISE_M_S,
    INTRUDER_MAX_ACC_H_M_S2,
    INTRUDER_MAX_ACC_V_M_S2,
    INTRUDER_START_NED_M,
    INTRUDER_WAYPOINTS_NED_M,
)
from gcs.validation import as_finite_array, require_positive

IntruderKind = Literal["waypoints", "line", "circle", "random"]

_KINDS: tuple[str, ...] = ("waypoints", "line", "circle", "random")


@dataclass(frozen=True, kw_only=True)
class IntruderBehaviour:
    """What the intruder flies and the acceleration bound it promises the GCS.

    Defaults are the thesis geometry of :mod:`gcs.thesis`.
    """

    kind: IntruderKind = "waypoints"
    """Path kind: ``"waypoints"``, ``"line"``, ``"circle"`` or ``"random"``."""
    waypoints_ned_m: tuple[tuple[float, float, float], ...] = INTRUDER_WAYPOINTS_NED_M
    """Waypoints after the start, local NED, m (``"line"`` uses the first as its far end)."""
    cruise_m_s: float = INTRUDER_CRUISE_M_S
    """Cruise speed, m/s (> 0)."""
    max_acc_h_m_s2: float = INTRUDER_MAX_ACC_H_M_S2
    """Horizontal acceleration bound a_h of the GCS's contract, m/s^2 (> 0)."""
    max_acc_v_m_s2: float = INTRUDER_MAX_ACC_V_M_S2
    """Vertical acceleration bound a_v of the GCS's contract, m/s^2 (> 0)."""
    center_ned_m: tuple[float, float, float] = INTRUDER_START_NED_M
    """Circle centre, local NED, m (``"circle"`` only)."""
    radius_m: float = 10.0
    """Circle radius, m (``"circle"`` only, > 0)."""
    seed: int | None = None
    """Seed of the random path; None: draw from the generator given to the guidance."""
    loop: bool = False
    """Repeat the path (waypoints: back to the start and again; line: shuttle)."""
    margin: float = 0.75
    """Commanded accelerations satisfy the bound scaled by this factor, in (0, 1)."""
    max_jerk_m_s3: float = 1.5
    """Limit on the rate of change of the commanded acceleration, m/s^3 (> 0)."""
    acceptance_radius_m: float = 1.5
    """Distance at which an intermediate waypoint counts as reached, m (> 0)."""
    random_radius_m: float = 30.0
    """Half-width of the horizontal box random waypoints are drawn in, m (> 0)."""
    random_alt_band_m: float = 3.0
    """Half-height of the vertical band random waypoints are drawn in, m (>= 0)."""
    min_alt_m: float = 2.0
    """Lowest altitude above home a random waypoint may have, m (>= 0)."""

    def __post_init__(self) -> None:
        if self.kind not in _KINDS:
            raise ValueError(f"IntruderBehaviour.kind must be one of {_KINDS}, got {self.kind!r}")
        require_positive(
            self,
            (
                "cruise_m_s",
                "max_acc_h_m_s2",
                "max_acc_v_m_s2",
                "radius_m",
                "max_jerk_m_s3",
                "acceptance_radius_m",
                "random_radius_m",
            ),
        )
        require_positive(
            self,
            (
                "random_alt_band_m",
                "min_alt_m",
            ),
            allow_zero=True,
        )
        if not (0.0 < self.margin < 1.0):
            raise ValueError(f"IntruderBehaviour.margin must be in (0, 1), got {self.margin!r}")
        wps = tuple(tuple(float(c) for c in wp) for wp in self.waypoints_ned_m)
        if any(len(wp) != 3 or not all(math.isfinite(c) for c in wp) for wp in wps):
            raise ValueError("IntruderBehaviour.waypoints_ned_m must be finite (n, e, d) triples")
        if self.kind in ("waypoints", "line") and not wps:
            raise ValueError(f"IntruderBehaviour kind {self.kind!r} needs at least one waypoint")
        object.__setattr__(self, "waypoints_ned_m", wps)
        center = tuple(float(c) for c in self.center_ned_m)
        if len(center) != 3 or not all(math.isfinite(c) for c in center):
            raise ValueError("IntruderBehaviour.center_ned_m must be a finite (n, e, d) triple")
        object.__setattr__(self, "center_ned_m", center)

    @property
    def qa_diag_m2_s4(self) -> tuple[float, float, float]:
        """Diagonal of the GCS's acceleration shape matrix Q_a, (m/s^2)^2."""
        ah2 = self.max_acc_h_m_s2**2
        return (ah2, ah2, self.max_acc_v_m_s2**2)


def acceleration_bound_ratio(
    acc_ned_m_s2: np.ndarray, max_acc_h_m_s2: float, max_acc_v_m_s2: float
) -> np.ndarray:
    r"""Ellipsoidal norm of accelerations against the contract, :math:`\sqrt{a^T Q_a^{-1} a}`.

    .. math::

        r = \sqrt{\frac{a_n^2 + a_e^2}{a_h^2} + \frac{a_d^2}{a_v^2}}

    ``r <= 1`` means the acceleration is inside :math:`E(0, Q_a)`.

    Parameters
    ----------
    acc_ned_m_s2 : ndarray, shape (3,) or (k, 3)
        Accelerations, NED, m/s^2.
    max_acc_h_m_s2, max_acc_v_m_s2 : float
        The bounds a_h and a_v, m/s^2.

    Returns
    -------
    ndarray, shape () or (k,)
        The ratio r, dimensionless.
    """
    a = as_finite_array(acc_ned_m_s2, "acc_ned_m_s2")
    if a.shape[-1] != 3:
        raise ValueError(f"acc_ned_m_s2 must have 3 columns, got shape {a.shape}")
    h2 = (a[..., 0] ** 2 + a[..., 1] ** 2) / max_acc_h_m_s2**2
    return np.asarray(np.sqrt(h2 + (a[..., 2] / max_acc_v_m_s2) ** 2))


class IntruderGuidance:
    """Commanded kinematic acceleration of the intruder along its path (sans-I/O, stateful).

    Parameters
    ----------
    behaviour : IntruderBehaviour
        Path and bounds.
    start_pos_ned_m : ndarray, shape (3,)
        Where the intruder starts, local NED, m.
    rng : numpy.random.Generator
        Source of randomness of the ``"random"`` kind when ``behaviour.seed`` is None.
    """

    # Guidance gains (our choices): velocity error -> acceleration, 1/s; position
    # error -> speed near a stopping point, 1/s; braking deceleration as a fraction
    # of the margin-scaled bound.
    _K_VEL_1_S = 0.8
    _K_POS_1_S = 0.5
    _BRAKE_FRACTION = 0.5
    _K_RADIAL_1_S = 0.5

    def __init__(
        self,
        behaviour: IntruderBehaviour,
        start_pos_ned_m: np.ndarray,
        rng: np.random.Generator,
    ) -> None:
        start = as_finite_array(start_pos_ned_m, "start_pos_ned_m", ndim=1, shape=(3,))
        self._b = behaviour
        self._start = (float(start[0]), float(start[1]), float(start[2]))
        self._rng = np.random.default_rng(behaviour.seed) if behaviour.seed is not None else rng
        self._inv_ah2 = 1.0 / behaviour.max_acc_h_m_s2**2
        self._inv_av2 = 1.0 / behaviour.max_acc_v_m_s2**2
        self._t_prev: float | None = None
        self._acc = (0.0, 0.0, 0.0)
        self._index = 0
        path: list[tuple[float, float, float]]
        if behaviour.kind == "waypoints":
            path = list(behaviour.waypoints_ned_m)
            if behaviour.loop:
                path = [self._start, *path]
                self._index = 1
        elif behaviour.kind == "line":
            path = [self._start, behaviour.waypoints_ned_m[0]]
            self._index = 1
        else:
            path = []
        self._path = path
        # random kind: current waypoint, speed, perturbation and its expiry time
        self._rand_wp = self._start
        self._rand_speed = behaviour.cruise_m_s
        self._rand_pert = (0.0, 0.0, 0.0)
        self._rand_pert_until = -math.inf
        self._rand_wp_until = -math.inf
        if behaviour.kind == "random":
            self._draw_random_waypoint(0.0)
        circle_speed = math.sqrt(
            0.6 * behaviour.margin * behaviour.max_acc_h_m_s2 * behaviour.radius_m
        )
        self._circle_speed = min(behaviour.cruise_m_s, circle_speed)

    @property
    def behaviour(self) -> IntruderBehaviour:
        """The path and bounds this guidance flies."""
        return self._b

    @property
    def margin(self) -> float:
        """Fraction of the contract's ellipsoid the commanded acceleration stays in."""
        return self._b.margin

    def reset(self, t_s: float) -> None:
        """Restart the jerk limiter from zero acceleration at time ``t_s`` (keeps the path)."""
        self._t_prev = float(t_s)
        self._acc = (0.0, 0.0, 0.0)

    def acceleration(
        self, t_s: float, pos_ned_m: np.ndarray, vel_ned_m_s: np.ndarray
    ) -> np.ndarray:
        r"""Commanded kinematic acceleration at time ``t_s``.

        The raw command :math:`a^* = a_{ff} + k_v (v_{ref}(p) - v)` is scaled
        into the margin ellipsoid, then moved from the previous output by at
        most :math:`j_{max} (t - t_{prev})`. Both ends of that step lie in the
        (convex) margin ellipsoid, so the output does too:
        :math:`(\lVert a_h\rVert/a_h)^2 + (a_v/a_v)^2 \le \text{margin}^2`.

        Parameters
        ----------
        t_s : float
            Time, s; non-decreasing between calls.
        pos_ned_m : ndarray, shape (3,)
            Current position, local NED, m.
        vel_ned_m_s : ndarray, shape (3,)
            Current velocity, NED, m/s.

        Returns
        -------
        ndarray, shape (3,)
            Acceleration, NED, m/s^2.
        """
        n, e, d = (float(x) for x in pos_ned_m)
        vn, ve, vd = (float(x) for x in vel_ned_m_s)
        if not all(math.isfinite(x) for x in (t_s, n, e, d, vn, ve, vd)):
            raise ValueError("IntruderGuidance.acceleration: non-finite time, position or velocity")
        return np.array(self._accel_floats(float(t_s), n, e, d, vn, ve, vd))

    def acceleration_floats(
        self, t_s: float, n: float, e: float, d: float, vn: float, ve: float, vd: float
    ) -> tuple[float, float, float]:
        """Same as :meth:`acceleration` on plain floats (the autopilot's per-tick fast path)."""
        return self._accel_floats(t_s, n, e, d, vn, ve, vd)

    # -- internals -------------------------------------------------------------------------

    def _accel_floats(
        self, t_s: float, n: float, e: float, d: float, vn: float, ve: float, vd: float
    ) -> tuple[float, float, float]:
        if self._t_prev is None:
            self._t_prev = t_s
        dt = t_s - self._t_prev
        if dt < 0.0:
            raise ValueError(f"IntruderGuidance: time went backwards ({t_s} < {self._t_prev})")
        kind = self._b.kind
        if kind == "circle":
            raw = self._circle(n, e, d, vn, ve, vd)
        elif kind == "random":
            raw = self._random(t_s, n, e, d, vn, ve, vd)
        else:
            raw = self._waypoints(n, e, d, vn, ve, vd)
        an, ae, ad = raw
        # scaled into the margin ellipsoid
        r2 = (an * an + ae * ae) * self._inv_ah2 + ad * ad * self._inv_av2
        m = self._b.margin
        if r2 > m * m:
            f = m / math.sqrt(r2)
            an, ae, ad = an * f, ae * f, ad * f
        # jerk limit: a step of at most j_max dt towards the raw command
        pn, pe, pd = self._acc
        sn, se, sd = an - pn, ae - pe, ad - pd
        step = math.sqrt(sn * sn + se * se + sd * sd)
        max_step = self._b.max_jerk_m_s3 * dt
        if step > max_step:
            f = max_step / step
            sn, se, sd = sn * f, se * f, sd * f
        acc = (pn + sn, pe + se, pd + sd)
        self._acc = acc
        self._t_prev = t_s
        return acc

    def _toward(
        self,
        target: tuple[float, float, float],
        speed: float,
        stop: bool,
        n: float,
        e: float,
        d: float,
        vn: float,
        ve: float,
        vd: float,
    ) -> tuple[tuple[float, float, float], float]:
        """Velocity-tracking command toward ``target``; returns (acceleration, distance)."""
        dn, de, dd = target[0] - n, target[1] - e, target[2] - d
        dist = math.sqrt(dn * dn + de * de + dd * dd)
        if stop:
            # v^2 = 2 a s: the speed from which the braking deceleration stops at the target
            a_brake = self._BRAKE_FRACTION * self._b.margin * self._b.max_acc_v_m_s2
            speed = min(speed, math.sqrt(2.0 * a_brake * dist), self._K_POS_1_S * dist)
        if dist > 1e-9:
            f = speed / dist
            rn, re, rd = dn * f, de * f, dd * f
        else:
            rn = re = rd = 0.0
        k = self._K_VEL_1_S
        return (k * (rn - vn), k * (re - ve), k * (rd - vd)), dist

    def _waypoints(
        self, n: float, e: float, d: float, vn: float, ve: float, vd: float
    ) -> tuple[float, float, float]:
        path = self._path
        loop = self._b.loop
        last = self._index == len(path) - 1
        stop = self._b.kind == "line" or (not loop and last)
        acc, dist = self._toward(path[self._index], self._b.cruise_m_s, stop, n, e, d, vn, ve, vd)
        reached = dist < self._b.acceptance_radius_m
        if self._b.kind == "line":
            speed2 = vn * vn + ve * ve + vd * vd
            reached = dist < 0.5 and speed2 < 0.25
        if reached and (loop or not last):
            self._index = (self._index + 1) % len(path)
        return acc

    def _circle(
        self, n: float, e: float, d: float, vn: float, ve: float, vd: float
    ) -> tuple[float, float, float]:
        cn, ce, cd = self._b.center_ned_m
        rn, re = n - cn, e - ce
        rho = math.hypot(rn, re)
        if rho < 1e-6:
            rn, re, rho = 1.0, 0.0, 1.0
        un, ue = rn / rho, re / rho
        s = self._circle_speed
        radius = self._b.radius_m
        # tangent (-ue, un) is clockwise seen from above in NED; radial term pulls onto the circle
        kr = self._K_RADIAL_1_S
        v_ref_n = -s * ue + kr * (radius - rho) * un
        v_ref_e = s * un + kr * (radius - rho) * ue
        v_ref_d = kr * (cd - d)
        cent = s * s / max(rho, 0.5 * radius)
        k = self._K_VEL_1_S
        return (
            -cent * un + k * (v_ref_n - vn),
            -cent * ue + k * (v_ref_e - ve),
            k * (v_ref_d - vd),
        )

    def _draw_random_waypoint(self, t_s: float) -> None:
        b = self._b
        rng = self._rng
        sn, se, sd = self._start
        wn = sn + float(rng.uniform(-b.random_radius_m, b.random_radius_m))
        we = se + float(rng.uniform(-b.random_radius_m, b.random_radius_m))
        wd = sd + float(rng.uniform(-b.random_alt_band_m, b.random_alt_band_m))
        self._rand_wp = (wn, we, min(wd, -b.min_alt_m))
        self._rand_speed = b.cruise_m_s * float(rng.uniform(0.3, 1.0))
        # give up on a waypoint after the time to fly the box diagonal twice at that speed
        self._rand_wp_until = t_s + 6.0 * b.random_radius_m / self._rand_speed

    def _random(
        self, t_s: float, n: float, e: float, d: float, vn: float, ve: float, vd: float
    ) -> tuple[float, float, float]:
        b = self._b
        rng = self._rng
        if t_s >= self._rand_pert_until:
            # uniform in the margin ellipsoid: direction uniform on the sphere, radius u^(1/3)
            g = rng.standard_normal(3)
            g /= max(float(np.linalg.norm(g)), 1e-12)
            r = b.margin * float(rng.uniform()) ** (1.0 / 3.0)
            self._rand_pert = (
                r * b.max_acc_h_m_s2 * float(g[0]),
                r * b.max_acc_h_m_s2 * float(g[1]),
                r * b.max_acc_v_m_s2 * float(g[2]),
            )
            self._rand_pert_until = t_s + float(rng.uniform(1.0, 4.0))
        (an, ae, ad), dist = self._toward(
            self._rand_wp, self._rand_speed, True, n, e, d, vn, ve, vd
        )
        if dist < b.acceptance_radius_m or t_s >= self._rand_wp_until:
            self._draw_random_waypoint(t_s)
        pn, pe, pd = self._rand_pert
        return an + pn, ae + pe, ad + pd


def fly_kinematic(
    guidance: IntruderGuidance,
    start_pos_ned_m: np.ndarray,
    duration_s: float,
    dt_s: float,
    start_vel_ned_m_s: np.ndarray | None = None,
    t0_s: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    r"""Fly the guidance on a kinematic double integrator (no 6-DOF plant).

    The acceleration is held over each step (zero-order hold), integrated exactly:
    :math:`p^+ = p + v\,\Delta t + a\,\Delta t^2/2`, :math:`v^+ = v + a\,\Delta t`
    (:func:`gcs.core.models.double_integrator3`).

    Parameters
    ----------
    guidance : IntruderGuidance
    start_pos_ned_m : ndarray, shape (3,)
        Initial position, NED, m.
    duration_s, dt_s : float
        Flight time and step, s.
    start_vel_ned_m_s : ndarray, shape (3,), optional
        Initial velocity, NED, m/s (default zero).
    t0_s : float
        Time of the first sample, s.

    Returns
    -------
    t_s : ndarray, shape (k + 1,)
    pos_ned_m : ndarray, shape (k + 1, 3)
    vel_ned_m_s : ndarray, shape (k + 1, 3)
    acc_ned_m_s2 : ndarray, shape (k, 3)
        Acceleration applied over step i.
    """
    if not (math.isfinite(dt_s) and dt_s > 0 and math.isfinite(duration_s) and duration_s >= 0):
        raise ValueError("fly_kinematic: dt_s must be > 0 and duration_s >= 0")
    k = round(duration_s / dt_s)
    pos = np.empty((k + 1, 3))
    vel = np.empty((k + 1, 3))
    acc = np.empty((k, 3))
    pos[0] = as_finite_array(start_pos_ned_m, "start_pos_ned_m", ndim=1)
    vel[0] = 0.0 if start_vel_ned_m_s is None else start_vel_ned_m_s
    if not np.all(np.isfinite(vel[0])):
        raise ValueError("fly_kinematic: start_vel_ned_m_s must be finite")
    t = t0_s + dt_s * np.arange(k + 1)
    # on plain floats (the same operations in the same order as on the 3-vectors, so the
    # same path to the bit): numpy's per-call cost on 3-element arrays was most of a step
    n, e, d = (float(x) for x in pos[0])
    vn, ve, vd = (float(x) for x in vel[0])
    half_dt2 = 0.5 * dt_s**2
    times = t.tolist()
    p_out: list[tuple[float, float, float]] = []
    v_out: list[tuple[float, float, float]] = []
    a_out: list[tuple[float, float, float]] = []
    for i in range(k):
        an, ae, ad = guidance.acceleration_floats(times[i], n, e, d, vn, ve, vd)
        a_out.append((an, ae, ad))
        n, e, d = (
            n + vn * dt_s + half_dt2 * an,
            e + ve * dt_s + half_dt2 * ae,
            d + vd * dt_s + half_dt2 * ad,
        )
        vn, ve, vd = vn + an * dt_s, ve + ae * dt_s, vd + ad * dt_s
        p_out.append((n, e, d))
        v_out.append((vn, ve, vd))
    if k:
        acc[:] = a_out
        pos[1:] = p_out
        vel[1:] = v_out
    return t, pos, vel, acc
