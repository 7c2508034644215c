"""The thesis experiment (Table 3.1) made physical: the named defaults every runner shares.

The thesis (Han 2020, §3.3.1, Table 3.1) is planar and treats the drones as
points: controlled start ``x0c = [-0.5, 2]``, terminal position
``xNc = [-20.5, -18]``, intruder start ``x0uc = [0, 2]``, MPC horizon 9. It
gives no time step, disturbance bound or intruder path. Our stated choices:

* planar axes map x -> north, y -> east, flown at a fixed altitude
  (:data:`ALTITUDE_M` above home, i.e. ``d = -ALTITUDE_M``);
* the geometry is scaled uniformly by :data:`SCALE` = 4: at the thesis' own
  scale the drones start 0.5 m apart, which is inside any physically sound
  reachable set of a real quadrotor grown by its safety radius, so the
  problem would be infeasible from the first step;
* ``dt`` = 0.1 s, so the thesis' delays of 1 to 4 steps are 100 to 400 ms;
* the intruder flies ahead along the controlled drone's route and holds
  position just beside its midpoint, so the controlled drone must pass it
  (the thesis' Fig. 3.4 shows an encounter but not the intruder's path); a
  hovering intruder still has reachable sets that grow with the delay, so the
  detour grows with it;
* accelerations are bounded as a small quadrotor's tilt and thrust limits
  allow; the controlled drone's speed is capped so the mission lasts well under
  a minute.

The same numbers drive the offline scenarios (:mod:`gcs.experiments.scenarios`), the
simulator's default scenario (:mod:`vehicle_sim`) and the end-to-end missions.
"""

from __future__ import annotations

SCALE = 4.0
"""Uniform scale applied to Table 3.1's positions (dimensionless)."""

ALTITUDE_M = 10.0
"""Flight altitude above home, m (NED down = -ALTITUDE_M)."""

DT_S = 0.1
"""Control period, s."""

HORIZON_STEPS = 9
"""MPC horizon, steps (Table 3.1)."""


def _ned(x: float, y: float) -> tuple[float, float, float]:
    return (SCALE * x, SCALE * y, -ALTITUDE_M)


CONTROLLED_START_NED_M = _ned(-0.5, 2.0)
"""Controlled drone's start, NED m (Table 3.1 x0c, scaled)."""

GOAL_NED_M = _ned(-20.5, -18.0)
"""Controlled drone's terminal position, NED m (Table 3.1 xNc, scaled)."""

INTRUDER_START_NED_M = _ned(0.0, 2.0)
"""Intruder's start, NED m (Table 3.1 x0uc, scaled)."""

INTRUDER_HOLD_OFFSET_M = 0.5
"""How far beside the controlled drone's straight route the intruder holds, m."""


def _beside_route_midpoint() -> tuple[float, float, float]:
    n0, e0, d0 = CONTROLLED_START_NED_M
    n1, e1, _ = GOAL_NED_M
    mid_n, mid_e = 0.5 * (n0 + n1), 0.5 * (e0 + e1)
    length = ((n1 - n0) ** 2 + (e1 - e0) ** 2) ** 0.5
    # unit vector perpendicular to the route, towards the intruder's start side
    perp_n, perp_e = -(e1 - e0) / length, (n1 - n0) / length
    return (
        mid_n + INTRUDER_HOLD_OFFSET_M * perp_n,
        mid_e + INTRUDER_HOLD_OFFSET_M * perp_e,
        d0,
    )


INTRUDER_WAYPOINTS_NED_M: tuple[tuple[float, float, float], ...] = (_beside_route_midpoint(),)
"""Intruder's path after its start, NED m: it flies ahead along the controlled
drone's route and holds position :data:`INTRUDER_HOLD_OFFSET_M` beside the
route's midpoint, so the controlled drone must pass it (our choice; see module
notes)."""

INTRUDER_HEAD_START_S = 8.0
"""How long the intruder has been flying when the mission starts, s: in the
live system the controlled drone first arms and takes off, which takes about this
long; the offline scenarios start the intruder as far ahead."""

INTRUDER_CRUISE_M_S = 4.0
"""Intruder cruise speed along its waypoints, m/s."""

INTRUDER_MAX_ACC_H_M_S2 = 2.0
"""Bound on the intruder's horizontal acceleration, m/s^2 -- the bound its
reachable sets assume; the simulated intruder never exceeds it."""

INTRUDER_MAX_ACC_V_M_S2 = 1.0
"""Bound on the intruder's vertical acceleration, m/s^2."""

CONTROLLED_MAX_SPEED_M_S = 3.0
"""Speed cap of the controlled drone in the MPC, m/s."""

SAFETY_RADIUS_M = 0.6
"""Safety radius around the intruder's predicted set, m: two 0.225 m-arm
airframes (0.45 m rotor-tip to centre each, with guards) and a margin."""

COLLISION_DISTANCE_M = 0.45
"""Centre-to-centre distance below which two of our airframes touch, m
(two 0.225 m arms, :class:`gcs.core.models.QuadrotorParams`)."""
