"""gcs/live/goto.py with a fake clock: the lead to the start, held back while an intruder's
course comes near."""

from __future__ import annotations

import numpy as np
import pytest

from gcs.live.config import GOTO_SPEED_M_S
from gcs.live.goto import CLEARANCE_M, GotoLeader

DT = 0.1


def _fly(leader: GotoLeader, intruder_at: object = None, steps: int = 200) -> list[np.ndarray]:
    """The lead over ``steps`` calls, the vehicle exactly on it; ``intruder_at(t)`` ->
    (pos, vel) or None."""
    leads = []
    here = leader.from_m.copy()
    for k in range(1, steps + 1):
        t = leader.t0_s + k * DT
        intr = intruder_at(t) if callable(intruder_at) else None
        (pos, _vel), done = leader.lead(t, here, np.zeros(3), [] if intr is None else [intr])
        leads.append(pos)
        here = pos
        if done:
            break
    return leads


def test_the_lead_runs_straight_to_the_start_at_its_speed() -> None:
    leader = GotoLeader(
        from_m=np.array([0.0, 0.0, -10.0]), start_m=np.array([-2.0, 8.0, -10.0]), t0_s=0.0
    )
    leads = _fly(leader)
    steps = np.linalg.norm(np.diff(np.array(leads), axis=0), axis=1)
    assert steps.max() <= GOTO_SPEED_M_S * DT + 1e-9
    np.testing.assert_allclose(leads[-1], [-2.0, 8.0, -10.0])
    assert len(leads) == pytest.approx(leader.dist_m / (GOTO_SPEED_M_S * DT), abs=2)
    assert leader.blocked_steps == 0


def test_an_intruder_crossing_the_way_holds_the_lead_back_until_it_passed() -> None:
    """The thesis intruder departing from beside the start across the way there (as ArduCopter
    SITL met it): the lead waits, never closer to the intruder than the clearance, then goes on."""
    leader = GotoLeader(
        from_m=np.array([0.0, 0.0, -10.0]), start_m=np.array([-2.0, 8.0, -10.0]), t0_s=0.0
    )
    v = np.array([-2.0, -2.0, 0.0])

    def intruder(t: float) -> tuple[np.ndarray, np.ndarray]:
        depart = 2.0  # hovers at (0, 8) until then, then flies south-west at 2.8 m/s
        if t < depart:
            return np.array([0.0, 8.0, -10.0]), np.zeros(3)
        return np.array([0.0, 8.0, -10.0]) + v * (t - depart), v

    leads = _fly(leader, intruder, steps=400)
    assert leader.blocked_steps > 0
    np.testing.assert_allclose(leads[-1], [-2.0, 8.0, -10.0])
    gaps = [float(np.linalg.norm(p - intruder(0.0 + (k + 1) * DT)[0])) for k, p in enumerate(leads)]
    assert min(gaps) >= CLEARANCE_M - GOTO_SPEED_M_S * DT


def test_an_intruder_far_away_changes_nothing() -> None:
    leader = GotoLeader(from_m=np.zeros(3), start_m=np.array([5.0, 0.0, 0.0]), t0_s=0.0)
    away = (np.array([0.0, 30.0, 0.0]), np.array([0.0, 3.0, 0.0]))
    _fly(leader, lambda t: away)
    assert leader.blocked_steps == 0
