r"""Separating half-spaces between the controlled drone and an intruder's predicted sets.

For horizon step :math:`j = 1..N` the controlled drone's position :math:`p_j`
(NED, m) must stay out of the intruder's predicted set :math:`X_j` grown by a
safety radius :math:`r`. The non-convex condition
:math:`\operatorname{dist}(p_j, X_j) \ge r` is replaced by one half-space per
step (ARCHITECTURE.md "Safety constraints"; thesis §3.2, Algorithms 3-5 "hyperplanes
:math:`h_k`", appendix A.1):

.. math::

    a_j^\top p_j \;\ge\; \rho(a_j \mid X_j) + r, \qquad \|a_j\| = 1,

where :math:`\rho(l \mid X) = \max_{x \in X} l^\top x` is the support function.
Any unit :math:`a_j` gives a *sound* constraint as long as :math:`\rho` is the
support of (a superset of) the true reachable set: the half-space lies at
distance :math:`\ge r` from :math:`X_j`. The offset therefore always comes from
the predictor's **exact** support function (thesis Eq. 2.6 evaluated as a sum
of ellipsoid supports, the LGG09 trick), never from the displayed
(over-approximating) ellipsoid, which is only used to choose the *direction*.

Direction rules, linearised about the previous plan's position
:math:`\bar p_j` and the displayed ellipsoid :math:`E(c_j, Q_j)`:

``"tangent"`` (default)
    :math:`a_j \propto Q_j^{+}(\bar p_j - c_j)`: the gradient of the
    ellipsoid's gauge :math:`(x - c)^\top Q^{+} (x - c)` at :math:`\bar p_j`,
    i.e. the normal of the tangent plane of the scaled ellipsoid through
    :math:`\bar p_j`. For a singular :math:`Q` the limit of
    :math:`(Q + \varepsilon I)^{-1}(\bar p - c)` as :math:`\varepsilon \to 0`
    is used: the component of :math:`\bar p - c` in the null space of
    :math:`Q` when there is one, :math:`Q^{+}(\bar p - c)` otherwise.
``"closest"``
    :math:`a_j \propto \bar p_j - \Pi_{E_j}(\bar p_j)` with :math:`\Pi_E` the
    closest point of the displayed ellipsoid (:meth:`gcs.core.sets.Ellipsoid.closest_point`);
    the tightest rule for a point outside :math:`E_j`. Falls back to
    ``"tangent"`` when :math:`\bar p_j` is inside :math:`E_j`.
``"above"``
    Thesis appendix A.1 ("the controlled UAV should be above the uncontrolled
    UAV"): the principal axis of :math:`Q_j` (eigenvector) most aligned with
    *up* (:math:`-d`), signed towards up.
``"behind"``
    Thesis §3.2 tracking ("restrict :math:`x^c(k)` behind :math:`x^{uc}(k)`"):
    the principal axis of :math:`Q_j` most aligned with the intruder's direction
    of travel, signed towards *minus* the travel direction.

The radial normal :math:`\bar p - c` is deliberately absent: for an elongated
ellipsoid it points far from the ellipsoid's normal, its exact offset is then
large, and the half-space can exclude a perfectly safe :math:`\bar p` (see
``tests/gcs/core/test_safety.py``).

Degenerate cases (:math:`\bar p_j = c_j`, zero travel direction, a projection
that vanishes) use ``default_normal_ned`` (default: up, :math:`(0, 0, -1)`), so
the result is never NaN.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np

from gcs.validation import as_finite_array

Method = Literal["tangent", "closest", "above", "behind"]

UP_NED = np.array([0.0, 0.0, -1.0])
"""Unit vector pointing up in NED (minus the down axis)."""

_REL_EIG_TOL = 1e-10
"""Eigenvalues below this fraction of the largest count as zero (numerical null space)."""

_CLUSTER_REL_TOL = 1e-9
"""Eigenvalues within this fraction of the largest are treated as one (repeated) eigenvalue."""

ExactSupport = Callable[[np.ndarray], np.ndarray]
"""``exact_support(normals (N, 3)) -> (N,)``: support of step j's set in direction normals[j]."""


