"""End to end over real UDP on 127.0.0.1: ``delaygcs run avoidance`` against ``delaygcs sim``.

The controlled vehicle and the intruder run in one simulator process; the
intruder hovers at its start for ``SIM_INTR_DELAY_S`` = 8 s (the controlled
vehicle's arming and climb) so the encounter of Table 3.1 happens as timed,
not after a take-off's head start. Delays: uplink 100 ms, downlink 200 ms,
20 ms jitter, injected by the simulator.
"""

from __future__ import annotations

import json
from collections.abc import Callable

import pytest
from pymavlink import mavutil

from gcs import thesis
from gcs.experiments.evaluate import COLLISION_DISTANCE_M
from gcs.live.grid import delay_steps, measurement_step
from gcs.steplog import read_jsonl
from tests.conftest import DelaygcsProcess
from tests.helpers.runs import LiveFlight, evaluate, run_args, summary_of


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


@pytest.mark.integration
@pytest.mark.slow
def test_avoidance_end_to_end_reaches_goal_safely_with_full_containment(flight: LiveFlight) -> None:
    run = flight.run("avoidance", downlink_ms=200, timeout_s=85)
    # one simulator process: the intruder hovers at its start for the ~8 s the controlled
    # vehicle needs to arm and climb, then flies its Table 3.1 path
    flight.sim(downlink_ms=200, extra=("--jitter-ms", "20", "--param", "SIM_INTR_DELAY_S=8"))
    run.proc.wait(timeout=85)
    run.stop()  # joins the reader
    assert run.proc.returncode == 0, "\n".join(run.lines)
    assert any("goal_reached" in ln for ln in run.lines), "\n".join(run.lines)
    tlog = mavutil.mavlink_connection(str(flight.log_dir / "mission.tlog"))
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
    first = next(read_jsonl(flight.steps))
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

    metrics = evaluate(flight.steps, [flight.truth], 200)
    assert metrics["steps_evaluated"] > 100
    assert metrics["containment_rate"] == 1.0
    assert metrics["min_separation_m"] >= thesis.SAFETY_RADIUS_M
    assert metrics["min_separation_m"] >= COLLISION_DISTANCE_M
    assert metrics["collision"] is False


@pytest.mark.integration
def test_run_json_without_vehicles_reports_setup_failed(
    udp_port: Callable[[], int], delaygcs: Callable[..., DelaygcsProcess]
) -> None:
    run = delaygcs(
        *run_args("avoidance", udp_port(), timeout_s=1.5, extra=("--json",)),
    )
    run.proc.wait(timeout=30)
    run.stop()
    assert run.proc.returncode == 1
    summary = json.loads(run.lines[-1])
    assert summary["status"] == "setup_failed" and summary["goal_reached"] is False
    assert {"status", "reason", "goal_reached", "min_separation_m", "steps"} <= set(summary)
    assert summary["steps"] == 0


@pytest.mark.integration
@pytest.mark.slow
def test_a_vehicle_without_a_position_yet_is_waited_for(flight: LiveFlight) -> None:
    """Started with the vehicles, before their EKF has a position (``SIM_EKF_DELAY_S`` 12 s,
    past the 10 s the runner used to allow), the GCS waits, says so, and flies."""
    run = flight.run("tracking", timeout_s=60, extra=("--duration-s", "2", "--json"))
    flight.sim(extra=("--param", "SIM_EKF_DELAY_S=12"))
    summary = summary_of(run, 70)
    assert summary["status"] == "completed", "\n".join(run.lines)
    assert any("waiting for a position of the controlled vehicle" in ln for ln in run.lines)
