"""Command lines of ``delaygcs run`` and ``delaygcs sim`` as the live tests start them, and
``delaygcs evaluate`` on what they logged."""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from tests.conftest import LOCALHOST, REPO_ROOT


def run_args(
    mission: str,
    gcs_port: int,
    *,
    uplink_ms: float = 100,
    downlink_ms: float = 100,
    intruders: str = "2",
    log_dir: Path | None = None,
    timeout_s: float | None = None,
    extra: Sequence[str] = (),
) -> list[str]:
    """``run MISSION`` listening on 127.0.0.1:``gcs_port`` for sysid 1 against ``intruders``."""
    args = [
        "run",
        mission,
        "--listen",
        f"udpin:{LOCALHOST}:{gcs_port}",
        "--controlled",
        "1",
        "--intruder",
        intruders,
        "--uplink-ms",
        f"{uplink_ms:g}",
        "--downlink-ms",
        f"{downlink_ms:g}",
    ]
    if log_dir is not None:
        args += ["--log-dir", str(log_dir)]
    if timeout_s is not None:
        args += ["--timeout-s", f"{timeout_s:g}"]
    return [*args, *extra]


def sim_args(
    gcs_port: int,
    *,
    truth: Path | None = None,
    uplink_ms: float = 100,
    downlink_ms: float = 100,
    vehicles: str | None = "controlled,intruder",
    sysid: int = 1,
    extra: Sequence[str] = (),
) -> list[str]:
    """``sim`` of ``vehicles`` (None: one controlled vehicle) from ``sysid`` on, sending to
    127.0.0.1:``gcs_port``, with the delays injected."""
    args = [] if vehicles is None else ["--vehicles", vehicles]
    args += [
        "--sysid",
        str(sysid),
        "--port",
        "0",
        "--gcs",
        f"{LOCALHOST}:{gcs_port}",
        "--uplink-ms",
        f"{uplink_ms:g}",
        "--downlink-ms",
        f"{downlink_ms:g}",
    ]
    if truth is not None:
        args += ["--truth", str(truth)]
    return [*args, *extra]


def evaluate(steps: Path, truths: list[Path], downlink_ms: float) -> dict[str, Any]:
    """``delaygcs evaluate --json`` on a step log and truth logs."""
    truth_args = [a for t in truths for a in ("--truth", str(t))]
    cmd = [sys.executable, "-m", "gcs.cli", "evaluate", "--log", str(steps), *truth_args]
    ev = subprocess.run(
        [*cmd, "--downlink-ms", str(downlink_ms), "--json"],
        cwd=REPO_ROOT,
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert ev.returncode == 0, ev.stdout + ev.stderr
    result: dict[str, Any] = json.loads(ev.stdout.strip().splitlines()[-1])
    return result
