r"""Closed-form pieces of the simulated autopilot's controller (:mod:`vehicle_sim.autopilot`).

:func:`govern_collective`, the intruder's thrust governor, and :func:`quat_from_columns`,
the attitude setpoint's quaternion; both on plain floats (the controller runs 400 times a
simulated second).
"""

from __future__ import annotations

import math

from vehicle_sim.airframe import Airframe

GOVERNOR_RHO = 0.97
"""Fraction of the acceleration contract the governor keeps the next tick in."""


def govern_collective(
    total_des_n: float,
    thrust_now_n: float,
    vel_ned_m_s: tuple[float, float, float],
    quat_wxyz: tuple[float, float, float, float],
    rates_xy_frd_rad_s: tuple[float, float],
    airframe: Airframe,
    max_acc_h_m_s2: float,
    max_acc_v_m_s2: float,
    rho: float = GOVERNOR_RHO,
) -> float:
    r"""Collective thrust command keeping the next tick's true acceleration in the contract.

    Over one tick the plant (:mod:`vehicle_sim.physics`, steps 1 and 4) gives
    the kinematic acceleration :math:`a(T) = a_0 + T w` in the collective
    :math:`T^+` at the end of the tick, with :math:`c_e = (1 - e^{-k_d\Delta t})/\Delta t`,
    :math:`c_f = c_e / k_d`, :math:`a_0 = -c_e v + c_f g e_d`, :math:`w = c_f u / m`,
    :math:`u = -b_3` the thrust axis predicted to first order in the body
    rates, :math:`b_3^+ \approx b_3 + \Delta t\,R(\omega \times e_3)`. The
    admissible :math:`T^+` solve the quadratic
    :math:`\alpha T^2 + 2\beta T + \gamma \le 0` with
    :math:`\alpha = w^T S w`, :math:`\beta = a_0^T S w`,
    :math:`\gamma = a_0^T S a_0 - \rho^2`, :math:`S = \mathrm{diag}(a_h^{-2}, a_h^{-2}, a_v^{-2})`.
    The desired collective's :math:`T^+` (through the motor lag
    :math:`T^+ = T + (T_{cmd} - T)\lambda`) is clipped to that interval (to its
    minimiser :math:`-\beta/\alpha` when it is empty) and the lag inverted.

    Parameters
    ----------
    total_des_n : float
        Collective the attitude/thrust loop wants, N.
    thrust_now_n : float
        Sum of the motors' current thrust, N.
    vel_ned_m_s : (float, float, float)
        Velocity, NED, m/s.
    quat_wxyz : (float, float, float, float)
        Attitude, unit quaternion.
    rates_xy_frd_rad_s : (float, float)
        Roll and pitch rates, rad/s.
    airframe : Airframe
    max_acc_h_m_s2, max_acc_v_m_s2 : float
        The contract's bounds, m/s^2.
    rho : float
        Fraction of the contract to stay in (default 0.97).

    Returns
    -------
    float
        Collective command, N, in ``[0, 4 max_thrust_per_motor_n]``.
    """
    p = airframe.params
    dt = airframe.dt_s
    vn, ve, vd = vel_ned_m_s
    qw, qx, qy, qz = quat_wxyz
    wx, wy = rates_xy_frd_rad_s
    # thrust axis u = -b3 after this tick: b3+ = b3 + dt R (w x e3), w x e3 = (wy, -wx, 0)
    r11 = 1.0 - 2.0 * (qy * qy + qz * qz)
    r21 = 2.0 * (qx * qy + qw * qz)
    r31 = 2.0 * (qx * qz - qw * qy)
    r12 = 2.0 * (qx * qy - qw * qz)
    r22 = 1.0 - 2.0 * (qx * qx + qz * qz)
    r32 = 2.0 * (qy * qz + qw * qx)
    r13 = 2.0 * (qx * qz + qw * qy)
    r23 = 2.0 * (qy * qz - qw * qx)
    r33 = 1.0 - 2.0 * (qx * qx + qy * qy)
    un = -(r13 + dt * (wy * r11 - wx * r12))
    ue = -(r23 + dt * (wy * r21 - wx * r22))
    ud = -(r33 + dt * (wy * r31 - wx * r32))
    kd = p.drag_coeff_kg_s / p.mass_kg
    if kd > 0:
        ce = -math.expm1(-kd * dt) / dt
        cf = ce / kd
    else:
        ce, cf = 0.0, 1.0
    k = cf / p.mass_kg
    a0n, a0e, a0d = -ce * vn, -ce * ve, -ce * vd + cf * p.gravity_m_s2
    w_n, w_e, w_d = k * un, k * ue, k * ud
    sh = 1.0 / max_acc_h_m_s2**2
    sv = 1.0 / max_acc_v_m_s2**2
    alpha = sh * (w_n * w_n + w_e * w_e) + sv * w_d * w_d
    beta = sh * (a0n * w_n + a0e * w_e) + sv * a0d * w_d
    gamma = sh * (a0n * a0n + a0e * a0e) + sv * a0d * a0d - rho * rho
    tau_m = p.motor_time_constant_s
    lam = -math.expm1(-dt / tau_m) if tau_m > 0 else 1.0
    t_next = thrust_now_n + (total_des_n - thrust_now_n) * lam
    disc = beta * beta - alpha * gamma
    if disc >= 0.0:
        root = math.sqrt(disc)
        lo, hi = (-beta - root) / alpha, (-beta + root) / alpha
        if lo <= t_next <= hi:
            return total_des_n
        t_next = min(max(t_next, lo), hi)
    else:
        t_next = -beta / alpha
    cmd = thrust_now_n + (t_next - thrust_now_n) / lam
    return min(max(cmd, 0.0), 4.0 * p.max_thrust_per_motor_n)


def quat_from_columns(
    r11: float,
    r21: float,
    r31: float,
    r12: float,
    r22: float,
    r32: float,
    r13: float,
    r23: float,
    r33: float,
) -> tuple[float, float, float, float]:
    """Unit quaternion (w, x, y, z) of a rotation matrix given by columns (Shepperd 1978)."""
    tr = r11 + r22 + r33
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        return 0.25 * s, (r32 - r23) / s, (r13 - r31) / s, (r21 - r12) / s
    if r11 > r22 and r11 > r33:
        s = 2.0 * math.sqrt(1.0 + r11 - r22 - r33)
        return (r32 - r23) / s, 0.25 * s, (r12 + r21) / s, (r13 + r31) / s
    if r22 > r33:
        s = 2.0 * math.sqrt(1.0 + r22 - r11 - r33)
        return (r13 - r31) / s, (r12 + r21) / s, 0.25 * s, (r23 + r32) / s
    s = 2.0 * math.sqrt(1.0 + r33 - r11 - r22)
    return (r21 - r12) / s, (r13 + r31) / s, (r23 + r32) / s, 0.25 * s
