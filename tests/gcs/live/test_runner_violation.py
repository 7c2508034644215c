"""Truthful outcomes (issue 20 point 1): a mission whose own measurements show the safety
radius violated is never reported as a plain success.

An intruder from the outside world (:class:`tests.helpers.rammer.Rammer`) reports itself
0.3 m from the controlled vehicle all along a short tracking mission: closer than the
collision distance. Real ``delaygcs run`` and ``delaygcs sim`` processes on 127.0.0.1.
"""

from __future__ import annotations

from gcs import thesis
from gcs.steplog import read_jsonl
from tests.helpers.rammer import Rammer
from tests.helpers.runs import LiveFlight, summary_of


def test_a_run_that_measured_a_collision_says_so_and_exits_1(flight: LiveFlight) -> None:
    ctrl = flight.sim(vehicles=None)
    with Rammer(flight.gcs_port, ctrl.ports[1]) as rammer:
        run = flight.run("tracking", timeout_s=60, extra=("--duration-s", "2", "--json"))
        summary = summary_of(run, 60)
    assert rammer.reports > 0
    assert run.proc.returncode == 1, summary
    assert summary["status"] == "completed", summary  # the mission itself ran as planned
    assert summary["violation"] == "collision", summary
    sep = summary["separation"]["2"]
    assert sep["min_separation_m"] < thesis.COLLISION_DISTANCE_M
    assert sep["below_collision_count"] >= 1
    assert sep["below_safety_radius_count"] >= sep["below_collision_count"]
    assert summary["min_separation_m"] == sep["min_separation_m"]
    lines = list(read_jsonl(flight.steps))
    flagged = [ln for ln in lines if ln["below_safety_radius"] == [2]]
    assert len(flagged) == sep["below_safety_radius_count"]
    assert all(ln["separation_m"] < thesis.SAFETY_RADIUS_M for ln in flagged)
    assert sep["below_safety_radius_steps"] == [ln["step"] for ln in flagged][:1000]
    assert any("SAFETY RADIUS VIOLATED" in line for line in run.lines)
    assert any("measurements show a collision violation" in line for line in run.lines)
