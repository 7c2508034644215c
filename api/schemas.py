"""Request and response bodies of the HTTP API, split by direction (``...Create``/``...Public``).

Units and frames are in the field names, as in the core (``pos_ned_m``:
MAVLink LOCAL_NED, metres; ``*_ms``: milliseconds; ``*_unix``: Unix time, s).
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationInfo,
    field_validator,
    model_validator,
)

from gcs import thesis
from gcs.core.mission import (
    DEFAULT_POSITION_NOISE_M,
    Estimator,
    IntruderModel,
    MissionConfig,
    MissionKind,
    ModelName,
)
from gcs.core.mpc import SolverName, TerminalSet
from gcs.link.address import parse_address
from gcs.live.config import LIVE_MODEL, MAX_INTRUDERS, live_mission, short_horizon

MissionState = Literal[
    "pending",
    "running",
    "completed",
    "completed_with_violation",
    "stopped",
    "infeasible",
    "failed",
    "aborted",
]
"""A mission's status. ``completed_with_violation``: it ended as planned (goal reached,
tracking done) but its own measurements showed a separation below the safety radius
(``metrics.violation``, ``metrics.separation``): never reported as a plain success."""
ACTIVE_STATES: tuple[str, ...] = ("pending", "running")
Role = Literal["controlled", "intruder"]
Sysid = Field(ge=1, le=254)


class _In(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class _Out(BaseModel):
    model_config = ConfigDict(frozen=True)


class ErrorPublic(_Out):
    """Every error but 422: one clear message."""

    detail: str


# ---------------------------------------------------------------- health
class HealthPublic(_Out):
    status: Literal["ok"]
    version: str
    uptime_s: float
    listen: list[str] = Field(description="MAVLink link addresses the GCS uses")
    vehicles: int = Field(description="systems seen on the link")
    auth: bool = Field(description="mutating routes need the bearer token")


# ---------------------------------------------------------------- vehicles
class SigningPublic(_Out):
    """MAVLink 2 signing of one vehicle as the GCS sees it (the key itself is never shown)."""

    enabled: bool = Field(
        description="the GCS has a signing key (then it accepts only "
        "frames signed with it and signs everything it sends)"
    )
    key_id: str | None = Field(description="short public id of the GCS's key (not the key)")
    vehicle_signed: bool = Field(
        description="signing on and the vehicle's newest accepted frame was signed and verified"
    )
    last_frame_signed: bool | None = Field(
        description="the newest accepted frame carried a signature (unverified without a key)"
    )
    frames_verified: int = Field(ge=0, description="frames whose signature checked out")
    rejected: dict[str, int] = Field(
        description="frames claiming this sysid dropped: unsigned, bad_signature (wrong key), "
        "replay, stale_timestamp"
    )


class VehiclePublic(_Out):
    sysid: int
    role: Role | None
    autopilot: str | None
    mode: str | None
    armed: bool
    stale: bool = Field(description="no heartbeat within the stale timeout")
    link: str | None = Field(description="link address and peer it is heard on")
    pos_ned_m: list[float] | None
    vel_ned_m_s: list[float] | None
    measurement_age_s: float | None = Field(description="age of the position on our clock, s")
    downlink_ms: float | None = Field(description="measured vehicle->GCS delay, ms")
    uplink_ms: float | None = Field(description="measured GCS->vehicle delay, ms")
    rtt_ms: float | None
    loss_pct: float = Field(description="downlink loss from sequence gaps, %")
    in_mission: str | None = Field(description="id of the active mission using it")
    signing: SigningPublic
    spoof_suspected: bool = Field(
        default=False,
        description="a report it could not have made was rejected in the last 5 s: a "
        "position it could not have reached, or a stamp later than the report's arrival "
        "(forged, or corrupt; gcs.link.tracker notes (d), (e))",
    )
    implausible_reports: int = Field(
        default=0, description="position reports rejected by the reachability gate"
    )
    clock_ahead_reports: int = Field(
        default=0,
        description="reports stamped later than they arrived (rejected: the vehicle clock "
        "may run ahead of its stream by the measured link delay only)",
    )
    off_route_heartbeats: int = Field(
        default=0,
        description="heartbeats claiming this sysid from a sender other than the one its "
        "telemetry comes from (not believed)",
    )
    unconfirmed_modes: int = Field(
        default=0,
        description="heartbeats of a mode or armed state the next one did not repeat (not "
        "believed: a change counts once repeated)",
    )


class VehicleConnect(_In):
    """Connect to a vehicle at ``address`` and/or assign ``role`` to ``sysid``."""

    address: str | None = Field(
        default=None,
        max_length=200,
        description="pymavlink-style address, e.g. tcp:127.0.0.1:5760 or udpout:HOST:PORT",
    )
    sysid: int | None = Field(default=None, ge=1, le=254)
    role: Role | None = None

    @field_validator("address")
    @classmethod
    def _address(cls, v: str | None) -> str | None:
        if v is not None:
            parse_address(v)  # ValueError with the reason -> 422
        return v

    @model_validator(mode="after")
    def _something(self) -> VehicleConnect:
        if self.address is None and self.sysid is None:
            raise ValueError("give an address to connect to and/or a sysid to assign a role to")
        if (self.role is None) != (self.sysid is None):
            raise ValueError("sysid and role go together")
        return self


class VehicleRemovedPublic(_Out):
    sysid: int
    closed_links: list[str] = Field(
        description="links opened by POST /vehicles that only this vehicle used, now closed"
    )


class VehicleConnectPublic(_Out):
    connected: str | None = Field(description="the link opened, if an address was given")
    sysid: int | None
    role: Role | None


# ---------------------------------------------------------------- link
class LinkValues(_In):
    """Delay settings, numbers only (``true`` is not 1 ms); a missing field keeps its
    current value, on the GCS and on the vehicles (only the fields named are set)."""

    uplink_ms: float | None = Field(default=None, ge=0, le=10000, strict=True)
    downlink_ms: float | None = Field(default=None, ge=0, le=10000, strict=True)
    jitter_ms: float | None = Field(default=None, ge=0, le=5000, strict=True)
    loss_up_pct: float | None = Field(default=None, ge=0, le=100, strict=True)
    loss_down_pct: float | None = Field(default=None, ge=0, le=100, strict=True)


class LinkUpdate(LinkValues):
    """``PUT /link``: values for every vehicle, optionally other values per sysid."""

    per_sysid: dict[int, LinkValues] = Field(default_factory=dict)

    @field_validator("per_sysid")
    @classmethod
    def _sysids(cls, v: dict[int, LinkValues]) -> dict[int, LinkValues]:
        bad = [s for s in v if not 1 <= s <= 254]
        if bad:
            raise ValueError(f"sysids must be 1..254, got {bad}")
        return v


class LinkConfigPublic(_Out):
    uplink_ms: float
    downlink_ms: float
    jitter_ms: float
    loss_up_pct: float
    loss_down_pct: float


class LinkApplied(_Out):
    sysid: int
    simulated: bool = Field(description="answered PARAM_SET of the SIM_* parameters")
    params: dict[str, float] = Field(description="SIM_* values read back over MAVLink")
    error: str | None


class PlannerBounds(_Out):
    uplink_ms: float = Field(description="uplink bound the next mission plans with, ms")
    downlink_ms: float = Field(description="downlink bound, ms")


class LinkPublic(_Out):
    configured: LinkConfigPublic
    per_sysid: dict[int, LinkConfigPublic]
    applied: list[LinkApplied] = Field(description="which vehicles took which values")
    planner: dict[int, PlannerBounds] = Field(description="bounds by controlled sysid")


# ---------------------------------------------------------------- missions
class OriginCreate(_In):
    """A mission frame's origin (WGS84)."""

    lat_deg: float = Field(gt=-90, lt=90)
    lon_deg: float = Field(ge=-180, le=180)
    alt_amsl_m: float = Field(ge=-1000, le=20000)


