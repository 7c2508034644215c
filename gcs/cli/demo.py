"""``delaygcs demo``: the main job on embedded defaults.

1. Offline: the reachable-set figure of thesis Figs. 2.2/2.3 and the thesis
   experiments (avoidance for delays 1-4, tracking), report and table.
2. Live (:mod:`gcs.cli.demo_live`): two simulated vehicles with the thesis' delays
   injected, the GCS service with its API and viewer, and the Table 3.1
   avoidance mission started over HTTP; ``--once`` exits after the mission.
"""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Fill the ``demo`` subcommand's parser."""
    parser.add_argument("--out", type=Path, default=Path("out/demo"), help="output folder")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--offline-only", action="store_true", help="skip the live mission")
    from gcs.cli import demo_live

    demo_live.add_arguments(parser)


def run(args: argparse.Namespace) -> int:
    """Run the demo; exit code 0 on success."""
    from gcs import console
    from gcs.core.mission import MissionConfig
    from gcs.experiments import loop as scenarios_loop
    from gcs.experiments import report
    from gcs.experiments.scenarios import PredictionConfig, run_prediction
    from gcs.experiments.thesis_report import write_thesis

    out: Path = args.out
    console.emit("delaygcs demo: reachable sets under delay (thesis Figs. 2.2/2.3)")
    pred = run_prediction(PredictionConfig(seed=args.seed))
    paths = report.write_prediction(pred, out / "prediction")
    last = pred.table()[-1]
    console.emit(
        f"  after {last['step']} steps: initial-condition set {last['ic_area_m2']:.3g} m^2, "
        f"delayed-state set (tau = {pred.config.delay_steps}) {last['ds_area_m2']:.3g} m^2"
    )
    console.emit(f"  figure written to {paths['png']}")
    console.emit("")
    console.emit("delaygcs demo: thesis experiments offline (Algorithm 5, Table 3.1 geometry)")
    console.emit(f"  {MissionConfig().estimator_line}")
    avoid, track = scenarios_loop.run_thesis(seed=args.seed)
    md = write_thesis(avoid, track, out / "thesis")
    console.emit_table([scenarios_loop.summary_row(r) for r in avoid + track])
    console.emit(f"  report written to {md}, with its figures:")
    for png in sorted(md.parent.glob("*.png")):
        console.emit(f"    {png}")
    unsafe = [r for r in avoid + track if r.metrics["collision"]]
    if unsafe:
        return 1
    if args.offline_only:
        return 0
    console.emit("")
    console.emit("delaygcs demo: live mission over MAVLink/UDP and the HTTP API")
    from gcs.cli import demo_live

    return demo_live.run(args)
