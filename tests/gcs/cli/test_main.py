"""gcs/cli/main.py: arguments as a person types them (issue 20 point 4)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from gcs.cli.main import build_parser


@pytest.mark.parametrize(
    ("argv", "name", "value"),
    [
        (["run", "avoidance", "--goal", "-60,-72,-10"], "goal", (-60.0, -72.0, -10.0)),
        (["run", "avoidance", "--goal", "-.5,2,-10"], "goal", (-0.5, 2.0, -10.0)),
        (["run", "avoidance", "--origin", "-35.36,149.16,584"], "origin", (-35.36, 149.16, 584.0)),
        (["sim", "--home", "-35.36,149.16,584"], "home", (-35.36, 149.16, 584.0)),
        (["run", "avoidance", "--goal=-60,-72,-10"], "goal", (-60.0, -72.0, -10.0)),
    ],
)
def test_coordinates_that_start_with_a_minus_are_values(
    argv: list[str], name: str, value: tuple[float, ...]
) -> None:
    args = build_parser().parse_args(argv)
    assert tuple(float(x) for x in getattr(args, name)) == pytest.approx(value)


def test_an_option_is_still_an_option() -> None:
    """A token that is an option stays one: '--goal' with its value missing is an error that
    names it, not a goal of '--json'."""
    proc = subprocess.run(
        [sys.executable, "-m", "gcs.cli", "run", "avoidance", "--goal", "--json"],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert proc.returncode == 2
    assert "--goal: expected one argument" in proc.stderr