class MissionCreate(_In):
    """``POST /missions``. Defaults are the thesis' (Table 3.1 goal), but for the live model and
    a horizon of the stopping time (:func:`gcs.live.config.live_mission`)."""

    kind: MissionKind
    controlled_sysid: int = Sysid
    intruder_sysids: list[int] = Field(
        min_length=1, max_length=10, description="intruders by MAVLink sysid (1 to 10)"
    )
    adsb_intruders: int = Field(
        default=0,
        ge=0,
        le=10,
        description="MPC slots for ADS-B traffic the controlled vehicle relays (0: ignore it); "
        "telemetry and ADS-B intruders together at most 10",
    )
    goal_ned_m: tuple[float, float, float] = thesis.GOAL_NED_M
    dt_s: float = Field(default=thesis.DT_S, ge=0.02, le=1.0)
    horizon_steps: int | None = Field(
        default=None,
        ge=1,
        le=60,
        description="MPC horizon, steps; default the stopping time from the speed cap "
        "(15 at dt 0.1 s); a shorter one needs allow_short_horizon",
    )
    allow_short_horizon: bool = Field(
        default=False,
        description="fly a horizon shorter than the stopping time (the thesis' 9 steps)",
    )
    estimator: Estimator = Field(
        default="delayed_state",
        description="how intruder sets are predicted: delayed_state (Algorithm 1, exact "
        "position and velocity), delayed_output (Algorithm 2, positions with bounded noise) "
        "or initial_condition (Eq. 2.2)",
    )
    position_noise_m: float | None = Field(
        default=None,
        gt=0,
        le=10,
        validate_default=True,
        description="delayed_output: radius of the ball the intruders' position noise stays "
        f"in, m (null: {DEFAULT_POSITION_NOISE_M}; a simulator's SIM_POS_NOISE of the same "
        "value is the matching pair); only with delayed_output",
    )
    model: ModelName = LIVE_MODEL
    terminal: TerminalSet = Field(
        default="none",
        description="the MPC's terminal set (thesis Eq. 3.7): none (a terminal cost only) or "
        "stop (at rest and level at the end of every plan; slower, and the horizon "
        "must hold a stop from the speed flown)",
    )
    intruder_model: IntruderModel = Field(
        default="double_integrator",
        description="the intruders' model: double_integrator (bounded acceleration) or "
        "quadrotor12 (thesis Eq. 3.16 with our airframe's input bounds: sound, but its sets "
        "grow so fast that the drone rarely finds a plan)",
    )
    solver: SolverName = Field(
        default="clarabel",
        description="the MPC's QP solver: clarabel (interior point) or daqp (dual active set, "
        "warm-started, faster a step; Clarabel solves again any step DAQP does not, counted "
        "in the metrics' solver_fallbacks)",
    )
    origin: OriginCreate | None = Field(
        default=None,
        description="the mission frame's origin; default the controlled vehicle's own EKF "
        "origin (then its positions and setpoints need no conversion)",
    )
    setpoint: Literal["auto", "pos_vel_acc", "vel_acc", "vel"] = Field(
        default="auto",
        description="what the setpoints carry; auto: velocity for ArduPilot, "
        "position + velocity + acceleration otherwise",
    )
    velocity_lead_steps: int | None = Field(
        default=None,
        ge=0,
        le=60,
        description="with velocity setpoints, send the plan's velocity this many steps past "
        "the effect step (ahead of the autopilot's own shaping), at most the horizon; null: "
        "by autopilot (2 for ArduCopter, 0 otherwise)",
    )
    guided_limits: bool = Field(
        default=True,
        description="set the autopilot's guided-mode speed and acceleration limits to the "
        "plan's for the mission (ArduPilot's WPNAV_*), its own values put back after",
    )
    goto_start: bool | None = Field(
        default=None,
        description="after take-off fly to the mission's start and hold there before the "
        "intruders are waited for (an autopilot takes off where it stands); null: on for the "
        "thesis geometry (avoidance to the thesis goal)",
    )
    safety_radius_m: float = Field(default=thesis.SAFETY_RADIUS_M, gt=0, le=100)
    uplink_ms: float | None = Field(
        default=None, ge=0, le=10000, description="uplink bound; default from /link"
    )
    downlink_ms: float | None = Field(
        default=None, ge=0, le=10000, description="downlink bound; default from /link"
    )
    timeout_s: float = Field(default=120.0, gt=0, le=3600)
    duration_s: float = Field(default=25.0, gt=0, le=3600, description="tracking length, s")
    stale_limit_s: float = Field(
        default=10.0,
        ge=1.0,
        le=600,
        description="the mission ends (failed, vehicle lost) after the controlled vehicle sent "
        "no heartbeat for this long, s; shorter link outages are held through and resumed",
    )
    position_wait_s: float = Field(
        default=90.0,
        ge=1.0,
        le=600,
        description="setup waits this long for each vehicle's first position (an autopilot's "
        "EKF: ArduCopter about 42 s after boot), s; progress lines say so every 5 s",
    )

    @field_validator("intruder_sysids")
    @classmethod
    def _intruders(cls, v: list[int]) -> list[int]:
        if any(not 1 <= s <= 254 for s in v):
            raise ValueError("intruder sysids must be 1..254")
        if len(set(v)) != len(v):
            raise ValueError("intruder sysids must be distinct")
        return v

    @field_validator("position_noise_m")
    @classmethod
    def _noise(cls, v: float | None, info: ValidationInfo) -> float | None:
        estimator = info.data.get("estimator")
        if estimator is None:  # the estimator itself was refused: that error says it
            return v
        if estimator != "delayed_output":
            if v is not None:
                raise ValueError(
                    "position_noise_m is the noise bound of the delayed_output estimator; "
                    f"{estimator} assumes exact states"
                )
            return None
        return DEFAULT_POSITION_NOISE_M if v is None else v

    @field_validator("goal_ned_m")
    @classmethod
    def _goal(cls, v: tuple[float, float, float]) -> tuple[float, float, float]:
        if any(abs(x) > 10000 or not math.isfinite(x) for x in v):
            raise ValueError("goal coordinates must be finite and within 10 km")
        return v

    @model_validator(mode="after")
    def _distinct(self) -> MissionCreate:
        if self.controlled_sysid in self.intruder_sysids:
            raise ValueError("the controlled vehicle cannot be its own intruder")
        if len(self.intruder_sysids) + self.adsb_intruders > MAX_INTRUDERS:
            raise ValueError(f"at most {MAX_INTRUDERS} intruders (telemetry + ADS-B slots)")
        mission = self.mission_config()
        short = short_horizon(mission)
        if short is not None and not self.allow_short_horizon:
            raise ValueError(f"{short}; set allow_short_horizon to fly it anyway")
        lead = self.velocity_lead_steps
        if lead is not None and lead > mission.horizon_steps:
            raise ValueError(
                f"velocity_lead_steps {lead} is beyond the horizon ({mission.horizon_steps} steps)"
            )
        return self

    def mission_config(self) -> MissionConfig:
        """What the mission is, as the core takes it (the delays and intruder count are the
        runner's to set; the horizon, unless given, the stopping time)."""
        mission = live_mission(
            kind=self.kind,
            model=self.model,
            estimator=self.estimator,
            **(
                {} if self.position_noise_m is None else {"position_noise_m": self.position_noise_m}
            ),
            terminal=self.terminal,
            intruder_model=self.intruder_model,
            solver=self.solver,
            dt_s=self.dt_s,
            safety_radius_m=self.safety_radius_m,
            goal_ned_m=self.goal_ned_m,
        )
        if self.horizon_steps is None:
            return mission
        return replace(mission, horizon_steps=self.horizon_steps)


