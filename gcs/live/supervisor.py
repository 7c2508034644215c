r"""The live mission's supervisor: when to fly the plan, hold, resume, or end (sans-I/O).

A state machine fed, once per control step, the controlled vehicle's tracker
snapshot, the age of the newest own measurement and the step's outcome, with
the step's instant as a plain number; it returns decisions and never touches a
socket or a clock (the runner, :mod:`gcs.live.runner`, does the I/O). The rules
(the runner's module docstring, "Link faults"):

* no heartbeat for longer than ``stale_limit_s``: end ``vehicle_lost``;
* the vehicle restarted (the tracker saw its boot time go back): end ``vehicle_lost``;
* the vehicle landing, returning or disarmed: end ``vehicle_failsafe``; in a
  mode that is neither the mission mode nor a hold mode: end ``mode_changed``;
  holding with no resumes left (or resumes refused): end ``vehicle_failsafe``;
* *link gap*: the own measurement older than the downlink planning bound by
  more than ``link_gap_s`` -- hold at the measured position; after a gap, hold
  until a heartbeat newer than the gap tells the mode;
* holding in a hold mode with the link back: switch back to the mission mode
  (a *resume*), at most ``max_resumes`` times;
* ``infeasible_hold_steps`` unsolved steps in a row (not counting holds): end
  ``infeasible_hold``.

A heartbeat received within ``mode_settle_s`` of our own mode change may
predate it, so the vehicle counts as engaged then. What ends a mission (a failsafe, a
mode change) is decided on the tracker's believed mode and armed state (a change counts
from the heartbeat that repeats it, from the vehicle's route: :mod:`gcs.link.tracker`),
timed by ``mode_rx_s``. A change to a hold mode, armed, counts from its first heartbeat:
what it leads to, a resume, is only our own mode command again, harmless if the heartbeat
was forged; so after a link gap the vehicle's hold is seen, and resumed, a heartbeat
sooner.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from gcs.link.tracker import VehicleSnapshot
from gcs.live.records import VehicleState

HOLD_MODES = frozenset({"AUTO.LOITER", "AUTO.READY", "LOITER", "BRAKE"})
"""Modes a vehicle holds position in by itself (setpoint timeout, first failsafe stage):
the supervisor switches back to the mission mode from these."""

FAILSAFE_MODES = frozenset({"LAND", "RTL", "AUTO.LAND", "AUTO.RTL", "SMART_RTL"})
"""Modes of a failsafe the supervisor does not override: the mission ends ``vehicle_failsafe``."""


@dataclass(frozen=True, kw_only=True, slots=True)
class SupervisorConfig:
    """The supervisor's limits (from :class:`gcs.live.config.RunnerConfig`)."""

    controlled_sysid: int
    stale_limit_s: float
    link_gap_s: float
    max_resumes: int
    max_refusals: int
    """Refused resumes that end the mission (the runner's ``ack_retries``)."""
    infeasible_hold_steps: int
    mode_settle_s: float = 0.5


@dataclass(frozen=True, kw_only=True, slots=True)
class End:
    """The mission ends: a :data:`gcs.live.runner.MissionStatus` and why."""

    status: str
    reason: str


@dataclass(frozen=True, kw_only=True, slots=True)
class Watch:
    """What the vehicle's heartbeat says at a step (before planning)."""

    silence_s: float
    vehicle: VehicleState


@dataclass(frozen=True, kw_only=True, slots=True)
class Decision:
    """How a planned step is flown."""

    hold: bool
    """Stream a hold at the measured position instead of the plan."""
    gap: bool
    mode_unknown: bool
    resume: bool
    """Switch the vehicle back to the mission mode now (the runner does it)."""


