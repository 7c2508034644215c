r"""Reachable-set predictors under delayed measurements (thesis chapter 2).

The intruder follows the linear model of thesis Eq. 2.1 (Eq. 2.7 with outputs)

.. math::

    x_{k+1} = A x_k + G w_k, \quad w_k \in W = \mathcal E(w_c, Q_W), \qquad
    z_k = H x_k + v_k, \quad v_k \in V,

with one time-invariant ``(A, G, W)``. Three predictors, all generic in the model:

* :class:`InitialConditionPredictor` -- thesis Eq. 2.2: from an initial set
  :math:`X_0` only, :math:`\hat X_{k+1} = A \hat X_k \oplus G W`; grows without bound.
* :class:`DelayedStatePredictor` -- Algorithm 1, Eq. 2.6: from the newest
  (delayed, exact) state measurement :math:`x(t_m)`,
  :math:`X(t_m + n\,\Delta t) = A^n x \oplus \bigoplus_{i<n} A^i G W`.
* :class:`DelayedOutputPredictor` -- Algorithm 2, Eqs. 2.8-2.12: the
  set-membership filter :math:`S_{k|k} = (A S_{k-1|k-1} \oplus G W) \cap \{x : z_k - H x \in V\}`
  up to the newest output measurement, then the same propagation.

Every predictor counts ``n`` in steps *from the measurement's own time*, so a
delay that changes from one measurement to the next is just a different ``n``.

Two representations of each predicted set are offered:

* ``support`` / ``support_many`` return the **exact** support function of the
  true (non-ellipsoidal) Minkowski sum, using that the support function of a
  sum is the sum of the supports (Le Guernic & Girard 2009, "Reachability
  analysis of hybrid systems using support functions", and Le Guernic & Girard
  2010, Nonlinear Analysis: Hybrid Systems 4(2)):

  .. math::

      \rho(l \mid A^n X \oplus \textstyle\bigoplus_{i<n} A^i G W)
      = \rho\big((A^n)^T l \mid X\big)
        + \sum_{i<n} \Big( l^T A^i G w_c + \sqrt{l^T A^i G Q_W G^T A^{iT} l} \Big).

  This is what the MPC half-spaces use.
* ``predict`` returns ellipsoids built with the minimum-trace external
  Minkowski sum (one outer ellipsoid per step, for display and the API); they
  contain the exact sets.

The disturbance sets of the intruder's bounded acceleration are built in
:mod:`gcs.core.disturbance`: :func:`~gcs.core.disturbance.sound_acceleration_disturbance`
(sound for any measurable acceleration inside its bound), its general form for any
linear model :func:`~gcs.core.disturbance.sound_input_disturbance`, and
:func:`~gcs.core.disturbance.zoh_acceleration_disturbance` (piecewise-constant
acceleration only; *not* sound for the real intruder, kept for comparison).

Everything here is pure computation: no clocks, sockets or threads. The
predictors cache the matrix powers :math:`A^i` and factors of
:math:`A^i G Q_W G^T A^{iT}` (grown on demand); the cache is the only state
they hold and it never changes a result.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from gcs.core.sets import Ellipsoid
from gcs.validation import as_finite_array

__all__ = [
    "DelayedOutputPredictor",
    "DelayedStatePredictor",
    "InitialConditionPredictor",
    "OutputFilterState",
]

_LOG = logging.getLogger(__name__)

#: Initial capacity (steps) of the power cache.
_MIN_CACHE_STEPS = 32
#: Largest step count accepted (a guard against a nonsense delay, e.g. ms passed as steps).
MAX_STEPS = 100_000


# --------------------------------------------------------------------------- shared propagation


class _Propagation:
    r"""The model ``(A, G, W)`` with a growing cache of :math:`A^i` and disturbance factors.

    Cached, for :math:`i = 0 .. c` (capacity :math:`c`):

    * ``powers[i]`` :math:`= A^i`, shape (c+1, n, n);
    * ``factor_row`` :math:`= [F_0, \dots, F_{c-1}]`, :math:`F_i = A^i G S` with
      :math:`S S^T = Q_W`, shape (n, c r), so
      :math:`\sqrt{l^T A^i G Q_W G^T A^{iT} l} = \lVert F_i^T l \rVert`;
    * ``centers[k]`` :math:`= \sum_{i<k} A^i G w_c`, shape (c+1, n).
    """

    __slots__ = (
        "_centers",
        "_factor_row",
        "_gs",
        "_gwc",
        "_has_center",
        "_point_shapes",
        "_powers",
        "_stacked_shapes",
        "a",
        "dim",
        "g",
        "gw",
        "w",
    )

    def __init__(self, a: object, g: object | None, w: Ellipsoid) -> None:
        a_arr = as_finite_array(a, "A", ndim=2)
        n = a_arr.shape[0]
        if a_arr.shape != (n, n) or n == 0:
            raise ValueError(f"A must be a non-empty square matrix, got shape {a_arr.shape}")
        if g is None:
            g_arr = np.eye(n)
        else:
            g_arr = as_finite_array(g, "G", ndim=2)
            if g_arr.shape[0] != n:
                raise ValueError(
                    f"G must have {n} rows to match A ({n}x{n}), got shape {g_arr.shape}"
                )
        if not isinstance(w, Ellipsoid):
            raise ValueError(f"W must be an Ellipsoid, got {type(w).__name__}")
        w_center = np.asarray(w.center, dtype=np.float64)
        w_shape = np.asarray(w.shape, dtype=np.float64)
        p = g_arr.shape[1]
        if w_center.shape != (p,):
            raise ValueError(
                f"W has dimension {w_center.shape[0]} but G has {p} columns "
                f"(G is {g_arr.shape[0]}x{p}; G=None means the {n}x{n} identity)"
            )
        self.a = _readonly(a_arr)
        self.g = _readonly(g_arr)
        self.w = w
        self.dim = n
        # G W as a set in state space: E(G w_c, G Q_W G^T) (affine image).
        self.gw = w.affine(g_arr)
        # Factor Q_W = S S^T from its eigen-decomposition, dropping the null space
        # (degenerate W is the normal case, e.g. rank 3 in 6-D).
        lam, vec = np.linalg.eigh(0.5 * (w_shape + w_shape.T))
        keep = lam > max(float(lam.max(initial=0.0)), 0.0) * p * np.finfo(float).eps
        s = vec[:, keep] * np.sqrt(lam[keep])
        if s.shape[1] == 0:
            s = np.zeros((p, 1))
        self._gs = g_arr @ s
        self._gwc = g_arr @ w_center
        self._has_center = bool(np.any(self._gwc != 0.0))
        self._powers = np.eye(n)[None, :, :]
        self._factor_row = np.zeros((n, 0))
        self._centers = np.zeros((1, n))
        self._point_shapes: list[np.ndarray] = []
        self._stacked_shapes: np.ndarray | None = None
        self._grow(_MIN_CACHE_STEPS)

    # -- cache

    def _grow(self, steps: int) -> None:
        """Make the cache hold at least ``steps`` steps (doubling, so growth is amortised)."""
        cap = self._powers.shape[0] - 1
        if steps <= cap:
            return
        new_cap = max(steps, 2 * cap, _MIN_CACHE_STEPS)
        n = self.dim
        powers = np.empty((new_cap + 1, n, n))
        powers[: cap + 1] = self._powers
        for i in range(cap, new_cap):
            powers[i + 1] = self.a @ powers[i]
        factors = np.matmul(powers[:new_cap], self._gs)  # (new_cap, n, r): A^i G S
        # block row [F_0, F_1, ...], shape (n, new_cap * r), for one product l^T [F_0, F_1, ...]
        factor_row = np.ascontiguousarray(factors.transpose(1, 0, 2).reshape(n, -1))
        centers = np.zeros((new_cap + 1, n))
        if self._has_center:
            np.cumsum(powers[:new_cap] @ self._gwc, axis=0, out=centers[1:])
        # Swap in complete arrays only, so a reader never sees a half-built cache.
        self._powers, self._factor_row, self._centers = powers, factor_row, centers
        _LOG.debug("prediction cache grown to %d steps (dim %d)", new_cap, n)

    def power(self, n: int) -> np.ndarray:
        """:math:`A^n`, shape (dim, dim) (read from the cache)."""
        self._grow(n)
        return self._powers[n]

    # -- exact support terms

    def transposed(self, steps: np.ndarray, dirs: np.ndarray) -> np.ndarray:
        r""":math:`u_j = (A^{n_j})^T l_j`, (N, dim): :math:`\rho(l_j|A^{n_j} X) = \rho(u_j|X)`."""
        self._grow(int(steps.max()) if steps.shape[0] else 0)
        # l^T A^n as a row: (N, 1, dim) @ (N, dim, dim) -> (N, 1, dim)
        return np.matmul(dirs[:, None, :], self._powers[steps])[:, 0, :]

    def propagated_point(self, steps: np.ndarray, dirs: np.ndarray, x: np.ndarray) -> np.ndarray:
        r""":math:`l_j^T A^{n_j} x`, shape (N,)."""
        self._grow(int(steps.max()) if steps.shape[0] else 0)
        return np.einsum("jn,jn->j", dirs, self._powers[steps] @ x)

    def disturbance_support(self, steps: np.ndarray, dirs: np.ndarray) -> np.ndarray:
        r"""Exact :math:`\sum_{i<n_j} \rho(l_j \mid A^i G W)` for each pair ``(n_j, l_j)``.

        .. math::

            \sum_{i<n_j} \rho(l_j \mid A^i G W)
            = l_j^T \sum_{i<n_j} A^i G w_c + \sum_{i<n_j} \lVert F_i^T l_j \rVert

        (Le Guernic & Girard 2009). All :math:`F_i^T l_j`, ``i < max n_j``, come
        from one matrix product with the cached ``(dim, c r)`` block row
        :math:`[F_0, F_1, \dots]`; terms with :math:`i \ge n_j` are masked out.

        Parameters
        ----------
        steps : ndarray of int, shape (N,)
            :math:`n_j \ge 0`.
        dirs : ndarray, shape (N, dim)
            :math:`l_j`.

        Returns
        -------
        ndarray, shape (N,)
        """
        count = steps.shape[0]
        nmax = int(steps.max()) if count else 0
        self._grow(nmax)
        rank = self._gs.shape[1]
        proj = (dirs @ self._factor_row[:, : nmax * rank]).reshape(count, nmax, rank)
        norms = np.sqrt(np.einsum("jir,jir->ji", proj, proj))
        dist = np.einsum("ji,ji->j", norms, np.arange(nmax)[None, :] < steps[:, None])
        if self._has_center:
            dist = dist + np.einsum("jn,jn->j", dirs, self._centers[steps])
        return dist

    # -- outer ellipsoids

    def propagate(self, first: Ellipsoid, n: int) -> list[Ellipsoid]:
        r"""``[X_1 .. X_n]``: :math:`X_{k+1} = A X_k \oplus G W` (min-trace), ``X_1 = first``."""
        sets: list[Ellipsoid] = []
        current = first
        for k in range(n):
            if k > 0:
                current = current.affine(self.a).minkowski_sum(self.gw)
            sets.append(current)
        return sets

    def propagate_point(self, x: np.ndarray, n: int) -> list[Ellipsoid]:
        r"""``[X_1 .. X_n]`` from the exact point ``x``: :meth:`propagate` of ``A x + G W``.

        The min-trace recursion :math:`S_{k+1} = (1 + 1/p) A S_k A^T + (1 + p) G Q_W G^T`
        involves shapes only, and the centre of :math:`X_k` is
        :math:`A^k x + \sum_{i<k} A^i G w_c`; so the shapes are computed once per
        model and cached, and each call costs ``n`` matrix-vector products. The
        result equals :meth:`propagate` of ``first = A x + G W``.
        """
        self._grow(n)
        shapes = self._point_shapes
        if len(shapes) < n:
            current = (
                Ellipsoid._trusted(np.zeros(self.dim), shapes[-1])
                if shapes
                else self.gw.affine(np.eye(self.dim), -np.asarray(self.gw.center))
            )
            while len(shapes) < n:
                if shapes:
                    current = (
                        current.affine(self.a)
                        .minkowski_sum(self.gw)
                        .affine(np.eye(self.dim), -np.asarray(self.gw.center))
                    )
                shapes.append(np.asarray(current.shape))
        # centre of X_k = A^k x + sum_{i<k} A^i G w_c, k = 1..n
        centers = self._powers[1 : n + 1] @ x + self._centers[1 : n + 1]
        return [Ellipsoid._trusted(centers[k], shapes[k]) for k in range(n)]

    def point_blocks(self, x: np.ndarray, steps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Centres (N, dim) and shapes (N, dim, dim) of :meth:`propagate_point` at ``steps``.

        The same sets, for steps ``>= 1``, as arrays (no :class:`Ellipsoid` objects:
        the hot path of an MPC step needs only a few of them).
        """
        n = int(steps.max()) if steps.shape[0] else 0
        if len(self._point_shapes) < n:
            self.propagate_point(x, n)
        if self._stacked_shapes is None or self._stacked_shapes.shape[0] < n:
            self._stacked_shapes = np.array(self._point_shapes)
        centers = self._powers[steps] @ x + self._centers[steps]
        return centers, self._stacked_shapes[steps - 1]

    # -- input checks

    def check_directions(self, directions: object) -> tuple[np.ndarray, bool]:
        """Directions as (k, dim) and whether a single (dim,) direction was given."""
        d = as_finite_array(directions, "directions")
        if d.ndim == 1 and d.shape[0] == self.dim:
            return d[None, :], True
        if d.ndim == 2 and d.shape[1] == self.dim:
            return d, False
        raise ValueError(
            f"directions must have shape ({self.dim},) or (k, {self.dim}), got {d.shape}"
        )

    def check_state(self, x: object) -> np.ndarray:
        arr = as_finite_array(x, "x", ndim=1)
        if arr.shape != (self.dim,):
            raise ValueError(f"x must have shape ({self.dim},), got {arr.shape}")
        return arr

    def check_set(self, x_set: object, name: str) -> Ellipsoid:
        if not isinstance(x_set, Ellipsoid):
            raise ValueError(f"{name} must be an Ellipsoid, got {type(x_set).__name__}")
        if np.shape(x_set.center) != (self.dim,):
            raise ValueError(
                f"{name} must have dimension {self.dim}, got {np.shape(x_set.center)[0]}"
            )
        return x_set

    def check_many(self, steps: object, directions: object) -> tuple[np.ndarray, np.ndarray]:
        st = _check_step_array(steps)
        d = as_finite_array(directions, "directions", ndim=2)
        if d.shape != (st.shape[0], self.dim):
            raise ValueError(
                f"directions must have shape ({st.shape[0]}, {self.dim}) "
                f"(one direction per step), got {d.shape}"
            )
        return st, d


