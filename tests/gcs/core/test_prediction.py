"""Tests of gcs/core/prediction.py: the reachable-set predictors of thesis chapter 2.

The containment tests simulate the *continuous-time* intruder (acceleration
changing 20 times per control step, adversarially chosen) and check every
trajectory against the exact support functions and the min-trace ellipsoids.
"""

from __future__ import annotations

from dataclasses import FrozenInstanceError

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.core.disturbance import sound_acceleration_disturbance, zoh_acceleration_disturbance
from gcs.core.models import double_integrator3, quadrotor12
from gcs.core.prediction import (
    DelayedOutputPredictor,
    DelayedStatePredictor,
    InitialConditionPredictor,
    OutputFilterState,
)
from gcs.core.sets import Ellipsoid

DT_S = 0.1
SUBSTEPS = 20
N_TRAJ = 10_000
MAX_DELAY = 10


# --------------------------------------------------------------------------- fixtures, helpers


def _accel_shape(rng: np.random.Generator) -> np.ndarray:
    """An anisotropic, rotated acceleration bound: semi-axes 3, 2 and 1 m/s^2."""
    q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
    return q @ np.diag([9.0, 4.0, 1.0]) @ q.T


def _unit_rows(rng: np.random.Generator, count: int, dim: int) -> np.ndarray:
    u = rng.standard_normal((count, dim))
    return u / np.linalg.norm(u, axis=1, keepdims=True)


def _boundary_points(ell: Ellipsoid, rng: np.random.Generator, count: int) -> np.ndarray:
    """Points on the boundary of ``ell`` (c + S u, S S^T = Q, |u| = 1)."""
    lam, vec = np.linalg.eigh(np.asarray(ell.shape))
    s = vec * np.sqrt(np.clip(lam, 0.0, None))
    return np.asarray(ell.center) + _unit_rows(rng, count, lam.shape[0]) @ s.T


def _explicit_support(
    a: np.ndarray, gw: Ellipsoid, start: Ellipsoid, n: int, dirs: np.ndarray
) -> np.ndarray:
    """rho(l | A^n X) + sum_{i<n} rho(l | A^i G W), term by term through the Ellipsoid API."""
    total = np.asarray(start.affine(np.linalg.matrix_power(a, n)).support(dirs), dtype=float)
    for i in range(n):
        total = total + np.asarray(gw.affine(np.linalg.matrix_power(a, i)).support(dirs))
    return total


def _point(x: np.ndarray) -> Ellipsoid:
    return Ellipsoid(center=x, shape=np.zeros((x.shape[0], x.shape[0])))


