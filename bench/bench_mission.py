"""The whole ``mission.step`` (prediction + half-spaces + MPC) timed in the offline closed loop.

Each row is one thesis avoidance run (delays 1-4 steps both ways, 12-state
model, horizon 9 as Table 3.1 and also N = 20): the wall time of every
:meth:`gcs.core.mission.MissionCore.step` call, median and p99, against the
Clarabel solve time inside it. Target: p99 <= 2 ms.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from bench.cli import table_main
from gcs.core.mission import MissionConfig, MissionCore, StepOutput
from gcs.experiments import loop


class _TimedCore(MissionCore):
    times_ms: list[float]

    def __init__(self, config: MissionConfig | None = None) -> None:
        super().__init__(config)
        self.times_ms = []

    def step(self, *args: Any, **kwargs: Any) -> StepOutput:
        t0 = time.perf_counter()
        out = super().step(*args, **kwargs)
        self.times_ms.append(1e3 * (time.perf_counter() - t0))
        return out


def rows_mission(horizons: tuple[int, ...] = (9, 20)) -> list[dict[str, Any]]:
    """One row per (delay, horizon): step median/p99/max in ms and the solve share."""
    rows: list[dict[str, Any]] = []
    original_core = loop.MissionCore
    original_cfg = loop.MissionConfig
    try:
        for n_h in horizons:
            cores: list[_TimedCore] = []

            def make(config: MissionConfig, cores: list[_TimedCore] = cores) -> _TimedCore:
                core = _TimedCore(config)
                cores.append(core)
                return core

            def cfg(n_h: int = n_h, **kw: Any) -> MissionConfig:
                return original_cfg(horizon_steps=n_h, **kw)

            loop.MissionCore = make  # type: ignore[assignment,misc]
            loop.MissionConfig = cfg  # type: ignore[assignment,misc]
            for d in (1, 2, 3, 4):
                result = loop.run_avoidance(d, d)
                t = np.array(cores[-1].times_ms)
                rows.append(
                    {
                        "delay_steps": d,
                        "N": n_h,
                        "steps": int(t.size),
                        "step_ms_median": float(np.median(t)),
                        "step_ms_p99": float(np.percentile(t, 99)),
                        "step_ms_max": float(t.max()),
                        "solve_ms_median": result.metrics["solve_ms_median"],
                        "p99_target_2ms": "pass" if np.percentile(t, 99) <= 2.0 else "FAIL",
                    }
                )
    finally:
        loop.MissionCore = original_core  # type: ignore[misc]
        loop.MissionConfig = original_cfg  # type: ignore[misc]
    return rows


main = table_main(rows_mission, "mission.step in the offline avoidance loop (ms)")
"""Print the table."""


if __name__ == "__main__":
    raise SystemExit(main())
