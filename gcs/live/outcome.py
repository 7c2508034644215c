"""What a mission's own measurements say about its safety: the outcome no summary may hide.

Each control step the runner measures the distance from the controlled vehicle to every
intruder (:func:`gcs.live.records.measured_separations`, both carried to the same instant).
:class:`SeparationTally` keeps, per intruder, the smallest of those distances and the steps
at which it fell below the safety radius (the separation the method guarantees, thesis
§3.2: the controlled drone stays out of every predicted set grown by that radius) or below
the collision distance (:data:`gcs.thesis.COLLISION_DISTANCE_M`: the airframes touch).
:meth:`SeparationTally.violation` is the worst of them, and a mission that ends as planned
with a violation is not reported as a plain success (``completed_with_violation`` in the
API, a non-zero exit of ``delaygcs run``).

The distances are *measured*: telemetry of both vehicles, aligned in time. Against the
truth (a simulator's) ``delaygcs evaluate`` reports the true separation beside them.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

from gcs import thesis

Violation = Literal["none", "safety_radius", "collision"]
"""The worst a mission's measurements showed: nothing, a separation below the safety
radius, or one below the collision distance."""


def violation_of(
    min_separation_m: float | None,
    safety_radius_m: float,
    collision_distance_m: float = thesis.COLLISION_DISTANCE_M,
) -> Violation:
    """The violation a smallest separation is (None: nothing measured, so none)."""
    if min_separation_m is None:
        return "none"
    if min_separation_m < collision_distance_m:
        return "collision"
    return "safety_radius" if min_separation_m < safety_radius_m else "none"


STEPS_KEPT = 1000
"""Steps listed per intruder and kind of violation (all are counted)."""


@dataclass
class SeparationTally:
    """Per-intruder smallest measured separation and the steps below each limit.

    Parameters
    ----------
    safety_radius_m : float
        The mission's safety radius (:attr:`gcs.core.mission.MissionConfig.safety_radius_m`).
    collision_distance_m : float
        Centre distance at which the airframes touch.
    """

    safety_radius_m: float
    collision_distance_m: float = thesis.COLLISION_DISTANCE_M
    min_m: dict[int, float] = field(default_factory=dict)
    below_safety: dict[int, list[int]] = field(default_factory=dict)
    below_collision: dict[int, list[int]] = field(default_factory=dict)
    counts: dict[int, list[int]] = field(default_factory=dict)
    """Per intruder: [steps below the safety radius, steps below the collision distance]."""

    def add(self, step: int, separations_m: Mapping[int, float]) -> tuple[int, ...]:
        """Count one step's measured separations; the intruders below the safety radius."""
        below = []
        for sysid, d in separations_m.items():
            if not math.isfinite(d):
                continue
            old = self.min_m.get(sysid)
            self.min_m[sysid] = d if old is None else min(old, d)
            count = self.counts.setdefault(sysid, [0, 0])
            if d < self.safety_radius_m:
                below.append(sysid)
                count[0] += 1
                steps = self.below_safety.setdefault(sysid, [])
                if len(steps) < STEPS_KEPT:
                    steps.append(step)
            if d < self.collision_distance_m:
                count[1] += 1
                steps = self.below_collision.setdefault(sysid, [])
                if len(steps) < STEPS_KEPT:
                    steps.append(step)
        return tuple(below)

    @property
    def min_overall_m(self) -> float | None:
        """The smallest measured separation to any intruder, m (None: none measured)."""
        return min(self.min_m.values()) if self.min_m else None

    def violation(self) -> Violation:
        """The worst the measurements showed."""
        if any(c[1] for c in self.counts.values()):
            return "collision"
        if any(c[0] for c in self.counts.values()):
            return "safety_radius"
        return "none"

    def as_dict(self) -> dict[int, dict[str, Any]]:
        """``{sysid: {"min_separation_m", "below_safety_radius_steps" (the first
        :data:`STEPS_KEPT`), "below_safety_radius_count", "below_collision_steps",
        "below_collision_count"}}``, by sysid."""
        return {
            sysid: {
                "min_separation_m": self.min_m[sysid],
                "below_safety_radius_steps": list(self.below_safety.get(sysid, ())),
                "below_safety_radius_count": self.counts[sysid][0],
                "below_collision_steps": list(self.below_collision.get(sysid, ())),
                "below_collision_count": self.counts[sysid][1],
            }
            for sysid in sorted(self.min_m)
        }
