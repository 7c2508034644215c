"""SIM_INTR_DELAY_S and SIM_INTR_PATH: a held intruder and the tracking path (no sockets)."""

from __future__ import annotations

import numpy as np
import pytest

from gcs import thesis
from vehicle_sim.autopilot import FlightMode
from vehicle_sim.runner import SimConfig, SimRunner, scenario_vehicles, tracking_controlled_start
from vehicle_sim.scenarios import TRACKING_BEHAVIOUR_WAYPOINTS


def _runner(params: dict[str, float]) -> SimRunner:
    vehicles = scenario_vehicles(("controlled", "intruder"), params=params)
    return SimRunner(SimConfig(vehicles=vehicles, gcs_addr=None))


@pytest.mark.parametrize("delay_s", [2.0, 3.5])
def test_intruder_hovers_at_its_start_until_the_delay_then_flies(delay_s: float) -> None:
    runner = _runner({"SIM_INTR_DELAY_S": delay_s})
    intr = runner.vehicle(2).autopilot
    start = np.array(thesis.INTRUDER_START_NED_M)
    assert intr.mode is FlightMode.HOLD
    runner.step_to(delay_s - 0.05, max_ticks=10_000)
    assert intr.mode is FlightMode.HOLD
    assert np.linalg.norm(intr.body.pos_ned_m - start) < 0.05
    runner.step_to(delay_s + 3.0, max_ticks=10_000)
    assert intr.mode is FlightMode.AUTO
    assert np.linalg.norm(intr.body.pos_ned_m - start) > 1.0


def test_without_delay_the_intruder_flies_from_time_zero() -> None:
    runner = _runner({})
    intr = runner.vehicle(2).autopilot
    assert intr.mode is FlightMode.AUTO
    runner.step_to(3.0, max_ticks=10_000)
    assert np.linalg.norm(intr.body.pos_ned_m - np.array(thesis.INTRUDER_START_NED_M)) > 1.0


def test_tracking_path_flies_the_tracking_waypoints_from_behind() -> None:
    runner = _runner({"SIM_INTR_PATH": 1})
    intr = runner.vehicle(2).autopilot
    behaviour = intr.intruder_behaviour
    assert behaviour is not None
    assert behaviour.waypoints_ned_m == TRACKING_BEHAVIOUR_WAYPOINTS
    own = np.array(runner.vehicle(1).spec.start_pos_ned_m)
    assert np.allclose(own[:2], tracking_controlled_start()[:2])
    first_leg = np.array(TRACKING_BEHAVIOUR_WAYPOINTS[0]) - np.array(thesis.INTRUDER_START_NED_M)
    # the controlled vehicle starts behind the intruder along its first leg
    assert float(first_leg[:2] @ (own[:2] - np.array(thesis.INTRUDER_START_NED_M)[:2])) < 0
