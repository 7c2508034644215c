"""The DAQP path (issue 19): ``MPCConfig.solver = "daqp"`` solves problem 3.10 to the same
first input as a tight Clarabel solve, for both models and every horizon 1-30, on the
benchmark's closed-loop sequence and on random instances; whatever DAQP does not solve to
optimality is solved again by the persistent Clarabel solver, counted and logged with the
reason, with Clarabel's infeasibility handling and fallback exactly as without DAQP."""

from __future__ import annotations

import logging
from dataclasses import replace

import numpy as np
import pytest

from bench.bench_mpc import TIGHT, record_sequence
from gcs.core.mission import MissionConfig
from gcs.core.mpc import AvoidanceMPC, MPCConfig, MPCStatus, TrackingMPC
from gcs.core.safety import HalfSpaces
from tests.helpers.mpc_instances import random_instance

MODELS = ("quadrotor12", "double_integrator3")
HORIZONS = tuple(range(1, 31))
AGREE = 1e-5
"""Largest |u0_daqp - u0_tight| accepted, model units (issue 19)."""


def _tight(cfg: MPCConfig, form: int = 1000) -> AvoidanceMPC:
    """The reference: Clarabel with the benchmark's tight settings (bench/bench_mpc.py; its
    fully condensed form, or the sparse one with ``form=1``)."""
    tight = TIGHT | {"condense_block_steps": form}
    return AvoidanceMPC(replace(cfg, solver="clarabel", max_iter=300, time_limit_s=None, **tight))


def _agree(daqp: AvoidanceMPC, tight: AvoidanceMPC, cases: list) -> int:
    """Solve every case with both; assert the verdicts and first inputs agree, and that
    DAQP handed Clarabel exactly the cases without a plan. Returns how many both solved."""
    solved = unsolved = 0
    sparse: AvoidanceMPC | None = None
    for x0, ref, hs in cases:
        want = tight.solve(x0, ref, hs)
        got = daqp.solve(x0, ref, hs)
        if want.status is MPCStatus.ALMOST_SOLVED:  # not tight here: the sparse form's
            sparse = sparse or _tight(tight.config, form=1)
            want = sparse.solve(x0, ref, hs)
        if want.status.ok:
            assert got.status is MPCStatus.SOLVED, got.reason
            assert (got.solver, got.reason) == ("daqp", "daqp: optimal")  # DAQP's own plan
            assert np.abs(got.u0 - want.u0).max() <= AGREE, (got.u0, want.u0)
            solved += 1
        else:  # no plan: DAQP says so, Clarabel's verdict and the same fresh fallback fly
            assert not got.status.ok and got.solver == "clarabel", got.reason
            assert got.solver_fallback is not None
            np.testing.assert_array_equal(got.u0, want.u0)
            unsolved += 1
    assert daqp.solver_fallbacks == unsolved
    return solved


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("n_h", HORIZONS)
def test_daqp_gives_the_tight_first_input_on_random_instances(model: str, n_h: int) -> None:
    rng = np.random.default_rng([19, n_h, len(model)])
    cfg = MPCConfig(model=model, horizon_steps=n_h, time_limit_s=None)  # type: ignore[arg-type]
    daqp = AvoidanceMPC(replace(cfg, solver="daqp"))
    # two in three with a plane across the way there
    cases = [random_instance(rng, daqp, n_hs=int(rng.random() < 2 / 3)) for _ in range(6)]
    solved = _agree(daqp, _tight(cfg), cases)
    if n_h >= 5:  # long enough to plan around a plane 2 m ahead from 2 m/s
        assert solved >= 4


