"""Safety half-spaces: directions, exact offsets, degenerate cases, and why not radial."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.core.safety import HalfSpaces, embed_position_directions, halfspaces, tangent_normals
from gcs.core.sets import Ellipsoid

UP = np.array([0.0, 0.0, -1.0])


def random_spd(rng: np.random.Generator, n: int, cond: float = 50.0) -> np.ndarray:
    """(n, 3, 3) random SPD matrices with eigenvalues in [1, cond]."""
    q, _ = np.linalg.qr(rng.normal(size=(n, 3, 3)))
    lam = rng.uniform(1.0, cond, size=(n, 3))
    return np.einsum("nij,nj,nkj->nik", q, lam, q)


def ellipsoid_support(centers: np.ndarray, shapes: np.ndarray):  # type: ignore[no-untyped-def]
    """Exact support of E(c_j, Q_j), one direction per step: l.c + sqrt(l^T Q l)."""

    def support(normals: np.ndarray) -> np.ndarray:
        quad = np.einsum("ni,nij,nj->n", normals, shapes, normals)
        return np.einsum("ni,ni->n", normals, centers) + np.sqrt(np.maximum(quad, 0.0))

    return support


def radial_rule(p_bar: np.ndarray, centers: np.ndarray, support) -> HalfSpaces:  # type: ignore[no-untyped-def]
    """The rule NOT to use (only here, as the counterexample): a = (p̄ - c)/|p̄ - c|."""
    d = p_bar - centers
    normals = d / np.linalg.norm(d, axis=1, keepdims=True)
    return HalfSpaces(normals=normals, offsets=support(normals))


def test_radial_normal_excludes_a_safe_point_the_tangent_keeps() -> None:
    # elongated ellipsoid along north (semi-axes 10, 1, 1 m); p̄ beside its long side
    centers = np.zeros((1, 3))
    shapes = np.diag([100.0, 1.0, 1.0])[None]
    p_bar = np.array([[8.0, 2.0, 0.0]])
    r = 0.6
    ell = Ellipsoid(center=centers[0], shape=shapes[0])
    assert ell.distance(p_bar[0]) > r  # p̄ is safe: outside the set grown by r
    support = ellipsoid_support(centers, shapes)
    radial = radial_rule(p_bar, centers, lambda a: support(a) + r)
    tangent = halfspaces(p_bar, centers, shapes, support, r, "tangent")
    # the radial half-space (with its exact offset!) cuts off the safe linearisation point,
    # so the MPC would be deflected or made infeasible for no reason
    assert radial.margins(p_bar)[0] < -1.0
    assert tangent.margins(p_bar)[0] > 0.0


def test_tangent_normal_is_q_inverse_direction_and_offset_is_exact_support() -> None:
    rng = np.random.default_rng(1)
    n = 30
    shapes = random_spd(rng, n)
    centers = rng.normal(scale=5.0, size=(n, 3))
    p_bar = centers + rng.normal(scale=10.0, size=(n, 3))
    hs = halfspaces(p_bar, centers, shapes, ellipsoid_support(centers, shapes), 0.5)
    expected = np.linalg.solve(shapes, (p_bar - centers)[..., None])[..., 0]
    expected /= np.linalg.norm(expected, axis=1, keepdims=True)
    np.testing.assert_allclose(hs.normals, expected, atol=1e-10)
    rho = ellipsoid_support(centers, shapes)(hs.normals)
    np.testing.assert_allclose(hs.offsets, rho + 0.5, atol=1e-12)


def test_offsets_come_from_the_exact_support_not_the_displayed_ellipsoid() -> None:
    # set = E1 + E2 (Minkowski sum); displayed = min-trace outer ellipsoid of the sum
    rng = np.random.default_rng(2)
    n = 20
    q1, q2 = random_spd(rng, n, 20.0), random_spd(rng, n, 20.0)
    c1, c2 = rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
    tr1, tr2 = np.trace(q1, axis1=1, axis2=2), np.trace(q2, axis1=1, axis2=2)
    p = np.sqrt(tr1 / tr2)[:, None, None]
    shown = (1 + 1 / p) * q1 + (1 + p) * q2  # the minimum-trace rule (gcs/core/sets.py)
    centers = c1 + c2
    s1, s2 = ellipsoid_support(c1, q1), ellipsoid_support(c2, q2)

    def exact(a: np.ndarray) -> np.ndarray:
        return s1(a) + s2(a)  # rho(l | E1 + E2) = rho(l | E1) + rho(l | E2)

    p_bar = centers + rng.normal(scale=12.0, size=(n, 3))
    hs = halfspaces(p_bar, centers, shown, exact, 0.3)
    np.testing.assert_allclose(hs.offsets, exact(hs.normals) + 0.3, atol=1e-12)
    shown_rho = ellipsoid_support(centers, shown)(hs.normals)
    assert np.all(hs.offsets <= shown_rho + 0.3 + 1e-12)
    assert np.any(hs.offsets < shown_rho + 0.3 - 1e-3)  # strictly tighter somewhere
    # sound: sampled points of E1 + E2 never enter the open half-space shrunk by r
    for j in range(n):
        u = rng.normal(size=(200, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        l1, v1 = np.linalg.eigh(q1[j])
        l2, v2 = np.linalg.eigh(q2[j])
        pts = c1[j] + (u * np.sqrt(l1)) @ v1.T + c2[j] + (u[::-1] * np.sqrt(l2)) @ v2.T
        assert np.all(pts @ hs.normals[j] <= hs.offsets[j] - 0.3 + 1e-9)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), scale=st.floats(0.05, 50.0))
def test_tangent_never_excludes_an_outside_point_from_the_ungrown_set(
    seed: int, scale: float
) -> None:
    # with a = Q^-1 d (unnormalised): a.p̄ - rho_E(a) = g - sqrt(g) >= 0 for gauge g >= 1
    rng = np.random.default_rng(seed)
    shapes = random_spd(rng, 8, 1e3) * scale
    centers = rng.normal(size=(8, 3))
    d = rng.normal(size=(8, 3))
    gauge = np.einsum("ni,ni->n", d, np.linalg.solve(shapes, d[..., None])[..., 0])
    d *= np.sqrt(rng.uniform(1.0, 10.0, size=8) / gauge)[:, None]  # gauge in [1, 10]
    hs = halfspaces(centers + d, centers, shapes, ellipsoid_support(centers, shapes), 0.0)
    assert np.all(hs.margins(centers + d) >= -1e-9 * np.sqrt(scale))


def test_singular_shape_uses_the_null_direction() -> None:
    # flat disc in the horizontal plane (no vertical extent); p̄ straight above its edge
    shapes = np.diag([4.0, 1.0, 0.0])[None]
    centers = np.zeros((1, 3))
    p_bar = np.array([[1.0, 0.5, -3.0]])
    hs = halfspaces(p_bar, centers, shapes, ellipsoid_support(centers, shapes), 0.5)
    np.testing.assert_allclose(hs.normals[0], UP, atol=1e-12)
    np.testing.assert_allclose(hs.offsets[0], 0.5, atol=1e-12)
    # inside the plane of the disc the pseudo-inverse direction is used
    hs2 = halfspaces(
        np.array([[4.0, 0.0, 0.0]]), centers, shapes, ellipsoid_support(centers, shapes), 0.0
    )
    np.testing.assert_allclose(hs2.normals[0], [1.0, 0.0, 0.0], atol=1e-12)


@pytest.mark.parametrize("method", ["tangent", "closest", "above", "behind"])
def test_degenerate_cases_give_the_default_normal_never_nan(method: str) -> None:
    centers = np.array([[1.0, 2.0, -3.0], [0.0, 0.0, 0.0]])
    shapes = np.array([np.eye(3), np.zeros((3, 3))])
    p_bar = centers.copy()  # p̄ == c
    travel = np.zeros((2, 3))
    default = np.array([0.0, 1.0, 0.0])
    hs = halfspaces(
        p_bar,
        centers,
        shapes,
        ellipsoid_support(centers, shapes),
        0.2,
        method,
        travel_ned=travel,
        default_normal_ned=default,
    )
    assert np.all(np.isfinite(hs.normals)) and np.all(np.isfinite(hs.offsets))
    if method in ("tangent", "closest", "behind"):
        np.testing.assert_allclose(hs.normals, np.tile(default, (2, 1)))


@pytest.mark.parametrize("method", ["tangent", "above", "behind"])
def test_a_kept_eigen_decomposition_gives_the_same_halfspaces(method: str) -> None:
    # the delayed-state sets pass their eigh table (MissionCore.delayed_state_sets):
    # singular shapes included, the half-spaces must be exactly those computed here
    rng = np.random.default_rng(5)
    shapes = random_spd(rng, 12)
    shapes[::3, :, 2] = shapes[::3, 2, :] = 0.0  # flat discs, no vertical extent
    shapes[1] = 0.0  # a point
    centers = rng.normal(size=(12, 3))
    p_bar = centers + rng.normal(size=(12, 3)) * 3.0
    args = (p_bar, centers, shapes, ellipsoid_support(centers, shapes), 0.4, method)
    travel = rng.normal(size=3)
    plain = halfspaces(*args, travel_ned=travel)
    eigh = np.linalg.eigh(0.5 * (shapes + np.swapaxes(shapes, 1, 2)))
    kept = halfspaces(*args, travel_ned=travel, shapes_eigh=(eigh[0], eigh[1]))
    np.testing.assert_array_equal(kept.normals, plain.normals)
    np.testing.assert_array_equal(kept.offsets, plain.offsets)
    with pytest.raises(ValueError, match="shapes_eigh"):
        halfspaces(*args, travel_ned=travel, shapes_eigh=(eigh[0][:5], eigh[1][:5]))


def test_closest_point_normal_gives_the_distance_as_margin() -> None:
    rng = np.random.default_rng(3)
    n = 10
    shapes = random_spd(rng, n, 30.0)
    centers = rng.normal(size=(n, 3))
    p_bar = centers + rng.normal(scale=15.0, size=(n, 3))
    support = ellipsoid_support(centers, shapes)
    hs = halfspaces(p_bar, centers, shapes, support, 0.0, "closest")
    dist = np.array(
        [
            Ellipsoid(center=c, shape=q).distance(p)
            for c, q, p in zip(centers, shapes, p_bar, strict=True)
        ]
    )
    assert np.all(dist > 0)
    np.testing.assert_allclose(hs.margins(p_bar), dist, rtol=1e-7, atol=1e-9)
    tangent = halfspaces(p_bar, centers, shapes, support, 0.0, "tangent")
    assert np.all(hs.margins(p_bar) >= tangent.margins(p_bar) - 1e-9)  # the tightest rule
    # inside the displayed ellipsoid: falls back to tangent
    inside = centers + 0.1 * (p_bar - centers) / np.linalg.norm(p_bar - centers, axis=1)[:, None]
    hs_in = halfspaces(inside, centers, shapes, support, 0.0, "closest")
    np.testing.assert_allclose(
        hs_in.normals, tangent_normals(inside, centers, shapes, UP), atol=1e-12
    )


def test_above_is_the_principal_axis_most_aligned_with_up() -> None:
    rot = np.array(
        [[1.0, 0.0, 0.0], [0.0, np.cos(0.3), -np.sin(0.3)], [0.0, np.sin(0.3), np.cos(0.3)]]
    )
    q_tilted = rot @ np.diag([9.0, 4.0, 1.0]) @ rot.T
    shapes = np.array([q_tilted, 2.0 * np.eye(3), np.diag([1.0, 1.0, 5.0])])
    centers = np.zeros((3, 3))
    p_bar = np.array([[0.0, 0.0, -5.0]] * 3)
    hs = halfspaces(p_bar, centers, shapes, ellipsoid_support(centers, shapes), 0.5, "above")
    np.testing.assert_allclose(hs.normals[0], rot[:, 2] * -1.0, atol=1e-12)  # signed up
    np.testing.assert_allclose(hs.normals[1], UP, atol=1e-12)  # isotropic: exactly up
    np.testing.assert_allclose(hs.normals[2], UP, atol=1e-12)
    np.testing.assert_allclose(hs.offsets[2], np.sqrt(5.0) + 0.5)
    assert np.all(hs.normals @ UP > 0)


def test_behind_points_against_the_travel_direction() -> None:
    # intruder elongated along its travel (north-east); the constraint keeps us behind it
    axis = np.array([1.0, 1.0, 0.0]) / np.sqrt(2.0)
    q = 16.0 * np.outer(axis, axis) + np.eye(3)
    n = 4
    shapes = np.tile(q, (n, 1, 1))
    centers = np.arange(n)[:, None] * axis[None, :]
    p_bar = centers - 8.0 * axis
    travel = np.tile([3.0, 2.0, 0.0], (n, 1))
    hs = halfspaces(
        p_bar, centers, shapes, ellipsoid_support(centers, shapes), 0.6, "behind", travel_ned=travel
    )
    np.testing.assert_allclose(hs.normals, np.tile(-axis, (n, 1)), atol=1e-12)
    np.testing.assert_allclose(hs.offsets, -(centers @ axis) + np.sqrt(17.0) + 0.6)
    assert np.all(hs.margins(p_bar) > 0)  # 8 m behind the centre, set reaches 4.1 + 0.6 m
    with pytest.raises(ValueError, match="travel_ned"):
        halfspaces(p_bar, centers, shapes, ellipsoid_support(centers, shapes), 0.6, "behind")


def test_embed_position_directions() -> None:
    a = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
    out = embed_position_directions(a, 6)
    np.testing.assert_array_equal(out, [[0, 1, 0, 0, 0, 0], [1, 0, 0, 0, 0, 0]])


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"p_bar_ned_m": np.zeros((2, 2))}, "p_bar_ned_m"),
        ({"centers_ned_m": np.zeros((3, 3))}, "centers_ned_m"),
        ({"shapes_m2": np.zeros((2, 2, 2))}, "shapes_m2"),
        ({"radius_m": -1.0}, "radius_m"),
        ({"method": "radial"}, "unknown method"),
        ({"exact_support": lambda a: np.zeros(3)}, "exact_support"),
        ({"exact_support": lambda a: np.full(2, np.nan)}, "NaN"),
    ],
)
def test_bad_inputs_raise(kwargs: dict[str, object], match: str) -> None:
    args: dict[str, object] = {
        "p_bar_ned_m": np.ones((2, 3)),
        "centers_ned_m": np.zeros((2, 3)),
        "shapes_m2": np.tile(np.eye(3), (2, 1, 1)),
        "exact_support": lambda a: np.zeros(2),
        "radius_m": 0.5,
    }
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        halfspaces(**args)  # type: ignore[arg-type]


def test_halfspaces_value_checks() -> None:
    with pytest.raises(ValueError, match="unit"):
        HalfSpaces(normals=np.ones((2, 3)), offsets=np.zeros(2))
    with pytest.raises(ValueError, match="offsets"):
        HalfSpaces(normals=np.tile(UP, (2, 1)), offsets=np.zeros(3))
    hs = HalfSpaces(normals=np.tile(UP, (2, 1)), offsets=np.zeros(2))
    with pytest.raises(ValueError):
        hs.normals[0, 0] = 1.0


def test_with_the_delayed_state_predictor_offsets_are_exact_and_sound() -> None:
    # intruder: double integrator with piecewise-constant acceleration |a| <= 2 m/s^2
    from gcs.core.models import double_integrator3
    from gcs.core.prediction import DelayedStatePredictor
    from gcs.core.safety import embed_position_directions

    a_mat, g_mat = double_integrator3(0.1)
    w = Ellipsoid(center=np.zeros(3), shape=4.0 * np.eye(3))
    pred = DelayedStatePredictor(a_mat, g_mat, w)
    x_meas = np.array([10.0, 0.0, -10.0, 0.0, -2.0, 0.0])
    n_h, delay = 9, 3
    steps = delay + np.arange(1, n_h + 1)  # measurement age + horizon step
    shown = [pred.predict(x_meas, int(steps[-1]))[s - 1].project([0, 1, 2]) for s in steps]
    centers = np.array([e.center for e in shown])
    shapes = np.array([e.shape for e in shown])

    def exact(normals: np.ndarray) -> np.ndarray:
        return pred.support_many(x_meas, steps, embed_position_directions(normals, 6))

    p_bar = centers + np.array([-4.0, 1.0, 0.0])
    hs = halfspaces(p_bar, centers, shapes, exact, 0.6)
    np.testing.assert_allclose(hs.offsets, exact(hs.normals) + 0.6, atol=1e-12)
    assert np.all(hs.offsets <= ellipsoid_support(centers, shapes)(hs.normals) + 0.6 + 1e-9)
    # simulate intruders with bounded (bang-bang and random) accelerations: never past the plane
    rng = np.random.default_rng(5)
    for _ in range(200):
        acc = rng.normal(size=(int(steps[-1]), 3))
        acc *= 2.0 / np.maximum(np.linalg.norm(acc, axis=1, keepdims=True), 1.0)
        x = x_meas.copy()
        traj = []
        for s in range(int(steps[-1])):
            x = a_mat @ x + g_mat @ acc[s]
            traj.append(x[:3].copy())
        pos = np.array(traj)[steps - 1]
        assert np.all(np.einsum("ni,ni->n", hs.normals, pos) <= hs.offsets - 0.6 + 1e-9)