@dataclass(frozen=True, kw_only=True)
class HalfSpaces:
    r"""One half-space per horizon step: ``normals[j] @ p_j >= offsets[j]``.

    Attributes
    ----------
    normals : ndarray, shape (N, 3)
        Unit normals in NED, pointing away from the intruder set (into the safe side).
    offsets : ndarray, shape (N,)
        Offsets, m: :math:`\rho(a_j \mid X_j) + r`.
    """

    normals: np.ndarray
    offsets: np.ndarray

    def __post_init__(self) -> None:
        normals = as_finite_array(self.normals, "HalfSpaces.normals", ndim=2)
        offsets = as_finite_array(self.offsets, "HalfSpaces.offsets", ndim=1)
        if normals.shape[1] != 3:
            raise ValueError(f"HalfSpaces.normals must have shape (N, 3), got {normals.shape}")
        if offsets.shape[0] != normals.shape[0]:
            raise ValueError(
                f"HalfSpaces.offsets must have shape ({normals.shape[0]},), got {offsets.shape}"
            )
        norms = np.linalg.norm(normals, axis=1)
        if not (np.abs(norms - 1.0) <= 1e-9).all():
            raise ValueError("HalfSpaces.normals must be unit vectors")
        normals = normals.copy()
        offsets = offsets.copy()
        normals.flags.writeable = False
        offsets.flags.writeable = False
        object.__setattr__(self, "normals", normals)
        object.__setattr__(self, "offsets", offsets)

    @property
    def n_steps(self) -> int:
        """Number of horizon steps N."""
        return int(self.offsets.shape[0])

    def margins(self, pos_ned_m: np.ndarray) -> np.ndarray:
        """Signed slack ``normals[j] @ pos[j] - offsets[j]``, m; >= 0 where satisfied.

        Parameters
        ----------
        pos_ned_m : ndarray, shape (N, 3)

        Returns
        -------
        ndarray, shape (N,)
        """
        pos = as_finite_array(pos_ned_m, "pos_ned_m", ndim=2)
        if pos.shape != self.normals.shape:
            raise ValueError(f"pos_ned_m must have shape {self.normals.shape}, got {pos.shape}")
        return np.einsum("ij,ij->i", self.normals, pos) - self.offsets


def split_halfspaces(rows: HalfSpaces, n_parts: int) -> tuple[HalfSpaces, ...]:
    """Split K x N validated rows (intruder-major) into K :class:`HalfSpaces` of N rows.

    The batched path of :meth:`gcs.core.mission.MissionCore.step` builds the
    half-spaces of all K intruders in one :func:`halfspaces` call; the parts are
    read-only views of rows already validated there, so they are not checked again.

    Parameters
    ----------
    rows : HalfSpaces
        K N rows.
    n_parts : int
        K >= 1, dividing the number of rows.

    Returns
    -------
    tuple of HalfSpaces, length K
    """
    total = rows.n_steps
    if n_parts < 1 or total % n_parts:
        raise ValueError(f"cannot split {total} rows into {n_parts} equal parts")
    n = total // n_parts
    out = []
    for i in range(n_parts):
        part = object.__new__(HalfSpaces)
        object.__setattr__(part, "normals", rows.normals[i * n : (i + 1) * n])
        object.__setattr__(part, "offsets", rows.offsets[i * n : (i + 1) * n])
        out.append(part)
    return tuple(out)


