"""delaygcs: one command line with a subcommand per job.

Each subcommand lives in its own module, which exposes
``add_arguments(parser)`` and ``run(args) -> int``; modules are imported only
when their subcommand runs, so ``delaygcs sim`` does not import the MPC.

A subcommand that needs an optional extra which is not installed ends with one
line naming the extra and exit status 2 (:data:`EXTRA_OF_MODULE`).
"""

from __future__ import annotations

import argparse
import importlib
import importlib.metadata
import logging
import sys
from collections.abc import Sequence

import gcs
from gcs import console

# subcommand -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "scenario": ("gcs.scenarios_cli", "run the thesis experiments offline (no sockets)"),
    "demo": ("gcs.demo", "the main job on embedded defaults"),
    "bench": ("gcs.bench_cli", "benchmarks that print tables (from a repository checkout)"),
    "sim": ("vehicle_sim.cli", "SITL quadrotor(s) speaking MAVLink over UDP"),
    "proxy": ("vehicle_sim.proxy_cli", "latency/jitter/loss proxy between a GCS and a vehicle"),
    "serve": ("api.serve_cli", "the GCS service: MAVLink link + HTTP API + live viewer"),
    "run": ("gcs.run_cli", "fly a mission over real MAVLink (avoidance or tracking)"),
    "campaign": ("gcs.campaign_cli", "Monte Carlo safety campaign of offline missions (Dask)"),
    "evaluate": ("gcs.evaluate", "join a mission's step log with the simulator's truth"),
    "signing": ("gcs.signing_cli", "MAVLink 2 signing keys of a vehicle: setup, remove, status"),
}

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


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser; subcommand parsers are filled by their modules."""
    parser = argparse.ArgumentParser(prog="delaygcs", description=__doc__.splitlines()[0])
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more logging")
    parser.add_argument("--version", action="version", version=f"delaygcs {version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name, (module, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.set_defaults(_module=module)
        try:
            mod = importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if exc.name is not None and module.startswith(exc.name):
                # not built yet in this checkout: keep the name, say so when run
                p.set_defaults(_missing=True)
                continue
            raise
        mod.add_arguments(p)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``delaygcs`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.WARNING - 10 * min(args.verbose, 2),
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
    if getattr(args, "_missing", False):
        parser.error(f"subcommand {args.command!r} is not available in this build")
    try:
        mod = importlib.import_module(args._module)
        return int(mod.run(args))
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
