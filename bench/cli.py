"""``delaygcs bench WHICH [--json]``: run benchmarks and print their tables.

``WHICH`` is one of ``sets`` (:func:`bench.bench_sets.rows_ops`),
``prediction`` (:func:`bench.bench_prediction.rows_prediction`), ``intruder_models``
(:func:`bench.bench_prediction.rows_intruder_models`), ``mpc``
(:func:`bench.bench_mpc.rows_mpc`), ``terminal`` (:func:`bench.bench_mpc.terminal_rows`),
``link`` (:func:`bench.bench_link.rows_link`), ``campaign``
(:func:`bench.bench_campaign.rows_campaign`),
``sim`` (:func:`bench.bench_sim.rows_sim`) or ``all`` (every one, in that order).

Output: one table per benchmark; with ``--json`` a single JSON document on one
line, ``{"rows": [...]}``, each row the benchmark's own dict (its keys
unchanged) plus ``"bench"`` naming the benchmark it came from.
Benchmark modules are imported only when they run; one that prints a single table
makes its ``main`` (``python -m bench.bench_X``) with :func:`table_main`.
"""

from __future__ import annotations

import argparse
import importlib
from collections.abc import Callable, Mapping, Sequence
from typing import Any

# name -> (module, rows function)
BENCHES: dict[str, tuple[str, str]] = {
    "sets": ("bench.bench_sets", "rows_ops"),
    "prediction": ("bench.bench_prediction", "rows_prediction"),
    "intruder_models": ("bench.bench_prediction", "rows_intruder_models"),
    "mpc": ("bench.bench_mpc", "rows_mpc"),
    "terminal": ("bench.bench_mpc", "terminal_rows"),
    "link": ("bench.bench_link", "rows_link"),
    "sim": ("bench.bench_sim", "rows_sim"),
    "mission": ("bench.bench_mission", "rows_mission"),
    "gcs_cycle": ("bench.bench_gcs_cycle", "rows_gcs_cycle"),
    "multi": ("bench.bench_multi", "rows_multi"),
    "campaign": ("bench.bench_campaign", "rows_campaign"),
    "api_load": ("bench.bench_api_load", "rows_api_load"),
    "strangers": ("bench.bench_strangers", "rows_strangers"),
}


def table_main(
    rows: Callable[[], Sequence[Mapping[str, Any]]],
    title: str,
    columns: Sequence[str] | None = None,
) -> Callable[[], int]:
    """A benchmark module's ``main``: run ``rows()`` and print them as one table.

    Parameters
    ----------
    rows : callable
        The benchmark, run with its defaults; one dict per table row.
    title : str
        The line above the table.
    columns : sequence of str, optional
        The columns shown, in order (default: every key, in the rows' order).

    Returns
    -------
    callable
        ``main()``, which prints the table and returns the exit status 0.
    """

    def main() -> int:
        from gcs.console import emit_table

        emit_table(rows(), columns, title=title)
        return 0

    return main


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``which``, ``--json`` and ``--mpc-steps`` to the ``bench`` subcommand's parser."""
    parser.add_argument("which", choices=[*BENCHES, "all"], help="benchmark to run")
    parser.add_argument(
        "--json",
        action="store_true",
        help='print {"rows": [...]} as one JSON line instead of tables',
    )
    parser.add_argument(
        "--mpc-steps",
        type=int,
        default=500,
        metavar="N",
        help="closed-loop steps of the MPC benchmark (default 500)",
    )


def collect(which: str, mpc_steps: int = 500) -> list[tuple[str, list[dict[str, Any]]]]:
    """Run the selected benchmarks; returns (name, rows) per benchmark."""
    names = list(BENCHES) if which == "all" else [which]
    out = []
    for name in names:
        module, func = BENCHES[name]
        rows_fn = getattr(importlib.import_module(module), func)
        rows = rows_fn(steps=mpc_steps) if name in ("mpc", "terminal") else rows_fn()
        out.append((name, [dict(r) for r in rows]))
    return out


def run(args: argparse.Namespace) -> int:
    """Run ``delaygcs bench``; returns the exit status."""
    from gcs.console import emit_json, emit_table

    if args.mpc_steps < 1:
        raise SystemExit("--mpc-steps must be >= 1")
    results = collect(args.which, args.mpc_steps)
    if args.json:
        emit_json({"rows": [{"bench": name, **row} for name, rows in results for row in rows]})
        return 0
    for name, rows in results:
        emit_table(rows, title=f"bench {name}")
        if name == "mpc":
            from bench.bench_mpc import target_rows

            emit_table(target_rows(rows), title="targets (quadrotor12, N = 20)")
    return 0
