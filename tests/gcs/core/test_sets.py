"""Tests of gcs/core/sets.py: soundness of every external approximation, exactness checks
against brute force, degenerate/ill-conditioned numerics and input validation."""

from __future__ import annotations

import math
import pickle
from collections.abc import Callable

import numpy as np
import pytest
import scipy.optimize
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.core.sets import Ellipsoid, EmptyIntersectionError

# --------------------------------------------------------------------------- helpers


def random_psd(
    rng: np.random.Generator, n: int, rank: int | None = None, cond: float = 1e2
) -> np.ndarray:
    """Random PSD matrix with ``rank`` nonzero eigenvalues log-spread over ``cond``."""
    r = n if rank is None else rank
    u, _ = np.linalg.qr(rng.standard_normal((n, n)))
    lam = np.zeros(n)
    if r > 0:
        lam[:r] = np.exp(rng.uniform(0.0, math.log(cond), r)) * rng.uniform(0.1, 3.0)
        lam[0] = lam[:r].min() * cond if r > 1 else lam[0]
    return (u * lam) @ u.T


def random_ellipsoid(
    rng: np.random.Generator, n: int, rank: int | None = None, cond: float = 1e2
) -> Ellipsoid:
    return Ellipsoid(rng.normal(0.0, 2.0, n), random_psd(rng, n, rank, cond))


def surface_points(e: Ellipsoid, k: int, rng: np.random.Generator) -> np.ndarray:
    """Points on the relative boundary of E (the critical ones for containment)."""
    lam, vec = np.linalg.eigh(e.shape)
    lam[: e.dim - e.rank] = 0.0  # eigenvalues at rounding level span no direction of E
    root = (vec * np.sqrt(np.clip(lam, 0.0, None))) @ vec.T
    u = rng.standard_normal((k, e.dim))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    return e.center + u @ root


def points_of(e: Ellipsoid, k: int, rng: np.random.Generator) -> np.ndarray:
    return np.vstack([e.sample(k, rng), surface_points(e, k, rng)])


def directions(rng: np.random.Generator, n: int, *shapes: np.ndarray, k: int = 1000) -> np.ndarray:
    """k random unit directions, +- axes and +- eigenvectors of the given shapes."""
    d = [rng.standard_normal((k, n)), np.eye(n), -np.eye(n)]
    for q in shapes:
        vec = np.linalg.eigh(q)[1].T
        d += [vec, -vec]
    out = np.vstack(d)
    return out / np.linalg.norm(out, axis=1, keepdims=True)


def assert_finite_psd(e: Ellipsoid) -> None:
    assert np.all(np.isfinite(e.center)) and np.all(np.isfinite(e.shape))
    np.testing.assert_array_equal(e.shape, e.shape.T)
    lam = np.linalg.eigvalsh(e.shape)
    assert lam[0] >= -1e-9 * max(abs(lam[-1]), 1e-300)


def fusion_min_volume(e: Ellipsoid, a: np.ndarray, mid: float, half: float) -> float:
    """Reference: min-volume member of the fusion (Schweppe) family of E with the slab
    {|a.x - mid| <= half}, as the Ellipsoidal Toolbox intersects with a hyperplane slab.

    Member q > 0: Q(q) = beta (Q - K a^T Q), K = q Q a / s, s = half^2 + q a^T Q a,
    beta = 1 + q - q e^2 / s, e = mid - a.c. The volume is minimised over log q by a
    grid plus bounded Brent; q -> 0 is E itself.
    """
    q0, c = e.shape, e.center
    qa = q0 @ a
    aqa = float(a @ qa)
    err = mid - float(a @ c)
    n = e.dim

    def logdet(lq: float) -> float:
        q = math.exp(lq)
        s = half * half + q * aqa
        beta = 1.0 + q - q * err * err / s
        if beta <= 0.0:
            return math.inf
        m = beta * (q0 - q * np.outer(qa, qa) / s)
        sign, ld = np.linalg.slogdet(m)
        return ld if sign > 0 else math.inf

    grid = np.linspace(-25.0, 25.0, 201)
    vals = np.array([logdet(g) for g in grid])
    i = int(np.argmin(vals))
    res = scipy.optimize.minimize_scalar(
        logdet,
        bounds=(grid[max(i - 1, 0)], grid[min(i + 1, grid.size - 1)]),
        method="bounded",
        options={"xatol": 1e-10},
    )
    best = min(float(res.fun), float(vals[i]), float(np.linalg.slogdet(q0)[1]))
    unit = 0.5 * n * math.log(math.pi) - math.lgamma(0.5 * n + 1.0)
    return math.exp(unit + 0.5 * best)


# ----------------------------------------------------------- 1. soundness of sums


