"""delaygcs: one command line with a subcommand per job.

Each subcommand lives in its own module, which exposes
``add_arguments(parser)`` and ``run(args) -> int``; modules are imported only
when their subcommand runs, so ``delaygcs sim`` does not import the MPC.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from collections.abc import Sequence

# subcommand -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "scenario": ("gcs.scenarios_cli", "run the thesis experiments offline (no sockets)"),
    "demo": ("gcs.demo", "the main job on embedded defaults"),
    "bench": ("bench.cli", "benchmarks that print tables"),
    "sim": ("vehicle_sim.cli", "SITL quadrotor(s) speaking MAVLink over UDP"),
    "proxy": ("vehicle_sim.proxy_cli", "latency/jitter/loss proxy between a GCS and a vehicle"),
    "serve": ("api.serve_cli", "the GCS service: MAVLink link + HTTP API + live viewer"),
    "run": ("gcs.run_cli", "fly a mission over real MAVLink (avoidance or tracking)"),
    "campaign": ("gcs.campaign_cli", "Monte Carlo safety campaign of offline missions (Dask)"),
    "evaluate": ("gcs.evaluate", "join a mission's step log with the simulator's truth"),
    "signing": ("gcs.signing_cli", "MAVLink 2 signing keys of a vehicle: setup, remove, status"),
}


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser; subcommand parsers are filled by their modules."""
    parser = argparse.ArgumentParser(prog="delaygcs", description=__doc__.splitlines()[0])
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more logging")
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
    mod = importlib.import_module(args._module)
    return int(mod.run(args))


if __name__ == "__main__":
    sys.exit(main())