def _adversarial_accelerations(
    qa: np.ndarray, rng: np.random.Generator, count: int, steps: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Accelerations a[t, k, s, :] for trajectory t, step k, sub-step s, all in E(0, Qa).

    Five families, one fifth of the trajectories each:

    0. a fresh random boundary point every sub-step;
    1. bang-bang: +d for the first half of each step, -d for the second (d on the boundary);
    2. bang-bang with a random switch time and random signs per step;
    3. constant boundary acceleration per step (the zero-order-hold extreme);
    4. support-optimal for a random direction l over a random horizon n* (1..steps):
       a(s) = Qa m(s) / sqrt(m^T Qa m), m(s) = (T - s) l_p + l_v, T = n* dt, at sub-step
       midpoints; this drives l^T x(n*) towards the true reachable set's support.

    Returns the accelerations, and for family 4 the directions (count, 6) and horizons
    (count,) (zero rows / -1 for the other families).
    """
    chol = np.linalg.cholesky(qa)
    h = DT_S / SUBSTEPS
    family = np.arange(count) % 5
    acc = np.empty((count, steps, SUBSTEPS, 3))
    # 0: fresh boundary point per sub-step
    acc[family == 0] = (
        _unit_rows(rng, int(np.sum(family == 0)) * steps * SUBSTEPS, 3) @ chol.T
    ).reshape(-1, steps, SUBSTEPS, 3)
    # 1: bang-bang at mid-step
    n1 = int(np.sum(family == 1))
    d1 = (_unit_rows(rng, n1 * steps, 3) @ chol.T).reshape(n1, steps, 1, 3)
    sign = np.where(np.arange(SUBSTEPS) < SUBSTEPS // 2, 1.0, -1.0)[None, None, :, None]
    acc[family == 1] = d1 * sign
    # 2: bang-bang at a random sub-step, random leading sign
    n2 = int(np.sum(family == 2))
    d2 = (_unit_rows(rng, n2 * steps, 3) @ chol.T).reshape(n2, steps, 1, 3)
    switch = rng.integers(0, SUBSTEPS + 1, size=(n2, steps, 1, 1))
    lead = rng.choice([-1.0, 1.0], size=(n2, steps, 1, 1))
    acc[family == 2] = (
        d2 * lead * np.where(np.arange(SUBSTEPS)[None, None, :, None] < switch, 1, -1)
    )
    # 3: constant per step
    n3 = int(np.sum(family == 3))
    acc[family == 3] = (_unit_rows(rng, n3 * steps, 3) @ chol.T).reshape(n3, steps, 1, 3)
    # 4: support-optimal for (l, n*)
    n4 = int(np.sum(family == 4))
    dirs4 = _unit_rows(rng, n4, 6)
    horizon4 = rng.integers(1, steps + 1, size=n4)
    s_mid = (np.arange(steps * SUBSTEPS) + 0.5) * h  # absolute sub-step midpoints
    remaining = horizon4[:, None] * DT_S - s_mid[None, :]  # T - s, (n4, steps*SUBSTEPS)
    m = remaining[:, :, None] * dirs4[:, None, :3] + dirs4[:, None, 3:]
    qm = m @ qa
    norm = np.sqrt(np.einsum("tsi,tsi->ts", qm, m))
    a4 = qm / np.maximum(norm, 1e-300)[:, :, None]
    # after the horizon: keep pushing along the last direction (any bounded choice is fine)
    a4 = np.where(
        (remaining > 0)[:, :, None], a4, a4[np.arange(n4), horizon4 * SUBSTEPS - 1][:, None]
    )
    acc[family == 4] = a4.reshape(n4, steps, SUBSTEPS, 3)
    dirs = np.zeros((count, 6))
    horizon = np.full(count, -1)
    dirs[family == 4] = dirs4
    horizon[family == 4] = horizon4
    return acc, dirs, horizon


def _simulate_continuous(x0: np.ndarray, acc: np.ndarray) -> np.ndarray:
    """Exact integration of p' = v, v' = a with a piecewise constant on sub-steps.

    Over a sub-step [s, s+h] of a step of length dt, the contribution to the
    step's position change is a h (dt - s - h/2) and to the velocity change a h.

    Returns
    -------
    ndarray, shape (count, steps + 1, 6)
    """
    count, steps = acc.shape[:2]
    h = DT_S / SUBSTEPS
    lever = h * (DT_S - (np.arange(SUBSTEPS) + 0.5) * h)  # (SUBSTEPS,)
    dp = np.einsum("tksi,s->tki", acc, lever)
    dv = acc.sum(axis=2) * h
    xs = np.empty((count, steps + 1, 6))
    xs[:, 0] = x0
    for k in range(steps):
        xs[:, k + 1, :3] = xs[:, k, :3] + DT_S * xs[:, k, 3:] + dp[:, k]
        xs[:, k + 1, 3:] = xs[:, k, 3:] + dv[:, k]
    return xs


@pytest.fixture(scope="module")
def continuous_runs() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(20240601)
    qa = _accel_shape(rng)
    x0 = np.array([5.0, -3.0, -10.0, 1.5, -0.5, 0.2])
    acc, dirs, horizon = _adversarial_accelerations(qa, rng, N_TRAJ, MAX_DELAY)
    xs = _simulate_continuous(x0, acc)
    return {"qa": qa, "x0": x0, "xs": xs, "dirs": dirs, "horizon": horizon}


# --------------------------------------------------------------------------- disturbance sets


@pytest.mark.parametrize("dt_s", [0.01, 0.1, 0.5])
def test_sound_disturbance_closed_form(dt_s: float) -> None:
    qa = np.diag([4.0, 1.0, 0.25])
    w = sound_acceleration_disturbance(qa, dt_s)
    k = np.array([[dt_s**3 / 3, dt_s**2 / 2], [dt_s**2 / 2, dt_s]])
    np.testing.assert_allclose(np.asarray(w.shape), dt_s * np.kron(k, qa), rtol=1e-14)
    np.testing.assert_array_equal(np.asarray(w.center), np.zeros(6))
    _, g = double_integrator3(dt_s)
    zoh = zoh_acceleration_disturbance(qa, dt_s)
    np.testing.assert_allclose(np.asarray(zoh.shape), g @ qa @ g.T, rtol=1e-14)
    # ZOH outcomes are one-step outcomes too: the sound set must be at least as wide.
    dirs = _unit_rows(np.random.default_rng(1), 500, 6)
    assert np.all(np.asarray(w.support(dirs)) >= np.asarray(zoh.support(dirs)) - 1e-15)
    # Tight along pure-velocity directions: rho = dt sqrt(l_v^T Qa l_v) (constant m(s)).
    lv = _unit_rows(np.random.default_rng(2), 50, 3)
    dirs_v = np.hstack([np.zeros((50, 3)), lv])
    exact = dt_s * np.sqrt(np.einsum("ki,ij,kj->k", lv, qa, lv))
    np.testing.assert_allclose(np.asarray(w.support(dirs_v)), exact, rtol=1e-12)


@pytest.mark.parametrize(
    ("qa", "dt_s", "message"),
    [
        (np.eye(2), 0.1, "shape"),
        (np.array([[1.0, 0.5, 0], [0, 1, 0], [0, 0, 1]]), 0.1, "symmetric"),
        (np.diag([1.0, -1.0, 1.0]), 0.1, "positive semidefinite"),
        (np.diag([1.0, np.nan, 1.0]), 0.1, "NaN"),
        (np.eye(3), 0.0, "dt_s"),
        (np.eye(3), -0.1, "dt_s"),
        (np.eye(3), float("inf"), "dt_s"),
        (np.eye(3), "fast", "dt_s"),
    ],
)
def test_disturbance_rejects_bad_inputs(qa: np.ndarray, dt_s: object, message: str) -> None:
    for build in (sound_acceleration_disturbance, zoh_acceleration_disturbance):
        with pytest.raises(ValueError, match=message):
            build(qa, dt_s)  # type: ignore[arg-type]


# --------------------------------------------------------------------------- acceptance 3


def test_delayed_state_contains_continuous_trajectories(
    continuous_runs: dict[str, np.ndarray],
) -> None:
    """10 000 continuous-acceleration trajectories inside the sound sets for delays 1..10."""
    qa, x0, xs = continuous_runs["qa"], continuous_runs["x0"], continuous_runs["xs"]
    a, _ = double_integrator3(DT_S)
    pred = DelayedStatePredictor(a, None, sound_acceleration_disturbance(qa, DT_S))
    dirs = _unit_rows(np.random.default_rng(7), 256, 6)
    sets = pred.predict(x0, MAX_DELAY)
    for n in range(1, MAX_DELAY + 1):
        rho = pred.support(x0, n, dirs)
        reach = xs[:, n] @ dirs.T  # (N_TRAJ, 256)
        excess = reach - np.asarray(rho)[None, :]
        assert excess.max() <= 1e-9 * (1.0 + np.abs(rho).max()), f"delay {n}: {excess.max()}"
        assert np.all(sets[n - 1].contains(xs[:, n])), f"delay {n}: min-trace ellipsoid"
    # Each support-optimal trajectory checked in its own direction at its own horizon:
    # inside, and close to the boundary (the sets are not grossly conservative).
    own = continuous_runs["horizon"] > 0
    steps = continuous_runs["horizon"][own]
    ldirs = continuous_runs["dirs"][own]
    rho_own = pred.support_many(x0, steps, ldirs)
    reached = np.einsum("ti,ti->t", xs[own, steps], ldirs)
    assert np.all(reached <= rho_own + 1e-9 * (1.0 + np.abs(rho_own)))
    powers = np.stack([np.linalg.matrix_power(a, n) for n in range(MAX_DELAY + 1)])
    centre = np.einsum("ti,tij,j->t", ldirs, powers[steps], x0)
    ratio = (reached - centre) / (rho_own - centre)
    assert ratio.min() > 0.85, ratio.min()
    assert np.median(ratio) > 0.97, np.median(ratio)


def test_zoh_disturbance_is_not_sound(continuous_runs: dict[str, np.ndarray]) -> None:
    """The same trajectories leave the ZOH-based sets: the containment test can fail."""
    qa, x0, xs = continuous_runs["qa"], continuous_runs["x0"], continuous_runs["xs"]
    a, g = double_integrator3(DT_S)
    zoh_g = DelayedStatePredictor(a, g, Ellipsoid(center=np.zeros(3), shape=qa))
    zoh_w = DelayedStatePredictor(a, None, zoh_acceleration_disturbance(qa, DT_S))
    dirs = _unit_rows(np.random.default_rng(7), 256, 6)
    # One direction that the ZOH set cannot see at delay 1: l = (e, -dt/2 e) is orthogonal to G.
    dirs = np.vstack([dirs, np.hstack([np.eye(3), -DT_S / 2 * np.eye(3)])])
    own = continuous_runs["horizon"] > 0
    steps = continuous_runs["horizon"][own]
    ldirs = continuous_runs["dirs"][own]
    for pred in (zoh_g, zoh_w):
        worst = [
            float((xs[:, n] @ dirs.T - np.asarray(pred.support(x0, n, dirs))[None, :]).max())
            for n in range(1, MAX_DELAY + 1)
        ]
        assert worst[0] > 1e-4, worst  # delay 1: mid-step bang-bang is outside
        sets = pred.predict(x0, MAX_DELAY)
        assert not np.all(sets[0].contains(xs[:, 1]))
        # At every delay, support-optimal trajectories leave the ZOH set in their own direction
        # (by Jensen, piecewise-constant acceleration under-estimates int sqrt(m^T Qa m) ds).
        reached = np.einsum("ti,ti->t", xs[own, steps], ldirs)
        excess = reached - pred.support_many(x0, steps, ldirs)
        for n in range(1, MAX_DELAY + 1):
            assert excess[steps == n].max() > 1e-6, (n, excess[steps == n].max())


# --------------------------------------------------------------------------- acceptance 4


@pytest.mark.slow
def test_output_predictor_contains_truth_in_every_run() -> None:
    """10 000 runs, each with its own disturbance and noise: x_k in S_k|k and in S_{m+n|m}."""
    rng = np.random.default_rng(4242)
    runs, meas_steps, ahead = N_TRAJ, 2, 3  # short runs: the filter runs 20 000 cuts
    a, _ = double_integrator3(DT_S)
    qa = _accel_shape(rng)
    w = sound_acceleration_disturbance(qa, DT_S)
    h = np.hstack([np.eye(3), np.zeros((3, 3))])
    v = Ellipsoid(center=np.zeros(3), shape=0.05**2 * np.eye(3))
    x0_set = Ellipsoid(
        center=np.array([0.0, 0, -10, 1, 0, 0]), shape=np.diag([1, 1, 1, 0.5, 0.5, 0.5])
    )
    pred = DelayedOutputPredictor(a, None, w, h, v, x0_set)
    total = meas_steps + ahead
    x = np.empty((runs, total + 1, 6))
    x[:, 0] = _boundary_points(x0_set, rng, runs) * 0.999 + 0.001 * np.asarray(x0_set.center)
    wk = _boundary_points(w, rng, runs * total).reshape(runs, total, 6)
    for k in range(total):
        x[:, k + 1] = x[:, k] @ a.T + wk[:, k]
    noise = _boundary_points(v, rng, runs * meas_steps).reshape(runs, meas_steps, 3)
    zs = np.einsum("ij,tkj->tki", h, x[:, 1 : meas_steps + 1]) + noise
    dirs = _unit_rows(rng, 16, 6)
    inside_filter = 0
    inside_pred = 0
    for t in range(runs):
        state = pred.initial_state()
        ok = True
        for k in range(meas_steps):
            state = pred.update(state, zs[t, k])
            ok &= bool(state.estimate.contains(x[t, k + 1]))
        inside_filter += ok
        steps = np.arange(1, ahead + 1).repeat(dirs.shape[0])
        ldirs = np.tile(dirs, (ahead, 1))
        rho = pred.support_many(state, steps, ldirs)
        reached = np.einsum("ji,ji->j", ldirs, x[t, meas_steps + steps])
        inside_pred += bool(np.all(reached <= rho + 1e-9))
    assert inside_filter == runs
    assert inside_pred == runs


def test_output_filter_incremental_equals_batch_and_gap() -> None:
    rng = np.random.default_rng(5)
    a, _ = double_integrator3(DT_S)
    w = sound_acceleration_disturbance(np.eye(3), DT_S)
    h = np.hstack([np.eye(3), np.zeros((3, 3))])
    v = Ellipsoid(center=np.full(3, 0.01), shape=0.02 * np.eye(3))
    x0_set = Ellipsoid(center=np.zeros(6), shape=np.eye(6))
    pred = DelayedOutputPredictor(a, None, w, h, v, x0_set)
    zs = rng.normal(scale=0.3, size=(6, 3)) * 0.1
    batch = pred.filter(zs)
    state = pred.initial_state()
    for z in zs:
        state = pred.update(state, z)
    assert state.step == 6
    np.testing.assert_allclose(np.asarray(state.estimate.shape), np.asarray(batch.shape))
    np.testing.assert_allclose(np.asarray(state.estimate.center), np.asarray(batch.center))
    with pytest.raises(FrozenInstanceError):
        state.step = 0  # type: ignore[misc]
    # A step without a measurement is the time update only: larger than with one.
    skipped = pred.update(state, None)
    measured = pred.update(state, zs[-1])
    assert skipped.step == measured.step == 7
    assert np.trace(np.asarray(skipped.estimate.shape)) > np.trace(
        np.asarray(measured.estimate.shape)
    )
    # predict/support accept the state, the ellipsoid or the history
    dirs = _unit_rows(rng, 8, 6)
    for source in (state, state.estimate, zs):
        np.testing.assert_allclose(pred.support(source, 4, dirs), pred.support(state, 4, dirs))
        assert len(pred.predict(source, 4)) == 4
    exact = _explicit_support(a, w, state.estimate, 4, dirs)
    np.testing.assert_allclose(pred.support(state, 4, dirs), exact, rtol=1e-10, atol=1e-12)


# --------------------------------------------------------------------------- exactness


System = tuple[str, np.ndarray, np.ndarray | None, Ellipsoid]
"""A predictor's case: its name, A, G (None: the identity) and the disturbance set W."""


def _cases() -> list[System]:
    a6, g6 = double_integrator3(DT_S)
    a12, b12 = quadrotor12(DT_S)
    g12 = np.zeros((12, 3))
    g12[3:6] = np.eye(3) * DT_S  # velocity disturbance only: rank 3 in 12-D
    qa = np.diag([4.0, 2.0, 1.0])
    return [
        ("di-sound", a6, None, sound_acceleration_disturbance(qa, DT_S)),
        ("di-zoh-G", a6, g6, Ellipsoid(center=np.zeros(3), shape=qa)),
        (
            "di-offset",
            a6,
            None,
            Ellipsoid(center=np.array([0, 0, 0.01, 0, 0, 0.05]), shape=0.01 * np.eye(6)),
        ),
        ("quad12-rank3", a12, g12, Ellipsoid(center=np.zeros(3), shape=qa)),
        (
            "quad12-B",
            a12,
            b12,
            Ellipsoid(center=np.array([0.1, 0, 0, 0]), shape=np.diag([1.0, 1e-4, 1e-4, 1e-5])),
        ),
    ]


@pytest.fixture(params=_cases(), ids=lambda case: case[0])
def system(request: pytest.FixtureRequest) -> System:
    """Each case of :func:`_cases`."""
    case: System = request.param
    return case


def test_support_is_exact_sum_of_supports(system: System) -> None:
    _, a, g, w = system
    rng = np.random.default_rng(11)
    dim = a.shape[0]
    gw = w.affine(np.eye(dim) if g is None else g)
    x = np.asarray(rng.normal(size=dim))
    x0_set = Ellipsoid(center=x, shape=0.1 * np.eye(dim))
    dirs = rng.normal(size=(40, dim))
    state = DelayedStatePredictor(a, g, w)
    init = InitialConditionPredictor(a, g, w)
    for n in (0, 1, 3, 12, 40):  # 40 > initial cache capacity: the cache grows
        np.testing.assert_allclose(
            state.support(x, n, dirs),
            _explicit_support(a, gw, _point(x), n, dirs),
            rtol=1e-10,
            atol=1e-12,
        )
        np.testing.assert_allclose(
            init.support(x0_set, n, dirs),
            _explicit_support(a, gw, x0_set, n, dirs),
            rtol=1e-10,
            atol=1e-12,
        )
    # one direction -> float
    value = state.support(x, 5, dirs[0])
    assert isinstance(value, float)
    assert value == pytest.approx(float(np.asarray(state.support(x, 5, dirs[:1]))[0]))


def test_support_many_matches_support(system: System) -> None:
    _, a, g, w = system
    rng = np.random.default_rng(12)
    dim = a.shape[0]
    x = np.asarray(rng.normal(size=dim))
    steps = rng.permutation(np.arange(0, 30))  # unsorted, includes 0
    dirs = rng.normal(size=(steps.shape[0], dim))
    pred = DelayedStatePredictor(a, g, w)
    many = pred.support_many(x, steps, dirs)
    loop = np.array([pred.support(x, int(n), d) for n, d in zip(steps, dirs, strict=True)])
    np.testing.assert_allclose(many, loop, rtol=1e-12, atol=1e-14)
    x0_set = Ellipsoid(center=x, shape=0.2 * np.eye(dim))
    init = InitialConditionPredictor(a, g, w)
    loop0 = np.array([init.support(x0_set, int(n), d) for n, d in zip(steps, dirs, strict=True)])
    np.testing.assert_allclose(
        init.support_many(x0_set, steps, dirs), loop0, rtol=1e-12, atol=1e-14
    )
    assert pred.support_many(x, np.zeros(0, dtype=int), np.zeros((0, dim))).shape == (0,)
    # the spread alone (x = 0) and the point term add up to the support of x
    spread = pred.support_many_at_zero(steps, dirs)
    np.testing.assert_array_equal(spread, pred.support_many(np.zeros(dim), steps, dirs))
    point = np.einsum("jn,jn->j", dirs, np.array([np.linalg.matrix_power(a, n) @ x for n in steps]))
    np.testing.assert_allclose(spread + point, many, rtol=1e-12, atol=1e-12)
    powers = pred.powers(6)
    assert powers.shape == (7, dim, dim) and not powers.flags.writeable
    for n in range(7):
        np.testing.assert_allclose(powers[n], np.linalg.matrix_power(a, n), rtol=1e-12, atol=1e-12)


def test_min_trace_ellipsoids_contain_exact_sets(system: System) -> None:
    name, a, g, w = system
    rng = np.random.default_rng(13)
    dim = a.shape[0]
    x = np.asarray(rng.normal(size=dim))
    dirs = rng.normal(size=(300, dim))
    pred = DelayedStatePredictor(a, g, w)
    sets = pred.predict(x, 15)
    assert len(sets) == 15
    for n, ell in enumerate(sets, start=1):
        outer = np.asarray(ell.support(dirs))
        exact = pred.support(x, n, dirs)
        assert np.all(outer >= exact - 1e-9 * (1 + np.abs(exact))), (name, n)
    # step 1 is exact: A x + G W
    np.testing.assert_allclose(
        np.asarray(sets[0].support(dirs)), pred.support(x, 1, dirs), rtol=1e-10, atol=1e-12
    )


def test_degenerate_disturbance_contains_discrete_trajectories() -> None:
    """12-state model, W of rank 3: sampled discrete trajectories stay inside."""
    rng = np.random.default_rng(14)
    a, _ = quadrotor12(DT_S)
    g = np.zeros((12, 3))
    g[3:6] = np.eye(3) * DT_S
    w = Ellipsoid(center=np.zeros(3), shape=np.diag([4.0, 2.0, 1.0]))
    pred = DelayedStatePredictor(a, g, w)
    x0 = rng.normal(size=12) * 0.1
    runs, steps = 2000, 8
    x = np.tile(x0, (runs, 1))
    dirs = rng.normal(size=(64, 12))
    sets = pred.predict(x0, steps)
    for n in range(1, steps + 1):
        x = x @ a.T + _boundary_points(w, rng, runs) @ g.T
        assert np.all(x @ dirs.T <= np.asarray(pred.support(x0, n, dirs))[None, :] + 1e-9)
        assert np.all(sets[n - 1].contains(x))


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    dim=st.integers(1, 7),
    p=st.integers(1, 4),
    n_max=st.integers(0, 45),
)
def test_support_many_equals_explicit_sum_for_random_models(
    seed: int, dim: int, p: int, n_max: int
) -> None:
    """Any (A, G, W), W possibly degenerate and off-centre: support_many = the explicit sum."""
    rng = np.random.default_rng(seed)
    a = np.eye(dim) + 0.2 * rng.standard_normal((dim, dim)) / np.sqrt(dim)
    g = rng.standard_normal((dim, p))
    root = rng.standard_normal((p, rng.integers(1, p + 1)))
    w = Ellipsoid(center=0.1 * rng.standard_normal(p), shape=root @ root.T)
    gw = w.affine(g)
    x = rng.standard_normal(dim)
    steps = rng.integers(0, n_max + 1, size=6)
    dirs = rng.standard_normal((6, dim))
    pred = DelayedStatePredictor(a, g, w)
    got = pred.support_many(x, steps, dirs)
    want = np.array(
        [
            float(_explicit_support(a, gw, _point(x), int(n), d[None, :])[0])
            for n, d in zip(steps, dirs, strict=True)
        ]
    )
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9 * (1 + np.abs(want).max()))