@settings(max_examples=60, deadline=None, derandomize=True, database=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(2, 12),
    rank_drop1=st.integers(0, 12),
    rank_drop2=st.integers(0, 12),
    log_cond=st.floats(0.0, 8.0),
)
def test_minkowski_sums_are_sound_and_direction_tight(
    seed: int, n: int, rank_drop1: int, rank_drop2: int, log_cond: float
) -> None:
    rng = np.random.default_rng(seed)
    r1 = max(n - rank_drop1, 1)
    r2 = max(n - rank_drop2, 0)  # rank 0 (a point) included
    e1 = random_ellipsoid(rng, n, r1, 10.0**log_cond)
    e2 = random_ellipsoid(rng, n, r2, 10.0**log_cond)
    dirs = directions(rng, n, e1.shape, e2.shape)
    exact = e1.support(dirs) + e2.support(dirs)
    scale = (
        np.abs(dirs @ e1.center)
        + np.abs(dirs @ e2.center)
        + np.sqrt(np.einsum("ki,ij,kj->k", dirs, e1.shape + e2.shape, dirs).clip(0.0))
    )
    radius = exact - dirs @ (e1.center + e2.center)  # sqrt(l'Q1 l) + sqrt(l'Q2 l)

    def rounding(q: np.ndarray) -> np.ndarray:
        # l'Ql of the stored matrix is exact only to ~n eps max|Q| (p may be extreme).
        delta = 16.0 * n * np.finfo(float).eps * float(np.max(np.abs(q)))
        return np.minimum(math.sqrt(delta), delta / (2.0 * np.maximum(radius, 1e-300)))

    total = e1.minkowski_sum(e2)
    assert_finite_psd(total)
    assert np.all(total.support(dirs) >= exact - 1e-10 * scale - rounding(total.shape))
    # Tight to 1e-9 along generic directions; along a null eigen-direction of a
    # degenerate operand (l'Q1 l at rounding level nu1) floating point allows only
    # ~sqrt(nu1 * l'Q2 l) in the squared radius (see Ellipsoid.minkowski_sum).
    eps = float(np.finfo(float).eps)
    nu1 = n * eps * float(np.max(np.abs(e1.shape)))
    nu2 = n * eps * float(np.max(np.abs(e2.shape)))
    picks = list(dirs[:4]) + list(dirs[rng.choice(np.arange(1000, len(dirs)), 3)])
    for ell in picks:
        tight = e1.minkowski_sum(e2, direction=ell)
        assert_finite_psd(tight)
        assert np.all(tight.support(dirs) >= exact - 1e-10 * scale - rounding(tight.shape))
        s1, s2 = float(ell @ e1.shape @ ell), float(ell @ e2.shape @ ell)
        want = float(ell @ (e1.center + e2.center)) + math.sqrt(max(s1, 0)) + math.sqrt(max(s2, 0))
        ref = abs(float(ell @ e1.center)) + abs(float(ell @ e2.center)) + math.sqrt(abs(s1 + s2))
        floor = 8.0 * math.sqrt(nu1 * max(s2, 0) + nu2 * max(s1, 0)) / math.sqrt(
            max(abs(s1 + s2), 1e-300)
        ) + 2.0 * math.sqrt(nu1 + nu2)  # sqrt of a form at rounding level
        assert abs(float(tight.support(ell)) - want) <= 1e-9 * ref + floor
        if min(s1, s2) > 1e-6 * max(s1, s2):  # generic direction: the plain 1e-9 rule
            assert abs(float(tight.support(ell)) - want) <= 1e-9 * ref


def test_min_trace_rule_minimises_trace_over_the_family() -> None:
    rng = np.random.default_rng(5)
    for n in (2, 6, 12):
        e1, e2 = random_ellipsoid(rng, n), random_ellipsoid(rng, n, rank=min(3, n - 1))
        best = float(np.trace(e1.minkowski_sum(e2).shape))
        for p in np.exp(rng.uniform(-5.0, 5.0, 50)):
            family = (1.0 + 1.0 / p) * e1.shape + (1.0 + p) * e2.shape
            assert best <= float(np.trace(family)) * (1.0 + 1e-12)


def test_direction_tight_sum_along_null_direction_of_one_operand() -> None:
    rng = np.random.default_rng(11)
    e1 = random_ellipsoid(rng, 6)
    q2 = random_psd(rng, 6, rank=3)
    e2 = Ellipsoid(np.zeros(6), q2)
    ell = np.linalg.eigh(q2)[1][:, 0]  # in the null space of Q2: tight p is infinite
    tight = e1.minkowski_sum(e2, direction=ell)
    assert_finite_psd(tight)
    want = e1.support(ell) + e2.support(ell)
    nu2 = 6 * np.finfo(float).eps * float(np.max(np.abs(q2)))
    # rounding-limited: error ~ sqrt(nu2) (see Ellipsoid.minkowski_sum); far below the
    # min-trace rule's excess along ell.
    err = abs(tight.support(ell) - want)
    assert err <= 4.0 * math.sqrt(nu2)
    assert err < 1e-3 * (e1.minkowski_sum(e2).support(ell) - want)


