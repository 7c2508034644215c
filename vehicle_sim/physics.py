r"""Nonlinear 6-DOF quadrotor plant: a pure step function at a fixed rate.

Frames: position and velocity in local NED (m, m/s), body axes FRD, attitude
as the unit quaternion :math:`q = (w, x, y, z)` rotating body vectors into
NED (:math:`v_{ned} = q \otimes v_{frd} \otimes q^*`, Hamilton convention).

Equations of motion (Luukkonen 2011, "Modelling and control of quadcopter",
Eqs. 9-12; Sabatino 2015, §2.5), with the motor lag and ground contact added:

.. math::

    \tau_m \dot T_i &= T_{cmd,i} - T_i, \qquad T_{cmd,i} \in [0, T_{max}] \\
    m \dot v &= R(q)\,(0, 0, -\textstyle\sum_i T_i)^T + m g\,e_d - c\,v \\
    I \dot\omega &= \tau - \omega \times I \omega, \qquad
    \dot q = \tfrac12\, q \otimes (0, \omega) \\
    \tau_x &= l \textstyle\sum_i s^x_i T_i,\ \tau_y = l \sum_i s^y_i T_i,\
    \tau_z = k \sum_i s^z_i T_i

(signs and layout in :mod:`vehicle_sim.airframe`; :math:`l` = arm / sqrt 2,
:math:`k` = rotor drag torque per thrust).

Integration over one tick :math:`\Delta t` (semi-implicit, in this order):

1. motor thrust, exact for a command held over the tick:
   :math:`T^+ = T + (T_{cmd} - T)(1 - e^{-\Delta t/\tau_m})`;
2. body rates, explicit Euler on the torques of :math:`T^+`;
3. attitude, exact exponential map of the new rates,
   :math:`q^+ = q \otimes (\cos\tfrac{\theta}{2}, \sin\tfrac{\theta}{2}\hat\omega)`,
   :math:`\theta = \lVert\omega^+\rVert \Delta t`, then renormalised;
4. translation, exact for the specific force :math:`f` of :math:`(q^+, T^+)`
   held over the tick with linear drag :math:`k_d = c/m`:
   :math:`v^+ = v e^{-k_d \Delta t} + f (1 - e^{-k_d \Delta t})/k_d`,
   :math:`p^+ = p + v (1 - e^{-k_d\Delta t})/k_d + f (\Delta t - (1 - e^{-k_d\Delta t})/k_d)/k_d`;
5. ground (:math:`d \ge 0` is ground): no penetration; while the net vertical
   force presses the body down, static friction holds it still and levels it.

``acc_ned_m_s2`` is the kinematic acceleration over the tick,
:math:`(v^+ - v)/\Delta t` -- what the intruder's acceleration contract is
checked against.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from gcs.core.models import QuadrotorParams
from gcs.validation import as_finite_array
from vehicle_sim.airframe import Airframe


@dataclass(frozen=True, kw_only=True)
class BodyState:
    """State of the rigid body and its motors (validated, immutable arrays)."""

    pos_ned_m: np.ndarray
    """Position, local NED, m, shape (3,)."""
    vel_ned_m_s: np.ndarray
    """Velocity, NED, m/s, shape (3,)."""
    acc_ned_m_s2: np.ndarray
    """Kinematic acceleration over the last tick, NED, m/s^2, shape (3,)."""
    quat_wxyz: np.ndarray
    """Attitude, unit quaternion body FRD -> NED, (w, x, y, z), shape (4,)."""
    rates_frd_rad_s: np.ndarray
    """Body angular rates (p, q, r), FRD, rad/s, shape (3,)."""
    motor_thrust_n: np.ndarray
    """Thrust of each motor, N, shape (4,), in [0, max_thrust_per_motor_n]."""
    on_ground: bool = False
    """Resting on the ground (d = 0, held by contact)."""

    def __post_init__(self) -> None:
        for name, n in (
            ("pos_ned_m", 3),
            ("vel_ned_m_s", 3),
            ("acc_ned_m_s2", 3),
            ("quat_wxyz", 4),
            ("rates_frd_rad_s", 3),
            ("motor_thrust_n", 4),
        ):
            arr = as_finite_array(
                getattr(self, name), f"BodyState.{name}", ndim=1, shape=(n,)
            ).copy()
            arr.flags.writeable = False
            object.__setattr__(self, name, arr)
        norm = float(np.linalg.norm(self.quat_wxyz))
        if abs(norm - 1.0) > 1e-6:
            raise ValueError(f"BodyState.quat_wxyz must be a unit quaternion, norm {norm}")
        if np.any(self.motor_thrust_n < 0):
            raise ValueError("BodyState.motor_thrust_n must be >= 0")
        if self.pos_ned_m[2] > 0:
            raise ValueError("BodyState.pos_ned_m: d > 0 is below the ground")
        object.__setattr__(self, "on_ground", bool(self.on_ground))

    @property
    def euler_rad(self) -> tuple[float, float, float]:
        """(roll, pitch, yaw), ZYX Euler angles, rad."""
        return quat_to_euler_zyx(self.quat_wxyz)

    @property
    def tilt_rad(self) -> float:
        """Angle between the body z axis and the NED down axis, rad."""
        _, x, y, _ = self.quat_wxyz.tolist()
        r33 = 1.0 - 2.0 * (x * x + y * y)
        return math.acos(max(-1.0, min(1.0, r33)))


class BodyFloats(NamedTuple):
    """:class:`BodyState` on plain floats, its fields in the same order and units: position
    ``pn, pe, pd`` (local NED, m), velocity ``vn, ve, vd`` (m/s), kinematic acceleration
    ``an, ae, ad`` (m/s^2), attitude ``qw, qx, qy, qz``, body rates ``wx, wy, wz`` (FRD,
    rad/s), motor thrusts ``t0 .. t3`` (N) and ``on_ground``.

    The autopilot's tick works on these: building six read-only arrays every tick cost
    about as much as the tick's arithmetic.
    """

    pn: float
    pe: float
    pd: float
    vn: float
    ve: float
    vd: float
    an: float
    ae: float
    ad: float
    qw: float
    qx: float
    qy: float
    qz: float
    wx: float
    wy: float
    wz: float
    t0: float
    t1: float
    t2: float
    t3: float
    on_ground: bool


def body_floats(state: BodyState) -> BodyFloats:
    """The plain floats of ``state``."""
    return BodyFloats._make(
        [
            *state.pos_ned_m.tolist(),
            *state.vel_ned_m_s.tolist(),
            *state.acc_ned_m_s2.tolist(),
            *state.quat_wxyz.tolist(),
            *state.rates_frd_rad_s.tolist(),
            *state.motor_thrust_n.tolist(),
            state.on_ground,
        ]
    )


def body_state(f: BodyFloats) -> BodyState:
    """The :class:`BodyState` of plain floats the plant step produced.

    They are finite and shaped by construction, so ``__post_init__`` is skipped; the
    arrays are read-only as there.
    """
    s = object.__new__(BodyState)
    d = s.__dict__
    for name, values in (
        ("pos_ned_m", f[0:3]),
        ("vel_ned_m_s", f[3:6]),
        ("acc_ned_m_s2", f[6:9]),
        ("quat_wxyz", f[9:13]),
        ("rates_frd_rad_s", f[13:16]),
        ("motor_thrust_n", f[16:20]),
    ):
        arr = np.array(values)
        arr.flags.writeable = False
        d[name] = arr
    d["on_ground"] = f.on_ground
    return s


def quat_to_euler_zyx(quat_wxyz: np.ndarray) -> tuple[float, float, float]:
    """ZYX Euler angles (roll, pitch, yaw), rad, of a unit quaternion (w, x, y, z).

    Standard aerospace sequence (Diebel 2006, "Representing attitude", Eq. 290).
    """
    w, x, y, z = (float(c) for c in quat_wxyz)
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


def euler_zyx_to_quat(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """Unit quaternion (w, x, y, z), shape (4,), of ZYX Euler angles (Diebel 2006, Eq. 297)."""
    cr, sr = math.cos(0.5 * roll_rad), math.sin(0.5 * roll_rad)
    cp, sp = math.cos(0.5 * pitch_rad), math.sin(0.5 * pitch_rad)
    cy, sy = math.cos(0.5 * yaw_rad), math.sin(0.5 * yaw_rad)
    return np.array(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )


def hover_state(pos_ned_m: np.ndarray, airframe: Airframe, yaw_rad: float = 0.0) -> BodyState:
    """Level, at rest, each motor at m g / 4 (the hover equilibrium)."""
    t = airframe.params.hover_thrust_n / 4.0
    return BodyState(
        pos_ned_m=pos_ned_m,
        vel_ned_m_s=np.zeros(3),
        acc_ned_m_s2=np.zeros(3),
        quat_wxyz=euler_zyx_to_quat(0.0, 0.0, yaw_rad),
        rates_frd_rad_s=np.zeros(3),
        motor_thrust_n=np.full(4, t),
    )


def ground_state(pos_ne_m: np.ndarray, yaw_rad: float = 0.0) -> BodyState:
    """Resting on the ground (d = 0) at ``pos_ne_m`` (shape (2,) or (3,), d ignored), motors off."""
    p = as_finite_array(pos_ne_m, "pos_ne_m", ndim=1)
    return BodyState(
        pos_ned_m=np.array([p[0], p[1], 0.0]),
        vel_ned_m_s=np.zeros(3),
        acc_ned_m_s2=np.zeros(3),
        quat_wxyz=euler_zyx_to_quat(0.0, 0.0, yaw_rad),
        rates_frd_rad_s=np.zeros(3),
        motor_thrust_n=np.zeros(4),
        on_ground=True,
    )


def step_body(
    state: BodyState, motor_cmd_n: np.ndarray, dt_s: float, airframe: Airframe
) -> BodyState:
    """Advance the plant by one tick (pure).

    Parameters
    ----------
    state : BodyState
        State at the start of the tick.
    motor_cmd_n : ndarray, shape (4,)
        Commanded thrust per motor, N (motor order of :mod:`vehicle_sim.airframe`);
        saturated to ``[0, max_thrust_per_motor_n]`` and held over the tick.
    dt_s : float
        Tick, s (> 0); the simulator uses ``airframe.dt_s``.
    airframe : Airframe

    Returns
    -------
    BodyState
        State at the end of the tick; see the module notes for the scheme.
    """
    cmd = motor_cmd_n.tolist() if isinstance(motor_cmd_n, np.ndarray) else list(motor_cmd_n)
    if len(cmd) != 4 or not all(math.isfinite(c) for c in cmd):
        raise ValueError(f"motor_cmd_n must be 4 finite thrusts, got {motor_cmd_n!r}")
    if not (math.isfinite(dt_s) and dt_s > 0):
        raise ValueError(f"dt_s must be finite and > 0, got {dt_s!r}")
    k = plant_constants(airframe, float(dt_s))
    return body_state(step_floats(body_floats(state), cmd[0], cmd[1], cmd[2], cmd[3], k))


@dataclass(frozen=True, slots=True)
class PlantConstants:
    """Per-(airframe, tick) constants of :func:`step_body`, computed once (the 400 Hz fast path)."""

    params: QuadrotorParams
    """The airframe's mass, inertias, motor thrust limit, rotor drag torque and gravity."""
    dt_s: float
    lag: float
    """Motor lag factor over a tick, 1 - exp(-dt / tau_m)."""
    ell_m: float
    """Roll/pitch moment arm of a rotor in the X layout, arm length / sqrt(2), m."""
    decay: float
    """exp(-k_d dt), k_d = c / m."""
    cv_s: float
    """Position gain of the velocity, (1 - exp(-k_d dt)) / k_d (dt without drag), s."""
    cf_s2: float
    """Position gain of the specific force, (dt - cv) / k_d (dt^2 / 2 without drag), s^2."""
    vf_s: float
    """Velocity gain of the specific force, cv, s."""