# --------------------------------------------------------------------------- Fig. 2.2 / 2.3


def test_delayed_state_size_constant_initial_condition_grows() -> None:
    """Thesis Figs. 2.2-2.3: with a measurement refreshed each step the set keeps its size."""
    rng = np.random.default_rng(15)
    tau, horizon = 4, 12
    a, _ = double_integrator3(DT_S)
    w = sound_acceleration_disturbance(np.eye(3), DT_S)
    truth = np.zeros((horizon + 1, 6))
    for k in range(horizon):
        truth[k + 1] = a @ truth[k] + _boundary_points(w, rng, 1)[0]
    delayed = DelayedStatePredictor(a, None, w)
    shapes = [
        np.asarray(delayed.predict(truth[k - tau], tau)[-1].shape) for k in range(tau, horizon + 1)
    ]
    for s in shapes[1:]:
        np.testing.assert_allclose(s, shapes[0], rtol=1e-12)
    x0_set = Ellipsoid(center=np.zeros(6), shape=1e-4 * np.eye(6))
    grown = InitialConditionPredictor(a, None, w).predict(x0_set, horizon)
    traces = np.array([np.trace(np.asarray(e.shape)) for e in grown])
    assert np.all(np.diff(traces) > 0)
    assert traces[-1] > 5 * np.trace(shapes[0])


