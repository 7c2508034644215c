"""STATUSTEXT for what a pilot should read, as the autopilots phrase it (issue 21).

Sans-I/O: :class:`StatusText` compares the autopilot's state at each poll with the one
before and says what changed -- mode, arming, a failsafe starting or ending, a landing,
the touchdown -- and is told by the endpoint what it refused (arming) and what signing
did. Each line is ``(MAV_SEVERITY, text)``, worded after the firmware the vehicle
imitates (``kind``): ArduPilot's "Arming motors", "GCS Failsafe", PX4's "Armed by external
command", "Connection to ground station lost" and so on; a GCS shows them in its message
list, MAVProxy prints them.
"""

from __future__ import annotations

from dataclasses import dataclass

from pymavlink.dialects.v20 import common as M

from vehicle_sim.autopilot import (
    FAILSAFE_GCS_HEARTBEAT,
    FAILSAFE_SETPOINT_TIMEOUT,
    Autopilot,
    LandedState,
)
from vehicle_sim.modes import AutopilotKind, encode_mode, mode_name

Line = tuple[int, str]
"""(MAV_SEVERITY, text); the text fits STATUSTEXT's 50 characters."""

_WORDS: dict[str, dict[str, str]] = {
    "ardupilot": {
        "armed": "Arming motors",
        "disarmed": "Disarming motors",
        "arm_refused": "Arm: {reason}",
        FAILSAFE_GCS_HEARTBEAT: "GCS Failsafe",
        FAILSAFE_GCS_HEARTBEAT + "_end": "GCS Failsafe Cleared",
        FAILSAFE_SETPOINT_TIMEOUT: "Guided: setpoint timeout, holding",
        FAILSAFE_SETPOINT_TIMEOUT + "_end": "Guided: setpoints again",
        "mode": "Mode {name}",
        "landing": "Landing",
        "landed": "Landed",
        "signing_on": "Signing enabled",
        "signing_off": "Signing disabled",
    },
    "px4": {
        "armed": "Armed by external command",
        "disarmed": "Disarmed by external command",
        "arm_refused": "Arming denied: {reason}",
        FAILSAFE_GCS_HEARTBEAT: "Connection to ground station lost",
        FAILSAFE_GCS_HEARTBEAT + "_end": "Connection to ground station regained",
        FAILSAFE_SETPOINT_TIMEOUT: "Failsafe: offboard setpoints lost, holding",
        FAILSAFE_SETPOINT_TIMEOUT + "_end": "Offboard setpoints regained",
        "mode": "Switched to {name}",
        "landing": "Landing at current position",
        "landed": "Landing detected",
        "signing_on": "Signing enabled",
        "signing_off": "Signing disabled",
    },
}


@dataclass
class _Seen:
    mode: str
    armed: bool
    failsafe: str | None
    landed: LandedState


class StatusText:
    """What changed since the last :meth:`observe`, in the firmware's words (module notes)."""

    def __init__(self, kind: AutopilotKind) -> None:
        self.kind = kind
        self._words = _WORDS[kind]
        self._seen: _Seen | None = None
        self._pending: list[Line] = []

    def _name(self, ap: Autopilot) -> str:
        return mode_name(self.kind, encode_mode(self.kind, ap.mode, armed=ap.armed).custom_mode)

    def observe(self, ap: Autopilot) -> list[Line]:
        """The lines since the last call: what the endpoint was told, then what changed."""
        out, self._pending = self._pending, []
        now = _Seen(
            mode=self._name(ap), armed=ap.armed, failsafe=ap.failsafe, landed=ap.landed_state
        )
        was, self._seen = self._seen, now
        if was is None:
            return out
        w = self._words
        info, warn = M.MAV_SEVERITY_INFO, M.MAV_SEVERITY_WARNING
        if now.armed != was.armed:
            out.append((info, w["armed" if now.armed else "disarmed"]))
        if now.failsafe != was.failsafe:
            if was.failsafe is not None and now.failsafe is None:
                out.append((info, w[was.failsafe + "_end"]))
            if now.failsafe is not None:
                out.append((M.MAV_SEVERITY_CRITICAL, w[now.failsafe]))
        if now.mode != was.mode:
            out.append((info, w["mode"].format(name=now.mode)))
        if now.landed != was.landed:
            if now.landed is LandedState.LANDING:
                out.append((warn if now.failsafe else info, w["landing"]))
            elif now.landed is LandedState.ON_GROUND and was.landed is LandedState.LANDING:
                out.append((info, w["landed"]))
        return out

    def arm_refused(self, reason: str) -> None:
        """Arming was refused because ``reason`` (said at the next :meth:`observe`)."""
        self._pending.append(
            (M.MAV_SEVERITY_CRITICAL, self._words["arm_refused"].format(reason=reason))
        )

    def signing(self, on: bool) -> None:
        """Signing was turned on or off (said at the next :meth:`observe`)."""
        self._pending.append(
            (M.MAV_SEVERITY_NOTICE, self._words["signing_on" if on else "signing_off"])
        )