class ProgressPublic(_Out):
    t_unix: float
    text: str


class SeparationPublic(_Out):
    min_separation_m: float = Field(description="smallest measured separation, m")
    below_safety_radius_steps: list[int] = Field(
        description="grid steps with the measured separation below the safety radius (the "
        "first 1000)"
    )
    below_safety_radius_count: int
    below_collision_steps: list[int] = Field(
        description="grid steps with it below the collision distance (the first 1000)"
    )
    below_collision_count: int


class MissionMetrics(_Out):
    step: int = 0
    min_separation_m: float | None = None
    solve_ms_median: float | None = None
    solve_ms_p99: float | None = None
    infeasible_steps: int = 0
    goal_reached: bool = False
    setpoint: str | None = Field(
        default=None, description="the setpoint content flown (pos_vel_acc, vel_acc, vel)"
    )
    velocity_lead_steps: int = Field(
        default=0, description="with vel setpoints, the plan steps their velocity led by"
    )
    tracking: dict[str, float | int | None] = Field(
        default_factory=dict,
        description="how closely the vehicle flew its commands (speed against the plan's cap, "
        "position and velocity errors); at the end",
    )
    autopilot_params: dict[str, dict[str, float | bool | None]] = Field(
        default_factory=dict,
        description="autopilot parameters set for the mission: vehicle's value before, the "
        "mission's, whether it was put back",
    )
    spoof_suspected: dict[int, int] = Field(
        default_factory=dict,
        description="position reports rejected by the reachability gate during the mission, "
        "by sysid (physically impossible: forged or broken)",
    )
    estimator_resets: dict[int, int] = Field(
        default_factory=dict,
        description="delayed-output filters started again from a measurement outside the "
        "predicted set, by sysid (noise above the bound, or a forged or mistimed report)",
    )
    solver_fallbacks: int = Field(
        default=0,
        description="steps DAQP did not solve, solved again by Clarabel (solver daqp only); "
        "at the end",
    )
    progress: list[ProgressPublic] = Field(
        default_factory=list,
        description="the runner's newest progress lines (setup waits, holds, resumes)",
    )
    violation: Literal["none", "safety_radius", "collision"] = Field(
        default="none",
        description="the worst the mission's measurements showed: a separation below the "
        "safety radius, below the collision distance (0.45 m), or none",
    )
    separation: dict[int, SeparationPublic] = Field(
        default_factory=dict,
        description="per intruder sysid: smallest measured separation and the steps below "
        "the safety radius and the collision distance; at the end",
    )


