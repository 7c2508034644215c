"""``delaygcs campaign``: the Monte Carlo safety campaign (:mod:`gcs.experiments.campaign`) on Dask.

``delaygcs campaign --missions N [--workers W | --scheduler tcp://HOST:8786]
[--out DIR] [--seed S] [--steps K] [--physics-hz HZ] [--horizon-steps N]
[--estimator delayed_state|delayed_output [--position-noise-m R]] [--terminal none|stop]
[--intruder-model double_integrator|quadrotor12] [--solver clarabel|daqp] [--json]`` draws N random
encounter missions (the controlled drone flown by the simulator's autopilot on
its 6-DOF plant, in-process), runs them on a Dask ``LocalCluster`` of W worker processes (or on
the workers of a running scheduler), prints a text progress bar and the
summary, and writes ``campaign.md``, ``campaign.json`` and the plots into DIR.
Exit status 1 when any mission collided or a predicted set missed the truth.
Dask is an optional dependency (``pip install 'delaygcs[campaign]'``).
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

from gcs.cli.common import (
    Option,
    add_mission_arguments,
    add_options,
    mission_fields,
)

_BAR_WIDTH = 30

_RUN_OPTIONS: tuple[Option, ...] = (
    ("--out", Path, Path("out/campaign"), "report directory"),
    ("--seed", int, 0, "campaign seed (0)"),
    ("--steps", int, 80, "steps per mission (80 = 8 s)"),
    ("--batch-size", int, 5, "missions per Dask task (5)"),
    (
        "--physics-hz",
        float,
        None,
        "rate of the 6-DOF plant, Hz (default 200; the live simulator runs 400)",
    ),
    (
        "--horizon-steps",
        int,
        None,
        "MPC horizon, steps (default 15 = 1.5 s, the time to stop from the speed cap)",
    ),
)
"""Where the report goes and what each mission is: (flag, type, default, help); without
``--physics-hz`` or ``--horizon-steps`` the campaign's own defaults hold."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the campaign options to the ``campaign`` subcommand's parser."""
    parser.add_argument("--missions", type=int, default=200, help="missions to run (200)")
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=2, help="LocalCluster worker processes (2)")
    where.add_argument(
        "--scheduler", default=None, help="a running Dask scheduler, tcp://HOST:PORT"
    )
    add_options(parser, _RUN_OPTIONS)
    add_mission_arguments(parser)
    parser.add_argument("--json", action="store_true", help="print the summary as one JSON line")


def progress_line(done: int, total: int, elapsed_s: float) -> str:
    """A text progress bar: ``[#####.....]  50/100 missions  12.3 s  244 missions/min``."""
    filled = round(_BAR_WIDTH * done / total) if total else _BAR_WIDTH
    rate = 60.0 * done / elapsed_s if elapsed_s > 0 else 0.0
    width = len(str(total))
    return (
        f"[{'#' * filled}{'.' * (_BAR_WIDTH - filled)}] {done:>{width}}/{total} missions"
        f"  {elapsed_s:6.1f} s  {rate:5.0f} missions/min"
    )


def run(args: argparse.Namespace) -> int:
    """Run the campaign, print the summary, write the report; 0 when it is safe."""
    from gcs import console
    from gcs.experiments.campaign import CampaignConfig, run_campaign, write_report

    try:
        config = CampaignConfig(missions=args.missions, seed=args.seed, steps=args.steps)
        if args.physics_hz is not None:
            config = replace(config, physics_rate_hz=args.physics_hz)
        mission = replace(
            config.mission,
            **mission_fields(args),
        )
        if args.horizon_steps is not None:
            mission = replace(mission, horizon_steps=args.horizon_steps)
        config = replace(config, mission=mission)
    except ValueError as exc:
        console.emit(f"campaign: error: {exc}", stream=sys.stderr)
        return 2
    last_tenth = [-1]

    def progress(done: int, total: int, elapsed_s: float) -> None:
        tenth = 10 * done // total
        if tenth != last_tenth[0] or done == total:  # about ten lines per campaign
            last_tenth[0] = tenth
            if not args.json:
                console.emit(progress_line(done, total, elapsed_s))

    outcomes, summary = run_campaign(
        config,
        workers=args.workers,
        scheduler=args.scheduler,
        batch_size=args.batch_size,
        progress=progress,
    )
    paths = write_report(outcomes, summary, args.out)
    safe = summary["collisions"] == 0 and summary["containment_rate"] == 1.0
    if args.json:
        console.emit_json({"summary": summary, "report": {k: str(v) for k, v in paths.items()}})
    else:
        row: dict[str, Any] = {
            k: summary[k]
            for k in (
                "missions",
                "workers",
                "collisions",
                "containment_rate",
                "infeasible_stops",
                "encounters",
                "estimator",
                "missions_per_minute",
            )
        }
        row["min_sep_m"] = summary["min_separation_m"]["min"]
        row["solve_p99_ms"] = summary["solve_ms"]["p99"]
        console.emit_table([row], title="Monte Carlo safety campaign")
        console.emit(f"report written to {paths['markdown']}")
    return 0 if safe else 1


def main(argv: list[str] | None = None) -> int:
    """``python -m gcs.cli.campaign ...``: the same as ``delaygcs campaign ...``."""
    parser = argparse.ArgumentParser(prog="delaygcs campaign", description=__doc__)
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())