def halfspaces(
    p_bar_ned_m: np.ndarray,
    centers_ned_m: np.ndarray,
    shapes_m2: np.ndarray,
    exact_support: ExactSupport,
    radius_m: float,
    method: Method = "tangent",
    *,
    travel_ned: np.ndarray | None = None,
    default_normal_ned: np.ndarray | None = None,
    shapes_eigh: tuple[np.ndarray, np.ndarray] | None = None,
) -> HalfSpaces:
    r"""Safety half-spaces for N horizon steps, vectorised over the steps.

    Parameters
    ----------
    p_bar_ned_m : ndarray, shape (N, 3)
        Linearisation points: the previous plan's positions p̄_j, NED m.
    centers_ned_m : ndarray, shape (N, 3)
        Centres c_j of the displayed (position-projected) intruder ellipsoids, NED m.
    shapes_m2 : ndarray, shape (N, 3, 3)
        Their shape matrices Q_j (symmetric PSD, possibly singular), m^2.
    exact_support : callable
        ``exact_support(normals (N, 3)) -> (N,)``, m: the predictor's exact
        support of the position set of step j in direction ``normals[j]``
        (e.g. ``DelayedStatePredictor.support_many`` with the directions embedded
        in state space, :func:`embed_position_directions`).
    radius_m : float
        Safety radius r >= 0, m.
    method : {"tangent", "closest", "above", "behind"}
        Normal rule; see the module docstring.
    travel_ned : ndarray, shape (3,) or (N, 3), optional
        Intruder's direction of travel (any length); required for ``"behind"``.
    default_normal_ned : ndarray, shape (3,), optional
        Normal used where the rule degenerates; default up, (0, 0, -1).
    shapes_eigh : (ndarray (N, 3), ndarray (N, 3, 3)), optional
        ``numpy.linalg.eigh`` of the symmetrised shapes ``(Q + Q^T) / 2``, when the caller
        keeps it (the delayed-state sets repeat one table of shapes,
        :meth:`gcs.core.mission.MissionCore.delayed_state_sets`); computed here when None.

    Returns
    -------
    HalfSpaces
        ``normals[j] @ p_j >= exact_support(normals)[j] + radius_m``.
    """
    p_bar = as_finite_array(p_bar_ned_m, "p_bar_ned_m", ndim=2)
    n = p_bar.shape[0]
    if p_bar.shape != (n, 3):
        raise ValueError(f"p_bar_ned_m must have shape (N, 3), got {p_bar.shape}")
    centers = as_finite_array(centers_ned_m, "centers_ned_m", ndim=2)
    if centers.shape != (n, 3):
        raise ValueError(f"centers_ned_m must have shape ({n}, 3), got {centers.shape}")
    shapes = as_finite_array(shapes_m2, "shapes_m2", ndim=3)
    if shapes.shape != (n, 3, 3):
        raise ValueError(f"shapes_m2 must have shape ({n}, 3, 3), got {shapes.shape}")
    radius = float(radius_m)
    if not (np.isfinite(radius) and radius >= 0):
        raise ValueError(f"radius_m must be finite and >= 0, got {radius_m!r}")
    default = _unit_default(default_normal_ned)
    shapes = 0.5 * (shapes + np.swapaxes(shapes, 1, 2))
    if shapes_eigh is not None and (
        np.shape(shapes_eigh[0]) != (n, 3) or np.shape(shapes_eigh[1]) != (n, 3, 3)
    ):
        raise ValueError(f"shapes_eigh must have shapes ({n}, 3) and ({n}, 3, 3)")

    if method == "tangent":
        normals = tangent_normals(p_bar, centers, shapes, default, shapes_eigh)
    elif method == "closest":
        normals = _closest_normals(p_bar, centers, shapes, default)
    elif method == "above":
        up = np.broadcast_to(UP_NED, (n, 3))
        normals = principal_axis_normals(shapes, up, default, shapes_eigh)
    elif method == "behind":
        if travel_ned is None:
            raise ValueError('method "behind" needs travel_ned')
        travel = as_finite_array(travel_ned, "travel_ned")
        if travel.shape not in ((3,), (n, 3)):
            raise ValueError(f"travel_ned must have shape (3,) or ({n}, 3), got {travel.shape}")
        toward = -np.broadcast_to(travel, (n, 3))
        normals = principal_axis_normals(shapes, toward, default, shapes_eigh)
    else:
        raise ValueError(f"unknown method {method!r}; use tangent, closest, above or behind")

    support = as_finite_array(exact_support(normals), "exact_support(normals)", ndim=1)
    if support.shape != (n,):
        raise ValueError(f"exact_support must return shape ({n},), got {support.shape}")
    return HalfSpaces(normals=normals, offsets=support + radius)


