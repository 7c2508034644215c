r"""One-step disturbance sets of the intruder models, sound for inputs that vary within a
step (thesis Eq. 2.1 / 3.16 with the disturbance as a bounded input).

:func:`sound_acceleration_disturbance` is the double integrator's closed form,
:func:`sound_input_disturbance` any linear model's (the step's controllability Gramian), and
:func:`zoh_acceleration_disturbance` the zero-order-hold set that is *not* sound, kept for
the comparison (ARCHITECTURE.md, "Reachable sets"). The predictors that use them are in
:mod:`gcs.core.prediction`.
"""

from __future__ import annotations

import numpy as np

from gcs.core.sets import Ellipsoid
from gcs.validation import as_finite_array

__all__ = [
    "sound_acceleration_disturbance",
    "sound_input_disturbance",
    "zoh_acceleration_disturbance",
]

#: Relative tolerance for symmetry / PSD checks of user-supplied shape matrices.
_SYM_RTOL = 1e-9


def sound_acceleration_disturbance(accel_shape_m2_s4: object, dt_s: float) -> Ellipsoid:
    r"""One-step disturbance set of a 3-D double integrator under continuous bounded acceleration.

    Sound for the discrete model ``x+ = A x + w`` of
    :func:`gcs.core.models.double_integrator3` (state ``[p; v]``, ``A = [[I, dt I], [0, I]]``,
    ``G = I``): every outcome of *any* measurable acceleration
    :math:`a(s) \in \mathcal E(0, Q_a)`, :math:`s \in [0, \Delta t]`, lies in the returned set

    .. math::

        W = \mathcal E\big(0,\ \Delta t\,(K \otimes Q_a)\big), \qquad
        K = \begin{bmatrix} \Delta t^3/3 & \Delta t^2/2 \\ \Delta t^2/2 & \Delta t \end{bmatrix}

    (ARCHITECTURE.md, "Reachable sets").

    Derivation. Over one step,
    :math:`p^+ = p + \Delta t\,v + \int_0^{\Delta t} (\Delta t - s) a(s)\,ds`
    and :math:`v^+ = v + \int_0^{\Delta t} a(s)\,ds`, so the disturbance is
    :math:`w = \int_0^{\Delta t} [(\Delta t - s) I;\ I]\,a(s)\,ds`. For a direction
    :math:`l = (l_p, l_v)`,

    .. math::

        l^T w = \int_0^{\Delta t} m(s)^T a(s)\,ds, \qquad m(s) = (\Delta t - s)\,l_p + l_v,

    and since :math:`|m^T a| \le \sqrt{m^T Q_a m}` for :math:`a \in \mathcal E(0, Q_a)`,

    .. math::

        l^T w \le \int_0^{\Delta t} \sqrt{m(s)^T Q_a m(s)}\,ds
              \le \sqrt{\Delta t \int_0^{\Delta t} m(s)^T Q_a m(s)\,ds}
              = \sqrt{l^T\,\Delta t\,(K \otimes Q_a)\,l}

    by Cauchy-Schwarz, where :math:`\int_0^{\Delta t} m^T Q_a m\,ds
    = \tfrac{\Delta t^3}{3} l_p^T Q_a l_p + \Delta t^2\,l_p^T Q_a l_v + \Delta t\,l_v^T Q_a l_v`.
    The right-hand side is the support function of :math:`W`; a convex set whose
    support is everywhere below that of :math:`W` lies in :math:`W`. The bound is
    tight for directions with :math:`l_p = 0` (constant :math:`m`).

    Parameters
    ----------
    accel_shape_m2_s4 : array_like, shape (3, 3)
        Shape matrix :math:`Q_a` of the acceleration bound :math:`\mathcal E(0, Q_a)`,
        m^2/s^4, symmetric positive semidefinite (a ball of radius ``a_max`` is
        ``a_max**2 * I``).
    dt_s : float
        Step length, s, > 0.

    Returns
    -------
    Ellipsoid
        6-D, centre 0, shape ``dt_s * np.kron(K, Qa)`` (m, m/s).

    Raises
    ------
    ValueError
        If ``Qa`` is not a finite symmetric PSD 3x3 matrix or ``dt_s`` is not finite and > 0.
    """
    qa = _check_shape_matrix(accel_shape_m2_s4, "accel_shape_m2_s4", dim=3)
    dt = _check_dt(dt_s)
    k = np.array([[dt**3 / 3.0, dt**2 / 2.0], [dt**2 / 2.0, dt]])
    shape = dt * np.kron(k, qa)
    return Ellipsoid(center=np.zeros(6), shape=0.5 * (shape + shape.T))


