"""Typed step records of a live mission, and their JSON (the step log's line format).

The runner builds one :class:`StepRecord` per control step; the step log
(:mod:`gcs.steplog`), the service (``/predictions``, the event stream, the
mission metrics) and the viewer read it. :meth:`StepRecord.as_json` is the
line written to ``steps.jsonl``: its keys are an interface (``delaygcs
evaluate``, the viewer, users' scripts) and stay as they are.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any, Literal

import numpy as np

from gcs.core.mission import StepOutput
from gcs.core.models import POS, VEL
from gcs.link.world import MissionFrame
from gcs.live.guided import SetpointContent

CommandSource = Literal["mpc", "hold"]
"""Where a sent setpoint came from: the MPC's plan, or a hold at the measured position."""

VehicleState = Literal["engaged", "hold", "failsafe", "other"]
"""What the controlled vehicle's newest heartbeat says about the mission
(:meth:`gcs.live.supervisor.Supervisor.vehicle_state`)."""


@dataclass(frozen=True, kw_only=True, slots=True)
class MeasurementRecord:
    """One vehicle's measurement as the step used it, placed on the step grid.

    Attributes
    ----------
    sysid : int
        MAVLink sysid, or the ADS-B intruder key.
    pos_ned_m, vel_ned_m_s : ndarray, shape (3,)
        Carried back to the grid instant of ``meas_step`` at the measured velocity.
    t_unix : float
        When the vehicle measured it (our clock), s.
    age_s : float
        Its age at the step, s.
    meas_step, meas_step_t_unix
        Its grid step and that step's instant.
    stale : bool
        The vehicle's heartbeat is stale (the tracker's flag).
    """

    sysid: int
    pos_ned_m: np.ndarray
    vel_ned_m_s: np.ndarray
    t_unix: float
    age_s: float
    meas_step: int
    meas_step_t_unix: float
    stale: bool

    def as_json(self) -> dict[str, Any]:
        """The step log's measurement object: the fields by name, in their order."""
        return asdict(self)


def measured_separations(
    own: MeasurementRecord, intruders: Sequence[MeasurementRecord], dt_s: float
) -> dict[int, float]:
    """Measured distance to each intruder, m, by sysid (the smallest when a sysid is listed
    twice).

    Each intruder is carried at its measured velocity to the own measurement's grid
    step, so both positions are of the same instant.
    """
    out: dict[int, float] = {}
    for r in intruders:
        lead_s = (own.meas_step - r.meas_step) * dt_s
        d = float(np.linalg.norm(own.pos_ned_m - (r.pos_ned_m + r.vel_ned_m_s * lead_s)))
        out[r.sysid] = min(d, out.get(r.sysid, d))
    return out


@dataclass(frozen=True, kw_only=True, slots=True)
class CommandSent:
    """The setpoint sent at a step, and the input counted as in flight for it."""

    pos_ned_m: np.ndarray
    vel_ned_m_s: np.ndarray
    acc_ned_m_s2: np.ndarray
    u: np.ndarray
    source: CommandSource
    content: SetpointContent = "pos_vel_acc"
    """What the SET_POSITION_TARGET_LOCAL_NED carried (``vel_acc``: position masked out,
    ``vel``: acceleration too)."""


@dataclass(frozen=True, kw_only=True, slots=True)
class LinkState:
    """What the supervisor saw of the link and the vehicle at a step."""

    silence_s: float
    """Time since the controlled vehicle's newest heartbeat, s."""
    own_age_s: float
    """Age of the newest own measurement, s."""
    gap: bool
    """A link gap: the own state too old to plan from (the step held)."""
    mode: str | None
    """The vehicle's mode name (newest heartbeat)."""
    mode_unknown: bool
    """No heartbeat since the last gap: its mode is not known yet (the step held)."""
    vehicle: VehicleState
    resumes: int
    """Switches back to the mission mode so far."""


@dataclass(frozen=True, kw_only=True, slots=True)
class PlanningDelays:
    """The delays a step planned with, and what the link measured."""

    uplink_steps: int
    downlink_steps: int
    uplink_floor_ms: float
    downlink_floor_ms: float
    downlink_ms: float | None
    uplink_ms: float | None
    rtt_ms: float | None