def tangent_normals(
    p_bar_ned_m: np.ndarray,
    centers_ned_m: np.ndarray,
    shapes_m2: np.ndarray,
    default_normal_ned: np.ndarray,
    shapes_eigh: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    r"""Unit tangent-plane normals :math:`Q^{+}(\bar p - c)`, batched (see module docstring).

    Uses one batched ``eigh`` (no inverse): with :math:`Q = V \Lambda V^\top`,
    :math:`d = \bar p - c`, the null-space part :math:`d_0 = V_0 V_0^\top d` is
    returned when non-negligible (limit of :math:`(Q + \varepsilon I)^{-1} d`),
    else :math:`V \Lambda^{+} V^\top d`.

    Parameters
    ----------
    p_bar_ned_m, centers_ned_m : ndarray, shape (N, 3)
    shapes_m2 : ndarray, shape (N, 3, 3), symmetric PSD
    default_normal_ned : ndarray, shape (3,), unit
    shapes_eigh : (ndarray (N, 3), ndarray (N, 3, 3)), optional
        ``numpy.linalg.eigh(shapes_m2)`` if the caller has it.

    Returns
    -------
    ndarray, shape (N, 3), unit rows
    """
    d = p_bar_ned_m - centers_ned_m
    lam, vec = np.linalg.eigh(shapes_m2) if shapes_eigh is None else shapes_eigh
    lam_max = np.max(np.abs(lam), axis=1, keepdims=True)
    positive = lam > _REL_EIG_TOL * np.maximum(lam_max, np.finfo(float).tiny)
    coords = np.einsum("nij,ni->nj", vec, d)  # V^T d
    null_coords = np.where(positive, 0.0, coords)
    range_coords = np.where(positive, coords / np.where(positive, lam, 1.0), 0.0)
    d_norm = np.linalg.norm(d, axis=1)
    null_norm = np.linalg.norm(null_coords, axis=1)
    use_null = null_norm > 1e-9 * np.maximum(d_norm, np.finfo(float).tiny)
    coords_out = np.where(use_null[:, None], null_coords, range_coords)
    raw = np.einsum("nij,nj->ni", vec, coords_out)
    return _normalise_or_default(raw, default_normal_ned)


def principal_axis_normals(
    shapes_m2: np.ndarray,
    toward_ned: np.ndarray,
    default_normal_ned: np.ndarray,
    shapes_eigh: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """Principal axes of ``shapes_m2`` most aligned with ``toward_ned``, signed towards it.

    Thesis appendix A.1: the hyperplanes are built from the eigenvectors of the
    shape matrix. A repeated eigenvalue spans a principal *subspace*; there the
    axis is the projection of ``toward_ned`` onto that subspace (any vector of
    it is a principal axis), so the choice does not depend on how ``eigh``
    happens to split the subspace.

    Parameters
    ----------
    shapes_m2 : ndarray, shape (N, 3, 3), symmetric PSD
    toward_ned : ndarray, shape (N, 3)
        Direction the normal should point into (up for "above", minus travel
        for "behind"); rows of zero length give ``default_normal_ned``.
    default_normal_ned : ndarray, shape (3,), unit
    shapes_eigh : (ndarray (N, 3), ndarray (N, 3, 3)), optional
        ``numpy.linalg.eigh(shapes_m2)`` if the caller has it.

    Returns
    -------
    ndarray, shape (N, 3), unit rows
    """
    lam, vec = np.linalg.eigh(shapes_m2) if shapes_eigh is None else shapes_eigh
    scale = np.max(np.abs(lam), axis=1, keepdims=True)
    same = np.abs(lam[:, :, None] - lam[:, None, :]) <= _CLUSTER_REL_TOL * np.maximum(
        scale[:, :, None], np.finfo(float).tiny
    )  # (N, i, j): eigenvalue j is in the cluster of eigenvalue i
    coords = np.einsum("nij,ni->nj", vec, toward_ned)  # V^T t
    # projection of t onto the cluster of each eigenvalue i: sum_j same[i,j] coords_j v_j
    proj = np.einsum("nij,nj,nkj->nik", same.astype(float), coords, vec)
    norms = np.linalg.norm(proj, axis=2)
    best = np.argmax(norms, axis=1)
    raw = proj[np.arange(proj.shape[0]), best]
    t_norm = np.linalg.norm(toward_ned, axis=1)
    raw = np.where((t_norm > 0.0)[:, None], raw, 0.0)
    return _normalise_or_default(raw, default_normal_ned)


def embed_position_directions(
    normals_ned: np.ndarray, n_states: int, pos_index: slice = slice(0, 3)
) -> np.ndarray:
    """Lift position-space directions to state space (zeros outside the position block).

    The support of a set's position projection in direction ``a`` equals the
    support of the full state set in direction ``[a; 0]``.

    Parameters
    ----------
    normals_ned : ndarray, shape (N, 3)
    n_states : int
        State dimension (6 or 12).
    pos_index : slice
        Where the NED position sits in the state (default 0:3).

    Returns
    -------
    ndarray, shape (N, n_states)
    """
    normals = as_finite_array(normals_ned, "normals_ned", ndim=2)
    out = np.zeros((normals.shape[0], int(n_states)))
    out[:, pos_index] = normals
    return out


def _closest_normals(
    p_bar: np.ndarray, centers: np.ndarray, shapes: np.ndarray, default: np.ndarray
) -> np.ndarray:
    # Imported here: gcs.core.sets is a peer module; safety's other rules do not need it.
    from gcs.core.sets import Ellipsoid

    normals = tangent_normals(p_bar, centers, shapes, default)
    for j in range(p_bar.shape[0]):
        ell = Ellipsoid(center=centers[j], shape=shapes[j])
        if ell.contains(p_bar[j]):
            continue  # inside: keep the tangent normal
        diff = p_bar[j] - np.asarray(ell.closest_point(p_bar[j]), dtype=float)
        norm = float(np.linalg.norm(diff))
        if norm > 1e-12:
            normals[j] = diff / norm
    return normals


def _normalise_or_default(raw: np.ndarray, default: np.ndarray) -> np.ndarray:
    norm = np.linalg.norm(raw, axis=1, keepdims=True)
    ok = norm > 1e-300
    return np.where(ok, raw / np.where(ok, norm, 1.0), default[None, :])


def _unit_default(default_normal_ned: np.ndarray | None) -> np.ndarray:
    if default_normal_ned is None:
        return UP_NED.copy()
    d = as_finite_array(default_normal_ned, "default_normal_ned", ndim=1)
    if d.shape != (3,) or not np.linalg.norm(d) > 0:
        raise ValueError("default_normal_ned must be a non-zero 3-vector")
    return d / np.linalg.norm(d)
