"""Campaign missions per solver, in one process: what the QP solver buys the campaign.

The same campaign missions (:mod:`gcs.experiments.campaign`, seed 0: the 6-DOF plant and
its autopilot at 200 Hz, the intruder's truth, delays, loss) are flown by one process
with ``solver="clarabel"`` and ``solver="daqp"`` in alternating passes, so a slow spell of
this shared machine lands on both; each row is one solver's wall time per mission
(median over its passes), the part of it spent in the MPC steps (timed around
``LinearMPC._solve``) and the rest, and what that is in missions per minute per worker,
with the
ratio to Clarabel's, and the missions' outcomes (collisions, containment, steps without a
plan), which the solver must not change. ``delaygcs campaign --solver ...`` measures the
same on Dask, one solver per command.

Run: ``python -m bench.bench_campaign`` or ``delaygcs bench campaign``.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import replace
from typing import Any

import numpy as np

from bench.cli import table_main
from gcs.core.mpc import SOLVERS, LinearMPC
from gcs.experiments.campaign import CAMPAIGN_MISSION, CampaignConfig, run_batch

MISSIONS = 40
"""Missions per pass."""

PASSES = 3
"""Passes per solver, alternating."""


@contextmanager
def _timed_mpc() -> Iterator[list[float]]:
    """Inside: the wall time of every MPC step (``LinearMPC._solve``, the one entry both
    controllers solve through) is appended to the list yielded; the method is restored
    after."""
    spent: list[float] = []
    solve: Callable[..., Any] = LinearMPC._solve

    def timed(self: LinearMPC, *args: Any, **kwargs: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return solve(self, *args, **kwargs)
        finally:
            spent.append(time.perf_counter() - t0)

    LinearMPC._solve = timed  # type: ignore[method-assign]
    try:
        yield spent
    finally:
        LinearMPC._solve = solve  # type: ignore[method-assign]


def rows_campaign(missions: int = MISSIONS, passes: int = PASSES) -> list[dict[str, Any]]:
    """One row per solver: ``ms_per_mission`` (median of the passes), its
    ``missions_per_min_per_worker``, ``vs_clarabel`` (Clarabel's time over this one's: > 1
    is faster), and the outcomes of the last pass."""
    times: dict[str, list[float]] = {s: [] for s in SOLVERS}
    mpc: dict[str, list[float]] = {s: [] for s in SOLVERS}
    outcome: dict[str, tuple[int, int, int, int]] = {}
    for _ in range(passes):
        for solver in SOLVERS:
            cfg = CampaignConfig(
                missions=missions,
                mission=replace(CAMPAIGN_MISSION, solver=solver),
                keep_trajectories=False,
            )
            with _timed_mpc() as spent:
                t0 = time.perf_counter()
                out = run_batch(list(range(missions)), cfg)
                times[solver].append((time.perf_counter() - t0) / missions)
            mpc[solver].append(sum(spent) / missions)
            outcome[solver] = (
                sum(o.collision for o in out),
                sum(o.contained for o in out),
                sum(o.checked for o in out),
                sum(o.stops for o in out),
            )
    base = float(np.median(times["clarabel"]))
    rows = []
    for solver in SOLVERS:
        per = float(np.median(times[solver]))
        collisions, contained, checked, stops = outcome[solver]
        rows.append(
            {
                "solver": solver,
                "missions": missions,
                "passes": passes,
                "ms_per_mission": 1e3 * per,
                "mpc_ms_per_mission": 1e3 * float(np.median(mpc[solver])),
                "rest_ms_per_mission": 1e3 * (per - float(np.median(mpc[solver]))),
                "missions_per_min_per_worker": 60.0 / per,
                "vs_clarabel": base / per,
                "collisions": collisions,
                "containment": contained / checked,
                "steps_without_plan": stops,
            }
        )
    return rows


main = table_main(rows_campaign, f"campaign missions per solver ({MISSIONS} missions, seed 0)")
"""Print the table."""


if __name__ == "__main__":
    raise SystemExit(main())