# --------------------------------------------------------------------------- invalid inputs


def _di() -> tuple[np.ndarray, Ellipsoid]:
    a, _ = double_integrator3(DT_S)
    return a, sound_acceleration_disturbance(np.eye(3), DT_S)


def _ball(n: int) -> Ellipsoid:
    """The unit ball of R^n about the origin."""
    return Ellipsoid(center=np.zeros(n), shape=np.eye(n))


def _state_predictor() -> DelayedStatePredictor:
    """A valid delayed-state predictor (the double integrator) to call with bad arguments."""
    return DelayedStatePredictor(_di()[0], None, _di()[1])


def _output_predictor(h: np.ndarray, v: Ellipsoid) -> DelayedOutputPredictor:
    """The double integrator's delayed-output predictor measuring ``h x`` with noise in ``v``,
    from the unit ball of states."""
    return DelayedOutputPredictor(_di()[0], None, _di()[1], h, v, _ball(6))


@pytest.mark.parametrize(
    ("build", "message"),
    [
        (lambda: DelayedStatePredictor(np.ones((6, 5)), None, _di()[1]), "square"),
        (lambda: DelayedStatePredictor(_di()[0], np.ones((5, 3)), _di()[1]), "rows"),
        (lambda: DelayedStatePredictor(_di()[0], np.ones((6, 3)), _di()[1]), "dimension"),
        (lambda: DelayedStatePredictor(_di()[0], None, np.eye(6)), "Ellipsoid"),  # type: ignore[arg-type]
        (lambda: DelayedStatePredictor(np.full((6, 6), np.nan), None, _di()[1]), "NaN"),
        (lambda: _state_predictor().support(np.zeros(5), 1, np.ones(6)), "x must"),
        (lambda: _state_predictor().support(np.zeros(6), -1, np.ones(6)), "steps"),
        (
            lambda: _state_predictor().support(
                np.zeros(6),
                1.5,  # type: ignore[arg-type]
                np.ones(6),
            ),
            "integer",
        ),
        (lambda: _state_predictor().support(np.zeros(6), True, np.ones(6)), "integer"),
        (lambda: _state_predictor().support(np.zeros(6), 1, np.ones(5)), "directions"),
        (lambda: _state_predictor().predict(np.zeros(6), -2), "steps"),
        (
            lambda: _state_predictor().support_many(np.zeros(6), [1, 2], np.ones((3, 6))),
            "one direction per step",
        ),
        (lambda: _state_predictor().support_many(np.zeros(6), [1, -2], np.ones((2, 6))), "steps"),
        (
            lambda: _state_predictor().support_many(np.zeros(6), [1.0, 2.5], np.ones((2, 6))),
            "integers",
        ),
        (
            lambda: InitialConditionPredictor(_di()[0], None, _di()[1]).predict(np.zeros(6), 3),  # type: ignore[arg-type]
            "Ellipsoid",
        ),
        (
            lambda: InitialConditionPredictor(_di()[0], None, _di()[1]).predict(_ball(3), 3),
            "dimension 6",
        ),
        (lambda: _output_predictor(np.eye(3), _ball(3)), "H must"),
        (lambda: _output_predictor(np.eye(3, 6), _ball(2)), "V must"),
        (lambda: _output_predictor(np.eye(3, 6), _ball(3)).filter(np.zeros((2, 2))), "zs must"),
        (lambda: OutputFilterState(estimate=np.eye(2), step=0), "Ellipsoid"),  # type: ignore[arg-type]
        (lambda: OutputFilterState(estimate=_ball(2), step=-1), "steps"),
    ],
)
def test_invalid_inputs_raise_value_error(build: object, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        build()  # type: ignore[operator]


def test_inconsistent_measurement_is_reported() -> None:
    """A measurement far outside the predicted set is an error, not a silent estimate."""
    a, w = _di()
    h = np.eye(3, 6)
    v = Ellipsoid(center=np.zeros(3), shape=1e-4 * np.eye(3))
    pred = DelayedOutputPredictor(
        a, None, w, h, v, Ellipsoid(center=np.zeros(6), shape=1e-2 * np.eye(6))
    )
    with pytest.raises(ValueError):
        pred.update(pred.initial_state(), np.array([100.0, 0.0, 0.0]))


def test_predict_blocks_equal_the_predicted_ellipsoids() -> None:
    """The array fast path returns exactly predict()'s sets at the requested steps."""
    from gcs.core.models import double_integrator3

    a, _ = double_integrator3(0.1)
    w = sound_acceleration_disturbance(np.diag([4.0, 4.0, 1.0]), 0.1)
    pred = DelayedStatePredictor(a, None, w)
    rng = np.random.default_rng(7)
    for steps in (np.array([1]), np.array([3, 4, 5, 12]), np.array([30, 2, 17])):
        x = rng.normal(size=6)
        centers, shapes = pred.predict_blocks(x, steps)
        full = pred.predict(x, int(steps.max()))
        for j, n in enumerate(steps):
            np.testing.assert_allclose(centers[j], full[n - 1].center, rtol=0, atol=1e-12)
            np.testing.assert_allclose(shapes[j], full[n - 1].shape, rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="steps >= 1"):
        pred.predict_blocks(np.zeros(6), np.array([0, 1]))
