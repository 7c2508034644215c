"""``delaygcs scenario``: the thesis experiments offline.

Subcommands: prediction, avoidance (``--intruders K`` for several), tracking,
multi (avoidance with 3 intruders, plot, reachable-set figure and per-intruder
metrics), thesis.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

from gcs.cli.common import (
    add_estimator_arguments,
    add_mission_arguments,
    mission_fields,
    parse_value,
)


def _intruder_count(text: str) -> int:
    # the built-in geometry (vehicle_sim.scenarios.multi_intruder_specs) places up to 3
    n = parse_value(text, int, f"expected an integer, got {text!r}")
    if not 1 <= n <= 3:
        raise argparse.ArgumentTypeError(f"1..3 intruders, got {n}")
    return n


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Fill the ``scenario`` subcommand's parser."""
    sub = parser.add_subparsers(dest="scenario", metavar="SCENARIO")
    sub.required = True

    p = sub.add_parser("prediction", help="Figs. 2.2/2.3: initial condition vs delayed state")
    p.add_argument("--delay-steps", type=int, default=4, help="downlink delay tau, steps")
    p.add_argument("--steps", type=int, default=20, help="length of the run, steps")
    p.add_argument("--seed", type=int, default=0)
    add_estimator_arguments(p)
    p.add_argument("--out", type=Path, default=Path("out/prediction"), help="output folder")
    p.add_argument("--json", action="store_true", help="print the size table as JSON")

    for name, help_text in (
        ("avoidance", "§3.3.1 collision avoidance, Table 3.1 geometry"),
        ("tracking", "§3.3.2 tracking of the intruder"),
    ):
        q = sub.add_parser(name, help=help_text)
        q.add_argument("--uplink-steps", type=int, default=1, help="uplink delay tau_u, steps")
        q.add_argument("--downlink-steps", type=int, default=1, help="downlink delay tau_d, steps")
        q.add_argument("--seed", type=int, default=0)
        q.add_argument(
            "--model", choices=("quadrotor12", "double_integrator3"), default="quadrotor12"
        )
        add_mission_arguments(q)
        q.add_argument("--out", type=Path, default=None, help="write the plot into this folder")
        q.add_argument("--json", action="store_true", help="print the metrics as one JSON object")
        if name == "avoidance":
            q.add_argument(
                "--intruders",
                type=_intruder_count,
                default=1,
                help="number of intruders (1..3, the geometry of `scenario multi`)",
            )

    m = sub.add_parser(
        "multi",
        help="avoidance with several intruders: plot, reachable sets and per-intruder metrics",
    )
    m.add_argument("--intruders", type=_intruder_count, default=3, help="1..3 intruders")
    m.add_argument("--uplink-steps", type=int, default=1, help="uplink delay tau_u, steps")
    m.add_argument("--downlink-steps", type=int, default=1, help="downlink delay tau_d, steps")
    m.add_argument("--seed", type=int, default=0)
    m.add_argument("--model", choices=("quadrotor12", "double_integrator3"), default="quadrotor12")
    add_mission_arguments(m)
    m.add_argument("--out", type=Path, default=Path("out/multi"), help="output folder")
    m.add_argument("--json", action="store_true", help="print the metrics as one JSON object")

    t = sub.add_parser("thesis", help="all of the above for delays 1-4, one Markdown report")
    t.add_argument("--out", type=Path, default=Path("out/thesis"))
    t.add_argument("--seed", type=int, default=0)
    add_mission_arguments(t)
    t.add_argument("--json", action="store_true", help="print the summary rows as JSON")


def run(args: argparse.Namespace) -> int:
    """Run the chosen scenario; exit code 0 on success."""
    from gcs import console

    if args.scenario == "prediction" and args.estimator == "delayed_output":
        return _run_output_prediction(args)
    if args.scenario == "prediction":
        if args.position_noise_m is not None:
            console.emit("scenario: error: --position-noise-m needs --estimator delayed_output")
            return 2
        from gcs.experiments.report import write_prediction
        from gcs.experiments.scenarios import PredictionConfig, run_prediction

        result = run_prediction(
            PredictionConfig(delay_steps=args.delay_steps, steps=args.steps, seed=args.seed)
        )
        paths = write_prediction(result, args.out)
        if args.json:
            console.emit_json(
                {"rows": result.table(), "files": {k: str(v) for k, v in paths.items()}}
            )
        else:
            console.emit_table(result.table(), title="Predicted position sets per step")
            console.emit(f"figure written to {paths['png']}")
            console.emit(f"sizes written to {paths['csv']} and {paths['json']}")
        return 0
    return _run_loop(args)