def test_sum_with_point_is_exact_translate() -> None:
    rng = np.random.default_rng(1)
    e = random_ellipsoid(rng, 4)
    pt = Ellipsoid([1.0, 2.0, 3.0, 4.0], np.zeros((4, 4)))
    for s in (e.minkowski_sum(pt), pt.minkowski_sum(e), e.minkowski_sum(pt, direction=np.ones(4))):
        np.testing.assert_allclose(s.center, e.center + pt.center)
        np.testing.assert_allclose(s.shape, e.shape)


# ----------------------------------------------------- 2. cuts and measurement updates


CUT_CASES = [(n, rank, seed) for n in (2, 3, 6, 12) for rank in (None, 1, 2) for seed in range(4)]


Mask = Callable[[np.ndarray], np.ndarray]


def _halfspace_cut(
    e: Ellipsoid, a: np.ndarray, root: float, rng: np.random.Generator
) -> tuple[Ellipsoid, Mask]:
    """A deep or shallow cut of ``e`` by {a.x <= b}, and that half-space as a point mask."""
    b = float(a @ e.center) + rng.uniform(-0.95, 0.9) * root
    return e.cut_halfspace(a, b), lambda pts: pts @ a <= b


def _strip_cut(
    e: Ellipsoid, h: np.ndarray, root: float, rng: np.random.Generator
) -> tuple[Ellipsoid, Mask]:
    """A cut of ``e`` by the strip {|h.x - z| <= d}, and that strip as a point mask."""
    z = float(h @ e.center) + rng.uniform(-0.8, 0.8) * root
    d = rng.uniform(0.02, 0.6) * root
    return e.cut_strip(h, z, d), lambda pts: np.abs(pts @ h - z) <= d


@pytest.mark.parametrize(
    ("cut", "seed_base"), [(_halfspace_cut, 100), (_strip_cut, 200)], ids=["halfspace", "strip"]
)
@pytest.mark.parametrize(("n", "rank", "seed"), CUT_CASES)
def test_cut_contains_true_intersection(
    cut: Callable[..., tuple[Ellipsoid, Mask]], seed_base: int, n: int, rank: int | None, seed: int
) -> None:
    rng = np.random.default_rng(seed_base + seed)
    e = random_ellipsoid(rng, n, rank)
    a = rng.standard_normal(n)
    out, kept = cut(e, a, math.sqrt(a @ e.shape @ a), rng)
    assert_finite_psd(out)
    pts = points_of(e, 3000, rng)
    keep = pts[kept(pts)]
    assert keep.shape[0] > 0
    assert np.all(out.contains(keep, tol=1e-7))


def test_deep_cut_volume_not_larger_than_toolbox_slab_fusion() -> None:
    """ET intersects E with {a.x <= b} through the slab {b - w <= a.x <= b},
    w = rho(a|E) + rho(-a|E) (E's full width along a), fused with E by the
    Schweppe family at minimum volume (``fusion_min_volume``). Both contain
    E ∩ H; the deep cut, the minimum-volume ellipsoid of E ∩ H, must never be larger,
    and its volume is the closed form of Bland, Goldfarb & Todd (1981):
    vol(E+)/vol(E) = delta^(n/2) sqrt(1 - sigma), 1 - sigma = (n-1)(1-alpha)/((n+1)(1+alpha))
    (``Ellipsoid.cut_halfspace``)."""
    rng = np.random.default_rng(7)
    for _ in range(150):
        n = int(rng.integers(2, 13))
        e = random_ellipsoid(rng, n, cond=1e3)
        a = rng.standard_normal(n)
        root = math.sqrt(a @ e.shape @ a)
        alpha = rng.uniform(-0.5, 0.95)  # normalised depth (a.c - b) / sqrt(a'Qa)
        b = float(a @ e.center) - alpha * root
        w = float(e.support(a)) + float(e.support(-a))
        ref = fusion_min_volume(e, a, b - 0.5 * w, 0.5 * w)
        vol = e.cut_halfspace(a, b).volume()
        assert vol <= ref * (1.0 + 1e-9)
        delta = n**2 * (1.0 - alpha**2) / (n**2 - 1.0)
        shrink = delta ** (n / 2) * math.sqrt((n - 1) * (1.0 - alpha) / ((n + 1) * (1.0 + alpha)))
        if alpha > -1.0 / n:  # shallower cuts keep E itself
            assert vol == pytest.approx(shrink * e.volume(), rel=1e-9)


