"""What a live mission is and how it ended: :class:`RunnerConfig`, :class:`MissionSummary`.

The behaviour these settings steer is described in :mod:`gcs.live.runner` (the loop,
link faults, the default stale limit) and :mod:`gcs.live.supervisor`.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

from gcs import thesis
from gcs.core.mission import MissionConfig, ModelName
from gcs.geo import Home
from gcs.link.address import DEFAULT_LISTEN
from gcs.link.adsb import AdsbConfig
from gcs.live.guided import SetpointChoice
from gcs.live.outcome import Violation
from gcs.validation import require_positive

MissionStatus = Literal[
    "goal_reached",
    "completed",
    "stopped",
    "vehicle_lost",
    "vehicle_failsafe",
    "mode_changed",
    "infeasible_hold",
    "timeout",
    "setup_failed",
]
LIVE_MODEL: ModelName = "double_integrator3"
"""The live runner's MPC model: a vehicle tracking position, velocity and acceleration
setpoints with its own controller is what the double integrator models, so the own-state
compensation through the commands in flight is exact for it (:mod:`gcs.live.runner`)."""

GOTO_SPEED_M_S = 1.5
"""Speed of the setpoint that leads the vehicle to its start (``goto_start``), m/s."""
GOTO_TOLERANCE_M = 0.5
"""The vehicle is at its start within this horizontal distance, m (and below
:data:`GOTO_SETTLED_M_S`)."""
GOTO_SETTLED_M_S = 0.3
"""... and slower than this, m/s."""

MAX_INTRUDERS = 10
"""Most intruders (telemetry + ADS-B slots) one mission's MPC is sized for."""


