"""End to end over real UDP on 127.0.0.1: ``delaygcs run avoidance`` against ``delaygcs sim``.

The controlled vehicle and the intruder run in one simulator process; the
intruder hovers at its start for ``SIM_INTR_DELAY_S`` = 8 s (the controlled
vehicle's arming and climb) so the encounter of Table 3.1 happens as timed,
not after a take-off's head start. Delays: uplink 100 ms, downlink 200 ms,
20 ms jitter, injected by the simulator.
"""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
import threading
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from pymavlink import mavutil

from gcs import thesis
from gcs.experiments.evaluate import COLLISION_DISTANCE_M
from gcs.live.grid import delay_steps, measurement_step
from gcs.steplog import read_jsonl
from tests.conftest import LOCALHOST, REPO_ROOT, SimProcess


@pytest.mark.parametrize(
    ("k", "age_s", "expected"),
    [
        (10, 0.0, 10),
        (10, -0.01, 10),
        (10, 0.1, 9),
        (10, 0.1000001, 9),
        (10, 0.15, 8),
        (10, 0.2, 8),
        (10, 0.21, 7),
    ],
)
def test_measurement_step_is_k_minus_ceil_age(k: int, age_s: float, expected: int) -> None:
    assert measurement_step(k, age_s, 0.1) == expected


@pytest.mark.parametrize(
    ("bound_ms", "measured_s", "expected"),
    [(100.0, None, 1), (100.0, 0.13, 2), (200.0, 0.05, 2), (0.0, None, 1), (250.0, 0.0, 3)],
)
def test_delay_steps_is_ceil_of_the_larger(
    bound_ms: float, measured_s: float | None, expected: int
) -> None:
    assert delay_steps(bound_ms, measured_s, 0.1) == expected


@pytest.mark.parametrize(
    ("bound_ms", "measured_s", "slack_s", "expected"),
    [
        (100.0, 0.118, 0.02, 1),
        (100.0, 0.121, 0.02, 2),
        (200.0, 0.218, 0.02, 2),
        (200.0, 0.25, 0.02, 3),
        (100.0, 0.01, 0.02, 1),
        (300.0, None, 0.02, 3),
    ],
)
def test_delay_steps_discounts_the_measurement_bias(
    bound_ms: float, measured_s: float | None, slack_s: float, expected: int
) -> None:
    assert delay_steps(bound_ms, measured_s, 0.1, measured_slack_s=slack_s) == expected


class _Proc:
    """A delaygcs subprocess whose stdout lines are collected by a thread."""

    def __init__(self, args: list[str]) -> None:
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "gcs.cli", *args],
            cwd=REPO_ROOT,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        self.lines: list[str] = []
        self._seen = threading.Condition()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            with self._seen:
                self.lines.append(line.rstrip("\n"))
                self._seen.notify_all()
        with self._seen:
            self._seen.notify_all()

    def wait_line(self, text: str, timeout_s: float) -> bool:
        with self._seen:
            return self._seen.wait_for(
                lambda: any(text in ln for ln in self.lines) or self.proc.poll() is not None,
                timeout_s,
            ) and any(text in ln for ln in self.lines)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._thread.join(5)


@pytest.fixture
def delaygcs() -> Iterator[Callable[..., _Proc]]:
    """Factory of delaygcs subprocesses, terminated (then killed) at teardown."""
    procs: list[_Proc] = []

    def start(*args: str) -> _Proc:
        p = _Proc(list(args))
        procs.append(p)
        return p

    yield start
    for p in procs:
        with contextlib.suppress(Exception):
            p.stop()


@pytest.mark.integration
@pytest.mark.slow
def test_avoidance_end_to_end_reaches_goal_safely_with_full_containment(
    tmp_path: Path,
    udp_port: Callable[[], int],
    start_sim: Callable[..., SimProcess],
    delaygcs: Callable[..., _Proc],
) -> None:
    gcs_port = udp_port()
    truth = tmp_path / "truth.jsonl"
    log_dir = tmp_path / "log"
    run = delaygcs(
        "run",
        "avoidance",
        "--listen",
        f"udpin:{LOCALHOST}:{gcs_port}",
        "--controlled",
        "1",
        "--intruder",
        "2",
        "--uplink-ms",
        "100",
        "--downlink-ms",
        "200",
        "--log-dir",
        str(log_dir),
        "--timeout-s",
        "85",
    )
    # one simulator process: the intruder hovers at its start for the ~8 s the controlled
    # vehicle needs to arm and climb, then flies its Table 3.1 path
    start_sim(
        "--vehicles",
        "controlled,intruder",
        "--sysid",
        "1",
        "--port",
        "0",
        "--gcs",
        f"{LOCALHOST}:{gcs_port}",
        "--truth",
        str(truth),
        "--uplink-ms",
        "100",
        "--downlink-ms",
        "200",
        "--jitter-ms",
        "20",
        "--param",
        "SIM_INTR_DELAY_S=8",
    )
    run.proc.wait(timeout=85)
    run.stop()  # joins the reader
    assert run.proc.returncode == 0, "\n".join(run.lines)
    assert any("goal_reached" in ln for ln in run.lines), "\n".join(run.lines)
    tlog = mavutil.mavlink_connection(str(log_dir / "mission.tlog"))
    senders: set[tuple[int, str]] = set()
    while (msg := tlog.recv_match()) is not None:
        senders.add((msg.get_srcSystem(), msg.get_type()))
    tlog.close()
    assert {
        (255, "SET_POSITION_TARGET_LOCAL_NED"),
        (255, "HEARTBEAT"),
        (1, "LOCAL_POSITION_NED"),
        (2, "LOCAL_POSITION_NED"),
    } <= senders
    first = next(read_jsonl(log_dir / "steps.jsonl"))
    assert {
        "t_unix",
        "step",
        "own",
        "intruders",
        "predicted_sets",
        "halfspaces",
        "command",
        "solver",
    } <= set(first)
    assert {"sysid", "t_unix", "center_ned_m", "shape_m2"} <= set(first["predicted_sets"][0])

    ev = subprocess.run(
        [
            sys.executable,
            "-m",
            "gcs.cli",
            "evaluate",
            "--log",
            str(log_dir / "steps.jsonl"),
            "--truth",
            str(truth),
            "--downlink-ms",
            "200",
            "--json",
        ],
        cwd=REPO_ROOT,
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert ev.returncode == 0, ev.stdout + ev.stderr
    metrics = json.loads(ev.stdout.strip().splitlines()[-1])
    assert metrics["steps_evaluated"] > 100
    assert metrics["containment_rate"] == 1.0
    assert metrics["min_separation_m"] >= thesis.SAFETY_RADIUS_M
    assert metrics["min_separation_m"] >= COLLISION_DISTANCE_M
    assert metrics["collision"] is False


@pytest.mark.integration
def test_run_json_without_vehicles_reports_setup_failed(
    udp_port: Callable[[], int], delaygcs: Callable[..., _Proc]
) -> None:
    run = delaygcs(
        "run",
        "avoidance",
        "--listen",
        f"udpin:{LOCALHOST}:{udp_port()}",
        "--timeout-s",
        "1.5",
        "--json",
    )
    run.proc.wait(timeout=30)
    run.stop()
    assert run.proc.returncode == 1
    summary = json.loads(run.lines[-1])
    assert summary["status"] == "setup_failed" and summary["goal_reached"] is False
    assert {"status", "reason", "goal_reached", "min_separation_m", "steps"} <= set(summary)
    assert summary["steps"] == 0