def sound_input_disturbance(
    a_c: object, b_c: object, input_shape: object, dt_s: float
) -> Ellipsoid:
    r"""One-step disturbance set of a linear system under continuous bounded inputs.

    The general form of :func:`sound_acceleration_disturbance`, for
    :math:`\dot x = A_c x + B_c u` with *any* measurable :math:`u(s) \in \mathcal E(0,
    Q_u)` (thesis Eq. 3.16 with the input as the disturbance): over one step
    :math:`x^+ = e^{A_c \Delta t} x + w`, :math:`w = \int_0^{\Delta t} e^{A_c(\Delta t - s)}
    B_c u(s)\,ds`, and for a direction :math:`l`, with :math:`m(s) = B_c^T e^{A_c^T(\Delta t
    - s)} l`, Cauchy-Schwarz gives

    .. math::

        l^T w \le \int_0^{\Delta t} \sqrt{m^T Q_u m}\,ds
              \le \sqrt{\Delta t \int_0^{\Delta t} m^T Q_u m\,ds}
              = \sqrt{l^T\,\Delta t\,\Gamma\,l}, \qquad
        \Gamma = \int_0^{\Delta t} e^{A_c \sigma} B_c Q_u B_c^T e^{A_c^T \sigma}\,d\sigma,

    so :math:`W = \mathcal E(0, \Delta t\,\Gamma)` holds every outcome. :math:`\Gamma` is
    the controllability Gramian over one step, computed by Van Loan's block exponential
    (C. F. Van Loan, "Computing integrals involving the matrix exponential", IEEE TAC
    23(3), 1978): :math:`\exp\big(\begin{bmatrix} -A_c & B_c Q_u B_c^T \\ 0 & A_c^T
    \end{bmatrix} \Delta t\big) = \begin{bmatrix} \cdot & F_{12} \\ 0 & F_{22}
    \end{bmatrix}`, :math:`\Gamma = F_{22}^T F_{12}`. For the double integrator
    (:math:`A_c = [[0, I], [0, 0]]`, :math:`B_c = [0; I]`) it is the closed form
    :math:`K \otimes Q_a` of :func:`sound_acceleration_disturbance`.

    Parameters
    ----------
    a_c : array_like, shape (n, n)
    b_c : array_like, shape (n, m)
    input_shape : array_like, shape (m, m)
        :math:`Q_u`, symmetric PSD (a box :math:`|u_i| \le \bar u_i` lies in
        :math:`\mathcal E(0, m\,\mathrm{diag}(\bar u^2))`).
    dt_s : float
        Step length, s, > 0.

    Returns
    -------
    Ellipsoid
        n-D, centre 0, for the discrete model ``x+ = expm(A_c dt) x + w`` with ``G = I``.
    """
    import scipy.linalg

    a = as_finite_array(a_c, "a_c", ndim=2)
    n = a.shape[0]
    if a.shape != (n, n):
        raise ValueError(f"a_c must be square, got {a.shape}")
    b = as_finite_array(b_c, "b_c", ndim=2)
    if b.shape[0] != n:
        raise ValueError(f"b_c must have {n} rows, got {b.shape}")
    qu = _check_shape_matrix(input_shape, "input_shape", dim=b.shape[1])
    dt = _check_dt(dt_s)
    block = np.zeros((2 * n, 2 * n))
    block[:n, :n] = -a
    block[:n, n:] = b @ qu @ b.T
    block[n:, n:] = a.T
    f = scipy.linalg.expm(block * dt)
    gramian = f[n:, n:].T @ f[:n, n:]
    shape = dt * 0.5 * (gramian + gramian.T)
    return Ellipsoid(center=np.zeros(n), shape=shape)


def zoh_acceleration_disturbance(accel_shape_m2_s4: object, dt_s: float) -> Ellipsoid:
    r"""One-step disturbance set of a double integrator under *piecewise-constant* acceleration.

    :math:`W_{ZOH} = G\,\mathcal E(0, Q_a) = \mathcal E(0, G Q_a G^T)` with
    :math:`G = [\tfrac12 \Delta t^2 I;\ \Delta t I]` (:func:`gcs.core.models.double_integrator3`),
    i.e. shape :math:`[[\Delta t^4/4, \Delta t^3/2], [\Delta t^3/2, \Delta t^2]] \otimes Q_a`.

    **Not sound** for an intruder whose acceleration varies within a step: the
    shape has rank 3 in 6-D, and e.g. :math:`a = +a_{max}` then :math:`-a_{max}`
    switched at mid-step gives :math:`w = (\Delta t^2 a_{max}/4, 0)`, which is not in
    the range of :math:`G`. Use :func:`sound_acceleration_disturbance` for
    prediction; this function exists to show the difference.

    Parameters
    ----------
    accel_shape_m2_s4 : array_like, shape (3, 3)
        Shape matrix :math:`Q_a`, m^2/s^4, symmetric PSD.
    dt_s : float
        Step length, s, > 0.

    Returns
    -------
    Ellipsoid
        6-D, centre 0, shape ``G Qa G^T``.
    """
    qa = _check_shape_matrix(accel_shape_m2_s4, "accel_shape_m2_s4", dim=3)
    dt = _check_dt(dt_s)
    k = np.array([[dt**4 / 4.0, dt**3 / 2.0], [dt**3 / 2.0, dt**2]])
    shape = np.kron(k, qa)
    return Ellipsoid(center=np.zeros(6), shape=0.5 * (shape + shape.T))


def _check_dt(dt_s: object) -> float:
    try:
        dt = float(dt_s)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f"dt_s must be a number, got {dt_s!r}") from None
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt_s must be finite and > 0, got {dt_s!r}")
    return dt


def _check_shape_matrix(value: object, name: str, *, dim: int) -> np.ndarray:
    """A finite symmetric PSD ``dim x dim`` matrix, symmetrised."""
    q = as_finite_array(value, name, ndim=2)
    if q.shape != (dim, dim):
        raise ValueError(f"{name} must have shape ({dim}, {dim}), got {q.shape}")
    scale = max(1.0, float(np.abs(q).max()))
    if np.abs(q - q.T).max() > _SYM_RTOL * scale:
        raise ValueError(f"{name} must be symmetric")
    q = 0.5 * (q + q.T)
    lam_min = float(np.linalg.eigvalsh(q)[0])
    if lam_min < -_SYM_RTOL * scale:
        raise ValueError(f"{name} must be positive semidefinite, smallest eigenvalue {lam_min:.3g}")
    return q