@dataclass(frozen=True, kw_only=True)
class RunnerConfig:
    """One live mission: its :class:`MissionConfig` and what only a live mission has."""

    mission: MissionConfig = field(default_factory=lambda: live_mission())  # defined below
    """What the mission is: kind, MPC model, goal, control period, horizon, estimator,
    safety radius (default :func:`live_mission`). Its delay steps and intruder count are
    set from the delays and intruders below."""
    allow_short_horizon: bool = False
    """Fly a horizon shorter than the stopping time (:attr:`MissionConfig.stopping_steps`);
    refused otherwise: the MPC would see a head-on encounter only once it can no longer
    stop short of it."""
    listen: tuple[str, ...] = (DEFAULT_LISTEN,)
    """Link addresses (``udpin:127.0.0.1:14550``, ``tcp:HOST:PORT`` ...)."""
    controlled_sysid: int = 1
    """MAVLink system id of the controlled vehicle."""
    intruder_sysids: tuple[int, ...] = (2,)
    """MAVLink system ids of the intruders."""
    uplink_ms: float = 100.0
    """Configured upper bound on the uplink delay, ms (raised to what is measured)."""
    downlink_ms: float = 100.0
    """Configured upper bound on the downlink delay, ms (raised to what is measured)."""
    altitude_m: float = thesis.ALTITUDE_M
    """Take-off altitude above home, m."""
    altitude_tolerance_m: float = 0.5
    """Take-off is done within this much below ``altitude_m``, m."""
    timeout_s: float = 120.0
    """Whole mission (setup included) gives up after this long, s."""
    duration_s: float = 25.0
    """Tracking missions end ("completed") after this long in the loop, s."""
    ack_timeout_s: float = 0.5
    """Wait for a COMMAND_ACK this long per try (``ack_retries`` tries), s, plus the delay
    bounds."""
    heartbeat_wait_s: float = 15.0
    """How long to wait for the controlled vehicle's heartbeat, s."""
    intruder_wait_s: float = 30.0
    """How long to wait for the intruders once the controlled vehicle is at the start, s."""
    position_wait_s: float = 90.0
    """How long a vehicle that is heard may take to report its first LOCAL_POSITION_NED, s:
    an autopilot sends one only once its EKF has a position (ArduCopter SITL: about 42 s
    after start)."""
    ack_retries: int = 3
    """Tries of each command that wants a COMMAND_ACK."""
    infeasible_hold_steps: int = 30
    """This many consecutive unsolved steps end the mission (infeasible-hold); the brake
    fallback flies meanwhile, so a short infeasibility during an encounter does not end it."""
    log_dir: Path | None = None
    """Where ``steps.jsonl`` and ``mission.tlog`` go."""
    adsb_intruders: int = 0
    """ADS-B traffic as intruders: this many MPC slots are reserved for the ADSB_VEHICLE
    tracks the *controlled* vehicle relays (its receiver), on top of ``intruder_sysids``;
    0 (default) ignores ADS-B. Every track with a valid velocity is an intruder; when there
    are more tracks than slots the nearest ones (to the controlled vehicle) are taken. A
    track's intruder key is :func:`gcs.link.adsb.intruder_key` of its ICAO address (never a
    MAVLink sysid). Tracks are not de-duplicated against telemetry intruders: an aircraft
    seen both ways takes an ADS-B slot and gets two predictors (conservative); list its ICAO
    in ``adsb.ignore_icao`` (or size the slots for every track) so that it does not crowd
    out another aircraft."""
    adsb: AdsbConfig = field(default_factory=AdsbConfig)
    """Acceptance of ADS-B traffic (maximum age, ignored ICAO addresses)."""
    stale_limit_s: float = 10.0
    """The controlled vehicle without a heartbeat for longer than this ends the mission
    ``vehicle_lost``, s (>= 1, one MAVLink heartbeat period). Until then the runner rides
    the outage out (:mod:`gcs.live.runner`, "Link faults"; why 10 s by default)."""
    link_gap_s: float = 0.5
    """An own measurement older than the downlink planning bound by more than this is a
    link gap: the runner holds instead of flying the MPC plan, s."""
    max_resumes: int = 5
    """How many times a mission switches a holding vehicle back to OFFBOARD/GUIDED after a
    link loss; 0 never does (a hold then ends the mission ``vehicle_failsafe``)."""
    origin: Home | None = None
    """The mission frame's origin (WGS84); None: the controlled vehicle's own EKF origin
    (:mod:`gcs.link.world`). Configured, the controlled vehicle's positions are converted
    into it too and its setpoints back into its own frame."""
    setpoint: SetpointChoice = "auto"
    """What the plan's setpoints carry: ``pos_vel_acc``, ``vel_acc``, ``vel``, or ``auto`` (by
    autopilot, :func:`gcs.live.guided.setpoint_content`)."""
    velocity_lead_steps: int | None = None
    """With ``vel`` setpoints, take the velocity from this many plan steps past the effect
    step, ahead of the autopilot's own shaping; None (default): by autopilot
    (:func:`gcs.live.guided.velocity_lead_steps`: 2 for ArduCopter, 0 otherwise)."""
    guided_limits: bool = True
    """Set the autopilot's own guided-mode limits to the plan's for the mission (ArduPilot:
    :func:`gcs.live.guided.arducopter_limits`) and put its values back after."""
    goto_start: bool | None = None
    """After take-off, fly the controlled vehicle to :attr:`start_ned_m` (horizontally, at
    :data:`GOTO_SPEED_M_S`) and hold there before the intruders are waited for, so the
    mission's encounter happens where it is planned: an autopilot takes off where it
    stands (ArduCopter at its home). None (default): for the thesis geometry only (an
    avoidance mission to :data:`gcs.thesis.GOAL_NED_M`)."""
    start_ned_m: tuple[float, float, float] = thesis.CONTROLLED_START_NED_M
    """Where ``goto_start`` flies to, mission frame NED m (its down is ignored: the vehicle
    stays at the take-off altitude)."""
    measured_delay_slack_ms: float = 20.0
    """A *measured* delay raises the planning delay past a step boundary only when it
    exceeds the boundary by more than this, ms: the echo-based uplink estimate is an
    upper bound late by up to one echo period (20 ms at the 50 Hz requested), so
    smaller excesses are the estimator's own bias, not link delay."""

    @property
    def goes_to_start(self) -> bool:
        """Whether the vehicle flies to :attr:`start_ned_m` first (``goto_start`` resolved)."""
        if self.goto_start is not None:
            return self.goto_start
        m = self.mission
        return m.kind == "avoidance" and tuple(m.goal_ned_m) == tuple(thesis.GOAL_NED_M)

    def __post_init__(self) -> None:
        if not self.listen:
            raise ValueError("RunnerConfig: at least one listen address")
        if self.controlled_sysid in self.intruder_sysids:
            raise ValueError("RunnerConfig: the controlled vehicle cannot be an intruder")
        if len(set(self.intruder_sysids)) != len(self.intruder_sysids):
            raise ValueError(f"RunnerConfig: repeated intruder sysid in {self.intruder_sysids}")
        if self.adsb_intruders < 0:
            raise ValueError("RunnerConfig: adsb_intruders must be >= 0")
        lead = self.velocity_lead_steps
        if lead is not None and (
            not isinstance(lead, int)
            or isinstance(lead, bool)
            or not 0 <= lead <= self.mission.horizon_steps
        ):
            raise ValueError(
                "RunnerConfig: velocity_lead_steps must be a whole number of steps within "
                f"0..the horizon ({self.mission.horizon_steps}), got {lead!r}"
            )
        if len(self.intruder_sysids) + self.adsb_intruders > MAX_INTRUDERS:
            raise ValueError(
                f"RunnerConfig: at most {MAX_INTRUDERS} intruders (sysids + ADS-B slots)"
            )
        require_positive(
            self, ("uplink_ms", "downlink_ms", "measured_delay_slack_ms"), allow_zero=True
        )
        if not (math.isfinite(self.stale_limit_s) and self.stale_limit_s >= 1.0):
            raise ValueError(
                f"RunnerConfig: stale_limit_s must be >= 1 s (a heartbeat period), "
                f"got {self.stale_limit_s}"
            )
        if self.max_resumes < 0:
            raise ValueError("RunnerConfig: max_resumes must be >= 0")
        require_positive(
            self,
            (
                "altitude_m",
                "timeout_s",
                "duration_s",
                "ack_timeout_s",
                "heartbeat_wait_s",
                "intruder_wait_s",
                "position_wait_s",
                "link_gap_s",
            ),
        )
        if self.ack_retries < 1 or self.infeasible_hold_steps < 1:
            raise ValueError("RunnerConfig: ack_retries and infeasible_hold_steps must be >= 1")
        short = short_horizon(self.mission)
        if short is not None and not self.allow_short_horizon:
            raise ValueError(f"RunnerConfig: {short} (allow_short_horizon to fly it anyway)")


