r"""Ellipsoids and their calculus: the set representation of the reachable sets.

An ellipsoid with centre :math:`c \in \mathbb{R}^n` and symmetric positive
*semi*-definite shape :math:`Q` is

.. math::

    E(c, Q) = \{x : (x - c)^T Q^{+} (x - c) \le 1,\ x - c \in \operatorname{range}(Q)\}
            = \{c + Q^{1/2} u : \|u\| \le 1\},

with :math:`Q^+` the pseudo-inverse. Degenerate (rank-deficient) shapes are the
normal case: the one-step disturbance set :math:`G W G^T` has rank 3 in the 6-
and 12-state models. Every operation returns a sound *external* approximation
(the result contains the exact set) and keeps :math:`Q` symmetric.

Sources: support function and external Minkowski sums, Kurzhanski & Vályi
(1997), "Ellipsoidal calculus for estimation and control", and Kurzhanskiy &
Varaiya (2007), "Ellipsoidal techniques for reachability analysis of
discrete-time linear systems" (thesis refs [6], [7]); half-space and strip cuts,
Bland, Goldfarb & Todd (1981), "The ellipsoid method: a survey", Oper. Res.
29(6) (deep cuts §3, parallel cuts); output-measurement update, thesis Eq. 2.8
with the set-membership step of Bertsekas & Rhodes (1971), "Recursive state
estimation for a set-membership description of uncertainty", and the
ellipsoid family of Schweppe (1968).

The module is pure: no I/O, clocks or global random state (``sample`` takes a
``numpy.random.Generator``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, NoReturn

import numpy as np
import numpy.typing as npt
import scipy.optimize

from gcs.core.set_membership import min_trace_weight
from gcs.validation import as_finite_array

__all__ = ["Ellipsoid", "EmptyIntersectionError"]

#: Largest ``|Q - Q^T|`` accepted, relative to ``max |Q|``.
_SYM_RTOL = 1e-8
#: Most negative eigenvalue accepted, relative to the largest eigenvalue magnitude.
_PSD_RTOL = 1e-9
#: Eigenvalues at or below this fraction of the largest one span no direction of E.
_RANK_RTOL = 1e-12
#: Clamp of the direction-tight Minkowski parameter p (see ``minkowski_sum``).
_P_MIN, _P_MAX = 1e-8, 1e8
#: Cuts with normalised depth in (1, 1 + _DEPTH_TOL] touch E in one point instead of missing it.
_DEPTH_TOL = 1e-12
_EPS = float(np.finfo(np.float64).eps)


class EmptyIntersectionError(ValueError):
    """The intersection asked for is empty: the constraint and the ellipsoid do not meet."""


class Ellipsoid:
    r"""Immutable ellipsoid :math:`E(c, Q)` with a PSD (possibly degenerate) shape.

    Parameters
    ----------
    center : array_like, shape (n,)
        Centre :math:`c`, finite, n >= 1.
    shape : array_like, shape (n, n)
        Shape matrix :math:`Q`: finite, symmetric to a relative tolerance of
        ``1e-8`` (the symmetrised :math:`(Q + Q^T)/2` is stored), positive
        semi-definite (smallest eigenvalue >= ``-1e-9`` times the largest
        magnitude). Rank-deficient shapes are valid.

    Raises
    ------
    ValueError
        Naming the problem: NaN/infinity, wrong number of dimensions, shape not
        (n, n), not symmetric, negative eigenvalue.

    Notes
    -----
    The arrays exposed by :attr:`center` and :attr:`shape` are read-only; the
    instance refuses attribute assignment. Results of this class's own
    operations skip the eigenvalue check (they are PSD by construction) but are
    still symmetrised. The eigen-decomposition used by containment, projection,
    volume and sampling is computed on first use and cached.
    """

    __slots__ = ("_center", "_eig", "_shape")

    _center: np.ndarray
    _shape: np.ndarray
    _eig: tuple[np.ndarray, np.ndarray, int] | None

    def __init__(self, center: npt.ArrayLike, shape: npt.ArrayLike) -> None:
        c = as_finite_array(center, "center", ndim=1)
        n = c.shape[0]
        if n == 0:
            raise ValueError("center must have at least one coordinate, got shape (0,)")
        q = as_finite_array(shape, "shape", ndim=2)
        if q.shape != (n, n):
            raise ValueError(f"shape must be ({n}, {n}) to match center, got {q.shape}")
        scale = float(np.max(np.abs(q)))
        asym = float(np.max(np.abs(q - q.T)))
        if asym > _SYM_RTOL * scale:
            raise ValueError(
                f"shape is not symmetric: max |Q - Q^T| = {asym:.3g} > {_SYM_RTOL:g} * max |Q|"
            )
        q = 0.5 * (q + q.T)
        lam = np.linalg.eigvalsh(q)
        lam_scale = float(np.max(np.abs(lam))) if n else 0.0
        if lam[0] < -_PSD_RTOL * lam_scale:
            raise ValueError(
                f"shape is not positive semi-definite: negative eigenvalue {lam[0]:.3g} "
                f"(largest magnitude {lam_scale:.3g})"
            )
        self._init(c, q)

    def _init(self, c: np.ndarray, q: np.ndarray) -> None:
        c = np.array(c, dtype=np.float64)
        q = np.array(q, dtype=np.float64)
        c.setflags(write=False)
        q.setflags(write=False)
        object.__setattr__(self, "_center", c)
        object.__setattr__(self, "_shape", q)
        object.__setattr__(self, "_eig", None)

    @classmethod
    def _trusted(cls, center: np.ndarray, shape: np.ndarray) -> Ellipsoid:
        """Fast path for results of our own operations: symmetrise, skip the checks."""
        obj = cls.__new__(cls)
        obj._init(center, 0.5 * (shape + shape.T))
        return obj

    def __setattr__(self, name: str, value: object) -> NoReturn:
        raise AttributeError(f"Ellipsoid is immutable: cannot set {name!r}")

    def __delattr__(self, name: str) -> NoReturn:
        raise AttributeError(f"Ellipsoid is immutable: cannot delete {name!r}")

    def __reduce__(self) -> tuple[Any, ...]:
        return (Ellipsoid, (self._center.copy(), self._shape.copy()))

    def __repr__(self) -> str:
        return (
            f"Ellipsoid(center={np.array2string(self._center, separator=', ')}, "
            f"shape={np.array2string(self._shape, separator=', ')})"
        )

    # ------------------------------------------------------------------ values

    @property
    def center(self) -> np.ndarray:
        """Centre :math:`c`, shape (n,), read-only."""
        return self._center

    @property
    def shape(self) -> np.ndarray:
        """Symmetric PSD shape matrix :math:`Q`, shape (n, n), read-only."""
        return self._shape

    @property
    def dim(self) -> int:
        """Ambient dimension n."""
        return int(self._center.shape[0])

    @property
    def rank(self) -> int:
        """Number of eigenvalues of Q above ``1e-12`` times the largest (dimension of E)."""
        return self._eigen()[2]

    def _eigen(self) -> tuple[np.ndarray, np.ndarray, int]:
        """Cached ``(lam, U, r)``: eigenvalues (descending, >= 0), eigenvectors, rank.

        Eigenvalues not above ``max(1e-12 * lam_max, |lam_min|)`` are rounding
        noise (the magnitude of a negative eigenvalue measures it) and set to 0.
        """
        cached = self._eig
        if cached is None:
            lam, vec = np.linalg.eigh(self._shape)
            lam, vec = lam[::-1].copy(), vec[:, ::-1].copy()
            noise = max(_RANK_RTOL * max(float(lam[0]), 0.0), -float(lam[-1]), 0.0)
            keep = lam > noise
            r = int(np.count_nonzero(keep))
            lam[~keep] = 0.0
            lam.setflags(write=False)
            vec.setflags(write=False)
            cached = (lam, vec, r)
            object.__setattr__(self, "_eig", cached)
        return cached

    # ------------------------------------------------------------ input checks

    def _vector(self, value: object, name: str) -> np.ndarray:
        v = as_finite_array(value, name, ndim=1)
        if v.shape != (self.dim,):
            raise ValueError(f"{name} must have shape ({self.dim},), got {v.shape}")
        return v

    def _points(self, value: object, name: str) -> tuple[np.ndarray, bool]:
        """``(k, n)`` array and whether the input was a single ``(n,)`` vector."""
        p = as_finite_array(value, name)
        if p.ndim == 1 and p.shape == (self.dim,):
            return p[None, :], True
        if p.ndim == 2 and p.shape[1] == self.dim:
            return p, False
        raise ValueError(f"{name} must have shape ({self.dim},) or (k, {self.dim}), got {p.shape}")

    def _same_dim(self, other: object, name: str) -> Ellipsoid:
        if not isinstance(other, Ellipsoid):
            raise ValueError(f"{name} must be an Ellipsoid, got {type(other).__name__}")
        if other.dim != self.dim:
            raise ValueError(f"{name} has dimension {other.dim}, expected {self.dim}")
        return other

    # -------------------------------------------------------- support function

    def support(self, directions: npt.ArrayLike) -> float | np.ndarray:
        r"""Support function :math:`\rho(l \mid E) = l^T c + \sqrt{l^T Q l}`.

        (Kurzhanski & Vályi 1997, §2.1.) :math:`\sqrt{\cdot}` is taken of
        :math:`\max(l^T Q l, 0)` so rounding never produces NaN.

        Parameters
        ----------
        directions : array_like, shape (n,) or (k, n)
            Directions :math:`l` (need not be unit; the zero direction gives 0).

        Returns
        -------
        float or ndarray, shape (k,)
            :math:`\max_{x \in E} l^T x`, in the units of ``l`` times those of x.
        """
        ls, single = self._points(directions, "directions")
        quad = np.einsum("ki,ij,kj->k", ls, self._shape, ls)
        rho = ls @ self._center + np.sqrt(np.maximum(quad, 0.0))
        return float(rho[0]) if single else rho

    def support_point(self, direction: npt.ArrayLike) -> np.ndarray:
        r"""A point of E where :math:`l^T x` is maximal: :math:`c + Q l / \sqrt{l^T Q l}`.

        Parameters
        ----------
        direction : array_like, shape (n,)

        Returns
        -------
        ndarray, shape (n,)
            The support point. When :math:`l^T Q l` is zero (the zero direction,
            or l orthogonal to the range of Q -- then every point of E is a
            maximiser) or below rounding noise, the centre c is returned.
        """
        ell = self._vector(direction, "direction")
        ql = self._shape @ ell
        s = float(ell @ ql)
        noise = 4.0 * self.dim * _EPS * float(np.max(np.abs(self._shape))) * float(ell @ ell)
        if not s > noise:
            return self._center.copy()
        return self._center + ql / math.sqrt(s)

    # ------------------------------------------------------------- affine maps

    def affine(self, matrix: npt.ArrayLike, offset: npt.ArrayLike | None = None) -> Ellipsoid:
        r"""Image under :math:`x \mapsto A x + b`: :math:`E(A c + b,\ A Q A^T)`.

        Parameters
        ----------
        matrix : array_like, shape (m, n)
            :math:`A`; non-square A projects (m < n) or embeds (m > n).
        offset : array_like, shape (m,), optional
            :math:`b`, default 0.

        Returns
        -------
        Ellipsoid
            In :math:`\mathbb{R}^m`; exact (the image of an ellipsoid is one).
        """
        a = as_finite_array(matrix, "matrix", ndim=2)
        if a.shape[1] != self.dim or a.shape[0] == 0:
            raise ValueError(f"matrix must have shape (m, {self.dim}) with m >= 1, got {a.shape}")
        c = a @ self._center
        if offset is not None:
            b = as_finite_array(offset, "offset", ndim=1)
            if b.shape != (a.shape[0],):
                raise ValueError(f"offset must have shape ({a.shape[0]},), got {b.shape}")
            c = c + b
        return Ellipsoid._trusted(c, a @ self._shape @ a.T)

    def project(self, indices: Sequence[int] | npt.ArrayLike) -> Ellipsoid:
        r"""Projection on a subset of coordinates, e.g. ``[0, 1, 2]`` for the position block.

        Equal to :meth:`affine` with the selection matrix (rows of the identity).

        Parameters
        ----------
        indices : sequence of int, length m
            Distinct coordinate indices in ``[0, n)``, in the order wanted.

        Returns
        -------
        Ellipsoid
            In :math:`\mathbb{R}^m`.
        """
        idx = np.asarray(indices)
        if idx.ndim != 1 or idx.size == 0 or not np.issubdtype(idx.dtype, np.integer):
            raise ValueError(f"indices must be a non-empty 1-D integer sequence, got {indices!r}")
        if np.any(idx < 0) or np.any(idx >= self.dim):
            raise ValueError(f"indices must lie in [0, {self.dim}), got {idx.tolist()}")
        if np.unique(idx).size != idx.size:
            raise ValueError(f"indices must be distinct, got {idx.tolist()}")
        return Ellipsoid._trusted(self._center[idx], self._shape[np.ix_(idx, idx)])

    # ----------------------------------------------------------- Minkowski sum

    def minkowski_sum(self, other: Ellipsoid, direction: npt.ArrayLike | None = None) -> Ellipsoid:
        r"""External ellipsoid of the Minkowski sum :math:`E_1 \oplus E_2`.

        .. math::

            E(c_1 + c_2,\ (1 + 1/p) Q_1 + (1 + p) Q_2) \supseteq E_1 \oplus E_2
            \quad \text{for every } p > 0

        (Kurzhanski & Vályi 1997, §2.3; Kurzhanskiy & Varaiya 2007, Eq. 7):

        * ``direction is None`` -- minimum-trace member,
          :math:`p = \sqrt{\operatorname{tr} Q_1 / \operatorname{tr} Q_2}`;
        * ``direction = l`` -- the member tight along l,
          :math:`p = \sqrt{l^T Q_1 l / l^T Q_2 l}`, whose support function
          equals :math:`\rho(l|E_1) + \rho(l|E_2)`.

        If either shape is zero the sum is a translate and is returned exactly.
        If along ``l`` one quadratic form is zero (degenerate operand, l in its
        null space) the tight p is 0 or infinite. A form below its rounding
        noise :math:`\nu_i = n\,\epsilon \max|Q_i|\,\|l\|^2` is replaced by
        :math:`\nu_i`, and p is clamped to :math:`[10^{-8}, 10^{8}]` (every p
        is sound): along such a direction the tightness is limited by rounding
        to about :math:`\sqrt{\nu_1 / l^T Q_2 l}` relative, since the large
        coefficient multiplies the noise. If both forms are at noise level the
        minimum-trace p is used (every p is tight then).

        Parameters
        ----------
        other : Ellipsoid
            Same dimension n.
        direction : array_like, shape (n,), optional

        Returns
        -------
        Ellipsoid
        """
        other = self._same_dim(other, "other")
        q1, q2 = self._shape, other._shape
        c = self._center + other._center
        tr1, tr2 = float(np.trace(q1)), float(np.trace(q2))
        if tr1 <= 0.0:
            return Ellipsoid._trusted(c, q2)
        if tr2 <= 0.0:
            return Ellipsoid._trusted(c, q1)
        p = math.sqrt(tr1 / tr2)
        if direction is not None:
            ell = self._vector(direction, "direction")
            ll = float(ell @ ell)
            # A form below its rounding noise is replaced by the noise: this p balances
            # the tightness lost to (1 + p) against the noise amplified by 1/p.
            nu1 = self.dim * _EPS * float(np.max(np.abs(q1))) * ll
            nu2 = self.dim * _EPS * float(np.max(np.abs(q2))) * ll
            s1 = max(float(ell @ q1 @ ell), nu1)
            s2 = max(float(ell @ q2 @ ell), nu2)
            if s1 > nu1 or s2 > nu2:
                p = min(max(math.sqrt(s1 / s2), _P_MIN), _P_MAX)
        return Ellipsoid._trusted(c, (1.0 + 1.0 / p) * q1 + (1.0 + p) * q2)

    # ------------------------------------------------------------------- cuts

    def _cut_frame(self, normal: np.ndarray) -> tuple[float, np.ndarray]:
        """``(sqrt(a^T Q a), Q a)`` with rounding noise of ``a^T Q a`` mapped to 0."""
        qa = self._shape @ normal
        s = float(normal @ qa)
        noise = 4.0 * self.dim * _EPS * float(np.max(np.abs(self._shape))) * float(normal @ normal)
        return (math.sqrt(s) if s > noise else 0.0), qa

    def cut_halfspace(self, normal: npt.ArrayLike, offset: float) -> Ellipsoid:
        r"""Minimum-volume ellipsoid containing :math:`E \cap \{x : a^T x \le b\}` (deep cut).

        Bland, Goldfarb & Todd (1981), Eqs. (3.7)-(3.9), with
        :math:`g = Q a / \sqrt{a^T Q a}` and the depth
        :math:`\alpha = (a^T c - b) / \sqrt{a^T Q a}`:

        * :math:`\alpha \le -1/r`: E itself (the cut does not help);
        * :math:`\alpha > 1`: the intersection is empty;
        * otherwise :math:`c_+ = c - \tau g`,
          :math:`Q_+ = \delta (Q - \sigma g g^T)` with
          :math:`\tau = (1 + r\alpha)/(r + 1)`,
          :math:`\sigma = 2(1 + r\alpha)/((r + 1)(1 + \alpha))`,
          :math:`\delta = r^2 (1 - \alpha^2)/(r^2 - 1)`.

        r is the rank of Q (the dimension of E's affine hull, n for a full-rank
        Q): the result is minimal within that hull. For r = 1 the exact segment
        :math:`c_+ = c - \tfrac{1+\alpha}{2} g`, :math:`Q_+ = (\tfrac{1-\alpha}{2})^2 Q`
        is returned. If :math:`a^T Q a = 0`, E lies in a hyperplane
        :math:`a^T x = a^T c` and is either kept whole or the cut is empty.

        Parameters
        ----------
        normal : array_like, shape (n,)
            :math:`a`. The zero normal is the constraint :math:`0 \le b`.
        offset : float
            :math:`b`, in the units of :math:`a^T x`.

        Returns
        -------
        Ellipsoid
            E itself when the cut leaves no smaller one (:math:`\alpha \le -1/r`, or
            :math:`a^T Q a = 0` with E inside the half-space).

        Raises
        ------
        EmptyIntersectionError
            If E lies strictly on the far side (:math:`\alpha > 1 + 10^{-12}`).
        """
        a = self._vector(normal, "normal")
        b = _finite_scalar(offset, "offset")
        root_s, qa = self._cut_frame(a)
        ac = float(a @ self._center)
        if root_s == 0.0:
            if ac <= b + _DEPTH_TOL * max(abs(b), abs(ac)):
                return self
            _raise_empty(f"half-space a.x <= {b:g} misses the ellipsoid (a.c = {ac:g})")
        alpha = (ac - b) / root_s
        return self._deep_cut(alpha, qa / root_s)

    def _deep_cut(self, alpha: float, g: np.ndarray) -> Ellipsoid:
        r_dim = self.rank
        if alpha > 1.0 + _DEPTH_TOL:
            _raise_empty(f"half-space misses the ellipsoid (normalised depth {alpha:.6g} > 1)")
        alpha = min(alpha, 1.0)
        if r_dim <= 1:
            if alpha <= -1.0:
                return self
            return Ellipsoid._trusted(
                self._center - 0.5 * (1.0 + alpha) * g, (0.5 * (1.0 - alpha)) ** 2 * self._shape
            )
        if alpha <= -1.0 / r_dim:
            return self
        rn = float(r_dim)
        tau = (1.0 + rn * alpha) / (rn + 1.0)
        sigma = 2.0 * (1.0 + rn * alpha) / ((rn + 1.0) * (1.0 + alpha))
        delta = rn * rn / (rn * rn - 1.0) * (1.0 - alpha * alpha)
        return Ellipsoid._trusted(
            self._center - tau * g, delta * (self._shape - sigma * np.outer(g, g))
        )

    def cut_strip(self, normal: npt.ArrayLike, value: float, half_width: float) -> Ellipsoid:
        r"""Minimum-volume ellipsoid containing :math:`E \cap \{x : |h^T x - z| \le d\}`.

        Parallel cut (Bland, Goldfarb & Todd 1981, §3 "parallel cuts"). In the
        coordinates :math:`x = c + Q^{1/2} u` where E is the unit ball, the
        strip is :math:`t_1 \le u_1 \le t_2` with
        :math:`t_{1,2} = (z \mp d - h^T c)/\sqrt{h^T Q h}` (clipped to
        [-1, 1]). Every member of the S-procedure family

        .. math::

            \|u\|^2 - 1 + \lambda (u_1 - t_1)(u_1 - t_2) \le 0, \quad \lambda \ge 0

        contains the cut ball; it is the ellipsoid with centre
        :math:`m = \kappa s/2` (:math:`s = t_1 + t_2`, :math:`\kappa = \lambda/(1+\lambda)`)
        and squared semi-axes :math:`R/(1+\lambda)` along :math:`u_1` and R across,
        :math:`R = 1 + \lambda D/4 - \kappa s^2/4`, :math:`D = (t_2 - t_1)^2`.
        Its volume :math:`R^{r/2}(1+\lambda)^{-1/2}` is minimal at the positive
        root of

        .. math::

            (r-1) D \lambda^2 + (2 r D - 4 (1 - t_1 t_2)) \lambda - 4 (1 + r t_1 t_2) = 0,

        which exists iff :math:`1 + r t_1 t_2 > 0` (else E is returned, as in
        BGT's condition :math:`\alpha\hat\alpha < 1/n`). Mapped back:
        :math:`c_+ = c + m g`, :math:`Q_+ = R (Q - \kappa g g^T)`,
        :math:`g = Q h/\sqrt{h^T Q h}`. With one side not binding
        (:math:`t_1 \le -1` or :math:`t_2 \ge 1`) the single deep cut
        :meth:`cut_halfspace` of the other side is used (the family reduces to
        it). r is the rank of Q; r = 1 gives the exact segment and d = 0 the
        flat ellipsoid :math:`c + t g,\ (1 - t^2)(Q - g g^T)`.

        Parameters
        ----------
        normal : array_like, shape (n,)
            :math:`h`, nonzero.
        value : float
            :math:`z`, the strip's middle value of :math:`h^T x`.
        half_width : float
            :math:`d \ge 0`.

        Returns
        -------
        Ellipsoid
            E itself when the strip leaves no smaller one (neither side binding,
            :math:`h^T Q h = 0` with E inside the strip, or :math:`1 + r t_1 t_2 \le 0`).

        Raises
        ------
        EmptyIntersectionError
            If the strip misses E.
        """
        h = self._vector(normal, "normal")
        if not h.any():
            raise ValueError("normal must be nonzero")
        z = _finite_scalar(value, "value")
        d = _finite_scalar(half_width, "half_width")
        if d < 0.0:
            raise ValueError(f"half_width must be >= 0, got {d:g}")
        root_s, qh = self._cut_frame(h)
        hc = float(h @ self._center)
        if root_s == 0.0:
            tol = _DEPTH_TOL * max(abs(z) + d, abs(hc), 1.0)
            if abs(hc - z) <= d + tol:
                return self
            _raise_empty(f"strip |h.x - {z:g}| <= {d:g} misses the ellipsoid (h.c = {hc:g})")
        g = qh / root_s
        t1 = (z - d - hc) / root_s
        t2 = (z + d - hc) / root_s
        if t1 > 1.0 + _DEPTH_TOL or t2 < -1.0 - _DEPTH_TOL:
            _raise_empty(f"strip misses the ellipsoid (normalised bounds [{t1:.6g}, {t2:.6g}])")
        t1, t2 = max(t1, -1.0), min(t2, 1.0)
        if t1 <= -1.0 and t2 >= 1.0:
            return self
        if t1 <= -1.0:
            return self._deep_cut(-t2, g)
        if t2 >= 1.0:
            return self._deep_cut(t1, -g)
        r_dim = self.rank
        s = t1 + t2
        if r_dim <= 1:
            return Ellipsoid._trusted(
                self._center + 0.5 * s * g, (0.5 * (t2 - t1)) ** 2 * self._shape
            )
        if 1.0 + r_dim * t1 * t2 <= 0.0:
            return self
        big_d = (t2 - t1) ** 2
        if big_d == 0.0:
            return Ellipsoid._trusted(
                self._center + t1 * g, (1.0 - t1 * t1) * (self._shape - np.outer(g, g))
            )
        a2 = (r_dim - 1.0) * big_d
        a1 = 2.0 * r_dim * big_d - 4.0 * (1.0 - t1 * t2)
        a0 = -4.0 * (1.0 + r_dim * t1 * t2)
        disc = math.sqrt(a1 * a1 - 4.0 * a2 * a0)
        # Stable root of a2 lam^2 + a1 lam + a0 = 0 (a2 > 0 > a0: one positive root).
        lam = -2.0 * a0 / (a1 + disc) if a1 > 0.0 else (disc - a1) / (2.0 * a2)
        kappa = lam / (1.0 + lam)
        big_r = 1.0 + 0.25 * lam * big_d - 0.25 * kappa * s * s
        return Ellipsoid._trusted(
            self._center + 0.5 * kappa * s * g, big_r * (self._shape - kappa * np.outer(g, g))
        )

    # ----------------------------------------------------- measurement update

    def measurement_update(
        self, output_matrix: npt.ArrayLike, measurement: npt.ArrayLike, noise_shape: npt.ArrayLike
    ) -> Ellipsoid:
        r"""External ellipsoid of :math:`E \cap \{x : z - H x \in E(0, V)\}` (thesis Eq. 2.8).

        Set-membership step of Bertsekas & Rhodes (1971) with the ellipsoid
        family of Schweppe (1968): for every :math:`q \ge 0`, with
        :math:`e = z - H c`, :math:`S = V + q H Q H^T`,
        :math:`K = q Q H^T S^{-1}`,

        .. math::

            c_+ = c + K e, \qquad
            Q_+ = (1 + q - q\, e^T S^{-1} e)\,(Q - K H Q)

        contains the intersection (it is the set where
        :math:`(x-c)^T Q^+ (x-c) + q (z-Hx)^T V^{-1} (z-Hx) \le 1 + q`).
        q is chosen for minimum trace by a log-spaced grid refined with a
        bounded Brent search on :math:`\log q`
        (``scipy.optimize.minimize_scalar``); q = 0 (E itself) is always a
        candidate. Scalars are evaluated in the generalised eigenbasis of
        :math:`(H Q H^T, V)` so each trial costs O(m); K is formed by
        Cholesky solves, never an inverse, and :math:`Q - K H Q` in the Joseph
        square-root form :math:`M M^T`,
        :math:`M = [(I - K H) L,\ K L_V / \sqrt{q}]` (:math:`Q = L L^T`,
        :math:`V = L_V L_V^T`), which stays PSD when the update cancels most
        of an ill-conditioned Q.

        The intersection is empty iff :math:`\beta(q) = 1 + q - q e^T S^{-1} e`
        is negative for some q (Lagrangian duality of the two convex
        quadratics; :math:`-\beta(q)` is the minimum over x of the family's form
        minus 1 + q); :math:`\beta` is convex, its minimum is found from the
        monotone root of :math:`\beta'(q)` (Brent).

        Parameters
        ----------
        output_matrix : array_like, shape (m, n)
            :math:`H`.
        measurement : array_like, shape (m,)
            :math:`z`.
        noise_shape : array_like, shape (m, m)
            :math:`V`, symmetric positive definite (the noise set :math:`E(0, V)`).

        Returns
        -------
        Ellipsoid

        Raises
        ------
        EmptyIntersectionError
            If no state in E is consistent with the measurement.
        ValueError
            On wrong shapes, NaN, or V not symmetric positive definite.
        """
        hm, z, v, l_v = self._measurement_data(output_matrix, measurement, noise_shape)
        n = self.dim
        q_mat = self._shape
        e = z - hm @ self._center
        hq = hm @ q_mat  # (m, n)
        # Generalised eigenbasis: L^-1 H Q H^T L^-T = W diag(mu) W^T.
        # One solve with the (well-conditioned, triangular) Cholesky factor of V for
        # all right-hand sides; numpy's small-matrix solve has far less call overhead.
        li = np.linalg.solve(l_v, np.column_stack([hq, e]))
        li_hq, li_e = li[:, :n], li[:, n]  # L^-1 H Q (m, n), L^-1 e (m,)
        p_w = np.linalg.solve(l_v, (li_hq @ hm.T).T)
        p_w = 0.5 * (p_w + p_w.T)  # = L^-1 H Q H^T L^-T, symmetrised
        mu, w = np.linalg.eigh(p_w)
        mu = np.maximum(mu, 0.0)
        e_hat = w.T @ li_e
        f_col = np.sum((w.T @ li_hq) ** 2, axis=1)  # |column i of Q H^T L^-T W|^2
        e2 = e_hat * e_hat

        self._check_nonempty(e2, mu)
        mu_max = float(mu[-1])
        tr_q = float(np.trace(q_mat))
        if mu_max <= 0.0 or tr_q <= 0.0:
            return self  # H Q H^T = 0: the measurement says nothing about the spread of E

        best_q, best_val = min_trace_weight(e2, mu, f_col, tr_q, _RANK_RTOL)
        if not best_val < tr_q:
            return self
        s_mat = v + best_q * (hq @ hm.T)
        l_s = np.linalg.cholesky(0.5 * (s_mat + s_mat.T))  # S = V + q H Q H^T is PD
        sol = _cho_solve(l_s, np.column_stack([hq, e]))
        gain = best_q * sol[:, :n].T  # K = q Q H^T S^-1, (n, m)
        s_inv_e = sol[:, n]
        b_q = max(1.0 + best_q - best_q * float(e @ s_inv_e), 0.0)
        # Q - K H Q in Joseph square-root form, (I - K H) Q (I - K H)^T + K (V/q) K^T =
        # M M^T with M = [(I - K H) L, K L_V / sqrt(q)], Q = L L^T: PSD by construction
        # even when the update cancels most of an ill-conditioned Q.
        # M and K e lie in range(Q) in exact arithmetic; expressing them in the
        # eigenbasis U_r of range(Q) keeps the rounding of this (possibly strongly
        # shrinking) update from adding spurious directions to a degenerate E.
        lam, vec, r = self._eigen()
        u_r = vec[:, :r]
        root = u_r * np.sqrt(lam[:r])
        fac = u_r.T @ np.hstack([root - gain @ (hm @ root), gain @ l_v / math.sqrt(best_q)])
        center = self._center + u_r @ (u_r.T @ (gain @ e))
        return Ellipsoid._trusted(center, b_q * (u_r @ (fac @ fac.T) @ u_r.T))

    def _measurement_data(
        self, output_matrix: npt.ArrayLike, measurement: npt.ArrayLike, noise_shape: npt.ArrayLike
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(H, z, V, L_V) of :meth:`measurement_update`, checked; ``V = L_V L_V^T``."""
        n = self.dim
        hm = as_finite_array(output_matrix, "output_matrix", ndim=2)
        if hm.shape[1] != n or hm.shape[0] == 0:
            raise ValueError(f"output_matrix must have shape (m, {n}) with m >= 1, got {hm.shape}")
        m = hm.shape[0]
        z = as_finite_array(measurement, "measurement", ndim=1)
        if z.shape != (m,):
            raise ValueError(f"measurement must have shape ({m},), got {z.shape}")
        v = as_finite_array(noise_shape, "noise_shape", ndim=2)
        if v.shape != (m, m):
            raise ValueError(f"noise_shape must have shape ({m}, {m}), got {v.shape}")
        v_scale = float(np.max(np.abs(v)))
        if float(np.max(np.abs(v - v.T))) > _SYM_RTOL * v_scale:
            raise ValueError("noise_shape is not symmetric")
        v = 0.5 * (v + v.T)
        try:
            l_v = np.linalg.cholesky(v)
        except np.linalg.LinAlgError:
            raise ValueError("noise_shape must be positive definite") from None
        if v_scale == 0.0 or float(np.min(np.diag(l_v))) <= 0.0:
            raise ValueError("noise_shape must be positive definite")

        return hm, z, v, l_v

    @staticmethod
    def _check_nonempty(e2: np.ndarray, mu: np.ndarray) -> None:
        """Raise if :math:`\\min_{q \\ge 0} \\beta(q) < 0` (see :meth:`measurement_update`)."""
        total = float(np.sum(e2))
        if total <= 1.0:
            return  # beta'(0) = 1 - |e_hat|^2 >= 0: beta is minimal at q = 0, beta(0) = 1
        free = mu <= 0.0
        if float(np.sum(e2[free])) > 1.0:
            _raise_empty("measurement is inconsistent with the ellipsoid (beta(q) -> -inf)")

        def dbeta(q: float) -> float:
            return 1.0 - float(np.sum(e2 / (1.0 + q * mu) ** 2))

        hi = 1.0 / float(np.max(mu))
        while dbeta(hi) < 0.0:
            hi *= 4.0
            if not math.isfinite(hi) or hi > 1e300:
                break
        if not math.isfinite(hi) or hi > 1e300:
            q_star = hi
        else:
            q_star = float(scipy.optimize.brentq(dbeta, 0.0, hi, xtol=1e-14 * hi, rtol=4 * _EPS))
        b_min = 1.0 + q_star * (1.0 - float(np.sum(e2 / (1.0 + q_star * mu))))
        if b_min < 0.0:
            _raise_empty(
                f"measurement is inconsistent with the ellipsoid (min beta(q) = {b_min:.3g} < 0)"
            )

    # ------------------------------------------------------------ containment

    def _coords(self, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Quadratic form on the range and distance off the affine hull, per point."""
        lam, vec, r = self._eigen()
        y = (pts - self._center) @ vec
        form = np.sum(y[:, :r] ** 2 / lam[:r], axis=1)
        off = np.sqrt(np.sum(y[:, r:] ** 2, axis=1))
        return form, off

    def contains(self, points: npt.ArrayLike, tol: float = 1e-9) -> bool | np.ndarray:
        r"""Exact membership test, vectorised.

        x is in E iff :math:`(x-c)^T Q^+ (x-c) \le 1 + \text{tol}` and the
        distance of :math:`x - c` from the range of Q is at most
        :math:`\text{tol}\sqrt{\lambda_{\max}(Q)}` (a point off E's affine hull
        is outside). Uses the cached eigen-decomposition of Q.

        Parameters
        ----------
        points : array_like, shape (n,) or (k, n)
        tol : float, default 1e-9
            Relative tolerance, >= 0.

        Returns
        -------
        bool or ndarray of bool, shape (k,)
        """
        pts, single = self._points(points, "points")
        tol = _finite_scalar(tol, "tol")
        if tol < 0.0:
            raise ValueError(f"tol must be >= 0, got {tol:g}")
        form, off = self._coords(pts)
        inside = (form <= 1.0 + tol) & (off <= tol * math.sqrt(float(self._eigen()[0][0])))
        return bool(inside[0]) if single else inside

    def _restrict(self, other: Ellipsoid, tol: float) -> tuple[np.ndarray, np.ndarray] | None:
        """``other`` in the coordinates where self is the unit ball of its hull, or None if
        ``other`` leaves the hull."""
        lam, vec, r = self._eigen()
        dc = other._center - self._center
        scale = tol * math.sqrt(float(lam[0]))
        if r < self.dim:
            null = vec[:, r:]
            off_c = float(np.linalg.norm(null.T @ dc))
            off_q = max(float(np.trace(null.T @ other._shape @ null)), 0.0)
            if off_c > scale or off_q > tol * float(lam[0]):
                return None
        t = vec[:, :r].T / np.sqrt(lam[:r])[:, None]  # (r, n): x - c -> unit-ball coordinates
        return t @ dc, t @ other._shape @ t.T

    def _max_form(self, other: Ellipsoid, tol: float) -> float:
        r"""Max over ``other`` of self's quadratic form (inf if ``other`` leaves the hull).

        In unit-ball coordinates other is :math:`E(\gamma, \operatorname{diag}(\kappa))`
        (after rotating by the eigenvectors of its shape); the maximum of
        :math:`\|\gamma + \operatorname{diag}(\sqrt\kappa) v\|^2` over
        :math:`\|v\| \le 1` is a trust-region problem whose multiplier
        :math:`\nu \ge \kappa_{\max}` solves the secular equation
        :math:`\sum_i \kappa_i \gamma_i^2 / (\nu - \kappa_i)^2 = 1`; then
        :math:`v_i = \sqrt{\kappa_i}\gamma_i/(\nu - \kappa_i)`. If the sum is
        <= 1 at :math:`\nu = \kappa_{\max}` (the "hard case") the rest of the unit
        norm of v goes to the top eigenvector.
        """
        if self.rank == 0:
            same = np.allclose(other._center, self._center, rtol=0.0, atol=0.0)
            return 0.0 if same and not other._shape.any() else math.inf
        restricted = self._restrict(other, tol)
        if restricted is None:
            return math.inf
        gc, gq = restricted
        kappa, wv = np.linalg.eigh(0.5 * (gq + gq.T))
        kappa = np.maximum(kappa, 0.0)
        gamma = wv.T @ gc
        k_max = float(kappa[-1])
        if k_max <= 0.0:
            return float(gamma @ gamma)
        delta = k_max - kappa
        weight = kappa * gamma * gamma
        act = weight > 0.0
        w_act, d_act = weight[act], delta[act]

        def secular(t: float) -> float:
            with np.errstate(divide="ignore"):
                total = float(np.sum(w_act / (t + d_act) ** 2))
            return 1.0 / math.sqrt(total) - 1.0 if total > 0.0 else 1.0

        t_hi = math.sqrt(float(np.sum(weight))) + 0.0
        v = np.zeros_like(gamma)
        pos = kappa > 0.0
        if secular(0.0) < 0.0 and t_hi > 0.0:
            t = float(scipy.optimize.brentq(secular, 0.0, t_hi, xtol=1e-15 * (t_hi + k_max)))
            v[pos] = np.sqrt(kappa[pos]) * gamma[pos] / (t + delta[pos])
        else:
            top = delta <= 0.0
            rest = pos & ~top
            v[rest] = np.sqrt(kappa[rest]) * gamma[rest] / delta[rest]
            fill = max(1.0 - float(v @ v), 0.0)
            i_top = int(np.flatnonzero(top)[-1])
            v[i_top] = math.copysign(math.sqrt(fill), gamma[i_top] if gamma[i_top] else 1.0)
        u = gamma + np.sqrt(kappa) * v
        return float(u @ u)

    def contains_ellipsoid(self, other: Ellipsoid, tol: float = 1e-9) -> bool:
        r"""Whether ``other`` :math:`\subseteq` self, without an SDP.

        Reduction: map self to the unit ball of its affine hull
        (:math:`u = \Lambda_r^{-1/2} U_r^T (x - c)`, eigen-decomposition of Q);
        ``other`` must first lie in that hull (its centre within ``tol``
        times self's largest semi-axis :math:`\sqrt{\lambda_{\max}}`, the trace
        of its shape across the hull at most ``tol`` :math:`\lambda_{\max}` --
        quadratic, like the form below), and then it is inside iff
        :math:`\max_{x \in \text{other}} \|u(x)\|^2 \le 1 + \text{tol}`. That
        maximum of a convex quadratic over an ellipsoid is a trust-region
        problem, solved exactly through its 1-D secular equation (the S-lemma
        multiplier; see :meth:`_max_form`).

        Parameters
        ----------
        other : Ellipsoid
            Same dimension.
        tol : float, default 1e-9

        Returns
        -------
        bool
        """
        other = self._same_dim(other, "other")
        tol = _finite_scalar(tol, "tol")
        if tol < 0.0:
            raise ValueError(f"tol must be >= 0, got {tol:g}")
        return self._max_form(other, tol) <= 1.0 + tol

    # ------------------------------------------------------------- projection

    def closest_point(self, point: npt.ArrayLike) -> np.ndarray:
        r"""Euclidean projection of ``point`` onto E.

        Points inside (:meth:`contains`, default tolerance) are returned as
        they are. Otherwise, in eigen coordinates :math:`y = U^T (p - c)`, the
        component off the range of Q cannot be reached and the range part is
        :math:`w_i = \lambda_i y_i / (\lambda_i + \mu)`, with :math:`\mu > 0`
        the root of the secular equation
        :math:`\sum_i \lambda_i y_i^2 / (\lambda_i + \mu)^2 = 1`
        (KKT of :math:`\min \|w - y\|^2` s.t. :math:`\sum w_i^2/\lambda_i \le 1`),
        found by Brent's method in :math:`[0, \sqrt{\sum_i \lambda_i y_i^2}]`.

        Parameters
        ----------
        point : array_like, shape (n,) or (k, n)

        Returns
        -------
        ndarray, shape (n,) or (k, n)
        """
        pts, single = self._points(point, "point")
        out = np.array(pts, dtype=np.float64)
        inside = np.atleast_1d(self.contains(pts))
        lam, vec, r = self._eigen()
        for i in np.flatnonzero(~inside):
            y = (pts[i] - self._center) @ vec[:, :r]
            lr = lam[:r]
            wy2 = lr * y * y
            mu_hi = math.sqrt(float(np.sum(wy2)))

            def secular(mu: float, wy2: np.ndarray = wy2, lr: np.ndarray = lr) -> float:
                return float(np.sum(wy2 / (lr + mu) ** 2)) - 1.0

            if r == 0 or float(np.sum(y * y / lr)) <= 1.0 or mu_hi == 0.0:
                w = y
            else:
                mu = float(
                    scipy.optimize.brentq(secular, 0.0, mu_hi, xtol=1e-15 * mu_hi, rtol=4 * _EPS)
                )
                w = lr * y / (lr + mu)
            out[i] = self._center + vec[:, :r] @ w
        return out[0] if single else out

    def distance(self, point: npt.ArrayLike) -> float | np.ndarray:
        """Euclidean distance from ``point`` to E (0 inside), see :meth:`closest_point`.

        Parameters
        ----------
        point : array_like, shape (n,) or (k, n)

        Returns
        -------
        float or ndarray, shape (k,)
            In the units of x.
        """
        pts, single = self._points(point, "point")
        dist = np.linalg.norm(pts - self.closest_point(pts), axis=1)
        return float(dist[0]) if single else dist

    # ------------------------------------------------------ volume and sample

    def volume(self) -> float:
        r"""n-dimensional volume :math:`\frac{\pi^{n/2}}{\Gamma(n/2 + 1)}\sqrt{\det Q}`.

        0 for a degenerate shape (rank < n).
        """
        lam, _, r = self._eigen()
        n = self.dim
        if r < n:
            return 0.0
        log_v = 0.5 * n * math.log(math.pi) - math.lgamma(0.5 * n + 1.0)
        return math.exp(log_v + 0.5 * float(np.sum(np.log(lam))))

    def sample(self, n_points: int, rng: np.random.Generator) -> np.ndarray:
        r"""Points uniformly distributed inside E.

        :math:`x = c + U_r \Lambda_r^{1/2} \rho\, d`, d uniform on the unit
        sphere of :math:`\mathbb{R}^r` (normalised normals) and
        :math:`\rho = U^{1/r}`, U uniform on [0, 1] (Muller 1959); r is the
        rank of Q, so a degenerate E is sampled uniformly inside its affine
        hull. For r = 0 every point is the centre.

        Parameters
        ----------
        n_points : int
            Number of points, >= 0.
        rng : numpy.random.Generator

        Returns
        -------
        ndarray, shape (n_points, n)
        """
        if not isinstance(rng, np.random.Generator):
            raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        if isinstance(n_points, bool) or not isinstance(n_points, int | np.integer):
            raise ValueError(f"n_points must be an integer, got {n_points!r}")
        k = int(n_points)
        if k < 0:
            raise ValueError(f"n_points must be >= 0, got {k}")
        lam, vec, r = self._eigen()
        if r == 0:
            return np.tile(self._center, (k, 1))
        d = rng.standard_normal((k, r))
        norms = np.linalg.norm(d, axis=1, keepdims=True)
        norms[norms == 0.0] = 1.0
        radius = rng.random((k, 1)) ** (1.0 / r)
        u = d / norms * radius
        return self._center + (u * np.sqrt(lam[:r])) @ vec[:, :r].T


def _cho_solve(chol: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Solve :math:`L L^T X = B` by two triangular solves with the Cholesky factor L."""
    return np.linalg.solve(chol.T, np.linalg.solve(chol, rhs))


def _finite_scalar(value: object, name: str) -> float:
    arr = as_finite_array(value, name, ndim=0)
    return float(arr)


def _raise_empty(message: str) -> NoReturn:
    raise EmptyIntersectionError(f"empty intersection: {message}")