# --------------------------------------------------------------------------- predictors


class _PredictorBase:
    __slots__ = ("_prop",)

    def __init__(self, a: object, g: object | None, w: Ellipsoid) -> None:
        self._prop = _Propagation(a, g, w)

    @property
    def a(self) -> np.ndarray:
        """State matrix ``A``, shape (n, n) (read-only)."""
        return self._prop.a

    @property
    def g(self) -> np.ndarray:
        """Disturbance matrix ``G``, shape (n, p) (read-only; identity if built with ``None``)."""
        return self._prop.g

    @property
    def w(self) -> Ellipsoid:
        """Disturbance set ``W`` (p-dimensional)."""
        return self._prop.w

    @property
    def dim(self) -> int:
        """State dimension ``n``."""
        return self._prop.dim

    def powers(self, n: int) -> np.ndarray:
        """:math:`A^0 .. A^n`, shape (n + 1, dim, dim): a read-only view of the cache."""
        prop = self._prop
        prop._grow(_check_step(n))
        view = prop._powers[: n + 1].view()
        view.flags.writeable = False
        return view

    def _support_set(self, x_set: Ellipsoid, steps: np.ndarray, dirs: np.ndarray) -> np.ndarray:
        u = self._prop.transposed(steps, dirs)
        rho = np.asarray(x_set.support(u), dtype=np.float64)
        return rho + self._prop.disturbance_support(steps, dirs)

    def _support_point(self, x: np.ndarray, steps: np.ndarray, dirs: np.ndarray) -> np.ndarray:
        prop = self._prop
        return prop.propagated_point(steps, dirs, x) + prop.disturbance_support(steps, dirs)


