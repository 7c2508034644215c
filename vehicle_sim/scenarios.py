"""The intruder paths of the built-in scenarios (our choices; the thesis gives none).

Shared by the offline experiments (:mod:`gcs.experiments.loop`) and the
simulator (:mod:`vehicle_sim.runner`), so an intruder flies the same path in
both. The multi-intruder geometry (:func:`multi_intruder_specs`) is the thesis
route (Table 3.1, scaled) with

1. sysid 2, the thesis intruder: flies ahead along the route and holds
   :data:`gcs.thesis.INTRUDER_HOLD_OFFSET_M` beside its midpoint;
2. sysid 3, a crosser: starts :data:`MULTI_CROSS_OFFSET_M` to one side of the
   route's point at :data:`MULTI_CROSS_FRACTION` and flies straight across
   it to as far on the other side at :data:`MULTI_CROSS_SPEED_M_S`, timed to
   meet the controlled drone there;
3. sysid 4, a holder: comes in from :data:`MULTI_HOLD_APPROACH_M` off the
   other side and holds :data:`MULTI_HOLD_OFFSET_M` beside the route's point
   at :data:`MULTI_HOLD_FRACTION`.

The tracking scenario's intruder flies :data:`TRACKING_BEHAVIOUR_WAYPOINTS`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gcs import thesis
from vehicle_sim.intruder import IntruderBehaviour


@dataclass(frozen=True, kw_only=True)
class IntruderSpec:
    """One intruder of an offline run: who it is, where it starts and what it flies.

    Attributes
    ----------
    sysid : int
        Its key in the mission (measurements, predicted sets).
    start_pos_ned_m : tuple of 3 floats
        Where it is when it starts flying (``intruder_head_start_s`` before step 0), NED m.
    behaviour : vehicle_sim.intruder.IntruderBehaviour
        Its path.
    """

    sysid: int
    start_pos_ned_m: tuple[float, float, float]
    behaviour: IntruderBehaviour


TRACKING_BEHAVIOUR_WAYPOINTS: tuple[tuple[float, float, float], ...] = (
    (-20.0, 8.0, -thesis.ALTITUDE_M),
    (-35.0, -5.0, -thesis.ALTITUDE_M),
    (-35.0, -25.0, -thesis.ALTITUDE_M),
)
"""Tracking scenario: the intruder's path after its start (our choice, an open S)."""

TRACKING_CRUISE_M_S = 2.0
"""Tracking scenario: the intruder's cruise speed, m/s (below the controlled drone's cap)."""

TRACKING_START_GAP_M = 3.0
"""Tracking scenario: how far behind the intruder's start the controlled drone starts, m."""

MULTI_CROSS_FRACTION = 0.25
"""Multi scenario: where along the route (0 start, 1 goal) the crosser crosses it."""

MULTI_CROSS_OFFSET_M = 21.0
"""Multi scenario: the crosser's start (and end) distance from the route, m."""

MULTI_CROSS_SPEED_M_S = 1.5
"""Multi scenario: the crosser's cruise speed, m/s (it reaches the route about
``offset / speed - head start`` = 6 s into the mission, as the controlled drone
gets there; they pass about 1.5 m apart with the 1-step delays)."""

MULTI_HOLD_FRACTION = 0.75
"""Multi scenario: where along the route the holder waits."""

MULTI_HOLD_OFFSET_M = 1.0
"""Multi scenario: how far beside the route the holder waits, m."""

MULTI_HOLD_APPROACH_M = 20.0
"""Multi scenario: how far off the route (on the crosser's end side) the holder starts, m."""

MULTI_INTRUDER_SPEED_M_S = 2.0
"""Multi scenario: the holder's cruise speed, m/s."""

MAX_BUILTIN_INTRUDERS = 3
"""Intruders :func:`multi_intruder_specs` can place."""


def _route_point(fraction: float, side_m: float) -> tuple[float, float, float]:
    """The point ``fraction`` along the thesis route, ``side_m`` to its left (NED m)."""
    start = np.array(thesis.CONTROLLED_START_NED_M)
    goal = np.array(thesis.GOAL_NED_M)
    along = goal - start
    length = float(np.linalg.norm(along[:2]))
    # unit vector perpendicular to the route in the horizontal plane (left of travel)
    perp = np.array([-along[1], along[0], 0.0]) / length
    p = start + fraction * along + side_m * perp
    return (float(p[0]), float(p[1]), float(p[2]))


def multi_intruder_specs(n: int) -> tuple[IntruderSpec, ...]:
    """The first ``n`` (1..3) intruders of the multi scenario (module notes)."""
    if not 1 <= n <= MAX_BUILTIN_INTRUDERS:
        raise ValueError(f"the built-in geometry has 1..{MAX_BUILTIN_INTRUDERS} intruders, got {n}")
    specs = [
        IntruderSpec(
            sysid=2, start_pos_ned_m=thesis.INTRUDER_START_NED_M, behaviour=IntruderBehaviour()
        ),
        IntruderSpec(
            sysid=3,
            start_pos_ned_m=_route_point(MULTI_CROSS_FRACTION, MULTI_CROSS_OFFSET_M),
            behaviour=IntruderBehaviour(
                waypoints_ned_m=(_route_point(MULTI_CROSS_FRACTION, -MULTI_CROSS_OFFSET_M),),
                cruise_m_s=MULTI_CROSS_SPEED_M_S,
            ),
        ),
        IntruderSpec(
            sysid=4,
            start_pos_ned_m=_route_point(MULTI_HOLD_FRACTION, -MULTI_HOLD_APPROACH_M),
            behaviour=IntruderBehaviour(
                waypoints_ned_m=(_route_point(MULTI_HOLD_FRACTION, -MULTI_HOLD_OFFSET_M),),
                cruise_m_s=MULTI_INTRUDER_SPEED_M_S,
            ),
        ),
    ]
    return tuple(specs[:n])