class MissionPublic(_Out):
    id: str
    kind: MissionKind
    status: MissionState
    reason: str | None
    controlled_sysid: int
    intruder_sysids: list[int]
    created_unix: float
    started_unix: float | None
    ended_unix: float | None
    uplink_ms: float = Field(description="uplink bound in force, ms")
    downlink_ms: float = Field(description="downlink bound in force, ms")
    request: MissionCreate
    metrics: MissionMetrics
    log_dir: str = Field(description="its log folder, relative to the server's data dir")


class Measurement(_Out):
    sysid: int
    pos_ned_m: list[float]
    vel_ned_m_s: list[float]
    t_unix: float = Field(description="when the vehicle measured it, our clock")
    age_s: float = Field(description="age when the step ran, s")


class HorizonStep(_Out):
    sysid: int
    plan_index: int
    target_step: int
    t_unix: float = Field(description="instant the set predicts")
    center_ned_m: list[float]
    shape_m2: list[list[float]] = Field(description="E(c, Q) = {x : (x-c)^T Q^+ (x-c) <= 1}")
    halfspace_normal: list[float] | None = Field(description="a in a^T p >= b, NED unit")
    halfspace_offset_m: float | None = Field(description="b in a^T p >= b, m")
    plan_pos_ned_m: list[float] | None = Field(description="our planned position then")


class FrameOrigin(_Out):
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float


class MissionFramePublic(_Out):
    """The local NED frame every position of a prediction is in (:mod:`gcs.link.world`)."""

    frame: str
    origin: FrameOrigin
    source: str
    owner_sysid: int | None


class PredictionsPublic(_Out):
    mission_id: str
    status: MissionState
    step: int
    t_unix: float
    own: Measurement
    intruders: list[Measurement]
    horizon: list[HorizonStep]
    own_predicted_pos_ned_m: list[float] | None
    command_pos_ned_m: list[float] | None
    goal_ned_m: list[float]
    solver_status: str | None
    solve_time_ms: float | None
    uplink_steps: int | None
    frame: MissionFramePublic | None = None
    spoof_suspected: list[int] = Field(
        default_factory=list,
        description="sysids whose position reports were rejected at this step (impossible)",
    )
    separation_m: float | None = Field(
        default=None, description="smallest measured separation to an intruder at this step, m"
    )
    below_safety_radius: list[int] = Field(
        default_factory=list,
        description="intruders whose measured separation at this step is below the safety radius",
    )
