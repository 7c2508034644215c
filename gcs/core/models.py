"""Linear models of the controlled and the intruder drone, and their exact discretisation.

Two models, both in MAVLink's local NED frame (north, east, down; metres,
seconds, radians):

* :func:`quadrotor12` -- the 12-state hover linearisation of a quadrotor
  (Sabatino 2015, §2.7, the model the thesis uses for both drones, thesis
  Eqs. 3.15-3.16).
* :func:`double_integrator3` -- 3-D position/velocity driven by an acceleration
  (input for the controlled drone, bounded disturbance for the intruder).

State order of ``quadrotor12`` (index: quantity, unit)::

    0 n, 1 e, 2 d               position NED, m
    3 vn, 4 ve, 5 vd            velocity NED, m/s
    6 roll, 7 pitch, 8 yaw      Euler angles ZYX, rad
    9 p, 10 q, 11 r             body rates FRD, rad/s

Inputs of ``quadrotor12``::

    0 thrust deviation from hover, N (positive = more thrust, i.e. upward)
    1 roll torque, 2 pitch torque, 3 yaw torque, N m (body FRD axes)

State order of ``double_integrator3``: ``[n, e, d, vn, ve, vd]``; input
``[an, ae, ad]`` in m/s^2.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from gcs.validation import as_finite_array, require_positive

#: Slices into the 12-state (and, for the first two, the 6-state) vector.
POS = slice(0, 3)
VEL = slice(3, 6)
ATT = slice(6, 9)
RATES = slice(9, 12)

NX_QUAD = 12
NU_QUAD = 4
NX_DI = 6
NU_DI = 3


@dataclass(frozen=True, kw_only=True)
class QuadrotorParams:
    """Airframe parameters shared by the GCS's linear model and the simulator's plant.

    The numbers are the small quadcopter of Luukkonen (2011), "Modelling and
    control of quadcopter", Aalto University, Table 1 -- the airframe class
    Sabatino (2015) models; motor limits and lag are our stated choices for a
    thrust-to-weight ratio of 2.
    """

    mass_kg: float = 0.468
    """Total mass, kg (Luukkonen 2011)."""
    ixx_kg_m2: float = 4.856e-3
    """Roll inertia, kg m^2 (Luukkonen 2011)."""
    iyy_kg_m2: float = 4.856e-3
    """Pitch inertia, kg m^2 (Luukkonen 2011)."""
    izz_kg_m2: float = 8.801e-3
    """Yaw inertia, kg m^2 (Luukkonen 2011)."""
    arm_length_m: float = 0.225
    """Centre to rotor axis, m (Luukkonen 2011)."""
    yaw_torque_per_thrust_m: float = 1.140e-7 / 2.980e-6
    """Rotor drag torque per unit thrust b/k, m (Luukkonen 2011:
    b = 1.140e-7 N m s^2, k = 2.980e-6 N s^2)."""
    drag_coeff_kg_s: float = 0.25
    """Linear translational drag per axis, kg/s (Luukkonen 2011, A_x = A_y = A_z)."""
    gravity_m_s2: float = 9.81
    """Gravitational acceleration, m/s^2."""
    max_thrust_per_motor_n: float = 0.468 * 9.81 * 2.0 / 4.0
    """Maximum thrust of one motor, N (our choice: thrust-to-weight ratio 2)."""
    motor_time_constant_s: float = 0.02
    """First-order lag of motor thrust, s (our choice, a typical small ESC/motor)."""

    def __post_init__(self) -> None:
        require_positive(
            self,
            (
                "mass_kg",
                "ixx_kg_m2",
                "iyy_kg_m2",
                "izz_kg_m2",
                "arm_length_m",
                "gravity_m_s2",
                "max_thrust_per_motor_n",
            ),
        )
        require_positive(
            self,
            ("drag_coeff_kg_s", "motor_time_constant_s", "yaw_torque_per_thrust_m"),
            allow_zero=True,
        )
        if 4 * self.max_thrust_per_motor_n <= self.mass_kg * self.gravity_m_s2:
            raise ValueError("QuadrotorParams: four motors at full thrust cannot lift the mass")

    @property
    def hover_thrust_n(self) -> float:
        """Total thrust at hover, m g, N."""
        return self.mass_kg * self.gravity_m_s2


def quadrotor12_continuous(params: QuadrotorParams | None = None) -> tuple[np.ndarray, np.ndarray]:
    r"""Continuous-time hover linearisation :math:`\dot x = A_c x + B_c u` of a quadrotor.

    Small-angle linearisation about hover with zero yaw (Sabatino 2015,
    §2.7.1), written in NED with FRD body axes:

    .. math::

        \dot p = v, \quad
        \dot v_n = -g\,\theta, \quad \dot v_e = g\,\phi, \quad
        \dot v_d = -\Delta T / m, \quad
        \dot{(\phi,\theta,\psi)} = (p, q, r), \quad
        \dot p = \tau_x / I_{xx}, \ \dot q = \tau_y / I_{yy}, \ \dot r = \tau_z / I_{zz}.

    (Pitching nose-up, :math:`\theta > 0`, tilts the thrust backwards, hence the
    sign of :math:`\dot v_n`.) Linear drag is left out, as in Sabatino's linear
    model; the simulator's plant has it.

    Returns
    -------
    a_c : ndarray, shape (12, 12)
    b_c : ndarray, shape (12, 4)
    """
    p = params if params is not None else QuadrotorParams()
    a_c = np.zeros((NX_QUAD, NX_QUAD))
    a_c[POS, VEL] = np.eye(3)
    a_c[3, 7] = -p.gravity_m_s2
    a_c[4, 6] = p.gravity_m_s2
    a_c[ATT, RATES] = np.eye(3)
    b_c = np.zeros((NX_QUAD, NU_QUAD))
    b_c[5, 0] = -1.0 / p.mass_kg
    b_c[9, 1] = 1.0 / p.ixx_kg_m2
    b_c[10, 2] = 1.0 / p.iyy_kg_m2
    b_c[11, 3] = 1.0 / p.izz_kg_m2
    return a_c, b_c


def double_integrator3_continuous() -> tuple[np.ndarray, np.ndarray]:
    r"""Continuous-time 3-D double integrator :math:`\dot p = v,\ \dot v = a`.

    Returns
    -------
    a_c : ndarray, shape (6, 6)
    b_c : ndarray, shape (6, 3)
    """
    a_c = np.zeros((NX_DI, NX_DI))
    a_c[POS, VEL] = np.eye(3)
    b_c = np.zeros((NX_DI, NU_DI))
    b_c[VEL, :] = np.eye(3)
    return a_c, b_c


def discretize_zoh(a_c: np.ndarray, b_c: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    r"""Exact zero-order-hold discretisation.

    .. math::

        \exp\!\left(\begin{bmatrix} A_c & B_c \\ 0 & 0 \end{bmatrix} \Delta t\right)
        = \begin{bmatrix} A & B \\ 0 & I \end{bmatrix},
        \qquad A = e^{A_c \Delta t},\ B = \int_0^{\Delta t} e^{A_c s}\,ds\,B_c

    (Van Loan 1978, "Computing integrals involving the matrix exponential").

    Parameters
    ----------
    a_c : ndarray, shape (n, n)
    b_c : ndarray, shape (n, m)
    dt_s : float
        Sampling period, s, > 0.

    Returns
    -------
    a : ndarray, shape (n, n)
    b : ndarray, shape (n, m)
    """
    a_c = as_finite_array(a_c, "a_c", ndim=2)
    b_c = as_finite_array(b_c, "b_c", ndim=2)
    n = a_c.shape[0]
    if a_c.shape != (n, n):
        raise ValueError(f"a_c must be square, got shape {a_c.shape}")
    if b_c.shape[0] != n:
        raise ValueError(f"b_c must have {n} rows to match a_c, got shape {b_c.shape}")
    dt_s = _check_dt(dt_s)
    m = b_c.shape[1]
    aug = np.zeros((n + m, n + m))
    aug[:n, :n] = a_c
    aug[:n, n:] = b_c
    phi = scipy.linalg.expm(aug * dt_s)
    return phi[:n, :n].copy(), phi[:n, n:].copy()


def quadrotor12(
    dt_s: float, params: QuadrotorParams | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Discrete-time 12-state quadrotor hover model ``x+ = A x + B u`` (exact ZOH).

    See :func:`quadrotor12_continuous` for the state and input order.

    Parameters
    ----------
    dt_s : float
        Sampling period, s.
    params : QuadrotorParams, optional
        Airframe; defaults to :class:`QuadrotorParams`.

    Returns
    -------
    a : ndarray, shape (12, 12)
    b : ndarray, shape (12, 4)
    """
    return discretize_zoh(*quadrotor12_continuous(params), dt_s)


def double_integrator3(dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    r"""Discrete-time 3-D double integrator ``x+ = A x + G a`` (exact ZOH).

    .. math::

        A = \begin{bmatrix} I & \Delta t\, I \\ 0 & I \end{bmatrix}, \qquad
        G = \begin{bmatrix} \tfrac12 \Delta t^2 I \\ \Delta t\, I \end{bmatrix}.

    ``G`` maps a piecewise-constant acceleration; a bounded acceleration that
    varies *within* a step needs the sound disturbance set of
    :func:`gcs.core.disturbance.sound_acceleration_disturbance` instead.

    Returns
    -------
    a : ndarray, shape (6, 6)
    g : ndarray, shape (6, 3)
    """
    dt_s = _check_dt(dt_s)
    a = np.eye(NX_DI)
    a[POS, VEL] = dt_s * np.eye(3)
    g = np.zeros((NX_DI, NU_DI))
    g[POS, :] = 0.5 * dt_s**2 * np.eye(3)
    g[VEL, :] = dt_s * np.eye(3)
    return a, g


def _check_dt(dt_s: float) -> float:
    dt = float(dt_s)
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt_s must be finite and > 0, got {dt_s!r}")
    return dt
