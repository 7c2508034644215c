"""gcs/live/outcome.py: the separation tally and what counts as a violation."""

from __future__ import annotations

import math

import pytest

from gcs import thesis
from gcs.live.outcome import STEPS_KEPT, SeparationTally, violation_of

R = thesis.SAFETY_RADIUS_M
C = thesis.COLLISION_DISTANCE_M


def test_a_clean_mission_has_no_violation() -> None:
    t = SeparationTally(R)
    for k, d in enumerate([5.0, 2.0, R, 3.0]):  # exactly the radius is not below it
        assert t.add(k, {2: d, 3: d + 1.0}) == ()
    assert t.violation() == "none"
    assert t.as_dict()[2] == {
        "min_separation_m": R,
        "below_safety_radius_steps": [],
        "below_safety_radius_count": 0,
        "below_collision_steps": [],
        "below_collision_count": 0,
    }
    assert t.as_dict()[3]["min_separation_m"] == R + 1.0


def test_steps_below_each_limit_are_listed_per_intruder() -> None:
    t = SeparationTally(R)
    assert t.add(10, {2: 0.5 * (R + C), 3: 4.0}) == (2,)
    assert t.violation() == "safety_radius"
    assert t.add(11, {2: 0.9 * C, 3: 0.5 * (R + C)}) == (2, 3)
    assert t.add(12, {2: math.nan, 3: 4.0}) == ()  # a non-finite distance is not a figure
    assert t.violation() == "collision"
    d = t.as_dict()
    assert d[2]["below_safety_radius_steps"] == [10, 11]
    assert d[2]["below_collision_steps"] == [11]
    assert d[3]["below_safety_radius_steps"] == [11] and d[3]["below_collision_count"] == 0
    assert d[2]["min_separation_m"] == pytest.approx(0.9 * C)


def test_every_step_is_counted_but_only_the_first_are_listed() -> None:
    t = SeparationTally(R)
    for k in range(STEPS_KEPT + 5):
        t.add(k, {2: 0.1})
    d = t.as_dict()[2]
    assert d["below_safety_radius_count"] == STEPS_KEPT + 5
    assert d["below_safety_radius_steps"] == list(range(STEPS_KEPT))


@pytest.mark.parametrize(
    ("sep", "expected"),
    [
        (None, "none"),
        (R, "none"),
        (R - 1e-9, "safety_radius"),
        (C, "safety_radius"),
        (C - 1e-9, "collision"),
    ],
)
def test_violation_of_a_smallest_separation(sep: float | None, expected: str) -> None:
    assert violation_of(sep, R) == expected