def live_mission(**fields: Any) -> MissionConfig:
    """A live mission: the live MPC model (:data:`LIVE_MODEL`) and a horizon of the stopping
    time (:attr:`MissionConfig.stopping_steps`) unless ``fields`` say otherwise."""
    base = MissionConfig(**({"model": LIVE_MODEL} | fields))
    if "horizon_steps" in fields:
        return base
    return replace(base, horizon_steps=base.stopping_steps)


def short_horizon(mission: MissionConfig) -> str | None:
    """Why ``mission``'s horizon is too short to stop within it, or None when it is not."""
    if mission.horizon_steps >= mission.stopping_steps:
        return None
    return (
        f"horizon {mission.horizon_steps} steps is shorter than the stopping time "
        f"{mission.stopping_steps} steps (speed cap over acceleration bound)"
    )


@dataclass(frozen=True, kw_only=True)
class MissionSummary:
    """How a live mission ended (``--json`` prints :meth:`as_dict`)."""

    status: MissionStatus
    reason: str
    goal_reached: bool
    min_separation_m: float | None
    """Smallest *measured* separation (telemetry aligned on the grid), m."""
    steps: int
    mission_time_s: float
    """Time in the control loop, s."""
    infeasible_steps: int
    solve_ms_median: float | None
    solve_ms_p99: float | None
    uplink_steps_max: int
    measured_delays_ms: dict[str, float | None] = field(default_factory=dict)
    hold_steps: int = 0
    """Steps that streamed a hold instead of the MPC plan (link gap, vehicle holding)."""
    resumes: int = 0
    """Attempts to switch the holding vehicle back to the mission mode (each acknowledged
    with retries, :meth:`MissionRunner._command`)."""
    longest_silence_s: float = 0.0
    """Longest the controlled vehicle went without a heartbeat during the loop, s."""
    setpoint: str | None = None
    """The setpoint content flown (:data:`gcs.live.guided.SetpointContent`)."""
    velocity_lead_steps: int = 0
    """The velocity lead flown with ``vel`` setpoints, steps
    (:attr:`RunnerConfig.velocity_lead_steps`)."""
    tracking: dict[str, float | int | None] = field(default_factory=dict)
    """How closely the vehicle flew its commands (:class:`gcs.live.tracking.TrackingSummary`)."""
    autopilot_params: dict[str, dict[str, float | bool | None]] = field(default_factory=dict)
    """Parameters set for the mission: ``{name: {"vehicle": its value before, "mission":
    the value flown, "restored": whether its value was put back}}``."""
    spoof_suspected: dict[int, int] = field(default_factory=dict)
    """Position reports rejected by the reachability gate during the loop, by sysid (only
    the sysids with any): physically impossible reports, forged or broken."""
    violation: Violation = "none"
    """The worst the mission's own measurements showed (:mod:`gcs.live.outcome`): a
    separation below the safety radius or the collision distance, or none. A mission that
    reached its goal with a violation is no plain success: ``delaygcs run`` exits 1."""
    estimator_resets: dict[int, int] = field(default_factory=dict)
    """Delayed-output filters started again from a measurement outside the predicted set,
    by sysid (only those with any; :class:`gcs.core.mission.EstimatorReset`)."""
    solver_fallbacks: int = 0
    """Steps the configured solver DAQP did not solve, solved again by Clarabel
    (``solver="daqp"`` only; :attr:`gcs.core.mpc.MPCResult.solver_fallback`)."""
    separation: dict[int, dict[str, Any]] = field(default_factory=dict)
    """Per intruder: the smallest measured separation and the steps below the safety radius
    and the collision distance (:meth:`gcs.live.outcome.SeparationTally.as_dict`)."""

    def as_dict(self) -> dict[str, Any]:
        """The summary as a JSON-ready dict (the fields by name, in their order)."""
        return asdict(self)
