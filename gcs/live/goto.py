r"""Leading the controlled vehicle to the mission's start before the mission (``goto_start``).

An autopilot takes off where it stands; the thesis encounter needs the vehicle at the
mission's start. :class:`GotoLeader` moves a hold setpoint from where the vehicle is to the
start in a straight line at :data:`gcs.live.config.GOTO_SPEED_M_S` (sans-I/O: the runner
hands it the clock, the vehicle's measured position and the intruders' newest measured
positions and velocities, all in the mission frame, and streams what it returns).

This is setup, not the mission: no reachable set is predicted and no MPC runs, so the
method's guarantee does not cover it. What it does instead: the lead stops advancing while
an intruder, carried at its measured velocity for :data:`LOOKAHEAD_S`, comes within
:data:`CLEARANCE_M` of the vehicle or of where the lead would be by then, and goes on once
that is clear (an intruder that crosses the way waits the vehicle out; one that flies at the
holding vehicle is not escaped). An intruder whose frame is not known yet is not seen.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from gcs.live.config import GOTO_SETTLED_M_S, GOTO_SPEED_M_S, GOTO_TOLERANCE_M

CLEARANCE_M = 3.0
"""How close an intruder's straight course may come to the vehicle or its lead, m: the
safety radius (0.6 m), the distance to stop from the lead's 1.5 m/s, and room for the
course's error over :data:`LOOKAHEAD_S`."""
LOOKAHEAD_S = 3.0
"""How far ahead the intruder's course and the lead are compared, s."""
_SAMPLES = 13


@dataclass
class GotoLeader:
    """The moving hold setpoint from ``from_m`` to ``start_m`` (module notes).

    Parameters
    ----------
    from_m, start_m : ndarray, shape (3,)
        Where the lead starts (the vehicle after take-off) and where it ends, mission NED m.
    t0_s : float
        The clock when the lead starts, s.
    """

    from_m: np.ndarray
    start_m: np.ndarray
    t0_s: float
    along_m: float = 0.0
    blocked_steps: int = 0
    """Calls at which an intruder held the lead back."""

    def __post_init__(self) -> None:
        self._t_last = self.t0_s
        gap = self.start_m - self.from_m
        self.dist_m = float(np.linalg.norm(gap))
        self._unit = gap / self.dist_m if self.dist_m > 0 else np.zeros(3)

    def _at(self, along_m: float) -> np.ndarray:
        return self.from_m + self._unit * min(self.dist_m, along_m)

    def clear(self, here_m: np.ndarray, intruders: Sequence[tuple[np.ndarray, np.ndarray]]) -> bool:
        """Whether no intruder's course comes within :data:`CLEARANCE_M` of the vehicle or
        of the advancing lead in the next :data:`LOOKAHEAD_S`."""
        ts = np.linspace(0.0, LOOKAHEAD_S, _SAMPLES)
        lead = np.array([self._at(self.along_m + GOTO_SPEED_M_S * t) for t in ts])
        for pos, vel in intruders:
            course = pos[None, :] + ts[:, None] * vel[None, :]
            near_lead = np.linalg.norm(course - lead, axis=1).min()
            near_here = np.linalg.norm(course - here_m[None, :], axis=1).min()
            if min(near_lead, near_here) < CLEARANCE_M:
                return False
        return True

    def lead(
        self,
        now_s: float,
        here_m: np.ndarray | None,
        here_vel_m_s: np.ndarray | None,
        intruders: Sequence[tuple[np.ndarray, np.ndarray]] = (),
    ) -> tuple[tuple[np.ndarray, np.ndarray], bool]:
        """The setpoint (position, velocity) at ``now_s``, and whether the vehicle is at the
        start (within :data:`GOTO_TOLERANCE_M`, slower than :data:`GOTO_SETTLED_M_S`)."""
        dt = max(0.0, now_s - self._t_last)
        self._t_last = now_s
        moving = self.along_m < self.dist_m
        if moving and (here_m is None or self.clear(here_m, intruders)):
            self.along_m = min(self.dist_m, self.along_m + GOTO_SPEED_M_S * dt)
        elif moving:
            self.blocked_steps += 1
            return (self._at(self.along_m), np.zeros(3)), False
        moving = self.along_m < self.dist_m
        vel = self._unit * GOTO_SPEED_M_S if moving else np.zeros(3)
        setpoint = (self._at(self.along_m), vel)
        if moving or here_m is None or here_vel_m_s is None:
            return setpoint, False
        slow = float(np.linalg.norm(here_vel_m_s[:2])) < GOTO_SETTLED_M_S
        there = float(np.linalg.norm(here_m[:2] - self.start_m[:2])) <= GOTO_TOLERANCE_M
        return setpoint, slow and there