class InitialConditionPredictor(_PredictorBase):
    r"""Reachable sets from an initial set only (thesis Eq. 2.2).

    .. math:: \hat X_0 = X_0, \qquad \hat X_{k+1} = A \hat X_k \oplus G W.

    Parameters
    ----------
    a : array_like, shape (n, n)
        State matrix ``A`` of Eq. 2.1.
    g : array_like, shape (n, p), or None
        Disturbance matrix ``G``; ``None`` is the identity (then ``p = n``).
    w : Ellipsoid
        Disturbance set ``W``, dimension ``p`` (may be degenerate).

    Raises
    ------
    ValueError
        On inconsistent shapes or non-finite entries.
    """

    __slots__ = ()

    def predict(self, x0_set: Ellipsoid, n: int) -> list[Ellipsoid]:
        r"""Outer ellipsoids :math:`\hat X_1, \dots, \hat X_n` (min-trace Minkowski sums).

        Parameters
        ----------
        x0_set : Ellipsoid
            :math:`X_0`, dimension ``n``.
        n : int
            Number of steps, >= 0.

        Returns
        -------
        list of Ellipsoid
            Length ``n``; entry ``k-1`` contains the true set :math:`\hat X_k`.
        """
        x0_set = self._prop.check_set(x0_set, "x0_set")
        n = _check_step(n)
        if n == 0:
            return []
        first = x0_set.affine(self._prop.a).minkowski_sum(self._prop.gw)
        return self._prop.propagate(first, n)

    def support(self, x0_set: Ellipsoid, n: int, directions: object) -> np.ndarray | float:
        r"""Exact support of :math:`\hat X_n = A^n X_0 \oplus \bigoplus_{i<n} A^i G W`.

        :math:`\rho(l) = \rho((A^n)^T l \mid X_0) + \sum_{i<n} \rho(l \mid A^i G W)`
        (Le Guernic & Girard 2009).

        Parameters
        ----------
        x0_set : Ellipsoid
        n : int
            Steps from time 0, >= 0.
        directions : array_like, shape (dim,) or (k, dim)

        Returns
        -------
        float or ndarray, shape (k,)
        """
        x0_set = self._prop.check_set(x0_set, "x0_set")
        n = _check_step(n)
        dirs, single = self._prop.check_directions(directions)
        out = self._support_set(x0_set, np.full(dirs.shape[0], n, dtype=np.intp), dirs)
        return float(out[0]) if single else out

    def support_many(self, x0_set: Ellipsoid, steps: object, directions: object) -> np.ndarray:
        """Exact supports for pairs ``(steps[j], directions[j])``; see :meth:`support`.

        Parameters
        ----------
        x0_set : Ellipsoid
        steps : array_like of int, shape (N,)
        directions : array_like, shape (N, dim)

        Returns
        -------
        ndarray, shape (N,)
        """
        x0_set = self._prop.check_set(x0_set, "x0_set")
        st, dirs = self._prop.check_many(steps, directions)
        return self._support_set(x0_set, st, dirs)


