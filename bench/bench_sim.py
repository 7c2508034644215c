"""Real-time factor of the simulator's physics + autopilot at 400 Hz.

Real-time factor = simulated seconds per wall-clock second, per vehicle; for
N vehicles stepped round-robin in one process the table also gives the
aggregate (N x per-vehicle), the number that decides how many vehicles one
core can run in real time. Run ``python -m bench.bench_sim``.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from bench.cli import table_main
from gcs.thesis import CONTROLLED_START_NED_M, INTRUDER_START_NED_M
from vehicle_sim.airframe import Airframe
from vehicle_sim.autopilot import Autopilot, AutopilotConfig, FlightMode, PositionTarget
from vehicle_sim.intruder import IntruderBehaviour


def _controlled(airframe: Airframe, seed: int) -> Autopilot:
    ap = Autopilot(
        AutopilotConfig(start_in_air=True),
        airframe,
        np.array(CONTROLLED_START_NED_M),
        np.random.default_rng(seed),
    )
    ap.set_mode(FlightMode.GUIDED)
    return ap


def _intruder(airframe: Airframe, seed: int) -> Autopilot:
    beh = IntruderBehaviour(kind="random", seed=seed)
    return Autopilot(
        AutopilotConfig(role="intruder", start_in_air=True, intruder=beh),
        airframe,
        np.array(INTRUDER_START_NED_M),
        np.random.default_rng(seed),
    )


def _run(vehicles: list[Autopilot], sim_s: float, airframe: Airframe) -> float:
    """Step every vehicle round-robin for ``sim_s``; controlled ones get a 20 Hz target stream."""
    n = round(sim_s * airframe.physics_rate_hz)
    every = round(airframe.physics_rate_hz / 20.0)
    goal = np.array(CONTROLLED_START_NED_M) + np.array([10.0, -5.0, 0.0])
    target = PositionTarget(pos_ned_m=goal, yaw_rad=0.5)
    t0 = time.perf_counter()
    for i in range(n):
        stream = i % every == 0
        for ap in vehicles:
            if stream and ap.role == "controlled":
                ap.set_position_target(target)
            ap.step()
    return time.perf_counter() - t0


def rows_sim(sim_s: float = 20.0) -> list[dict[str, Any]]:
    """One row per case: vehicles, simulated and wall seconds, real-time factors, us per tick."""
    af = Airframe()
    cases: list[tuple[str, list[Autopilot]]] = [
        ("1 controlled (GUIDED)", [_controlled(af, 0)]),
        ("1 intruder (AUTO random)", [_intruder(af, 0)]),
        (
            "10 mixed round-robin",
            [_controlled(af, i) if i % 2 == 0 else _intruder(af, i) for i in range(10)],
        ),
    ]
    rows: list[dict[str, Any]] = []
    for name, vehicles in cases:
        wall = _run(vehicles, sim_s, af)
        ticks = round(sim_s * af.physics_rate_hz) * len(vehicles)
        rows.append(
            {
                "case": name,
                "vehicles": len(vehicles),
                "sim_s": sim_s,
                "wall_s": wall,
                "rtf_per_vehicle": sim_s / wall,
                "rtf_aggregate": sim_s * len(vehicles) / wall,
                "us_per_tick": 1e6 * wall / ticks,
            }
        )
    return rows


main = table_main(rows_sim, "vehicle_sim physics + autopilot at 400 Hz (real-time factor)")
"""Print the table."""


if __name__ == "__main__":
    raise SystemExit(main())
