"""What a live mission's control loop carries from step to step (:mod:`gcs.live.runner`).

The grid (``t_origin``, ``dt_s``), the commands in flight, each intruder's recent positions,
the figures of the summary (smallest measured separation, each intruder's separation tally,
solve times, the largest uplink in steps), the tracking monitor and the reachability gate's
rejections during the loop.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from gcs.core.compensation import CommandHistory
from gcs.link.tracker import VehicleTracker
from gcs.live.outcome import SeparationTally
from gcs.live.records import MeasurementRecord, StepRecord
from gcs.live.tracking import TrackingMonitor

logger = logging.getLogger("gcs.live.runner")  # the runner's warnings, as before


@dataclass
class LoopState:
    """What the loop carries from step to step."""

    t_origin: float
    dt_s: float
    tracking: TrackingMonitor
    """Flown against commanded (:mod:`gcs.live.tracking`)."""
    separation: SeparationTally
    """Each intruder's measured separation and the steps below the limits
    (:mod:`gcs.live.outcome`)."""
    history: CommandHistory = field(default_factory=CommandHistory)
    intruder_history: dict[int, dict[int, np.ndarray]] = field(default_factory=dict)
    solve_ms: list[float] = field(default_factory=list)
    tau_u_max: int = 0
    implausible_at_start: dict[int, int] = field(default_factory=dict)
    """The tracker's rejected-report count of each mission vehicle when the loop began."""
    estimator_resets: dict[int, int] = field(default_factory=dict)
    """Delayed-output filters started again, by sysid (gcs.core.mission.EstimatorReset)."""
    solver_fallbacks: int = 0
    """Steps DAQP left to Clarabel (gcs.core.mpc.MPCResult.solver_fallback)."""
    rejected: dict[int, int] = field(default_factory=dict)
    """Reports rejected during the loop so far, by sysid (only those with any)."""

    def spoof_check(
        self, tracker: VehicleTracker, progress: Callable[[str], None]
    ) -> tuple[int, ...]:
        """The sysids with reports rejected as impossible since the last step (the first
        time for each: a warning and a progress line)."""
        flagged_before = set(self.rejected)
        flagged = self.rejected_since_last(tracker)
        for sysid in flagged:
            if sysid not in flagged_before:
                logger.warning(
                    "sysid %d: position reports it cannot have flown (spoof suspected); "
                    "planning on its accepted reports",
                    sysid,
                )
                progress(f"sysid {sysid}: spoof suspected (impossible position reports)")
        return flagged

    def separation_check(
        self, step: int, seps: dict[int, float], progress: Callable[[str], None]
    ) -> tuple[int, ...]:
        """Count the step's separations (:mod:`gcs.live.outcome`); the intruders below the
        safety radius (the first time for each: a warning and a progress line)."""
        seen = set(self.separation.below_safety)
        below = self.separation.add(step, seps)
        radius = self.separation.safety_radius_m
        for sysid in below:
            if sysid not in seen:
                logger.warning(
                    "sysid %d: measured separation %.2f m below the safety radius %.2f m",
                    sysid,
                    seps[sysid],
                    radius,
                )
                progress(
                    f"sysid {sysid}: SAFETY RADIUS VIOLATED (measured {seps[sysid]:.2f} m "
                    f"< {radius:g} m)"
                )
        return below

    def rejected_since_last(self, tracker: VehicleTracker) -> tuple[int, ...]:
        """Count the reports the tracker rejected since the last call; the sysids with any."""
        flagged = []
        for sysid, start in self.implausible_at_start.items():
            n = tracker.implausible(sysid) - start
            if n > self.rejected.get(sysid, 0):
                flagged.append(sysid)
                self.rejected[sysid] = n
        return tuple(flagged)

    def record(
        self, sysid: int, pv: np.ndarray, step: int, t_meas: float, age: float, stale: bool
    ) -> MeasurementRecord:
        """A measurement placed on this loop's grid."""
        return MeasurementRecord(
            sysid=sysid,
            pos_ned_m=pv[:3],
            vel_ned_m_s=pv[3:],
            t_unix=t_meas,
            age_s=age,
            meas_step=step,
            meas_step_t_unix=self.t_origin + step * self.dt_s,
            stale=stale,
        )

    def add(self, rec: StepRecord) -> None:
        """Count a logged step in the mission's figures (an estimator reset: a warning)."""
        self.solve_ms.append(rec.solve_time_ms)
        for r in rec.output.estimator_resets:
            self.estimator_resets[r.sysid] = self.estimator_resets.get(r.sysid, 0) + 1
            logger.warning(
                "estimator_reset: sysid %d measured %.2f m from its estimate at step %d, "
                "outside the predicted set (noise above the bound, or a forged or mistimed "
                "report); its filter starts again from the measurement",
                r.sysid,
                r.gap_m,
                r.step,
            )