def plant_constants(airframe: Airframe, dt_s: float) -> PlantConstants:
    """The constants :func:`step_body` uses for ``airframe`` at tick ``dt_s``."""
    p = airframe.params
    tau_m = p.motor_time_constant_s
    kd = p.drag_coeff_kg_s / p.mass_kg
    if kd > 0.0:
        one_m_e = -math.expm1(-kd * dt_s)
        cv = one_m_e / kd
        decay, cf, vf = 1.0 - one_m_e, (dt_s - cv) / kd, cv
    else:
        decay, cv, cf, vf = 1.0, dt_s, 0.5 * dt_s * dt_s, dt_s
    return PlantConstants(
        params=p,
        dt_s=dt_s,
        lag=-math.expm1(-dt_s / tau_m) if tau_m > 0 else 1.0,
        ell_m=p.arm_length_m / math.sqrt(2.0),
        decay=decay,
        cv_s=cv,
        cf_s2=cf,
        vf_s=vf,
    )


def step_floats(
    state: BodyFloats,
    c0: float,
    c1: float,
    c2: float,
    c3: float,
    k: PlantConstants,
) -> BodyFloats:
    """:func:`step_body` on plain floats, without input checks (the autopilot's path)."""
    p = k.params
    tmax = p.max_thrust_per_motor_n
    c0 = 0.0 if c0 < 0.0 else (tmax if c0 > tmax else c0)
    c1 = 0.0 if c1 < 0.0 else (tmax if c1 > tmax else c1)
    c2 = 0.0 if c2 < 0.0 else (tmax if c2 > tmax else c2)
    c3 = 0.0 if c3 < 0.0 else (tmax if c3 > tmax else c3)
    dt = k.dt_s

    pn0, pe0, pd, vn, ve, vd, _, _, _, qw, qx, qy, qz, wx, wy, wz, t0, t1, t2, t3, _ = state

    # 1. motor lag, exact for a held command
    lam = k.lag
    t0 += (c0 - t0) * lam
    t1 += (c1 - t1) * lam
    t2 += (c2 - t2) * lam
    t3 += (c3 - t3) * lam
    total = t0 + t1 + t2 + t3

    # 2. rates: I w' = tau - w x I w (Luukkonen 2011 Eq. 12)
    ell = k.ell_m
    tx = ell * (-t0 + t1 + t2 - t3)
    ty = ell * (t0 - t1 + t2 - t3)
    tz = p.yaw_torque_per_thrust_m * (t0 + t1 - t2 - t3)
    ix, iy, iz = p.ixx_kg_m2, p.iyy_kg_m2, p.izz_kg_m2
    hx, hy, hz = ix * wx, iy * wy, iz * wz
    wx += dt * (tx - (wy * hz - wz * hy)) / ix
    wy += dt * (ty - (wz * hx - wx * hz)) / iy
    wz += dt * (tz - (wx * hy - wy * hx)) / iz

    # 3. attitude: q+ = q (x) exp(w dt / 2)
    wn = math.sqrt(wx * wx + wy * wy + wz * wz)
    if wn > 0.0:
        half = 0.5 * wn * dt
        s = math.sin(half) / wn
        dw, dx, dy, dz = math.cos(half), wx * s, wy * s, wz * s
        qw, qx, qy, qz = (
            qw * dw - qx * dx - qy * dy - qz * dz,
            qw * dx + qx * dw + qy * dz - qz * dy,
            qw * dy - qx * dz + qy * dw + qz * dx,
            qw * dz + qx * dy - qy * dx + qz * dw,
        )
        inv = 1.0 / math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        qw, qx, qy, qz = qw * inv, qx * inv, qy * inv, qz * inv

    # 4. translation: exact for f held over the tick with linear drag
    r13 = 2.0 * (qx * qz + qw * qy)
    r23 = 2.0 * (qy * qz - qw * qx)
    r33 = 1.0 - 2.0 * (qx * qx + qy * qy)
    tm = total / p.mass_kg
    fn, fe, fd = -tm * r13, -tm * r23, -tm * r33 + p.gravity_m_s2
    cv, cf, e, vf = k.cv_s, k.cf_s2, k.decay, k.vf_s
    pn = pn0 + vn * cv + fn * cf
    pe = pe0 + ve * cv + fe * cf
    pd += vd * cv + fd * cf
    vn2, ve2, vd2 = vn * e + fn * vf, ve * e + fe * vf, vd * e + fd * vf

    # 5. ground contact: d >= 0 is ground
    on_ground = False
    if pd >= 0.0:
        pd = 0.0
        if vd2 > 0.0:
            vd2 = 0.0
        if fd >= 0.0:
            # pressed down: static friction holds it, the ground levels it (yaw kept)
            on_ground = True
            vn2 = ve2 = vd2 = 0.0
            pn, pe = pn0, pe0
            wx = wy = wz = 0.0
            yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
            qw, qx, qy, qz = math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw)

    inv_dt = 1.0 / dt
    return BodyFloats(
        pn,
        pe,
        pd,
        vn2,
        ve2,
        vd2,
        (vn2 - vn) * inv_dt,
        (ve2 - ve) * inv_dt,
        (vd2 - vd) * inv_dt,
        qw,
        qx,
        qy,
        qz,
        wx,
        wy,
        wz,
        t0,
        t1,
        t2,
        t3,
        on_ground,
    )