class DelayedStatePredictor(_PredictorBase):
    r"""Reachable sets from a delayed exact state measurement (thesis Algorithm 1, Eq. 2.6).

    For a measurement :math:`x = x(t_m)`, ``n`` steps after the measurement's own time:

    .. math::

        X(t_m + n\,\Delta t) = A^n x \oplus \bigoplus_{i=0}^{n-1} A^i G W,

    (Eq. 2.6 with a time-invariant model, where :math:`A^{(i,\tau)} = A^i`), with
    the exact support function

    .. math::

        \rho(l) = l^T A^n x + \sum_{i<n} \Big(l^T A^i G w_c
                   + \sqrt{l^T A^i G Q_W G^T A^{iT} l}\Big)

    (Le Guernic & Girard 2009). Refreshing the measurement every step keeps the
    set size constant in ``n`` (the thesis' Fig. 2.3).

    Parameters
    ----------
    a : array_like, shape (n, n)
        State matrix ``A``.
    g : array_like, shape (n, p), or None
        Disturbance matrix ``G``; ``None`` is the identity (use it with
        :func:`gcs.core.disturbance.sound_acceleration_disturbance`, which is already in
        state space).
    w : Ellipsoid
        Disturbance set ``W``, dimension ``p`` (may be degenerate).
    """

    __slots__ = ()

    def predict(self, x: object, n: int) -> list[Ellipsoid]:
        r"""Outer ellipsoids of :math:`X(t_m + k\,\Delta t)`, ``k = 1 .. n``.

        ``X_1 = E(A x + G w_c, G Q_W G^T)`` is exact; later steps use min-trace sums.

        Parameters
        ----------
        x : array_like, shape (dim,)
            The measured state at its own time :math:`t_m`.
        n : int
            Number of steps, >= 0.

        Returns
        -------
        list of Ellipsoid
            Length ``n``.
        """
        x_arr = self._prop.check_state(x)
        n = _check_step(n)
        if n == 0:
            return []
        return self._prop.propagate_point(x_arr, n)

    def predict_blocks(self, x: object, steps: object) -> tuple[np.ndarray, np.ndarray]:
        r"""The outer ellipsoids of :meth:`predict` at ``steps`` (each >= 1), as arrays.

        Returns
        -------
        centers : ndarray, shape (N, dim)
        shapes : ndarray, shape (N, dim, dim)
            ``predict(x, max(steps))[steps[j] - 1]`` is ``E(centers[j], shapes[j])``.
        """
        x_arr = self._prop.check_state(x)
        st = _check_step_array(steps)
        if st.shape[0] and int(st.min()) < 1:
            raise ValueError("predict_blocks needs steps >= 1")
        return self._prop.point_blocks(x_arr, st)

    def support(self, x: object, n: int, directions: object) -> np.ndarray | float:
        """Exact support of the set ``n`` steps after the measurement ``x``.

        Parameters
        ----------
        x : array_like, shape (dim,)
        n : int
            Steps from the measurement's time, >= 0 (``n = 0`` gives ``l^T x``).
        directions : array_like, shape (dim,) or (k, dim)

        Returns
        -------
        float or ndarray, shape (k,)
        """
        x_arr = self._prop.check_state(x)
        n = _check_step(n)
        dirs, single = self._prop.check_directions(directions)
        out = self._support_point(x_arr, np.full(dirs.shape[0], n, dtype=np.intp), dirs)
        return float(out[0]) if single else out

    def support_many(self, x: object, steps: object, directions: object) -> np.ndarray:
        r"""Exact supports for one measurement and pairs ``(steps[j], directions[j])``, vectorised.

        This is the per-intruder work of one MPC step: for future steps
        :math:`j = \tau+1 .. \tau+N` (``steps = tau + 1 + arange(N)``) with one
        half-space normal per step. Cost: one batched matmul over the cached
        factors :math:`F_i` and a cumulative sum, :math:`O(N\,n_{max}\,\dim\,r)`.

        Parameters
        ----------
        x : array_like, shape (dim,)
            Measured state at its own time.
        steps : array_like of int, shape (N,)
            Steps after the measurement, each >= 0 (need not be sorted).
        directions : array_like, shape (N, dim)
            One direction per entry of ``steps``.

        Returns
        -------
        ndarray, shape (N,)
        """
        x_arr = self._prop.check_state(x)
        st, dirs = self._prop.check_many(steps, directions)
        return self._support_point(x_arr, st, dirs)

    def support_many_at_zero(self, steps: object, directions: object) -> np.ndarray:
        r""":meth:`support_many` of the measurement :math:`x = 0`: the spread of the sets alone.

        .. math:: \rho(l_j \mid X_{n_j}(0)) = \sum_{i<n_j} \Big(l_j^T A^i G w_c
                   + \sqrt{l_j^T A^i G Q_W G^T A^{iT} l_j}\Big)

        The exact support of any measurement adds :math:`l_j^T A^{n_j} x`
        (:meth:`gcs.core.mission.MissionCore.delayed_state_sets` adds it for K intruders at once).

        Parameters
        ----------
        steps : array_like of int, shape (N,)
        directions : array_like, shape (N, dim)

        Returns
        -------
        ndarray, shape (N,)
        """
        st, dirs = self._prop.check_many(steps, directions)
        return self._prop.disturbance_support(st, dirs)