def _run_output_prediction(args: argparse.Namespace) -> int:
    """``scenario prediction --estimator delayed_output``: Fig. 2.3 for output measurements."""
    from gcs import console
    from gcs.core.mission import DEFAULT_POSITION_NOISE_M
    from gcs.experiments.report import write_output_prediction
    from gcs.experiments.scenarios import (
        OutputPredictionConfig,
        PredictionConfig,
        run_output_prediction,
    )

    noise = args.position_noise_m if args.position_noise_m is not None else DEFAULT_POSITION_NOISE_M
    base = PredictionConfig(delay_steps=args.delay_steps, steps=args.steps, seed=args.seed)
    result = run_output_prediction(OutputPredictionConfig(prediction=base, position_noise_m=noise))
    paths = write_output_prediction(result, args.out)
    if args.json:
        console.emit_json({"rows": result.table(), "files": {k: str(v) for k, v in paths.items()}})
    else:
        console.emit_table(
            result.table(), title=f"Algorithm 2 position sets per step (noise {noise:g} m)"
        )
        console.emit(f"figure written to {paths['png']}, sizes to {paths['json']}")
    return 0


def _run_loop(args: argparse.Namespace) -> int:
    """``delaygcs scenario avoidance|tracking|multi|thesis``."""
    from gcs import console
    from gcs.experiments import report
    from gcs.experiments.loop import run_avoidance, run_thesis, run_tracking, summary_row
    from gcs.experiments.thesis_report import write_thesis

    try:
        chosen = mission_fields(args)
    except ValueError as exc:
        console.emit(f"scenario: error: {exc}")
        return 2
    if args.scenario == "multi" or (
        args.scenario == "avoidance" and getattr(args, "intruders", 1) > 1
    ):
        return _run_multi_cli(args, chosen)
    if args.scenario in ("avoidance", "tracking"):
        run = run_avoidance if args.scenario == "avoidance" else run_tracking
        result = run(
            args.uplink_steps, args.downlink_steps, seed=args.seed, model=args.model, **chosen
        )
        out_dir: Path | None = args.out
        png = report.write_loop(result, out_dir) if out_dir is not None else None
        if args.json:
            metrics = dict(result.metrics)
            if png is not None:
                metrics["figure"] = str(png)
            console.emit_json(_finite(metrics))
        else:
            console.emit_table([result.metrics], title=f"{args.scenario} scenario")
            if png is not None:
                console.emit(f"figure written to {png}")
        return 0
    avoid, track = run_thesis(seed=args.seed, **chosen)
    md = write_thesis(avoid, track, args.out)
    rows = [summary_row(r) for r in avoid + track]
    if args.json:
        console.emit_json({"rows": [_finite(r) for r in rows], "report": str(md)})
    else:
        console.emit_table(rows, title="Thesis experiments (offline, Algorithm 5)")
        console.emit(f"report written to {md}")
    return 0


def _run_multi_cli(args: argparse.Namespace, chosen: dict[str, Any]) -> int:
    """``scenario multi`` / ``scenario avoidance --intruders K``: metrics, plot, set figure;
    ``chosen``: the mission's fields the options give (:func:`gcs.cli.common.mission_fields`)."""
    from gcs import console
    from gcs.experiments import report
    from gcs.experiments.loop import run_multi

    result = run_multi(
        args.intruders,
        args.uplink_steps,
        args.downlink_steps,
        seed=args.seed,
        model=args.model,
        **chosen,
    )
    out_dir: Path | None = args.out
    files: dict[str, str] = {}
    if out_dir is not None:
        files["figure"] = str(report.write_loop(result, out_dir))
        files["sets_figure"] = str(report.write_multi_prediction(result, out_dir))
    metrics = dict(result.metrics)
    if args.json:
        metrics["intruders"] = [_finite(r) for r in metrics["intruders"]]
        console.emit_json(_finite(metrics | files))
        return 0
    per_intruder = metrics.pop("intruders")
    console.emit_table([metrics], title=f"avoidance with {args.intruders} intruders")
    console.emit_table(per_intruder, title="per intruder")
    for name, path in files.items():
        console.emit(f"{name.replace('_', ' ')} written to {path}")
    return 0


def _finite(d: dict[str, Any]) -> dict[str, Any]:
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in d.items()}
