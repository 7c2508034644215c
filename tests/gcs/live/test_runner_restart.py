"""A controlled vehicle that restarts mid-mission (issue 16 point 4): its simulator is
killed and started again while the mission flies. The GCS sees the vehicle's boot time go
back (confirmed by a run of the new clock, so one forged frame cannot fake it) and ends the
mission ``vehicle_lost`` with that reason, instead of flying a vehicle that is now on the
ground, disarmed, with its streams and parameters reset. Real ``delaygcs run`` and
``delaygcs sim`` processes on 127.0.0.1.
"""

from __future__ import annotations

import time

import pytest

from tests.helpers.runs import LiveFlight, summary_of, wait_steps


@pytest.mark.integration
@pytest.mark.slow
def test_a_vehicle_that_restarts_mid_mission_ends_it_with_the_reason(flight: LiveFlight) -> None:
    run = flight.run("avoidance", timeout_s=90, extra=("--json",))
    ctrl = flight.sim(vehicles=None)
    flight.sim(
        vehicles=None, sysid=2, truth=flight.dir / "truth_i.jsonl", extra=("--role", "intruder")
    )
    wait_steps(flight.steps, 20, 60)
    ctrl.proc.kill()
    ctrl.proc.wait(10)
    t_kill = time.time()
    flight.sim(vehicles=None, truth=flight.dir / "truth_again.jsonl")  # the same vehicle, booted
    summary = summary_of(run, 60)
    assert summary["status"] == "vehicle_lost", summary
    assert "sysid 1 restarted during the mission" in summary["reason"], summary
    assert summary["goal_reached"] is False
    # it ended on the restart, well before the 10 s stale limit of a silent vehicle
    assert time.time() - t_kill < 10.0