@dataclass(frozen=True, kw_only=True)
class OutputFilterState:
    r"""State of the set-membership filter of :class:`DelayedOutputPredictor`: :math:`S_{k|k}`.

    Attributes
    ----------
    estimate : Ellipsoid
        :math:`S_{k|k}`, an outer ellipsoid of every state consistent with
        :math:`X_0` and the measurements :math:`z_1 .. z_k` (thesis Eq. 2.10).
    step : int
        ``k``: the number of time steps since :math:`X_0` (with or without a measurement).
    """

    estimate: Ellipsoid
    step: int = 0

    def __post_init__(self) -> None:
        if not isinstance(self.estimate, Ellipsoid):
            raise ValueError(
                f"OutputFilterState.estimate must be an Ellipsoid, got {type(self.estimate)}"
            )
        step = _check_step(self.step)
        object.__setattr__(self, "step", step)


class DelayedOutputPredictor(_PredictorBase):
    r"""Reachable sets from delayed output measurements (thesis Algorithm 2, Eqs. 2.8-2.12).

    Filter (Eq. 2.10; Bertsekas & Rhodes 1971, "Recursive state estimation for a
    set-membership description of uncertainty", IEEE TAC 16(2)):

    .. math::

        S_{0|0} = X_0, \qquad S_{k|k-1} = A S_{k-1|k-1} \oplus G W, \qquad
        S_{k|k} = S_{k|k-1} \cap \{x : z_k - H x \in V\},

    with the min-trace external sum and the min-trace Schweppe-family
    intersection (:meth:`gcs.core.sets.Ellipsoid.measurement_update`). Prediction
    ``n`` steps after the newest measurement ``m`` (Eqs. 2.11-2.12):
    :math:`S_{m+n|m} = A^n S_{m|m} \oplus \bigoplus_{i<n} A^i G W`, with the exact
    support :math:`\rho((A^n)^T l \mid S_{m|m}) + \sum_{i<n} \rho(l \mid A^i G W)`
    *given* the ellipsoid :math:`S_{m|m}`.

    The filter state is a small frozen :class:`OutputFilterState`;
    :meth:`update` returns a new one, so a stream of measurements costs one
    update per measurement, never a refilter of the history.

    Parameters
    ----------
    a : array_like, shape (n, n)
    g : array_like, shape (n, p), or None
    w : Ellipsoid
        Dimension ``p``.
    h : array_like, shape (m, n)
        Output matrix ``H``.
    v : Ellipsoid
        Measurement-noise set ``V``, dimension ``m`` (a nonzero centre is a known bias).
    x0_set : Ellipsoid
        :math:`X_0`, dimension ``n``: the set of the state at step 0.
    """

    __slots__ = ("_h", "_v", "_x0")

    def __init__(
        self,
        a: object,
        g: object | None,
        w: Ellipsoid,
        h: object,
        v: Ellipsoid,
        x0_set: Ellipsoid,
    ) -> None:
        super().__init__(a, g, w)
        h_arr = as_finite_array(h, "H", ndim=2)
        if h_arr.shape[1] != self.dim or h_arr.shape[0] == 0:
            raise ValueError(f"H must have shape (m, {self.dim}) with m >= 1, got {h_arr.shape}")
        if not isinstance(v, Ellipsoid):
            raise ValueError(f"V must be an Ellipsoid, got {type(v).__name__}")
        if np.shape(v.center) != (h_arr.shape[0],):
            raise ValueError(
                f"V must have dimension {h_arr.shape[0]} (the rows of H), "
                f"got {np.shape(v.center)[0]}"
            )
        self._h = _readonly(h_arr)
        self._v = v
        self._x0 = self._prop.check_set(x0_set, "x0_set")

    @property
    def h(self) -> np.ndarray:
        """Output matrix ``H``, shape (m, n) (read-only)."""
        return self._h

    @property
    def v(self) -> Ellipsoid:
        """Measurement-noise set ``V``."""
        return self._v

    @property
    def x0_set(self) -> Ellipsoid:
        """Initial set :math:`X_0`."""
        return self._x0

    def initial_state(self) -> OutputFilterState:
        """:math:`S_{0|0} = X_0` at step 0."""
        return OutputFilterState(estimate=self._x0, step=0)

    def update(self, state: OutputFilterState, z: object | None) -> OutputFilterState:
        r"""One filter step: time update, then the measurement cut (Eq. 2.10).

        Parameters
        ----------
        state : OutputFilterState
            :math:`S_{k-1|k-1}`.
        z : array_like, shape (m,), or None
            :math:`z_k`; ``None`` for a step without a measurement (a lost or
            late packet): only the time update is applied.

        Returns
        -------
        OutputFilterState
            :math:`S_{k|k}` at step ``k``.

        Raises
        ------
        gcs.core.sets.EmptyIntersectionError
            (a ``ValueError``) if ``z_k`` is inconsistent with the predicted set:
            the model, ``W`` or ``V`` is wrong for this vehicle.
        """
        if not isinstance(state, OutputFilterState):
            raise ValueError(f"state must be an OutputFilterState, got {type(state).__name__}")
        prior = self._prop.check_set(state.estimate, "state.estimate")
        predicted = prior.affine(self._prop.a).minkowski_sum(self._prop.gw)
        if z is None:
            return OutputFilterState(estimate=predicted, step=state.step + 1)
        z_arr = as_finite_array(z, "z", ndim=1)
        if z_arr.shape != self._h.shape[:1]:
            raise ValueError(f"z must have shape ({self._h.shape[0]},), got {z_arr.shape}")
        # {x : z - H x in E(v_c, V)} = {x : (z - v_c) - H x in E(0, V)}
        posterior = predicted.measurement_update(
            self._h, z_arr - np.asarray(self._v.center), self._v.shape
        )
        return OutputFilterState(estimate=posterior, step=state.step + 1)

    def filter_state(self, zs: object, start: OutputFilterState | None = None) -> OutputFilterState:
        """Run :meth:`update` over ``zs`` (k, m) from ``start`` (default :math:`S_{0|0}`)."""
        z_arr = as_finite_array(zs, "zs", ndim=2)
        if z_arr.shape[1] != self._h.shape[0]:
            raise ValueError(f"zs must have shape (k, {self._h.shape[0]}), got {z_arr.shape}")
        state = start if start is not None else self.initial_state()
        for z in z_arr:
            state = self.update(state, z)
        return state

    def filter(self, zs: object) -> Ellipsoid:
        r""":math:`S_{m|m}` from :math:`X_0` and the measurements ``zs`` = :math:`z_1 .. z_m`.

        Parameters
        ----------
        zs : array_like, shape (m_meas, m)

        Returns
        -------
        Ellipsoid
        """
        return self.filter_state(zs).estimate

    def _estimate(self, source: OutputFilterState | Ellipsoid | object) -> Ellipsoid:
        if isinstance(source, OutputFilterState):
            return self._prop.check_set(source.estimate, "state.estimate")
        if isinstance(source, Ellipsoid):
            return self._prop.check_set(source, "S_m|m")
        return self.filter(source)

    def predict(self, source: OutputFilterState | Ellipsoid | object, n: int) -> list[Ellipsoid]:
        r"""Outer ellipsoids of :math:`S_{m+k|m}`, ``k = 1 .. n`` (Eq. 2.11).

        Parameters
        ----------
        source : OutputFilterState, Ellipsoid, or array_like of shape (m_meas, m)
            :math:`S_{m|m}` as a filter state or an ellipsoid, or the
            measurement history to filter first.
        n : int
            Steps after the newest measurement, >= 0.

        Returns
        -------
        list of Ellipsoid
            Length ``n``.
        """
        estimate = self._estimate(source)
        n = _check_step(n)
        if n == 0:
            return []
        first = estimate.affine(self._prop.a).minkowski_sum(self._prop.gw)
        return self._prop.propagate(first, n)

    def support(
        self, source: OutputFilterState | Ellipsoid | object, n: int, directions: object
    ) -> np.ndarray | float:
        r"""Exact support of :math:`A^n S_{m|m} \oplus \bigoplus_{i<n} A^i G W` (Eq. 2.12).

        Parameters
        ----------
        source : OutputFilterState, Ellipsoid, or array_like of shape (m_meas, m)
        n : int
        directions : array_like, shape (dim,) or (k, dim)

        Returns
        -------
        float or ndarray, shape (k,)
        """
        estimate = self._estimate(source)
        n = _check_step(n)
        dirs, single = self._prop.check_directions(directions)
        out = self._support_set(estimate, np.full(dirs.shape[0], n, dtype=np.intp), dirs)
        return float(out[0]) if single else out

    def support_many(
        self, source: OutputFilterState | Ellipsoid | object, steps: object, directions: object
    ) -> np.ndarray:
        """Exact supports for pairs ``(steps[j], directions[j])``; see :meth:`support`.

        Returns
        -------
        ndarray, shape (N,)
        """
        estimate = self._estimate(source)
        st, dirs = self._prop.check_many(steps, directions)
        return self._support_set(estimate, st, dirs)