@pytest.mark.slow
@pytest.mark.parametrize("model", MODELS)
def test_daqp_gives_the_tight_first_input_on_the_bench_sequence(model: str) -> None:
    """bench/bench_mpc.py's closed loop (the intruder sweeping across the route, its
    half-space active through every encounter), 60 steps at every horizon 1-30."""
    solved = {}
    for n_h in HORIZONS:
        cfg = MPCConfig(model=model, horizon_steps=n_h, time_limit_s=None)  # type: ignore[arg-type]
        seq = record_sequence(cfg, 60)
        daqp = AvoidanceMPC(replace(cfg, solver="daqp"))
        solved[n_h] = _agree(daqp, _tight(cfg), [(x0, ref, [hs]) for x0, ref, hs in seq])
    # short horizons often have no plan that meets the boxes; the comparison is never empty
    assert min(solved.values()) >= 1 and sum(solved.values()) >= 0.8 * 60 * len(HORIZONS)


@pytest.mark.parametrize("warm", ["previous", "shifted"])
def test_both_warm_starts_reach_the_same_minimiser(warm: str) -> None:
    cfg = MPCConfig(horizon_steps=20, time_limit_s=None)
    seq = record_sequence(cfg, 120)
    daqp = AvoidanceMPC(replace(cfg, solver="daqp", daqp_warm_start=warm))  # type: ignore[arg-type]
    assert _agree(daqp, _tight(cfg), [(x0, ref, [hs]) for x0, ref, hs in seq]) == 120


def test_the_terminal_set_holds_on_the_daqp_path() -> None:
    """``terminal="stop"``: equality rows of DAQP's (fixed in its working set)."""
    rng = np.random.default_rng(7)
    cfg = MPCConfig(horizon_steps=20, terminal="stop", time_limit_s=None)
    daqp = AvoidanceMPC(replace(cfg, solver="daqp"))
    cases = [random_instance(rng, daqp, n_hs=1) for _ in range(8)]
    assert _agree(daqp, _tight(cfg), cases) >= 6
    for x0, ref, hs in cases:
        res = daqp.solve(x0, ref, hs)
        if res.status.ok:
            assert np.abs(res.plan_states[-1][cfg.stop_states]).max() <= 1e-6


def test_what_daqp_does_not_solve_clarabel_solves_counted_and_logged(
    caplog: pytest.LogCaptureFixture,
) -> None:
    """An iteration limit of 1 leaves most steps to Clarabel: each is counted with DAQP's
    reason and logged, and its answer is the persistent Clarabel solver's, bit for bit."""
    cfg = MPCConfig(horizon_steps=20, time_limit_s=None)
    seq = record_sequence(cfg, 40)
    starved = AvoidanceMPC(replace(cfg, solver="daqp", daqp_iter_limit=1))
    clarabel = AvoidanceMPC(cfg)
    with caplog.at_level(logging.INFO, logger="gcs.core.mpc.controller"):
        results = [starved.solve(x0, ref, [hs]) for x0, ref, hs in seq]
    left = [r for r in results if r.solver_fallback is not None]
    assert len(left) >= 20 and starved.solver_fallbacks == len(left)
    assert starved.solver_fallback_reasons == {"iteration limit": len(left)}
    assert sum("DAQP did not solve" in m and "iteration limit" in m for m in caplog.messages) == (
        len(left)
    )
    for (x0, ref, hs), res in zip(seq, results, strict=True):
        want = clarabel.solve(x0, ref, [hs])
        if res.solver_fallback is None:
            continue
        assert res.status is want.status
        assert res.reason == f"daqp: iteration limit; {want.reason}"
        np.testing.assert_array_equal(res.plan_inputs, want.plan_inputs)
    assert starved.solver_constructions == 1  # the same Clarabel solver throughout