def test_parallel_cut_is_the_min_volume_fusion_member() -> None:
    """The strip's S-procedure family equals the fusion family with the slab, so the
    parallel cut's volume equals its numerically found minimum, and beats two deep cuts."""
    rng = np.random.default_rng(8)
    for _ in range(60):
        n = int(rng.integers(2, 8))
        e = random_ellipsoid(rng, n)
        h = rng.standard_normal(n)
        root = math.sqrt(h @ e.shape @ h)
        z = float(h @ e.center) + rng.uniform(-0.5, 0.5) * root
        d = rng.uniform(0.05, 0.5) * root
        vol = e.cut_strip(h, z, d).volume()
        ref = fusion_min_volume(e, h, z, d)
        assert vol <= ref * (1.0 + 1e-9)
        assert ref <= vol * (1.0 + 1e-4)
        twice = e.cut_halfspace(h, z + d).cut_halfspace(-h, -(z - d)).volume()
        assert vol <= twice * (1.0 + 1e-9)


def test_strip_with_one_side_outside_equals_deep_cut() -> None:
    rng = np.random.default_rng(9)
    e = random_ellipsoid(rng, 5)
    h = rng.standard_normal(5)
    root = math.sqrt(h @ e.shape @ h)
    top = float(h @ e.center) + 0.3 * root
    strip = e.cut_strip(h, top - 5.0 * root, 5.0 * root)
    deep = e.cut_halfspace(h, top)
    np.testing.assert_allclose(strip.center, deep.center, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(strip.shape, deep.shape, rtol=1e-12, atol=1e-12)


def test_cut_one_dimensional_is_exact_interval() -> None:
    e = Ellipsoid([1.0], [[4.0]])  # [-1, 3]
    c = e.cut_halfspace([1.0], 2.0)
    np.testing.assert_allclose([c.center[0], c.shape[0, 0]], [0.5, 2.25])
    s = e.cut_strip([2.0], 2.0, 2.0)  # 0 <= x <= 2
    np.testing.assert_allclose([s.center[0], s.shape[0, 0]], [1.0, 1.0])


@pytest.mark.parametrize(
    ("alpha", "same"), [(-0.5, True), (-0.49, False), (0.0, False), (0.99, False)]
)
def test_deep_cut_depth_thresholds(alpha: float, same: bool) -> None:
    e = Ellipsoid(np.zeros(2), np.diag([4.0, 1.0]))  # n = 2: unchanged iff alpha <= -1/2
    out = e.cut_halfspace([1.0, 0.0], -alpha * 2.0)
    assert (out is e) == same


def test_empty_cuts_raise() -> None:
    e = Ellipsoid(np.zeros(3), np.eye(3))
    with pytest.raises(EmptyIntersectionError, match="empty intersection"):
        e.cut_halfspace([1.0, 0.0, 0.0], -1.01)
    with pytest.raises(EmptyIntersectionError, match="empty intersection"):
        e.cut_strip([1.0, 0.0, 0.0], 3.0, 1.5)
    flat = Ellipsoid(np.zeros(3), np.diag([1.0, 1.0, 0.0]))
    with pytest.raises(EmptyIntersectionError):
        flat.cut_halfspace([0.0, 0.0, 1.0], -0.1)
    assert flat.cut_halfspace([0.0, 0.0, 1.0], 0.1) is flat
    touch = e.cut_halfspace([1.0, 0.0, 0.0], -1.0)  # a single point
    np.testing.assert_allclose(touch.center, [-1.0, 0.0, 0.0])
    np.testing.assert_allclose(touch.shape, 0.0, atol=1e-15)


MEAS_CASES = [
    (n, m, rank, seed)
    for n in (2, 6, 12)
    for m in (1, 3)
    for rank in (None, 3)
    for seed in range(3)
]


@pytest.mark.parametrize(("n", "m", "rank", "seed"), MEAS_CASES)
def test_measurement_update_contains_consistent_states(
    n: int, m: int, rank: int | None, seed: int
) -> None:
    rng = np.random.default_rng(300 + 10 * n + seed)
    e = random_ellipsoid(rng, n, rank if rank is None or rank < n else None)
    hm = rng.standard_normal((m, n))
    v = random_psd(rng, m) * 0.05 * float(np.trace(hm @ e.shape @ hm.T)) / m
    truth = e.sample(1, rng)[0]
    z = hm @ truth + 0.8 * surface_points(Ellipsoid(np.zeros(m), v), 1, rng)[0]
    post = e.measurement_update(hm, z, v)
    assert_finite_psd(post)
    assert np.trace(post.shape) <= np.trace(e.shape) * (1 + 1e-12)
    pts = points_of(e, 4000, rng)
    res = z - pts @ hm.T
    keep = pts[np.einsum("ki,ki->k", res, np.linalg.solve(v, res.T).T) <= 1.0]
    keep = np.vstack([keep, truth])
    assert np.all(post.contains(keep, tol=1e-7))
    # Minimum trace over the family: no sampled q does better (family formula by solve).
    hq = hm @ e.shape
    e_res = z - hm @ e.center
    for q in np.exp(rng.uniform(-12.0, 12.0, 30)):
        s = v + q * hq @ hm.T
        beta = 1.0 + q - q * e_res @ np.linalg.solve(s, e_res)
        tr = beta * (np.trace(e.shape) - q * np.trace(hq.T @ np.linalg.solve(s, hq)))
        assert np.trace(post.shape) <= tr * (1.0 + 1e-6) + 1e-12


def test_measurement_update_empty_detection_is_exact() -> None:
    """For m = 1 the intersection is nonempty iff |z - h.c| <= sqrt(h'Qh) + sqrt(V):
    the update must raise exactly then (margins 1e-9 relative), and when it does not,
    sampled consistent states must be inside."""
    rng = np.random.default_rng(12)
    raised = kept = 0
    for _ in range(120):
        n = int(rng.integers(2, 7))
        e = random_ellipsoid(rng, n, rank=int(rng.integers(1, n + 1)))
        h = rng.standard_normal(n)
        v = rng.uniform(0.01, 0.3)
        reach = math.sqrt(float(h @ e.shape @ h)) + math.sqrt(v)
        gap_factor = rng.uniform(0.7, 1.3)
        if abs(gap_factor - 1.0) < 1e-6:
            continue
        z = float(h @ e.center) + rng.choice([-1.0, 1.0]) * gap_factor * reach
        try:
            post = e.measurement_update(h[None, :], [z], [[v]])
        except EmptyIntersectionError:
            raised += 1
            assert gap_factor > 1.0
        else:
            kept += 1
            assert gap_factor < 1.0
            assert_finite_psd(post)
            pts = points_of(e, 2000, rng)
            keep = pts[np.abs(z - pts @ h) <= math.sqrt(v)]
            assert np.all(post.contains(keep, tol=1e-7))
    assert raised > 20 and kept > 20


def test_measurement_update_keeps_e_when_uninformative() -> None:
    e = Ellipsoid(np.zeros(2), np.eye(2))
    post = e.measurement_update([[1.0, 0.0]], [0.0], [[1e6]])
    assert post.contains_ellipsoid(e)
    flat = Ellipsoid(np.zeros(2), np.diag([1.0, 0.0]))
    assert flat.measurement_update([[0.0, 1.0]], [0.5], [[1.0]]) is flat
    with pytest.raises(EmptyIntersectionError):
        flat.measurement_update([[0.0, 1.0]], [1.5], [[1.0]])


# ----------------------------------------- 3. degenerate and ill-conditioned numerics


@pytest.mark.parametrize("log_cond", [0.0, 4.0, 8.0])
@pytest.mark.parametrize("rank", [12, 3, 1])
def test_degenerate_and_ill_conditioned_give_finite_psd_results(log_cond: float, rank: int) -> None:
    rng = np.random.default_rng(int(log_cond) * 31 + rank)
    n = 12
    e = random_ellipsoid(rng, n, rank, 10.0**log_cond)
    other = random_ellipsoid(rng, n, 3, 10.0**log_cond)
    zero = np.zeros(n)
    a = rng.standard_normal(n)
    root = math.sqrt(max(a @ e.shape @ a, 0.0))
    b = float(a @ e.center) + 0.2 * root
    outs = [
        e.affine(rng.standard_normal((n, n))),
        e.affine(rng.standard_normal((3, n)), np.ones(3)),
        e.project([0, 1, 2]),
        e.minkowski_sum(other),
        e.minkowski_sum(other, direction=a),
        e.minkowski_sum(other, direction=zero),
        e.cut_halfspace(a, b),
        e.cut_halfspace(zero, 1.0),
        e.cut_strip(a, b, 0.3 * root),
        e.cut_strip(a, b, 0.0),
        e.measurement_update(np.eye(n)[:3], e.center[:3] + 0.01, np.eye(3) * 1e-2),
    ]
    for out in outs:
        assert_finite_psd(out)
    assert np.isfinite(e.support(zero)) and e.support(zero) == 0.0
    np.testing.assert_array_equal(e.support_point(zero), e.center)
    assert np.all(np.isfinite(e.support_point(a)))
    pts = e.sample(50, rng)
    assert np.all(np.isfinite(pts)) and np.all(e.contains(pts, tol=1e-7))
    far = e.center + 100.0 * rng.standard_normal(n)
    assert np.all(np.isfinite(e.closest_point(far))) and e.distance(far) > 0.0
    assert np.isfinite(e.volume()) and (e.volume() == 0.0) == (rank < n)
    assert e.contains_ellipsoid(e.affine(0.5 * np.eye(n), 0.5 * e.center))


def test_support_point_in_null_space_returns_center() -> None:
    e = Ellipsoid([1.0, 2.0, 3.0], np.diag([1.0, 4.0, 0.0]))
    np.testing.assert_array_equal(e.support_point([0.0, 0.0, 1.0]), e.center)
    np.testing.assert_allclose(e.support_point([0.0, 1.0, 0.0]), [1.0, 4.0, 3.0])
    assert e.rank == 2


# ------------------------------------------------------------- 4. invalid inputs


E3 = Ellipsoid(np.zeros(3), np.eye(3))

INVALID: list[tuple[str, Callable[[], object], str]] = [
    ("nan center", lambda: Ellipsoid([0.0, np.nan], np.eye(2)), "center contains NaN"),
    ("inf shape", lambda: Ellipsoid([0.0, 0.0], [[1.0, 0.0], [0.0, np.inf]]), "shape contains NaN"),
    ("2-D center", lambda: Ellipsoid(np.zeros((2, 1)), np.eye(2)), "center must have 1 dim"),
    ("empty center", lambda: Ellipsoid(np.zeros(0), np.zeros((0, 0))), "at least one"),
    ("1-D shape", lambda: Ellipsoid(np.zeros(2), np.ones(2)), "shape must have 2 dim"),
    ("wrong size", lambda: Ellipsoid(np.zeros(2), np.eye(3)), r"shape must be \(2, 2\)"),
    ("non-symmetric", lambda: Ellipsoid(np.zeros(2), [[1.0, 0.5], [0.0, 1.0]]), "not symmetric"),
    ("negative definite", lambda: Ellipsoid(np.zeros(2), -np.eye(2)), "negative eigenvalue"),
    ("indefinite", lambda: Ellipsoid(np.zeros(2), np.diag([1.0, -0.1])), "negative eigenvalue"),
    ("text", lambda: Ellipsoid(["a", "b"], np.eye(2)), "center must be numeric"),
    ("support dim", lambda: E3.support(np.ones(2)), r"directions must have shape \(3,\)"),
    ("support nan", lambda: E3.support([np.nan, 0.0, 0.0]), "directions contains NaN"),
    ("support_point dim", lambda: E3.support_point(np.ones((2, 3))), "direction must have 1"),
    ("affine dim", lambda: E3.affine(np.eye(2)), r"matrix must have shape \(m, 3\)"),
    ("affine offset", lambda: E3.affine(np.eye(3), np.ones(2)), r"offset must have shape \(3,\)"),
    ("affine nan", lambda: E3.affine(np.full((3, 3), np.nan)), "matrix contains NaN"),
    ("project range", lambda: E3.project([0, 3]), r"indices must lie in \[0, 3\)"),
    ("project dup", lambda: E3.project([0, 0]), "indices must be distinct"),
    ("project float", lambda: E3.project([0.5]), "integer"),
    ("sum dim", lambda: E3.minkowski_sum(Ellipsoid(np.zeros(2), np.eye(2))), "other has dim"),
    ("sum type", lambda: E3.minkowski_sum(np.eye(3)), "other must be an Ellipsoid"),  # type: ignore[arg-type]
    ("sum direction", lambda: E3.minkowski_sum(E3, direction=np.ones(4)), "direction must"),
    ("cut dim", lambda: E3.cut_halfspace(np.ones(2), 0.0), r"normal must have shape \(3,\)"),
    ("cut offset", lambda: E3.cut_halfspace(np.ones(3), np.nan), "offset contains NaN"),
    ("strip width", lambda: E3.cut_strip(np.ones(3), 0.0, -1.0), "half_width must be >= 0"),
    ("strip zero", lambda: E3.cut_strip(np.zeros(3), 0.0, 1.0), "normal must be nonzero"),
    ("strip dim", lambda: E3.cut_strip(np.ones(4), 0.0, 1.0), "normal must have shape"),
    ("meas H", lambda: E3.measurement_update(np.ones((1, 2)), [0.0], [[1.0]]), "output_matrix"),
    ("meas z", lambda: E3.measurement_update(np.ones((1, 3)), [0.0, 1.0], [[1.0]]), "measurement"),
    ("meas V shape", lambda: E3.measurement_update(np.ones((1, 3)), [0.0], [1.0]), "noise_shape"),
    ("meas V psd", lambda: E3.measurement_update(np.ones((1, 3)), [0.0], [[0.0]]), "positive def"),
    (
        "meas V sym",
        lambda: E3.measurement_update(np.ones((2, 3)), [0.0, 0.0], [[1.0, 0.5], [0.0, 1.0]]),
        "noise_shape is not symmetric",
    ),
    ("contains dim", lambda: E3.contains(np.ones((4, 2))), r"points must have shape \(3,\)"),
    ("contains tol", lambda: E3.contains(np.ones(3), tol=-1.0), "tol must be >= 0"),
    ("contains_e dim", lambda: E3.contains_ellipsoid(Ellipsoid([0.0], [[1.0]])), "other has dim"),
    ("closest dim", lambda: E3.closest_point(np.ones(2)), "point must have shape"),
    ("distance nan", lambda: E3.distance([np.nan, 0.0, 0.0]), "point contains NaN"),
    ("sample rng", lambda: E3.sample(3, 42), "rng must be a numpy.random.Generator"),  # type: ignore[arg-type]
    ("sample n", lambda: E3.sample(-1, np.random.default_rng(0)), "n_points must be >= 0"),
]


@pytest.mark.parametrize(("label", "call", "match"), INVALID, ids=[c[0] for c in INVALID])
def test_invalid_inputs_raise_value_error_naming_the_problem(
    label: str, call: Callable[[], object], match: str
) -> None:
    with pytest.raises(ValueError, match=match):
        call()


def test_immutable_and_read_only() -> None:
    e = Ellipsoid([0.0, 1.0], [[2.0, 1e-12], [0.0, 1.0]])  # symmetrised within tolerance
    assert e.shape[0, 1] == e.shape[1, 0]
    with pytest.raises(AttributeError):
        e.center = np.zeros(2)  # type: ignore[misc]
    with pytest.raises(ValueError, match="read-only"):
        e.shape[0, 0] = 5.0
    src = np.eye(2)
    f = Ellipsoid(np.zeros(2), src)
    src[0, 0] = 9.0
    assert f.shape[0, 0] == 1.0
    g = pickle.loads(pickle.dumps(e))
    np.testing.assert_array_equal(g.shape, e.shape)


# ------------------------------------------------------- brute-force cross-checks


def test_contains_matches_explicit_quadratic_form_and_affine_hull() -> None:
    rng = np.random.default_rng(21)
    e = random_ellipsoid(rng, 4)
    pts = e.center + rng.normal(0.0, 2.0, (2000, 4))
    d = pts - e.center
    form = np.einsum("ki,ki->k", d, np.linalg.solve(e.shape, d.T).T)
    np.testing.assert_array_equal(e.contains(pts, tol=0.0), form <= 1.0)
    flat = Ellipsoid(np.ones(3), np.diag([4.0, 1.0, 0.0]))
    assert flat.contains([2.9, 1.0, 1.0]) and not flat.contains([3.1, 1.0, 1.0])
    assert not flat.contains([1.0, 1.0, 1.0 + 1e-6])  # off the plane x3 = 1
    assert np.asarray(flat.contains(np.array([[1.0, 1.0, 1.0]]))).tolist() == [True]


@pytest.mark.parametrize("seed", range(6))
def test_closest_point_matches_constrained_optimisation(seed: int) -> None:
    rng = np.random.default_rng(40 + seed)
    n = 2 + seed % 2
    e = random_ellipsoid(rng, n, cond=50.0)
    p = e.center + rng.normal(0.0, 4.0, n)
    x = e.closest_point(p)
    q_inv = np.linalg.inv(e.shape)  # reference only
    cons = {"type": "ineq", "fun": lambda y: 1.0 - (y - e.center) @ q_inv @ (y - e.center)}
    ref = scipy.optimize.minimize(
        lambda y: float((y - p) @ (y - p)),
        e.center,
        constraints=[cons],
        method="SLSQP",
        options={"ftol": 1e-14, "maxiter": 500},
    )
    if e.contains(p):
        np.testing.assert_array_equal(x, p)
        assert e.distance(p) == 0.0
    else:
        assert e.distance(p) <= math.sqrt(ref.fun) * (1.0 + 1e-7)
        np.testing.assert_allclose(x, ref.x, atol=1e-5 * (1.0 + np.abs(p).max()))
        # KKT: on the boundary, p - x parallel to the outward normal Q^-1 (x - c)
        assert abs((x - e.center) @ q_inv @ (x - e.center) - 1.0) < 1e-9
        normal = q_inv @ (x - e.center)
        cosine = normal @ (p - x) / (np.linalg.norm(normal) * np.linalg.norm(p - x))
        assert cosine > 1.0 - 1e-9


def test_closest_point_degenerate_and_vectorised() -> None:
    flat = Ellipsoid(np.zeros(3), np.diag([4.0, 1.0, 0.0]))
    np.testing.assert_allclose(flat.closest_point([1.0, 0.0, 5.0]), [1.0, 0.0, 0.0])
    np.testing.assert_allclose(flat.distance([1.0, 0.0, 5.0]), 5.0)
    np.testing.assert_allclose(flat.closest_point([5.0, 0.0, 0.0]), [2.0, 0.0, 0.0])
    pts = np.array([[0.0, 0.0, 0.0], [0.0, 3.0, 2.0]])
    np.testing.assert_allclose(flat.distance(pts), [0.0, math.sqrt(4.0 + 4.0)])
    point = Ellipsoid([1.0, 1.0], np.zeros((2, 2)))
    np.testing.assert_allclose(point.closest_point([4.0, 5.0]), [1.0, 1.0])


@pytest.mark.parametrize("seed", range(10))
def test_contains_ellipsoid_matches_boundary_sampling(seed: int) -> None:
    rng = np.random.default_rng(60 + seed)
    n = 2 + seed % 2
    outer = random_ellipsoid(rng, n, cond=20.0)
    inner = Ellipsoid(
        outer.center + rng.normal(0.0, 0.3, n), random_psd(rng, n, cond=20.0) * rng.uniform(0.05, 1)
    )
    value = outer._max_form(inner, 1e-9)
    bnd = surface_points(inner, 20000, rng)
    d = bnd - outer.center
    sampled = float(np.max(np.einsum("ki,ki->k", d, np.linalg.solve(outer.shape, d.T).T)))
    assert sampled <= value * (1.0 + 1e-9)
    assert sampled >= value * (1.0 - 2e-3)
    assert outer.contains_ellipsoid(inner) == (value <= 1.0 + 1e-9)


@pytest.mark.parametrize(
    ("outer_shape", "inner_center", "inner_shape", "expected"),
    [
        (np.eye(2), [0.0, 0.0], np.diag([1.0, 0.25]), True),  # hard case, touching
        (np.eye(2), [0.0, 0.0], np.diag([1.0001, 0.25]), False),
        (np.eye(2), [0.0, 0.5], np.diag([0.25, 0.25]), True),  # internally tangent disc
        (np.eye(2), [0.0, 0.51], np.diag([0.25, 0.25]), False),
        (np.diag([4.0, 1.0]), [0.0, 0.0], np.diag([4.0, 1.0]), True),
        (np.diag([4.0, 1.0]), [0.0, 0.0], np.diag([1.0, 1.0]), True),
        (np.diag([4.0, 1.0]), [0.0, 0.0], np.diag([1.0, 1.1]), False),
        (np.eye(2), [0.3, 0.0], np.zeros((2, 2)), True),  # a point
    ],
)
def test_contains_ellipsoid_known_cases(
    outer_shape: np.ndarray, inner_center: list[float], inner_shape: np.ndarray, expected: bool
) -> None:
    outer = Ellipsoid(np.zeros(2), outer_shape)
    assert outer.contains_ellipsoid(Ellipsoid(inner_center, inner_shape)) is expected


def test_contains_ellipsoid_degenerate_outer() -> None:
    disk = Ellipsoid(np.zeros(3), np.diag([1.0, 1.0, 0.0]))
    assert disk.contains_ellipsoid(Ellipsoid([0.2, 0.0, 0.0], np.diag([0.5, 0.3, 0.0])))
    assert not disk.contains_ellipsoid(Ellipsoid([0.2, 0.0, 0.0], np.diag([0.5, 0.3, 1e-6])))
    assert not disk.contains_ellipsoid(Ellipsoid([0.0, 0.0, 0.01], np.diag([0.1, 0.1, 0.0])))
    assert not disk.contains_ellipsoid(Ellipsoid([0.0, 0.0, 0.0], np.diag([1.2, 0.1, 0.0])))
    point = Ellipsoid(np.ones(3), np.zeros((3, 3)))
    assert point.contains_ellipsoid(point)
    assert not point.contains_ellipsoid(disk)


# ----------------------------------------------- affine, projection, volume, sample


def test_affine_and_project_agree_with_support_function() -> None:
    rng = np.random.default_rng(80)
    e = random_ellipsoid(rng, 6, rank=3)
    a = rng.standard_normal((4, 6))
    b = rng.standard_normal(4)
    img = e.affine(a, b)
    ls = rng.standard_normal((200, 4))
    np.testing.assert_allclose(img.support(ls), e.support(ls @ a) + ls @ b, rtol=1e-10, atol=1e-10)
    pos = e.project([0, 1, 2])
    sel = np.eye(6)[[0, 1, 2]]
    ref = e.affine(sel)
    np.testing.assert_array_equal(pos.center, ref.center)
    np.testing.assert_allclose(pos.shape, ref.shape, rtol=0, atol=1e-15)
    assert pos.dim == 3


def test_volume_known_values() -> None:
    assert Ellipsoid(np.zeros(2), np.diag([4.0, 9.0])).volume() == pytest.approx(math.pi * 6.0)
    assert Ellipsoid(np.zeros(3), np.eye(3) * 4.0).volume() == pytest.approx(4 / 3 * math.pi * 8)
    assert Ellipsoid(np.zeros(3), np.diag([1.0, 1.0, 0.0])).volume() == 0.0


@pytest.mark.parametrize(("n", "rank"), [(2, None), (3, None), (6, None), (6, 3)])
def test_sample_uniformity(n: int, rank: int | None) -> None:
    rng = np.random.default_rng(90 + n)
    e = random_ellipsoid(rng, n, rank)
    k = 20000
    pts = e.sample(k, rng)
    assert pts.shape == (k, n)
    assert np.all(e.contains(pts, tol=1e-9))
    r = e.rank
    for scale in (0.5, 0.8, 0.95):
        inner = Ellipsoid(e.center, e.shape * scale**2)
        frac = float(np.mean(inner.contains(pts, tol=1e-12)))
        want = scale**r
        assert abs(frac - want) <= 4.0 * math.sqrt(want * (1 - want) / k) + 1e-3
    spread = math.sqrt(float(e.shape.diagonal().max()))
    np.testing.assert_allclose(pts.mean(axis=0), e.center, atol=0.05 * spread)
    assert e.sample(0, rng).shape == (0, n)
