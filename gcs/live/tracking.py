r"""Does the vehicle fly the plan? The live mission's tracking monitor (sans-I/O).

Each step's command is the plan's state :math:`x_0` at its effect step :math:`k+\tau_u`
(:meth:`gcs.core.mission.MissionCore.step`): where and how fast the vehicle should be when
the command lands. When a measurement of the vehicle for grid step :math:`m` arrives, it
is compared with the command whose effect step was :math:`m`:

* position error :math:`\lVert p_m - \hat p_m \rVert` and velocity error
  :math:`\lVert v_m - \hat v_m \rVert`;
* measured horizontal speed :math:`\lVert v_{ne,m} \rVert` against the plan's horizontal
  cap :math:`\sqrt2\,v_{max}` (the norm bound of the per-axis box,
  :meth:`gcs.core.mpc.config.MPCConfig.bounds`); a step above the cap by more than
  :data:`OVER_CAP` is counted.

Holds are commands too (a hold is planned to be flown at rest where it was sent). A
measured step without a command for it (the first :math:`\tau_u` steps, gaps in the grid)
is not compared.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

OVER_CAP = 0.10
"""A measured horizontal speed above the cap by more than this fraction is counted."""
_KEEP_STEPS = 400
"""Commands kept for comparison, steps (40 s at 10 Hz: far more than any delay)."""


@dataclass(frozen=True, kw_only=True, slots=True)
class TrackingSummary:
    """How closely the vehicle flew its commands over a mission (``tracking`` in the summary)."""

    compared_steps: int
    cap_h_m_s: float
    """The plan's horizontal speed cap, m/s."""
    max_speed_h_m_s: float | None
    """Largest measured horizontal speed, m/s."""
    over_cap_steps: int
    """Measured steps faster than the cap by more than :data:`OVER_CAP`."""
    max_pos_error_m: float | None
    rms_pos_error_m: float | None
    max_vel_error_m_s: float | None

    def as_dict(self) -> dict[str, float | int | None]:
        return asdict(self)


class TrackingMonitor:
    """Accumulates the comparisons of the module docstring over one mission.

    Parameters
    ----------
    cap_h_m_s : float
        The plan's horizontal speed cap, m/s.
    """

    def __init__(self, cap_h_m_s: float) -> None:
        if not (math.isfinite(cap_h_m_s) and cap_h_m_s > 0):
            raise ValueError(f"TrackingMonitor: cap_h_m_s must be > 0, got {cap_h_m_s}")
        self.cap_h_m_s = float(cap_h_m_s)
        self._planned: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._seen: set[int] = set()
        self._pos_err: list[float] = []
        self._vel_err: list[float] = []
        self._max_speed: float | None = None
        self._over = 0

    def commanded(self, effect_step: int, pos_ned_m: np.ndarray, vel_ned_m_s: np.ndarray) -> None:
        """The command that should hold at grid step ``effect_step`` (position m, velocity m/s)."""
        self._planned[effect_step] = (np.array(pos_ned_m, float), np.array(vel_ned_m_s, float))
        for old in [s for s in self._planned if s < effect_step - _KEEP_STEPS]:
            del self._planned[old]

    def measured(self, step: int, pos_ned_m: np.ndarray, vel_ned_m_s: np.ndarray) -> None:
        """The vehicle's measured state for grid step ``step``; each step is counted once."""
        if step in self._seen:
            return
        self._seen.add(step)
        self._seen.difference_update([s for s in self._seen if s < step - _KEEP_STEPS])
        vel = np.asarray(vel_ned_m_s, float)
        speed = float(np.hypot(vel[0], vel[1]))
        self._max_speed = speed if self._max_speed is None else max(self._max_speed, speed)
        if speed > (1.0 + OVER_CAP) * self.cap_h_m_s:
            self._over += 1
        plan = self._planned.get(step)
        if plan is None:
            return
        self._pos_err.append(float(np.linalg.norm(np.asarray(pos_ned_m, float) - plan[0])))
        self._vel_err.append(float(np.linalg.norm(vel - plan[1])))

    def summary(self) -> TrackingSummary:
        pos = np.array(self._pos_err)
        return TrackingSummary(
            compared_steps=pos.size,
            cap_h_m_s=self.cap_h_m_s,
            max_speed_h_m_s=self._max_speed,
            over_cap_steps=self._over,
            max_pos_error_m=float(pos.max()) if pos.size else None,
            rms_pos_error_m=float(np.sqrt(np.mean(pos**2))) if pos.size else None,
            max_vel_error_m_s=max(self._vel_err) if self._vel_err else None,
        )
