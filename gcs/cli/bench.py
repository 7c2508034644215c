"""``delaygcs bench``: the benchmarks of a repository checkout.

The benchmarks are a folder of the repository (``bench/``), not part of the
installed package: they need the ``bench`` extra and measure this source tree.
An editable install (``make bench``, ``pip install -e .``) finds the folder
beside the ``gcs`` package; an install from a wheel has none and says so.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from pathlib import Path
from types import ModuleType

from gcs import console

BENCH_CLI_MODULE = "bench.cli"
"""The module of ``bench/`` that defines the subcommand's arguments and runs it."""


def repository_root() -> Path | None:
    """The checkout this ``gcs`` package was imported from, when it has ``bench/``."""
    root = Path(__file__).resolve().parents[2]
    return root if (root / "bench" / "cli.py").is_file() else None


def _bench_cli(root: Path) -> ModuleType:
    """Import ``bench.cli`` from ``root`` (put first on ``sys.path``, so no other ``bench``
    package shadows it)."""
    if str(root) not in sys.path:
        sys.path.insert(0, str(root))
    return importlib.import_module(BENCH_CLI_MODULE)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The benchmark arguments of ``bench/cli.py``, or a catch-all outside a checkout."""
    root = repository_root()
    if root is None:
        parser.add_argument("args", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
        return
    _bench_cli(root).add_arguments(parser)


def run(args: argparse.Namespace) -> int:
    """Run the benchmarks; exit status 2 with one line when there is no checkout."""
    root = repository_root()
    if root is None:
        console.emit(
            "delaygcs bench: the benchmarks are the bench/ folder of a delaygcs repository, "
            f"which this install ({Path(__file__).resolve().parents[1]}) does not have: "
            "run `make bench` in a clone of the repository",
            stream=sys.stderr,
        )
        return 2
    return int(_bench_cli(root).run(args))
