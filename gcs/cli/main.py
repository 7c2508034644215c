"""delaygcs: one command line with a subcommand per job.

Each subcommand is a module of :mod:`gcs.cli` with ``add_arguments(parser)``
and ``run(args) -> int``. Those modules import only the standard library at
their top; what a subcommand runs is imported in its ``run``, so ``delaygcs
sim`` does not import the MPC.

A subcommand that needs an optional extra which is not installed ends with one
line naming the extra and exit status 2 (:data:`EXTRA_OF_MODULE`).
"""

from __future__ import annotations

import argparse
import importlib.metadata
import logging
import re
import sys
from collections.abc import Sequence
from types import ModuleType

import gcs
from gcs import console
from gcs.cli import (
    bench,
    campaign,
    demo,
    evaluate,
    proxy,
    run,
    scenario,
    serve,
    signing,
    sim,
)

COMMANDS: dict[str, tuple[ModuleType, str]] = {
    "scenario": (scenario, "run the thesis experiments offline (no sockets)"),
    "demo": (demo, "the main job on embedded defaults"),
    "bench": (bench, "benchmarks that print tables (from a repository checkout)"),
    "sim": (sim, "SITL quadrotor(s) speaking MAVLink over UDP"),
    "proxy": (proxy, "latency/jitter/loss proxy between a GCS and a vehicle"),
    "serve": (serve, "the GCS service: MAVLink link + HTTP API + live viewer"),
    "run": (run, "fly a mission over real MAVLink (avoidance or tracking)"),
    "campaign": (campaign, "Monte Carlo safety campaign of offline missions (Dask)"),
    "evaluate": (evaluate, "join a mission's step log with the simulator's truth"),
    "signing": (signing, "MAVLink 2 signing keys of a vehicle: setup, remove, status"),
}
"""Subcommand -> (its module, one-line help)."""

EXTRA_OF_MODULE: dict[str, str] = {
    "dask": "campaign",
    "distributed": "campaign",
    "cvxpy": "bench",
    "osqp": "bench",
}
"""Top-level module -> the optional extra of pyproject.toml that installs it."""


def version() -> str:
    """The installed distribution's version (the package's own when it is not installed)."""
    try:
        return importlib.metadata.version("delaygcs")
    except importlib.metadata.PackageNotFoundError:
        return gcs.__version__


NEGATIVE_VALUE = re.compile(r"-\.?\d")
"""What a value that starts with '-' looks like: a negative number or coordinate list
(``--goal -60,-72,-10``, ``--home -35.36,149.16,584``). The parsers take such a token as the
option's value, not as an option (none of our options is spelt '-' and a digit); argparse
before Python 3.14 took only plain numbers ("-60") so."""


def _takes_negative_values(parser: argparse.ArgumentParser) -> None:
    """Set :data:`NEGATIVE_VALUE` on ``parser`` and on every subcommand parser below it."""
    parser._negative_number_matcher = NEGATIVE_VALUE  # argparse's own hook for this
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for child in action.choices.values():
                _takes_negative_values(child)


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser; subcommand parsers are filled by their modules."""
    parser = argparse.ArgumentParser(prog="delaygcs", description=__doc__.splitlines()[0])
    _takes_negative_values(parser)
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more logging")
    parser.add_argument("--version", action="version", version=f"delaygcs {version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name, (module, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.set_defaults(_module=module)
        module.add_arguments(p)
    _takes_negative_values(parser)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``delaygcs`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.WARNING - 10 * min(args.verbose, 2),
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
    try:
        return int(args._module.run(args))
    except ModuleNotFoundError as exc:
        extra = EXTRA_OF_MODULE.get((exc.name or "").partition(".")[0])
        if extra is None:
            raise
        console.emit(
            f"delaygcs {args.command}: needs the '{extra}' extra: pip install 'delaygcs[{extra}]'",
            stream=sys.stderr,
        )
        return 2


if __name__ == "__main__":
    sys.exit(main())