# --------------------------------------------------------------------------- input checks


def _readonly(arr: np.ndarray) -> np.ndarray:
    out = np.array(arr, dtype=np.float64, copy=True)
    out.setflags(write=False)
    return out


def _check_step(n: object) -> int:
    if isinstance(n, bool) or not isinstance(n, int | np.integer):
        raise ValueError(f"n (steps) must be an integer, got {n!r}")
    step = int(n)
    if not 0 <= step <= MAX_STEPS:
        raise ValueError(f"n (steps) must be in [0, {MAX_STEPS}], got {step}")
    return step


def _check_step_array(steps: object) -> np.ndarray:
    arr = np.asarray(steps)
    if arr.ndim != 1:
        raise ValueError(f"steps must be a 1-D array of step counts, got shape {arr.shape}")
    if arr.dtype.kind not in "iu":
        integral_floats = (
            arr.dtype.kind == "f"
            and bool(np.all(np.isfinite(arr)))
            and bool(np.all(arr == np.round(arr)))
        )
        if not (integral_floats or arr.size == 0):
            raise ValueError("steps must hold integers (steps after the measurement)")
    out = arr.astype(np.intp, copy=False)
    if out.size and (out.min() < 0 or out.max() > MAX_STEPS):
        raise ValueError(f"steps must be in [0, {MAX_STEPS}], got min {out.min()}, max {out.max()}")
    return out