class Supervisor:
    """The per-step decisions of one live mission (module docstring).

    Parameters
    ----------
    config : SupervisorConfig
    mission_mode : str
        The mode the plan is flown in (``OFFBOARD`` for PX4, ``GUIDED`` for ArduPilot).
    """

    def __init__(self, config: SupervisorConfig, *, mission_mode: str) -> None:
        self.config = config
        self.mission_mode = mission_mode
        self.resumes = 0
        """Resumes started."""
        self.hold_steps = 0
        """Steps that streamed a hold instead of the plan."""
        self.infeasible_steps = 0
        """Flown steps without the optimiser's plan."""
        self.longest_silence_s = 0.0
        """Longest the vehicle went without a heartbeat so far, s."""
        self._consecutive_bad = 0
        self._last_gap_s = -math.inf
        self._mode_set_s = -math.inf
        self._refusals: list[str] = []
        self._reboots: int | None = None
        """The tracker's reboot count at the first watch (the mission's start)."""

    def mode_set(self, rx_time_s: float) -> None:
        """Our mission-mode change was acknowledged at ``rx_time_s`` (our clock)."""
        self._mode_set_s = rx_time_s

    def resume_refused(self, reason: str) -> None:
        """The vehicle refused a resume (the mode command's reason)."""
        self._refusals.append(reason)

    def vehicle_state(self, snap: VehicleSnapshot) -> VehicleState:
        """What the heartbeats say about the mission (module docstring): the believed
        state, or ``hold`` when a change from the mission to a hold mode waits for its
        repeat."""
        state = self._believed_state(snap)
        if state == "engaged" and _pending_hold(snap):
            assert snap.pending_rx_s is not None
            if snap.pending_rx_s >= self._mode_set_s + self.config.mode_settle_s:
                return "hold"  # resuming on it is harmless (module docstring)
        return state

    def _believed_state(self, snap: VehicleSnapshot) -> VehicleState:
        hb = snap.mode_rx_s  # a change waiting for its repeat is not believed yet
        if hb is None or hb < self._mode_set_s + self.config.mode_settle_s:
            return "engaged"
        if not snap.armed or snap.mode_name in FAILSAFE_MODES:
            return "failsafe"
        if snap.mode_name == self.mission_mode:
            return "engaged"
        if snap.mode_name in HOLD_MODES:
            return "hold"
        return "other"

    def watch(self, now_s: float, snap: VehicleSnapshot, *, resuming: bool) -> Watch | End:
        """Before planning: the vehicle's silence and state, or the mission's end."""
        cfg, ctrl = self.config, self.config.controlled_sysid
        last_hb = snap.last_heartbeat_rx_s
        silence = math.inf if last_hb is None else max(0.0, now_s - last_hb)
        if silence > cfg.stale_limit_s:
            return End(
                status="vehicle_lost",
                reason=(
                    f"controlled sysid {ctrl}: no heartbeat for {silence:.1f} s "
                    f"(stale limit {cfg.stale_limit_s:g} s)"
                ),
            )
        self.longest_silence_s = max(self.longest_silence_s, silence)
        reboots = snap.counters.reboots
        if self._reboots is None:
            self._reboots = reboots
        elif reboots > self._reboots:
            # its boot clock went back: whatever it was told (mode, streams, setpoints) is
            # gone; it is on the ground or holding by itself
            return End(
                status="vehicle_lost",
                reason=f"sysid {ctrl} restarted during the mission (its boot time went back)",
            )
        state = self.vehicle_state(snap)
        if state == "failsafe":
            what = "disarmed" if not snap.armed else f"in {snap.mode_name}"
            return End(
                status="vehicle_failsafe",
                reason=(
                    f"sysid {ctrl} {what} (its failsafe; longest silence "
                    f"{self.longest_silence_s:.1f} s); not overridden"
                ),
            )
        if state == "other":
            return End(
                status="mode_changed",
                reason=(
                    f"sysid {ctrl} switched to {snap.mode_name} (a pilot or another GCS took "
                    "over); not overridden"
                ),
            )
        exhausted = self.resumes >= cfg.max_resumes or len(self._refusals) >= cfg.max_refusals
        # an end, so on the believed state only (not on a hold that waits for its repeat)
        if state == "hold" and not resuming and exhausted and self._believed_state(snap) == "hold":
            why = (
                self._refusals[-1]
                if self._refusals
                else f"{self.resumes} of {cfg.max_resumes} resumes used"
            )
            return End(
                status="vehicle_failsafe",
                reason=f"sysid {ctrl} holds in {snap.mode_name} after a link loss; {why}",
            )
        return Watch(silence_s=silence, vehicle=state)

    def decide(
        self,
        now_s: float,
        snap: VehicleSnapshot,
        watch: Watch,
        *,
        own_age_s: float,
        downlink_bound_s: float,
        plan_ok: bool,
        resuming: bool,
    ) -> Decision:
        """After planning: fly the plan or hold, and whether to resume; counts the step."""
        cfg = self.config
        gap = own_age_s > downlink_bound_s + cfg.link_gap_s
        if gap:
            self._last_gap_s = now_s
        mode_hb = snap.mode_rx_s
        if _pending_hold(snap):  # the hold it shows is acted on at once (vehicle_state)
            assert snap.pending_rx_s is not None
            mode_hb = max(-math.inf if mode_hb is None else mode_hb, snap.pending_rx_s)
        # a heartbeat from before the gap ended says nothing of the mode after it (the
        # setpoint timeout may have switched it): hold until the vehicle is heard again
        mode_unknown = mode_hb is not None and mode_hb < self._last_gap_s
        holding = watch.vehicle == "hold"
        hold = gap or mode_unknown or holding
        resume = (
            holding
            and not (gap or mode_unknown)
            and not resuming
            and self.resumes < cfg.max_resumes
        )
        if resume:
            self.resumes += 1
        if hold:
            self.hold_steps += 1
        elif plan_ok:
            self._consecutive_bad = 0
        else:
            self.infeasible_steps += 1
            self._consecutive_bad += 1
        return Decision(hold=hold, gap=gap, mode_unknown=mode_unknown, resume=resume)

    def infeasible_end(self, status_name: str, silent: list[str]) -> End | None:
        """After the step: the end for too many unsolved steps in a row, or None.

        ``silent`` names the intruders whose newest measurement is old (their sets
        grew with that age): the likely reason, added to the end's reason.
        """
        if self._consecutive_bad < self.config.infeasible_hold_steps:
            return None
        reason = f"no safe plan for {self._consecutive_bad} steps ({status_name})"
        if silent:
            reason += "; " + ", ".join(silent) + " (its sets grew with that age)"
        return End(status="infeasible_hold", reason=reason)


def _pending_hold(snap: VehicleSnapshot) -> bool:
    """A change to a hold mode, armed, waits for its repeat."""
    return (
        snap.pending_rx_s is not None
        and snap.pending_armed
        and snap.pending_mode_name in HOLD_MODES
    )