@dataclass(frozen=True, kw_only=True, slots=True)
class StepRecord:
    """One control step of a live mission: what was measured, planned, sent and seen.

    Attributes
    ----------
    t_unix : float
        The step's instant (our clock), s.
    t_origin : float
        Instant of grid step 0, s; step k is at ``t_origin + k dt_s``.
    dt_s : float
    output : StepOutput
        What :meth:`gcs.core.mission.MissionCore.step` returned.
    own : MeasurementRecord
    intruders : tuple of MeasurementRecord
    command : CommandSent
    link : LinkState
    delays : PlanningDelays
    separation_m : float or None
        Smallest measured distance to an intruder at this step, each intruder carried
        at its measured velocity to the own measurement's grid step, m.
    frame : MissionFrame or None
        The local NED frame every position of the step is in (the mission frame:
        :mod:`gcs.link.world`); None for a record made without one.
    spoof_suspected : tuple of int
        Sysids whose position reports the reachability gate rejected since the step
        before (:mod:`gcs.link.tracker` notes (e)): the step planned on their accepted
        reports only.
    below_safety_radius : tuple of int
        Intruders whose measured separation at this step is below the mission's safety
        radius (:mod:`gcs.live.outcome`).
    """

    t_unix: float
    t_origin: float
    dt_s: float
    output: StepOutput
    own: MeasurementRecord
    intruders: tuple[MeasurementRecord, ...]
    command: CommandSent
    link: LinkState
    delays: PlanningDelays
    separation_m: float | None
    frame: MissionFrame | None = None
    spoof_suspected: tuple[int, ...] = ()
    below_safety_radius: tuple[int, ...] = ()

    @property
    def step(self) -> int:
        """The grid step k."""
        return self.output.step

    @property
    def solver_ok(self) -> bool:
        """The MPC's plan is the optimiser's (``MPCStatus.ok``)."""
        return self.output.status.ok

    @property
    def solve_time_ms(self) -> float:
        """The MPC's solve time, ms."""
        return 1e3 * self.output.result.solve_time_s

    def _t(self, step: int) -> float:
        return self.t_origin + step * self.dt_s

    def as_json(self) -> dict[str, Any]:
        """The step log line (arrays as numpy; :func:`gcs.steplog.jsonable` converts).

        ``own``, ``intruders``, ``link`` and ``delays`` are those records' fields by name,
        in their order: the fields of :class:`MeasurementRecord`, :class:`LinkState` and
        :class:`PlanningDelays` are step-log keys too.
        """
        out = self.output
        plan = out.result.plan_states
        cmd = self.command
        return {
            "t_unix": self.t_unix,
            "step": out.step,
            "own": self.own.as_json(),
            "intruders": [m.as_json() for m in self.intruders],
            "predicted_sets": [
                {
                    "sysid": p.sysid,
                    "t_unix": self._t(p.target_step),
                    "target_step": p.target_step,
                    "plan_index": p.plan_index,
                    "center_ned_m": p.center_ned_m,
                    "shape_m2": p.shape_m2,
                }
                for p in out.predicted_sets
            ],
            "own_predicted": {
                "t_unix": self._t(out.effect_step),
                "pos_ned_m": out.own_predicted[POS],
                "vel_ned_m_s": out.own_predicted[VEL],
            },
            "halfspaces": [{"normals": h.normals, "offsets": h.offsets} for h in out.halfspaces],
            "plan": {
                "t_unix": [self._t(out.effect_step + j) for j in range(plan.shape[0])],
                "pos_ned_m": plan[:, POS],
                "fallback": out.result.fallback,
            },
            "command": {
                "pos_ned_m": cmd.pos_ned_m,
                "vel_ned_m_s": cmd.vel_ned_m_s,
                "acc_ned_m_s2": cmd.acc_ned_m_s2,
                "u": cmd.u,
                "effect_step": out.effect_step,
                "source": cmd.source,
                "content": cmd.content,
            },
            "link": asdict(self.link),
            "solver": {
                "status": out.status.name,
                "solve_time_ms": self.solve_time_ms,
                "reason": out.result.reason,
                "solver_fallback": out.result.solver_fallback,
            },
            "delays": asdict(self.delays),
            "frame": None if self.frame is None else self.frame.as_json(),
            "spoof_suspected": list(self.spoof_suspected),
            "separation_m": self.separation_m,
            "below_safety_radius": list(self.below_safety_radius),
            "estimator_resets": [
                {"sysid": r.sysid, "step": r.step, "gap_m": r.gap_m} for r in out.estimator_resets
            ],
        }