@pytest.mark.parametrize("model", MODELS)
def test_an_infeasible_step_is_clarabels_verdict_and_the_same_fallback(model: str) -> None:
    """A plane 0.3 m ahead of a drone flying at it at 3 m/s: no plan exists. DAQP says
    infeasible, Clarabel is asked, and what flies is exactly what flies without DAQP."""
    cfg = MPCConfig(model=model, horizon_steps=10, time_limit_s=None)  # type: ignore[arg-type]
    daqp, clarabel = AvoidanceMPC(replace(cfg, solver="daqp")), AvoidanceMPC(cfg)
    x0 = np.zeros(daqp.nx)
    x0[3] = 3.0
    wall = HalfSpaces(normals=np.tile([-1.0, 0.0, 0.0], (10, 1)), offsets=np.full(10, -0.3))
    ref = daqp.state_reference(np.array([30.0, 0.0, 0.0]))
    got, want = daqp.solve(x0, ref, [wall]), clarabel.solve(x0, ref, [wall])
    assert want.status is MPCStatus.INFEASIBLE and got.status is MPCStatus.INFEASIBLE
    assert got.solver_fallback == "infeasible" and daqp.solver_fallbacks == 1
    assert got.fallback and got.reason.startswith("daqp: infeasible; clarabel: ")
    np.testing.assert_array_equal(got.plan_inputs, want.plan_inputs)
    # the brake/escape choice against the sets is the same too, and keeps the count
    centers = np.tile([1.5, 0.0, 0.0], (1, 10, 1))
    shapes = np.tile(np.eye(3), (1, 10, 1, 1))
    esc_got = daqp.escape_fallback(got, centers, shapes, 0.5)
    esc_want = clarabel.escape_fallback(want, centers, shapes, 0.5)
    np.testing.assert_array_equal(esc_got.plan_inputs, esc_want.plan_inputs)
    assert esc_got.solver_fallback == "infeasible"
    # and DAQP starts cold again on the next step, and solves it
    free = daqp.solve(np.zeros(daqp.nx), ref, [])
    assert free.status is MPCStatus.SOLVED and free.solver_fallback is None


def test_tracking_stop_on_the_daqp_path_is_the_stop_without_it() -> None:
    cfg = MPCConfig(horizon_steps=9, time_limit_s=None)
    daqp, clarabel = TrackingMPC(replace(cfg, solver="daqp")), TrackingMPC(cfg)
    x0 = np.zeros(12)
    x0[3] = 3.0
    ref = np.tile([20.0, 0.0, 0.0], (10, 1))
    wall = HalfSpaces(normals=np.tile([-1.0, 0.0, 0.0], (9, 1)), offsets=np.full(9, -0.3))
    got, want = daqp.solve(x0, ref, [wall]), clarabel.solve(x0, ref, [wall])
    assert got.status is MPCStatus.STOP and want.status is MPCStatus.STOP
    assert got.solver_fallback == "infeasible"
    np.testing.assert_array_equal(got.plan_inputs, want.plan_inputs)


def test_the_time_limit_is_one_budget_for_both_solvers() -> None:
    """A step's ``time_limit_s`` covers DAQP and Clarabel together: what DAQP leaves of it is
    Clarabel's, so a step DAQP ran out of time on ends ``TIME_LIMIT`` with the fallback, as
    a late Clarabel solve does, instead of taking a second full limit (1 us here: the cold
    first steps take longer, warm ones may not)."""
    cfg = MPCConfig(horizon_steps=20, solver="daqp", time_limit_s=1e-6)
    seq = record_sequence(MPCConfig(horizon_steps=20), 30)
    ctrl = AvoidanceMPC(cfg)
    results = [ctrl.solve(x0, ref, [hs]) for x0, ref, hs in seq]
    late = [r for r in results if r.solver_fallback == "time limit"]
    assert late and all(r.status is MPCStatus.TIME_LIMIT and r.fallback for r in late)
    assert all(r.solver == "daqp" for r in results if r.status.ok)  # never a second budget


def test_clarabel_is_the_default_everywhere() -> None:
    assert MPCConfig().solver == "clarabel"
    assert MissionConfig().mpc_config().solver == "clarabel"
    assert AvoidanceMPC().dense is None
    with pytest.raises(ValueError, match="solver"):
        MPCConfig(solver="osqp")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="daqp_primal_tol"):
        MPCConfig(daqp_primal_tol=0.0)
    with pytest.raises(ValueError, match="daqp_warm_start"):
        MPCConfig(daqp_warm_start="cold")  # type: ignore[arg-type]
