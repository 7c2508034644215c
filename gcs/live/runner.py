r"""The live mission: ``MissionCore.step`` (:mod:`gcs.core.mission`) on the ``dt`` grid over
real MAVLink.

The runner does no math of its own. It moves datagrams (:mod:`gcs.link.transport`),
decodes them (:mod:`gcs.link.codec`), keeps each vehicle's newest state and the
measured delays (:mod:`gcs.link.tracker`) and, every ``dt_s``, hands the core
the newest measurements placed on the step grid by their *age*:

* GCS step :math:`k` runs at :math:`t_k = t_0 + k\,\Delta t` (our clock);
* a measurement taken at vehicle time :math:`t_m` (mapped to our clock by the
  tracker) is given the step :math:`m = k - \lceil (t_k - t_m)/\Delta t \rceil`
  -- conservative: the set predictor then grows the set over at least the
  true age. Its position is carried back from :math:`t_m` to :math:`t_0 +
  m\,\Delta t` at the measured velocity (an error of at most
  :math:`\tfrac12 a_{max} \Delta t^2`, well inside the extra step of growth);
* planning delays (ARCHITECTURE.md "Delay compensation"): the uplink bound is
  :math:`\tau_u = \lceil \max(\tau_u^{cfg}, \hat\tau_u)/\Delta t \rceil` with
  :math:`\hat\tau_u` what the tracker measures from the echoed setpoints;
* the commands in flight are the MPC inputs sent (:class:`gcs.core.compensation.CommandHistory`).
  The vehicle follows the setpoints with its own controller, so that
  compensation is exact only for the model the MPC uses; the double-integrator
  model (input = acceleration, state = position and velocity) is the one that
  matches a vehicle tracking position + velocity + acceleration setpoints, and
  is the default here.

Vehicle control follows what real autopilots need: GCS heartbeat
1 Hz as sysid 255, streams requested with MAV_CMD_SET_MESSAGE_INTERVAL, a valid
LOCAL_POSITION_NED before arming, take-off right after arming, PX4's OFFBOARD
only with the setpoint stream running (ArduPilot: GUIDED), every command
acknowledged with retries. The mission ends with a reason (goal reached,
duration elapsed, stopped, vehicle lost, vehicle failsafe, mode changed,
infeasible-hold, timeout) and the vehicle is left holding position (unless it
is landing or returning on its own failsafe, which is never overridden).

Link faults: loss, gaps and cuts
-------------------------------------------
The runner keeps stepping while the controlled vehicle is silent, for up to
:attr:`RunnerConfig.stale_limit_s` without a heartbeat; past it the mission
ends ``vehicle_lost``. Meanwhile every measurement is placed on the grid by its
*true* age, so an intruder's sets grow with the silence (thesis Alg. 1 from
the newest measurement) and the own state is never taken as fresh:

* *link gap*: the newest own measurement is older than the downlink planning
  bound by more than :attr:`RunnerConfig.link_gap_s`. The MPC plan would start
  from a state that old through commands that may never have arrived, so it is
  not flown: the runner streams a hold at the newest measured position
  (velocity and acceleration 0, logged as ``command.source = "hold"``) and
  counts the commands in flight as zero input. It neither counts such steps as
  infeasible (nothing is planned to be flown) nor ends the mission for them.
  The vehicle does the same by itself: without setpoints it holds after its
  setpoint timeout (PX4 1 s, ArduPilot 3 s, the simulator's ``FS_SP_TIMEOUT``).
* *resume*: the link is back when the own measurement is fresh again; the hold
  goes on until a heartbeat received after the gap tells the vehicle's mode
  (one from before may be out of date). If the vehicle is still in the mission
  mode (ArduPilot GUIDED holds in GUIDED) the MPC takes over at that step. If it
  reports a *hold* mode (PX4 AUTO.LOITER,
  ArduCopter LOITER/BRAKE: the setpoint-timeout hold, or the first stage of the
  GCS-heartbeat failsafe, which our heartbeat clears) the runner streams the
  hold, sends its heartbeat (so the vehicle's GCS failsafe has heard it), switches
  the vehicle back to OFFBOARD/GUIDED (acknowledged, in the background) and
  resumes; at most :attr:`RunnerConfig.max_resumes` times. The same applies when
  the vehicle's heartbeat failsafe alone (lossy uplink) made it hold. An operator
  who wants the vehicle to stay put stops the mission or picks another mode
  (which ends it ``mode_changed``), or sets ``max_resumes`` to 0.
* *failsafe*: a vehicle found landing or returning (LAND, RTL, AUTO.LAND,
  AUTO.RTL) or disarmed ends the mission ``vehicle_failsafe``; any other mode
  (a pilot or another GCS took over) ends it ``mode_changed``. The runner does
  not fight either: no mode command, no hold stream afterwards.

Default stale limit, 10 s: a bit above the time after which a vehicle's GCS
failsafe has acted by itself -- the simulator holds after ``FS_GCS_TIMEOUT``
3 s and lands ``FS_GCS_LAND_S`` 5 s later (8 s), ArduCopter's
``FS_GCS_TIMEOUT`` is 5 s (``ArduCopter/Parameters.cpp``), PX4's ``COM_DL_LOSS_T``
10 s (``src/modules/commander/commander_params.yaml``). A shorter outage is
ridden out and resumed (a 5 s cut leaves the simulator holding, not landing);
after a longer one the vehicle has landed or returned, and there is nothing to
resume. It is also long enough that heartbeat loss alone does not end a
mission on a lossy link: at 30 % loss and a 1 Hz heartbeat, 10 lost in a row
has probability :math:`0.3^{10} \approx 6\cdot10^{-6}` per beat (the tracker's
own 3 s ``stale`` flag, :class:`gcs.link.tracker.TrackerConfig`, stays what the
API shows).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from gcs.core.compensation import SentCommand
from gcs.core.mission import (
    IntruderMeasurement,
    MissionCore,
    OwnMeasurement,
)
from gcs.core.models import ATT, POS, RATES, VEL
from gcs.link.adsb import AdsbTable, AdsbTrack
from gcs.link.events import AdsbVehicle
from gcs.link.tlog import TlogWriter
from gcs.link.tracker import VehicleSnapshot
from gcs.link.world import MissionFrame
from gcs.live.config import (
    GOTO_SPEED_M_S,
    GOTO_TOLERANCE_M,
    MissionStatus,
    MissionSummary,
    RunnerConfig,
)
from gcs.live.goto import GotoLeader
from gcs.live.grid import delay_steps, forward_filled, measurement_step
from gcs.live.ground_link import GroundLink
from gcs.live.guided import (
    SetpointContent,
    sent_velocity,
    setpoint_content,
    velocity_lead_steps,
)
from gcs.live.loop_state import LoopState
from gcs.live.outcome import SeparationTally
from gcs.live.records import (
    CommandSent,
    LinkState,
    MeasurementRecord,
    PlanningDelays,
    StepRecord,
    measured_separations,
)
from gcs.live.supervisor import End, Supervisor, SupervisorConfig, Watch
from gcs.live.tracking import TrackingMonitor
from gcs.live.vehicle_requests import SetupError, VehicleRequests
from gcs.steplog import StepLogWriter, jsonable

logger = logging.getLogger(__name__)

RecordHandler = Callable[[StepRecord, dict[str, Any]], None]
"""Called with each step's record and its step-log line (JSON-ready)."""

