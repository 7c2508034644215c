"""The API under concurrent readers keeps the control loop on time (issue 8, small size).

A real stack on 127.0.0.1 (``delaygcs sim`` + ``delaygcs serve`` subprocesses, the
API tests' :class:`Stack`) flies a tracking mission behind a hovering intruder; for
an idle window and then a window with 20 clients polling
``/missions/{id}/predictions`` at 10 Hz and 5 on the event stream, the cycle latency
of each control step (setpoint send time in the .tlog minus the step's grid instant
in the step log, :mod:`bench.bench_api_load`) gives the deadline-miss rate and the
p99. The larger run is ``python -m bench.bench_api_load``.
"""

from __future__ import annotations

import asyncio
import json
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from bench.bench_api_load import StepTiming, run_load, start_tracking, step_timing
from tests.api.conftest import Stack, running_stack

pytestmark = [pytest.mark.integration, pytest.mark.slow, pytest.mark.serial]


@pytest.fixture
def stack(tmp_path: Path) -> Iterator[Stack]:
    """The API tests' stack, but the intruder hovers (a steady mission through both windows)."""
    with running_stack(tmp_path / "serve", "--param", "SIM_INTR_DELAY_S=3600") as st:
        yield st


def test_step_timing_finds_latency_skips_and_late_steps() -> None:
    grid = np.array([10.0, 10.1, 10.3, 10.4])  # step 2 (10.2) skipped
    t = StepTiming(
        t_grid_s=grid,
        latency_s=np.array([0.002, 0.004, np.nan, 0.003]),
        skipped_grid_s=np.array([10.2]),
        dt_s=0.1,
    )
    w = t.window(10.0, 10.5)
    assert w["steps"] == 5 and w["misses"] == 2 and w["miss_rate"] == pytest.approx(0.4)
    assert w["p50_ms"] == pytest.approx(3.0)
    assert t.window(10.35, 10.5)["misses"] == 0


def test_control_loop_on_time_under_concurrent_readers(stack: Stack) -> None:
    with stack.client() as c:
        mid = start_tracking(c, 22.0, timeout_s=45)
        t_idle0 = time.time()
        time.sleep(7.0)
        t_load0 = time.time()
        load = asyncio.run(
            run_load(stack.url, mid, pollers=20, streams=5, period_s=0.1, duration_s=8.0)
        )
        t_load1 = time.time()
        assert c.get(f"/missions/{mid}").json()["status"] == "running"
        assert c.post(f"/missions/{mid}/stop", json={}).status_code == 200
    mdir = stack.data_dir / "missions" / mid
    timing = step_timing(mdir / "steps.jsonl", mdir / "mission.tlog")
    idle = timing.window(t_idle0, t_load0)
    loaded = timing.window(t_load0 + 0.5, t_load1)
    print(json.dumps({"idle": idle, "loaded": loaded, "load": load}))
    assert idle["steps"] >= 60 and loaded["steps"] >= 70
    # the load was there all along: every poller asks again as soon as its answer is in, up
    # to 10 Hz; how many the server answers is this machine's figure (bench/bench_api_load.py
    # reports it), so only at least one per poller and second is asserted
    assert load["errors"] == 0 and load["requests"] >= 20 * 8
    assert load["events"] > 5 * 0.8 * loaded["steps"]  # about one snapshot per step
    assert idle["miss_rate"] < 0.01 and loaded["miss_rate"] < 0.01
    # target: p99 within 2x of idle. ~75 steps make p99 nearly the maximum; on a shared
    # 2-core machine a single scheduler hiccup sets it, so below 20 ms (dt / 5) the ratio
    # is not asserted (the bench's longer run reports the ratio itself)
    assert loaded["p99_ms"] <= max(2.0 * idle["p99_ms"], 20.0)
