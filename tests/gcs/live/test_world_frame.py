"""Two vehicles whose local frames have different origins meet in one mission frame.

The controlled vehicle and the intruder are two simulators with homes 10 m apart
along the route (each reports LOCAL_POSITION_NED about its own home, and the home
in GPS_GLOBAL_ORIGIN and HOME_POSITION, as autopilots do). The GCS places the
intruder in the controlled vehicle's frame (:mod:`gcs.link.world`); its predicted
sets must hold the intruder's true position, taken into the same frame
(:meth:`gcs.experiments.evaluate.TruthTable.in_frame`). Before the mission frame,
none of them did.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from gcs import thesis
from gcs.geo import Home, ned_to_global
from tests.helpers.runs import LiveFlight, assert_safe, evaluate, summary_of

pytestmark = [pytest.mark.integration, pytest.mark.slow]

HOME_C = Home()
"""The controlled vehicle's home: the simulator's default."""


def _home_along_route(metres: float) -> Home:
    """A home ``metres`` from :data:`HOME_C` along the route start -> goal."""
    route = np.array(thesis.GOAL_NED_M) - np.array(thesis.CONTROLLED_START_NED_M)
    route[2] = 0.0
    lat, lon, alt = ned_to_global(metres * route / np.linalg.norm(route), HOME_C)
    return Home(lat_deg=lat, lon_deg=lon, alt_m=alt)


def _home_arg(home: Home) -> str:
    return f"--home={home.lat_deg:.9f},{home.lon_deg:.9f},{home.alt_m:.3f}"


@pytest.mark.parametrize(
    ("configured", "global_only"),
    [(False, False), (True, False), (False, True)],
    ids=["controlled_frame", "configured", "intruder_global_only"],
)
def test_intruder_of_another_home_is_predicted_in_the_mission_frame(
    flight: LiveFlight, configured: bool, global_only: bool
) -> None:
    """In the controlled vehicle's own frame (the default), and in a configured frame (here
    the intruder's home as the origin): then the controlled vehicle's positions are
    converted too and its setpoints back into its own frame, or it would not reach the goal
    of the mission frame. ``intruder_global_only``: the intruder has no local frame (no
    LOCAL_POSITION_NED, no origin; ``SIM_NO_LOCAL``) and is placed from its
    GLOBAL_POSITION_INT."""
    truth_c, truth_i = flight.truth, flight.dir / "truth_i.jsonl"
    home_i = _home_along_route(10.0)
    origin = (f"--origin={home_i.lat_deg:.9f},{home_i.lon_deg:.9f},{home_i.alt_m:.3f}",)
    run = flight.run("avoidance", timeout_s=85, extra=("--json", *(origin if configured else ())))
    flight.sim(vehicles=None, sysid=1, truth=truth_c, extra=("--role", "controlled"))
    no_local = ("--param", "SIM_NO_LOCAL=1") if global_only else ()
    flight.sim(
        vehicles=None,
        sysid=2,
        truth=truth_i,
        extra=("--role", "intruder", _home_arg(home_i), *no_local),
    )
    summary = summary_of(run, 95)
    assert summary["status"] == "goal_reached", summary
    last = json.loads(flight.steps.read_text().splitlines()[-1])
    # the step log says its frame: vehicle 1's own, or the configured one
    assert last["frame"]["owner_sysid"] == (None if configured else 1)
    # vehicle 1's frame is anchored by whichever of its GPS_GLOBAL_ORIGIN and HOME_POSITION
    # (both every 2 s, the same origin) the GCS had heard when the mission began
    sources = {"configured"} if configured else {"gps_global_origin", "home_position"}
    assert last["frame"]["source"] in sources, last["frame"]
    metrics = evaluate(flight.steps, [truth_c, truth_i], 100)
    assert_safe(metrics)
    # where the GCS says its own vehicle was is where it was, in the mission frame: the
    # controlled vehicle's conversion (configured frame) is right, so is "goal reached"
    assert metrics["own_measurement_error_m_max"] < 0.5, metrics