_SILENT_AFTER_S = 1.0
"""An intruder whose newest measurement is older than this is reported silent, s."""


class MissionRunner(VehicleRequests):
    """Fly one mission (see the module docstring). ``await runner.run()`` returns the summary.

    Parameters
    ----------
    config : RunnerConfig
    progress : callable(str), optional
        Receives one human-readable line per second of flight (the CLI prints them).
    clock : callable
        Our clock, Unix s (shared with the links and the tracker).
    signing_key : bytes, optional
        32-byte MAVLink 2 signing key: sign every command, accept only telemetry
        signed with it (:mod:`gcs.link.signing`; :meth:`run`'s links and codec).
    """

    def __init__(
        self,
        config: RunnerConfig,
        *,
        progress: Callable[[str], None] | None = None,
        clock: Callable[[], float] = time.time,
        signing_key: bytes | None = None,
        ground: GroundLink | None = None,
    ) -> None:
        self.config = config
        self._progress = progress or (lambda _line: None)
        self._clock = clock
        self._owns_ground = ground is None
        self.ground = (
            ground
            if ground is not None
            else GroundLink(config.listen, clock=clock, signing_key=signing_key)
        )
        """The links, codec and tracker this mission flies on: its own for :meth:`run`,
        a service's when it is given one."""
        dt_s = config.mission.dt_s
        self.mission_config = replace(
            config.mission,
            uplink_steps=delay_steps(config.uplink_ms, None, dt_s),
            downlink_steps=delay_steps(config.downlink_ms, None, dt_s),
            n_intruders=max(1, len(config.intruder_sysids) + config.adsb_intruders),
        )
        self.adsb = AdsbTable(config.adsb)
        """ADS-B traffic relayed by the controlled vehicle (fed when ``adsb_intruders`` > 0)."""
        self._floors_ms = (config.uplink_ms, config.downlink_ms)
        self.dt_s = self.mission_config.dt_s
        self._steplog: StepLogWriter | None = None
        self._on_record: RecordHandler | None = None
        self._stop = asyncio.Event()
        self._hold_sp: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self.frame: MissionFrame | None = None
        """The mission frame, fixed at setup: the controlled vehicle's own local frame (its
        positions and setpoints then pass unchanged), or the configured origin's
        (:attr:`RunnerConfig.origin`); every vehicle is placed in it."""
        self._boot_t0 = clock()
        self._autopilot: int | None = None
        self._mode_set_rx_s = -math.inf
        """When the last mission-mode change was acknowledged (our clock)."""
        self._resume_task: asyncio.Task[None] | None = None
        self._supervisor: Supervisor | None = None
        self._speed_cap_m_s = self.mission_config.mpc_config().max_speed_m_s
        """The plan's per-axis speed cap, m/s."""
        self._content: SetpointContent = "pos_vel_acc"
        """What the plan's setpoints carry (chosen at setup, :mod:`gcs.live.guided`)."""
        self._vel_lead_steps = 0  # chosen at setup (gcs.live.guided.velocity_lead_steps)
        self._params: dict[str, dict[str, float | bool | None]] = {}
        """Autopilot parameters set for the mission (:attr:`MissionSummary.autopilot_params`)."""
        self._param_types: dict[str, int] = {}

    # ------------------------------------------------------------------ I/O plumbing
    def stop(self) -> None:
        """Ask the mission to end ("stopped") at the next step."""
        self._stop.set()

    @property
    def delay_floors_ms(self) -> tuple[float, float]:
        """The planning floors (uplink, downlink) in force, ms."""
        return self._floors_ms

    def set_delay_floors(
        self, *, uplink_ms: float | None = None, downlink_ms: float | None = None
    ) -> None:
        """Change the configured delay bounds of a running mission (``PUT /link``).

        They are floors: every step plans with ``max(floor, measured)``
        (:func:`delay_steps`); the new values apply from the next step.
        """
        up, down = self._floors_ms
        for name, v in (("uplink_ms", uplink_ms), ("downlink_ms", downlink_ms)):
            if v is not None and not (math.isfinite(v) and v >= 0):
                raise ValueError(f"set_delay_floors: {name} must be >= 0, got {v}")
        self._floors_ms = (
            up if uplink_ms is None else float(uplink_ms),
            down if downlink_ms is None else float(downlink_ms),
        )
        self._tell_tracker_floors()

    def _tell_tracker_floors(self) -> None:
        """The tracker splits round trips by these floors (gcs.link.tracker (b))."""
        up, down = self._floors_ms
        self.tracker.set_delay_floors(1e-3 * up, 1e-3 * down)

    def ingest_adsb(self, events: Sequence[object]) -> None:
        """Feed the ADSB_VEHICLE events the controlled vehicle relays into :attr:`adsb`.

        Placed in the mission frame (:attr:`frame`, or the controlled vehicle's origin
        before setup has fixed it) with its downlink delay
        estimate (the report's age at reception, :func:`gcs.link.adsb.decode_track`);
        before the controlled vehicle's origin is known the report is counted
        (``no_home``) and dropped.
        While the mission flies it is subscribed to the ground link's traffic.
        """
        if self.config.adsb_intruders <= 0:
            return
        ctrl = self.config.controlled_sysid
        for ev in events:
            if not isinstance(ev, AdsbVehicle) or ev.sysid != ctrl:
                continue
            frame = self.frame
            if frame is None:  # before setup fixed it: the controlled vehicle's frame
                origin = self.tracker.origin(ctrl)
                if origin is None:
                    self.adsb.counters["no_home"] += 1
                    continue
                frame = MissionFrame.of_vehicle(origin)
            snap = self._snap(ctrl)
            dl = snap.downlink_delay_s if snap is not None else None
            dl_s = max(0.0, dl if dl is not None else 1e-3 * self._floors_ms[1])
            # ADS-B is global: straight into the mission frame about its origin
            self.adsb.ingest(ev, frame.origin, downlink_delay_s=dl_s)

    async def _hold_loop(self) -> None:
        """Stream the hold setpoint at 10 Hz whenever one is set (PX4 OFFBOARD needs it)."""
        while True:
            if self._hold_sp is not None:
                self._send_setpoint(*self._hold_sp)
            await asyncio.sleep(self.dt_s)

    def _send_setpoint(
        self,
        pos: np.ndarray,
        vel: np.ndarray,
        acc: np.ndarray,
        content: SetpointContent = "pos_vel_acc",
    ) -> None:
        """One SET_POSITION_TARGET_LOCAL_NED of a mission-frame position; ``vel_acc`` masks
        the position out, ``vel`` the acceleration too. The position goes out in the
        vehicle's own local frame (:meth:`gcs.link.world.MissionFrame.to_vehicle`; the
        same when the mission frame is the vehicle's)."""
        sysid = self.config.controlled_sysid
        now = self._clock()
        t_ms = int((now - self._boot_t0) * 1e3) & 0xFFFFFFFF
        v = tuple(float(x) for x in vel)
        a = None if content == "vel" else tuple(float(x) for x in acc)
        p = None
        if content == "pos_vel_acc":
            origin = self.tracker.origin(sysid)
            if self.frame is not None and origin is not None:
                pos = self.frame.to_vehicle(np.asarray(pos, dtype=float), origin)
            p = tuple(float(x) for x in pos)
        data = self.codec.set_position_target_local_ned(
            sysid, time_boot_ms=t_ms, pos_ned_m=p, vel_ned_m_s=v, acc_ned_m_s2=a
        )
        self._send(sysid, data)
        self.tracker.setpoint_sent(
            sysid, send_time_s=now, pos_ned_m=p, vel_ned_m_s=v, acc_ned_m_s2=a
        )

    async def _setup(self) -> None:
        """Controlled vehicle to altitude in OFFBOARD/GUIDED, then the intruders heard.

        The intruders are only needed once the controlled vehicle is at the
        start, so an intruder may join late (a real encounter, not a head start).
        """
        cfg = self.config
        ctrl = cfg.controlled_sysid
        await self._bring_up((ctrl,), cfg.heartbeat_wait_s, "controlled vehicle")
        origin = self.tracker.origin(ctrl)
        assert origin is not None
        if cfg.origin is None:
            self.frame = MissionFrame.of_vehicle(origin)
        else:  # positions and setpoints of the controlled vehicle are converted too
            self.frame = MissionFrame(origin=cfg.origin, source="configured")
        snap = self._snap(ctrl)
        assert snap is not None and snap.autopilot is not None
        autopilot = snap.autopilot
        px4 = autopilot == mavlink2.MAV_AUTOPILOT_PX4
        self._content = setpoint_content(autopilot, cfg.setpoint)
        lead, mission = cfg.velocity_lead_steps, self.mission_config
        auto = velocity_lead_steps(autopilot, self._content, mission.mpc_config())
        self._vel_lead_steps = min(auto if lead is None else lead, mission.horizon_steps)
        if cfg.guided_limits:  # before GUIDED starts its controllers, which read them
            await self._apply_guided_limits(ctrl, autopilot)
        pos = snap.pos_ned_m
        at_alt = pos is not None and -pos[2] >= cfg.altitude_m - cfg.altitude_tolerance_m
        if not (snap.armed and at_alt):
            guided = px4
            if not px4:  # ArduCopter takes off in GUIDED; some firmwares want it armed first
                try:
                    await self._set_mode(ctrl, autopilot, "GUIDED")
                    guided = True
                except SetupError as exc:
                    logger.info("%s; retrying after arming", exc)
            # The vehicle's GCS failsafe counts our heartbeats: one must reach it before it
            # arms (a just-restarted GCS may not have sent one yet; the vehicle would then
            # fail safe to hold at lift-off). The uplink keeps the order of the two.
            self._send(ctrl, self.codec.heartbeat())
            await self._accepted(
                ctrl,
                mavlink2.MAV_CMD_COMPONENT_ARM_DISARM,
                lambda n: self.codec.arm(ctrl, True, confirmation=n),
                "arm",
            )
            if not guided:
                await self._set_mode(ctrl, autopilot, "GUIDED")
            await self._accepted(
                ctrl,
                mavlink2.MAV_CMD_NAV_TAKEOFF,
                lambda n: self.codec.takeoff(ctrl, cfg.altitude_m, confirmation=n),
                "takeoff",
            )

            def at_altitude() -> bool:
                p = self.tracker.latest_position(ctrl)
                floor_m = cfg.altitude_m - cfg.altitude_tolerance_m
                return p is not None and -p.pos_ned_m[2] >= floor_m

            await self._wait_for(at_altitude, 40.0, f"take-off to {cfg.altitude_m} m")
        latest = self.tracker.latest_position(ctrl)
        assert latest is not None
        hold = np.array(latest.pos_ned_m, dtype=float)
        hold[2] = -cfg.altitude_m  # in the vehicle's own frame: the take-off altitude
        hold_m = self._in_frame(ctrl, hold)
        assert hold_m is not None  # the frame and the origin are known by now
        self._hold_sp = (hold_m, np.zeros(3), np.zeros(3))
        await asyncio.sleep(0.5)  # PX4: the setpoint stream must run before OFFBOARD
        await self._set_mode(ctrl, autopilot, "OFFBOARD" if px4 else "GUIDED")
        self._mode_set_rx_s = self._clock()
        self._autopilot = autopilot
        if cfg.goes_to_start:
            await self._goto_start(hold_m)
        self._progress(f"holding at {cfg.altitude_m:g} m; waiting for intruders")
        await self._bring_up(cfg.intruder_sysids, cfg.intruder_wait_s, "intruders", global_ok=True)

    async def _goto_start(self, hold_m: np.ndarray) -> None:
        """Lead the vehicle from ``hold_m`` to the mission's start (``goto_start``,
        :class:`gcs.live.goto.GotoLeader`: held back while an intruder's course comes near);
        already there: nothing to do."""
        cfg, ctrl = self.config, self.config.controlled_sysid
        start = np.array([cfg.start_ned_m[0], cfg.start_ned_m[1], hold_m[2]], dtype=float)
        leader = GotoLeader(from_m=hold_m, start_m=start, t0_s=self._clock())
        if leader.dist_m <= GOTO_TOLERANCE_M:
            return
        self._progress(f"flying {leader.dist_m:.1f} m to the mission's start {start[:2].round(2)}")

        def intruders() -> list[tuple[np.ndarray, np.ndarray]]:
            out = []
            for s in cfg.intruder_sysids:
                snap = self._snap(s)
                if snap is None or snap.pos_ned_m is None or snap.vel_ned_m_s is None:
                    continue
                pos = self._in_frame(s, np.array(snap.pos_ned_m, dtype=float))
                if pos is not None:
                    out.append((pos, np.array(snap.vel_ned_m_s, dtype=float)))
            return out

        def arrived() -> bool:
            p = self.tracker.latest_position(ctrl)
            here = None if p is None else self._in_frame(ctrl, np.array(p.pos_ned_m, float))
            vel = None if p is None else np.array(p.vel_ned_m_s, dtype=float)
            (pos, sp_vel), done = leader.lead(self._clock(), here, vel, intruders())
            self._hold_sp = (pos, sp_vel, np.zeros(3))
            return done

        wait_s = leader.dist_m / GOTO_SPEED_M_S + 60.0  # room for intruders passing by
        await self._wait_for(arrived, wait_s, "the vehicle at its start")
        self._hold_sp = (start, np.zeros(3), np.zeros(3))
        held = f", held back {leader.blocked_steps} times for an intruder" * bool(
            leader.blocked_steps
        )
        self._progress(f"at the start after {self._clock() - leader.t0_s:.1f} s{held}")

    async def _leave_holding(self, status: MissionStatus) -> None:
        """Stream a hold-position setpoint for a second; PX4 then goes to AUTO.LOITER.

        The hold is at the goal when it was reached (the mission ends at the first step
        within the goal tolerance, possibly still moving: held where it was measured, the
        vehicle would brake past the goal), else at the newest measured position.
        Not after ``vehicle_failsafe``/``mode_changed`` (someone else flies it now) nor
        ``vehicle_lost`` (unheard: it may be landing on its failsafe by now; a hold
        command arriving late would override that).
        """
        if status in ("vehicle_failsafe", "mode_changed", "vehicle_lost"):
            return
        ctrl = self.config.controlled_sysid
        latest = self.tracker.latest_position(ctrl)
        if latest is None:
            return
        hold: np.ndarray | None
        if status == "goal_reached":
            hold = np.array(self.mission_config.goal_ned_m, dtype=float)
        else:
            hold = self._in_frame(ctrl, np.array(latest.pos_ned_m, dtype=float))
        if hold is None:
            return
        self._hold_sp = (hold, np.zeros(3), np.zeros(3))
        await asyncio.sleep(1.0)
        autopilot = self._autopilot
        if autopilot is not None and autopilot == mavlink2.MAV_AUTOPILOT_PX4:
            with contextlib.suppress(SetupError):
                await self._set_mode(ctrl, autopilot, "AUTO.LOITER")
        # ArduPilot GUIDED holds the last position target by itself

    # ------------------------------------------------------------------ the loop
    def _measure(
        self, snap: VehicleSnapshot, k: int, t_origin: float, *, min_age_s: float = 0.0
    ) -> tuple[np.ndarray, int, float, float] | None:
        """(state pos+vel (6,), grid step, measurement time, age) of a snapshot, or None.

        The vehicle's LOCAL_POSITION_NED in the mission frame where its frame is anchored,
        else (an intruder without a local frame or an origin) its GLOBAL_POSITION_INT.
        ``min_age_s`` is a floor on the age used for the grid step (the downlink
        floor, for intruders): the set then grows over at least that long.
        """
        got = self._local_measurement(snap)
        if got is None:
            got = self._global_measurement(snap)
        if got is None:
            return None
        pos, vel, t_meas = got
        return self._grid_state(pos, vel, t_meas, k, t_origin, min_age_s)

    def _local_measurement(
        self, snap: VehicleSnapshot
    ) -> tuple[np.ndarray, np.ndarray, float] | None:
        """(position in the mission frame m, velocity m/s, time on our clock) of the newest
        LOCAL_POSITION_NED; None without one or without the vehicle's origin."""
        if snap.pos_ned_m is None or snap.vel_ned_m_s is None:
            return None
        pos = self._in_frame(snap.sysid, np.array(snap.pos_ned_m, dtype=float))
        if pos is None:
            return None
        if snap.state_time_s is not None:
            t_meas = snap.state_time_s
        else:  # no vehicle clock yet: receive time minus the downlink bound
            assert snap.state_rx_time_s is not None
            t_meas = snap.state_rx_time_s - self._floors_ms[1] * 1e-3
        return pos, np.array(snap.vel_ned_m_s, dtype=float), t_meas

    def _global_measurement(
        self, snap: VehicleSnapshot
    ) -> tuple[np.ndarray, np.ndarray, float] | None:
        r"""As :meth:`_local_measurement`, from the newest GLOBAL_POSITION_INT, for an intruder
        that has no local frame (the controlled vehicle needs its own: its setpoints).

        WGS84 straight into the mission frame (:meth:`gcs.link.world.MissionFrame.from_global`);
        the message's resolution (1e-7 deg, 1 mm, 1 cm/s) adds at most 0.6 cm and 0.5 cm/s,
        far inside a step of set growth.
        """
        if snap.sysid == self.config.controlled_sysid or self.frame is None:
            return None
        g = self.tracker.latest_global(snap.sysid)
        if g is None:
            return None
        pos = self.frame.from_global(g.lat_deg, g.lon_deg, g.alt_amsl_m)
        t_meas = self.tracker.to_our_clock(snap.sysid, g.time_boot_ms)
        if t_meas is None:
            t_meas = g.rx_time_s - self._floors_ms[1] * 1e-3
        return pos, np.array(g.vel_ned_m_s, dtype=float), t_meas

    def _in_frame(self, sysid: int, pos_ned_m: np.ndarray) -> np.ndarray | None:
        """A vehicle's local position in the mission frame; None while the vehicle's (or the
        mission's) frame is not anchored. Velocities need no conversion (gcs.geo.change_origin).
        """
        origin = self.tracker.origin(sysid)
        if self.frame is None or origin is None:
            return None
        return self.frame.from_vehicle(pos_ned_m, origin)

    def _grid_state(
        self,
        pos: np.ndarray,
        vel: np.ndarray,
        t_meas: float,
        k: int,
        t_origin: float,
        min_age_s: float,
    ) -> tuple[np.ndarray, int, float, float]:
        """A position/velocity at ``t_meas`` placed on the grid (module docstring)."""
        age = t_origin + k * self.dt_s - t_meas
        m = measurement_step(k, max(age, min_age_s), self.dt_s)
        pos = pos - vel * (t_meas - (t_origin + m * self.dt_s))
        return np.concatenate([pos, vel]), m, t_meas, age

    def _adsb_measurements(
        self, k: int, t_origin: float, own_pos: np.ndarray, min_age_s: float
    ) -> list[tuple[AdsbTrack, tuple[np.ndarray, int, float, float]]]:
        """The nearest ``adsb_intruders`` ADS-B tracks with a velocity, on the grid."""
        slots = self.config.adsb_intruders
        if slots <= 0:
            return []
        now = t_origin + k * self.dt_s
        out = []
        for tr in self.adsb.tracks(now):
            if tr.vel_ned_m_s is None:
                continue
            out.append(
                (
                    tr,
                    self._grid_state(
                        tr.pos_ned_m,
                        tr.vel_ned_m_s,
                        tr.t_meas_s,
                        k,
                        t_origin,
                        min_age_s,
                    ),
                )
            )
        out.sort(key=lambda e: float(np.linalg.norm(e[0].pos_ned_m - own_pos)))
        return out[:slots]

    def _own_state(self, pv: np.ndarray, snap: VehicleSnapshot, nx: int) -> np.ndarray:
        x = np.zeros(nx)
        x[POS], x[VEL] = pv[:3], pv[3:]
        if nx >= 12 and snap.rpy_rad is not None:
            x[ATT] = snap.rpy_rad
            x[RATES] = 0.0  # ATTITUDE rates are not in the snapshot
        return x

    def _mission_mode(self) -> str:
        """OFFBOARD (PX4) or GUIDED (ArduPilot): the mode the MPC's setpoints are flown in."""
        return "OFFBOARD" if self._autopilot == mavlink2.MAV_AUTOPILOT_PX4 else "GUIDED"

    def supervisor(self) -> Supervisor:
        """The supervisor of the mission flying now (made when the loop starts)."""
        if self._supervisor is None:
            cfg = self.config
            self._supervisor = Supervisor(
                SupervisorConfig(
                    controlled_sysid=cfg.controlled_sysid,
                    stale_limit_s=cfg.stale_limit_s,
                    link_gap_s=cfg.link_gap_s,
                    max_resumes=cfg.max_resumes,
                    max_refusals=cfg.ack_retries,
                    infeasible_hold_steps=cfg.infeasible_hold_steps,
                ),
                mission_mode=self._mission_mode(),
            )
            self._supervisor.mode_set(self._mode_set_rx_s)
        return self._supervisor

    async def _resume(self) -> None:
        """Switch the holding vehicle back to the mission mode (after a link loss)."""
        ctrl, mode = self.config.controlled_sysid, self._mission_mode()
        assert self._autopilot is not None
        # as before arming: our heartbeat first, or a vehicle whose GCS failsafe has not
        # heard us since the outage falls back to its failsafe hold right after the switch
        self._send(ctrl, self.codec.heartbeat())
        try:
            await self._set_mode(ctrl, self._autopilot, mode)
        except SetupError as exc:
            if "refused" in str(exc):
                self.supervisor().resume_refused(str(exc))
            logger.warning("resume: %s", exc)
            return
        self._mode_set_rx_s = self._clock()
        self.supervisor().mode_set(self._mode_set_rx_s)
        self._progress(f"link back: sysid {ctrl} switched back to {mode}, mission resumes")

    def _resuming(self) -> bool:
        return self._resume_task is not None and not self._resume_task.done()

    async def _next_step(self, k: int, t_origin: float) -> tuple[int, float]:
        """Wait for grid step ``k`` (skip to the current one after an overrun); (k, t_k)."""
        dt = self.dt_s
        now = self._clock()
        target = t_origin + k * dt
        if target > now:
            await asyncio.sleep(target - now)
        elif now - target > dt:
            k = int((now - t_origin) / dt)
        return k, t_origin + k * dt

    def _limit(self, steps: int, deadline: float) -> End | None:
        """The operator's stop, the mission timeout or a tracking mission's duration."""
        cfg = self.config
        if self._stop.is_set():
            return End(status="stopped", reason="stopped by the operator")
        if self._clock() > deadline:
            return End(status="timeout", reason="mission timeout")
        if cfg.mission.kind == "tracking" and steps * self.dt_s >= cfg.duration_s:
            return End(status="completed", reason=f"tracking for {cfg.duration_s:g} s")
        return None

    def _intruder_measurements(
        self, loop: LoopState, k: int, now: float, own: MeasurementRecord
    ) -> tuple[list[IntruderMeasurement], list[MeasurementRecord]]:
        """Every intruder's newest measurement on the grid (telemetry and ADS-B)."""
        floor_age_s = 1e-3 * self._floors_ms[1]
        sources: list[tuple[int, tuple[np.ndarray, int, float, float], bool]] = []
        for sid in self.config.intruder_sysids:
            try:
                isnap = self.tracker.snapshot(sid, now)
            except KeyError:
                continue
            im = self._measure(isnap, k, loop.t_origin, min_age_s=floor_age_s)
            if im is not None:
                sources.append((sid, im, isnap.stale))
        for track, am in self._adsb_measurements(k, loop.t_origin, own.pos_ned_m, floor_age_s):
            sources.append((track.key, am, False))
        measurements: list[IntruderMeasurement] = []
        records: list[MeasurementRecord] = []
        for sid, (ipv, istep, it, iage), istale in sources:
            hist = loop.intruder_history.setdefault(sid, {})
            hist[istep] = ipv[:3]
            for old in [s for s in hist if s < istep - 400]:
                del hist[old]
            measurements.append(
                IntruderMeasurement(
                    sysid=sid,
                    state=ipv,
                    step=istep,
                    history_pos_ned_m=forward_filled(hist, istep),
                )
            )
            records.append(loop.record(sid, ipv, istep, it, iage, istale))
        return measurements, records

    def _step(
        self,
        core: MissionCore,
        loop: LoopState,
        k: int,
        now: float,
        snap: VehicleSnapshot,
        watch: Watch,
    ) -> StepRecord | End:
        """One control step: measure, plan, decide, send; the step's record."""
        cfg, dt, sup = self.config, self.dt_s, self.supervisor()
        ctrl = cfg.controlled_sysid
        # never younger than the downlink floor: the measurement crossed the downlink too
        own_m = self._measure(snap, k, loop.t_origin, min_age_s=1e-3 * self._floors_ms[1])
        if own_m is None:
            return End(status="vehicle_lost", reason="no position of the controlled vehicle")
        own_pv, own_step, own_t, own_age = own_m
        own_rec = loop.record(ctrl, own_pv, own_step, own_t, own_age, False)
        own = OwnMeasurement(state=self._own_state(own_pv, snap, core.nx), step=own_step)
        intruders, intr_recs = self._intruder_measurements(loop, k, now, own_rec)
        seps = measured_separations(own_rec, intr_recs, dt)
        separation = min(seps.values()) if seps else None
        below = loop.separation_check(k, seps, self._progress)
        up_floor_ms, down_floor_ms = self._floors_ms
        slack_s = 1e-3 * cfg.measured_delay_slack_ms
        tau_d = delay_steps(down_floor_ms, snap.downlink_delay_s, dt, measured_slack_s=slack_s)
        tau_u = delay_steps(up_floor_ms, snap.uplink_delay_s, dt, measured_slack_s=slack_s)
        out = core.step(k, own, intruders, loop.history, tau_u)
        loop.solver_fallbacks += out.result.solver_fallback is not None
        decision = sup.decide(
            now,
            snap,
            watch,
            own_age_s=own_age,
            downlink_bound_s=tau_d * dt,
            plan_ok=out.status.ok,
            resuming=self._resuming(),
        )
        if decision.resume:
            self._resume_task = asyncio.create_task(self._resume())
        if decision.hold:
            # hold where last measured (own_m exists: the frame and the origin are known);
            # the vehicle holds by itself without setpoints
            assert snap.pos_ned_m is not None
            held = self._in_frame(ctrl, np.array(snap.pos_ned_m, dtype=float))
            assert held is not None
            zero = np.zeros(3)
            command = CommandSent(
                pos_ned_m=held,
                vel_ned_m_s=zero,
                acc_ned_m_s2=zero,
                u=np.zeros_like(out.u),
                source="hold",
            )
        else:
            sp = out.setpoint
            command = CommandSent(
                pos_ned_m=sp.pos_ned_m,
                vel_ned_m_s=sent_velocity(
                    out.result.plan_states, self._content, self._vel_lead_steps, self._speed_cap_m_s
                ),
                acc_ned_m_s2=sp.acc_ned_m_s2,
                u=out.u,
                source="mpc",
                content=self._content,
            )
        loop.history = loop.history.append(SentCommand(send_step=k, u=command.u)).prune(
            own_step, tau_u
        )
        self._send_setpoint(
            command.pos_ned_m, command.vel_ned_m_s, command.acc_ned_m_s2, command.content
        )
        loop.tau_u_max = max(loop.tau_u_max, tau_u)
        loop.tracking.measured(own_step, own_pv[:3], own_pv[3:6])
        # the vehicle should be at x_0 at the effect step (a led velocity is sent ahead of it)
        x0_vel = command.vel_ned_m_s
        if command.source != "hold":
            x0_vel = sent_velocity(out.result.plan_states, self._content, 0, self._speed_cap_m_s)
        loop.tracking.commanded(out.effect_step, command.pos_ned_m, x0_vel)
        return StepRecord(
            t_unix=now,
            t_origin=loop.t_origin,
            dt_s=dt,
            output=out,
            own=own_rec,
            intruders=tuple(intr_recs),
            command=command,
            link=LinkState(
                silence_s=watch.silence_s,
                own_age_s=own_age,
                gap=decision.gap,
                mode=snap.mode_name,
                mode_unknown=decision.mode_unknown,
                vehicle=watch.vehicle,
                resumes=sup.resumes,
            ),
            delays=PlanningDelays(
                uplink_steps=tau_u,
                downlink_steps=tau_d,
                uplink_floor_ms=up_floor_ms,
                downlink_floor_ms=down_floor_ms,
                downlink_ms=_ms(snap.downlink_delay_s),
                uplink_ms=_ms(snap.uplink_delay_s),
                rtt_ms=_ms(snap.rtt_s),
            ),
            separation_m=separation,
            frame=self.frame,
            spoof_suspected=loop.spoof_check(self.tracker, self._progress),
            below_safety_radius=below,
        )

    async def _loop(self) -> MissionSummary:
        cfg = self.config
        core = MissionCore(self.mission_config)
        dt = self.dt_s
        self._supervisor = None
        sup = self.supervisor()
        k0 = 50  # grid steps before the first one, so measurement steps stay >= 0
        t_start = self._clock()
        loop = LoopState(
            t_origin=t_start - k0 * dt,
            dt_s=dt,
            tracking=TrackingMonitor(math.sqrt(2.0) * self._speed_cap_m_s),
            separation=SeparationTally(self.mission_config.safety_radius_m),
            implausible_at_start={
                s: self.tracker.implausible(s) for s in (cfg.controlled_sysid, *cfg.intruder_sysids)
            },
        )
        end = End(status="timeout", reason="mission timeout")
        goal = False
        k = k0
        self._hold_sp = None
        deadline = t_start + cfg.timeout_s
        while True:
            k, now = await self._next_step(k, loop.t_origin)
            limit = self._limit(k - k0, deadline)
            if limit is not None:
                end = limit
                break
            snap = self.tracker.snapshot(cfg.controlled_sysid, now)
            watch = sup.watch(now, snap, resuming=self._resuming())
            if isinstance(watch, End):
                end = watch
                break
            rec = self._step(core, loop, k, now, snap, watch)
            if isinstance(rec, End):
                end = rec
                break
            loop.add(rec)
            self._publish(rec)
            if (k - k0) % 10 == 0:
                self._progress(_progress_line(k - k0, rec))
            if rec.output.goal_reached:
                end, goal = End(status="goal_reached", reason="within the goal tolerance"), True
                break
            silent = [
                f"intruder sysid {r.sysid} silent for {r.age_s:.1f} s"
                for r in rec.intruders
                if r.age_s > _SILENT_AFTER_S
            ]
            infeasible = sup.infeasible_end(rec.output.status.name, silent)
            if infeasible is not None:
                end = infeasible
                break
            k += 1
        if self._resuming():
            assert self._resume_task is not None
            self._resume_task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._resume_task
        return self._summary(end, goal, k - k0, loop, self._clock() - t_start)

    def _publish(self, rec: StepRecord) -> None:
        """The step's record to the step log and the record handler (one JSON encoding)."""
        if self._steplog is None and self._on_record is None:
            return
        line = jsonable(rec.as_json())
        if self._steplog is not None:
            self._steplog.write(line)
        if self._on_record is not None:
            try:
                self._on_record(rec, line)
            except Exception:  # the flight must not die of a display bug
                logger.exception("step record handler failed")

    def _summary(
        self, end: End, goal: bool, steps: int, loop: LoopState, elapsed_s: float
    ) -> MissionSummary:
        sup = self.supervisor()
        solve = np.array(loop.solve_ms) if loop.solve_ms else None
        last = self._snap(self.config.controlled_sysid)
        delays: dict[str, float | None] = {}
        if last is not None:
            delays = {
                "downlink": _ms(last.downlink_delay_s),
                "uplink": _ms(last.uplink_delay_s),
                "rtt": _ms(last.rtt_s),
            }
        return MissionSummary(
            status=end.status,  # type: ignore[arg-type]
            reason=end.reason,
            goal_reached=goal,
            min_separation_m=loop.separation.min_overall_m,
            steps=steps,
            mission_time_s=elapsed_s,
            infeasible_steps=sup.infeasible_steps,
            solve_ms_median=None if solve is None else float(np.median(solve)),
            solve_ms_p99=None if solve is None else float(np.percentile(solve, 99)),
            uplink_steps_max=loop.tau_u_max,
            measured_delays_ms=delays,
            hold_steps=sup.hold_steps,
            resumes=sup.resumes,
            longest_silence_s=sup.longest_silence_s,
            setpoint=self._content,
            velocity_lead_steps=self._vel_lead_steps if self._content == "vel" else 0,
            tracking=loop.tracking.summary().as_dict(),
            autopilot_params=self._params,
            spoof_suspected=dict(loop.rejected),
            estimator_resets=dict(loop.estimator_resets),
            solver_fallbacks=loop.solver_fallbacks,
            violation=loop.separation.violation(),
            separation=loop.separation.as_dict(),
        )

    async def fly(
        self,
        *,
        steplog: StepLogWriter | None = None,
        on_record: RecordHandler | None = None,
    ) -> MissionSummary:
        """Bring the vehicle to the start, fly the mission, leave it holding, on the ground
        link's links (open, with its heartbeat running: :meth:`run`, or a service's).

        Every step's record goes to ``steplog`` and ``on_record`` (with its JSON line).
        This streams the hold setpoint while it runs. A setup that fails or times out ends
        with status ``setup_failed`` and the reason.
        """
        self._steplog = steplog
        self._on_record = on_record
        self._tell_tracker_floors()
        unsubscribe = self.ground.subscribe(lambda _dg, dec: self.ingest_adsb(dec.events))
        hold = asyncio.create_task(self._hold_loop())
        try:
            t0 = self._clock()
            try:
                await asyncio.wait_for(self._setup(), self.config.timeout_s)
            except (SetupError, TimeoutError) as exc:
                reason = str(exc) or "setup timed out"
                await self._restore_guided_limits()
                return MissionSummary(
                    status="setup_failed",
                    reason=reason,
                    goal_reached=False,
                    min_separation_m=None,
                    steps=0,
                    mission_time_s=0.0,
                    infeasible_steps=0,
                    solve_ms_median=None,
                    solve_ms_p99=None,
                    uplink_steps_max=0,
                    autopilot_params=self._params,
                )
            self._progress(
                f"at altitude, mission starts ({self._clock() - t0:.1f} s of setup); "
                + self.config.mission.estimator_line
                + f"; QP solver {self.config.mission.solver}"
            )
            summary = await self._loop()
            await self._leave_holding(summary.status)
            # the vehicle's own limits back: they take effect when it next starts a guided
            # controller (it holds on the mission's until then)
            await self._restore_guided_limits()
            return summary
        finally:
            unsubscribe()
            hold.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await hold

    async def run(self) -> MissionSummary:
        """Open the links, bring the vehicle to the start, fly, leave it holding.

        With ``log_dir``, the step log and the mission's .tlog go there.
        """
        cfg = self.config
        steplog = tlog = None
        if cfg.log_dir is not None:
            tlog = TlogWriter(Path(cfg.log_dir) / "mission.tlog")
            steplog = StepLogWriter(Path(cfg.log_dir) / "steps.jsonl")
            self.ground.tlog.attach(tlog)
        try:
            if self._owns_ground:
                await self.ground.start()
            return await self.fly(steplog=steplog)
        finally:
            if self._owns_ground:
                await self.ground.close()
            if tlog is not None:
                self.ground.tlog.detach(tlog)
                tlog.close()
            if steplog is not None:
                steplog.close()


def _progress_line(step: int, rec: StepRecord) -> str:
    line = (
        f"step {step:4d}  sep {_fmt(rec.separation_m)} m  solve {rec.solve_time_ms:.1f} ms  "
        f"tau_u {rec.delays.uplink_steps}  {rec.output.status.name}"
    )
    if rec.command.source == "hold":
        line += f"  HOLD (own age {rec.link.own_age_s:.1f} s, {rec.link.mode})"
    return line


def _ms(v: float | None) -> float | None:
    return None if v is None else 1e3 * v


def _fmt(v: float | None) -> str:
    return "  -  " if v is None else f"{v:5.2f}"
