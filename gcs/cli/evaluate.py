"""``delaygcs evaluate``: join a mission's step log with the simulator's truth
(:mod:`gcs.experiments.evaluate`) and print the metrics."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``delaygcs evaluate``."""
    parser.add_argument(
        "--log", type=Path, required=True, metavar="STEP_LOG", help="steps.jsonl of delaygcs run"
    )
    parser.add_argument(
        "--truth",
        type=Path,
        action="append",
        required=True,
        metavar="TRUTH_LOG",
        help="truth file of delaygcs sim --truth (repeatable: one per simulator)",
    )
    parser.add_argument(
        "--downlink-ms",
        type=float,
        default=None,
        help="the injected downlink delay, ms (for the delay estimate error)",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def run(args: argparse.Namespace) -> int:
    """Print the metrics; exit 1 if nothing could be joined."""
    import itertools

    from gcs import console
    from gcs.experiments.evaluate import TruthTable, evaluate
    from gcs.steplog import read_jsonl

    try:
        truth = TruthTable(itertools.chain.from_iterable(read_jsonl(p) for p in args.truth))
        result = evaluate(read_jsonl(args.log), truth, downlink_ms=args.downlink_ms)
    except (OSError, KeyError, ValueError) as exc:
        console.emit(f"evaluate: error: {exc}")
        return 2
    if args.json:
        console.emit_json(result)
    else:
        console.emit_table(
            [{"metric": k, "value": v} for k, v in result.items()], title="mission vs truth"
        )
    return 0 if result["steps_evaluated"] else 1
