"""The vehicle's MAVLink endpoint: bytes in -> autopilot calls; autopilot state -> bytes out.

Sans-I/O (ARCHITECTURE.md "Layers"): :class:`VehicleEndpoint` never touches a socket
or a clock. The runner hands it each received datagram (after the uplink
delay) with the wall-clock Unix time, and polls it for due stream messages;
simulation time is the autopilot's own ``time_s``. Everything it returns is a
list of packed MAVLink 2 packets for the downlink.

What a GCS sees is modelled on PX4/ArduPilot SITL (what MAVSDK and MAVProxy
need of it is tested in ``tests/vehicle_sim/test_interop_*.py``):

* streams (default rates in :data:`DEFAULT_RATES_HZ`, simulation time):
  HEARTBEAT, SYS_STATUS, SYSTEM_TIME, ATTITUDE, ATTITUDE_QUATERNION,
  LOCAL_POSITION_NED, GLOBAL_POSITION_INT, POSITION_TARGET_LOCAL_NED,
  BATTERY_STATUS, HOME_POSITION, GPS_GLOBAL_ORIGIN (home: the local frame's origin),
  EXTENDED_SYS_STATE; rates set with
  MAV_CMD_SET_MESSAGE_INTERVAL (param2 µs; -1 off; 0 default);
* a COMMAND_ACK for every COMMAND_LONG / COMMAND_INT addressed to us
  (MAV_RESULT_UNSUPPORTED for commands we do not implement); NaN parameters
  mean "default";
* parameter protocol over :class:`~vehicle_sim.params.ParamStore`;
* TIMESYNC and PING replies; HEARTBEATs of type GCS feed the autopilot's
  GCS failsafe -- as ArduPilot, only those of ``SYSID_MYGCS`` (default 255) for the
  ArduPilot kind; PX4 takes any ground station's. ``SYSID_ENFORCE`` 1 drops commands,
  setpoints, mode changes and parameter writes of any other sysid (ArduPilot's);
* MAVLink 2 message signing (optional, :mod:`gcs.link.signing`): with a key,
  every frame is checked *before* it is parsed or handled and everything
  outgoing is signed. Rejected frames are counted as ``sign_unsigned``,
  ``sign_bad_signature``, ``sign_replay``, ``sign_stale_timestamp`` or
  ``sign_malformed`` (a frame whose CRC is wrong is ``bad_crc`` as before, as
  ArduPilot checks the CRC before the signature) and never reach a handler, so
  a foreign heartbeat does not feed the GCS failsafe and a foreign setpoint
  does not move the vehicle; the autopilot keeps its last valid setpoint and
  its setpoint timeout. Only :data:`UNSIGNED_ALLOWED_MSG_IDS` (RADIO_STATUS,
  RADIO: what an inline telemetry radio injects; ArduPilot's
  ``accept_unsigned_callback`` and MAVProxy's ``allow_unsigned`` accept
  exactly these) pass unsigned; they reach no handler here. ArduPilot also
  accepts everything unsigned on its USB channel; a UDP simulator has none;
* SETUP_SIGNING (message 256) sets, changes or removes the key at run time as
  ArduPilot's ``GCS_MAVLINK::handle_setup_signing`` does (key and
  initial_timestamp taken at once; an all-zero key with timestamp 0 turns
  signing off). It must name our sysid (no broadcast). When signing is off it
  is accepted unsigned, which is how MAVProxy's ``signing setup PASSPHRASE``
  provisions a fresh vehicle; when signing is on it must be signed with the
  current key like everything else. An all-zero key with a non-zero timestamp
  (which ArduPilot would take as a real key everyone knows) is refused, and so is a
  SETUP_SIGNING from any sysid but ``SYSID_MYGCS`` (a stranger cannot install its key
  and lock the operator out).

Anything that cannot be used -- bad CRC, garbage, unknown message ids,
packets for another system, handler errors -- is counted in
:attr:`VehicleEndpoint.counters` by reason and otherwise ignored.
"""

from __future__ import annotations

import functools
import logging
import math
import struct
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from gcs.geo import Home, global_to_ned, ned_to_global
from gcs.link.framing import split_frames
from gcs.link.signing import (
    KEY_LEN,
    SignatureVerifier,
    Verdict,
    advance_outgoing,
    configure_outgoing,
    key_id,
    signing_timestamp,
)
from vehicle_sim.adsb import AdsbOut, Traffic
from vehicle_sim.autopilot import (
    Autopilot,
    CommandResult,
    LandedState,
    PositionTarget,
)
from vehicle_sim.mission_protocol import MissionProtocol
from vehicle_sim.modes import (
    AutopilotKind,
    decode_do_set_mode,
    decode_mode,
)
from vehicle_sim.params import ParamStore
from vehicle_sim.status_text import StatusText
from vehicle_sim.telemetry import (
    FORCE_SET,
    IGNORE_ACC,
    IGNORE_POS,
    IGNORE_VEL,
    IGNORE_YAW,
    IGNORE_YAW_RATE,
    TelemetryMessages,
)

log = logging.getLogger(__name__)

M = mavlink2


DEFAULT_RATES_HZ: Mapping[int, float] = {
    M.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    M.MAVLINK_MSG_ID_SYS_STATUS: 2.0,
    M.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
    M.MAVLINK_MSG_ID_ATTITUDE: 50.0,
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 10.0,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 50.0,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 10.0,
    M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 10.0,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0,
    M.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: 0.5,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 2.0,
    M.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
}
"""Default stream rates, Hz of simulation time (PX4 SITL's GCS link is similar)."""

UNSIGNED_ALLOWED_MSG_IDS: frozenset[int] = frozenset(
    {
        M.MAVLINK_MSG_ID_RADIO_STATUS,  # 109
        166,  # RADIO (ardupilotmega dialect), the older SiK radio report
    }
)
"""Message ids accepted unsigned while signing is on (ArduPilot GCS_Signing.cpp accept_list)."""

SIGN_REJECT_COUNTERS = (
    "sign_unsigned",
    "sign_bad_signature",
    "sign_replay",
    "sign_stale_timestamp",
    "sign_malformed",
)
"""Counters of frames refused by the signature check, one per rejecting verdict."""

FORCE_ARM_MAGIC = 21196
"""MAV_CMD_COMPONENT_ARM_DISARM param2 that forces arming/disarming (MAVLink spec)."""


_INT32_MAX = 2**31 - 1

_FTP_HEADER = struct.Struct("<HBBBBBBI")
_FTP_ACK = 128
_FTP_NAK = 129
_FTP_ERR_UNKNOWN_COMMAND = 7
_FTP_ERR_FILE_NOT_FOUND = 10

_LOCAL_FRAMES = (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_OFFSET_NED)
# terrain frames are relative too: the simulated ground is flat at home altitude
_RELATIVE_ALT_FRAMES = (
    M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    M.MAV_FRAME_GLOBAL_TERRAIN_ALT,
    M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
)
_AMSL_FRAMES = (M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT)


_ENFORCED = frozenset(
    {
        "COMMAND_LONG",
        "COMMAND_INT",
        "SET_MODE",
        "SET_POSITION_TARGET_LOCAL_NED",
        "PARAM_SET",
        "SETUP_SIGNING",
        "MISSION_COUNT",
        "MISSION_ITEM_INT",
        "MISSION_ITEM",
        "MISSION_CLEAR_ALL",
        "MISSION_SET_CURRENT",
    }
)
"""What ``SYSID_ENFORCE`` takes only from ``SYSID_MYGCS``."""


@dataclass(frozen=True, kw_only=True)
class EndpointConfig:
    """Identity and firmware flavour of one simulated vehicle.

    Attributes
    ----------
    sysid : int
        MAVLink system id, 1..255.
    compid : int
        Component id (1, MAV_COMP_ID_AUTOPILOT1).
    kind : {"px4", "ardupilot"}
        Firmware whose HEARTBEAT and mode encoding are mimicked.
    home : Home
        Geodetic origin of LOCAL_NED.
    rates_hz : mapping of message id to Hz
        Default stream rates (<= 0 means off by default).
    """

    sysid: int
    compid: int = 1
    kind: AutopilotKind = "px4"
    home: Home = field(default_factory=Home)
    rates_hz: Mapping[int, float] = field(default_factory=lambda: dict(DEFAULT_RATES_HZ))

    def __post_init__(self) -> None:
        if not 1 <= self.sysid <= 255 or not 1 <= self.compid <= 255:
            raise ValueError(f"sysid/compid must be in 1..255, got {self.sysid}/{self.compid}")
        if self.kind not in ("px4", "ardupilot"):
            raise ValueError(f"kind must be 'px4' or 'ardupilot', got {self.kind!r}")


@dataclass(frozen=True)
class _Cmd:
    """COMMAND_LONG and COMMAND_INT in one shape (x, y as sent: deg*1e7 ints or floats)."""

    command: int
    params: tuple[float, float, float, float]
    x: float
    y: float
    z: float
    frame: int
    is_int: bool
    src_sys: int
    src_comp: int

    @classmethod
    def of(cls, msg: Any, x: float, y: float, z: float, frame: int, *, is_int: bool) -> _Cmd:
        """The command of ``msg``, with its position fields as given (they differ by type)."""
        return cls(
            msg.command,
            (msg.param1, msg.param2, msg.param3, msg.param4),
            x,
            y,
            z,
            frame,
            is_int,
            msg.get_srcSystem(),
            msg.get_srcComponent(),
        )


class VehicleEndpoint(TelemetryMessages):
    """MAVLink side of one simulated vehicle (see module notes).

    Parameters
    ----------
    config : EndpointConfig
        Identity and firmware flavour.
    autopilot : Autopilot
        The onboard autopilot; its ``time_s`` is the simulation clock.
    params : ParamStore
        Parameter memory served by the parameter protocol.
    rng : numpy.random.Generator
        Source of the reported-position noise (SIM_POS_NOISE).
    signing_key : bytes or None
        32-byte MAVLink 2 signing key (:func:`gcs.link.signing.key_from_passphrase`);
        None: signing off until a SETUP_SIGNING provisions one.
    """

    def __init__(
        self,
        *,
        config: EndpointConfig,
        autopilot: Autopilot,
        params: ParamStore,
        rng: np.random.Generator,
        signing_key: bytes | None = None,
    ) -> None:
        self.config = config
        self.autopilot = autopilot
        self.params = params
        self._rng = rng
        self._tx = M.MAVLink(None, srcSystem=config.sysid, srcComponent=config.compid)
        self._rx = self._new_parser()
        self.counters: Counter[str] = Counter()
        """Received datagrams and messages by outcome (``rx:NAME``, ``bad_crc``, ...)."""
        self._interval_s: dict[int, float | None] = {}
        self._next_due_s: dict[int, float] = {}
        self._adsb_out = AdsbOut()
        self.status = StatusText(config.kind)
        """STATUSTEXT of what a pilot should read (:mod:`vehicle_sim.status_text`)."""
        self.missions = MissionProtocol()
        """The stored mission, fence and rally lists (:mod:`vehicle_sim.mission_protocol`)."""
        self._builder_map = self._builders()
        self._builder_map[M.MAVLINK_MSG_ID_MISSION_CURRENT] = lambda _t: (
            self.missions.mission_current()
        )
        self._handler_map = self._handlers()
        for msg_id in self._builder_map:
            self._set_interval(msg_id, 0.0)
        self._now_unix_s = 0.0  # the latest wall clock handed in; stamps signed frames
        self._verifier: SignatureVerifier | None = None
        self._checker = self._new_parser()  # CRC check of refused frames only
        self._set_signing_key(signing_key)

    # ---------------------------------------------------------------- signing

    @property
    def signing_enabled(self) -> bool:
        """Whether incoming frames must be signed and outgoing ones are."""
        return self._verifier is not None

    @property
    def signing_key_id(self) -> str | None:
        """:func:`gcs.link.signing.key_id` of the current key (None: signing off)."""
        return None if self._verifier is None else key_id(self._verifier.key)

    @property
    def signing_rejected_count(self) -> int:
        """Frames refused by the signature check so far (all ``sign_*`` reasons)."""
        return sum(self.counters[k] for k in SIGN_REJECT_COUNTERS)

    def _set_signing_key(self, key: bytes | None, initial_timestamp: int = 0) -> None:
        """Use ``key`` from now on (None: off); outgoing timestamps start at ``initial_timestamp``.

        The replay state is kept when the key does not change, so re-sending the
        same key does not reopen a window for replaying frames already accepted.
        """
        if key is None:
            self._verifier = None
            configure_outgoing(self._tx, None, now_unix_s=self._now_unix_s)
            return
        if self._verifier is None or self._verifier.key != key:
            self._verifier = SignatureVerifier(key)
        configure_outgoing(self._tx, key, now_unix_s=self._now_unix_s)
        self._tx.signing.timestamp = max(int(self._tx.signing.timestamp), initial_timestamp)

    # ------------------------------------------------------------------ input

    def receive(self, data: bytes, now_unix_s: float) -> list[bytes]:
        """Handle one received datagram; returns the packets to send in reply.

        Never raises on bad input: everything unusable is counted. With signing
        on, each frame of the datagram is verified before it is parsed.
        """
        self.counters["datagrams"] += 1
        self._now_unix_s = now_unix_s
        if self._verifier is None:
            return self._parse_and_handle(data, now_unix_s)
        spans, rest = split_frames(data)
        out: list[bytes] = []
        for start, end, is_frame in spans:
            chunk = data[start:end]
            if is_frame:
                out += self._receive_signed_frame(chunk, now_unix_s)
            else:  # no magic byte in it: the parser can only count it as junk
                out += self._parse_and_handle(chunk, now_unix_s)
        if rest < len(data):
            self.counters["truncated"] += 1
        return out

    def _parse_and_handle(
        self, data: bytes, now_unix_s: float, *, max_msgs: int | None = None
    ) -> list[bytes]:
        try:
            msgs = self._rx.parse_buffer(data) or []
        except Exception:  # a parser failure must never stop the vehicle
            log.debug("parser error", exc_info=True)
            self.counters["parse_error"] += 1
            self._rx = self._new_parser()
            return []
        if self._rx.buf_len() > 0:
            # a UDP datagram carries whole packets; leftovers would corrupt the next one
            self.counters["truncated"] += 1
            self._rx = self._new_parser()
        out: list[bytes] = []
        for msg in msgs[:max_msgs]:
            try:
                out += self._handle(msg, now_unix_s)
            except Exception:
                log.warning("error handling %s", msg.get_type(), exc_info=True)
                self.counters["handler_error"] += 1
        return out

    def _receive_signed_frame(self, frame: bytes, now_unix_s: float) -> list[bytes]:
        """Verify one complete frame; parse and handle it only if it may pass."""
        assert self._verifier is not None
        verdict = self._verifier.check(frame, now_unix_s)
        if verdict == "ok":
            self.counters["sign_ok"] += 1
        elif verdict == "unsigned" and _msg_id(frame) in UNSIGNED_ALLOWED_MSG_IDS:
            self.counters["sign_unsigned_allowed"] += 1
        else:
            self.counters[self._refusal_reason(frame, verdict)] += 1
            return []
        # one frame, one message: bytes a robust parser might find inside a frame
        # after a CRC failure were never verified
        return self._parse_and_handle(frame, now_unix_s, max_msgs=1)

    def _refusal_reason(self, frame: bytes, verdict: Verdict) -> str:
        """Counter of a refused frame: ``bad_crc`` for line noise, else ``sign_<verdict>``."""
        if verdict in ("unsigned", "bad_signature"):
            try:
                msgs = self._checker.parse_buffer(frame) or []
            except Exception:
                msgs = []
            if self._checker.buf_len() > 0:
                self._checker = self._new_parser()
            if (
                msgs
                and msgs[0].get_type() == "BAD_DATA"
                and "CRC" in str(getattr(msgs[0], "reason", ""))
            ):
                return "bad_crc"
        return f"sign_{verdict}"

    @property
    def bad_datagram_count(self) -> int:
        """Total of the error counters (reported as SYS_STATUS.errors_comm)."""
        keys = (
            "parse_error",
            "truncated",
            "bad_crc",
            "bad_data",
            "unknown_msg",
            "wrong_target",
            "bad_setpoint",
            "handler_error",
            *SIGN_REJECT_COUNTERS,
        )
        return sum(self.counters[k] for k in keys)

    def _new_parser(self) -> Any:
        mav = M.MAVLink(None, srcSystem=self.config.sysid, srcComponent=self.config.compid)
        mav.robust_parsing = True
        return mav

    def _handle(self, msg: Any, now_unix_s: float) -> list[bytes]:
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            reason = str(getattr(msg, "reason", ""))
            if "CRC" in reason:
                self.counters["bad_crc"] += 1
            elif "unknown MAVLink message ID" in reason:
                self.counters["unknown_msg"] += 1
            else:
                self.counters["bad_data"] += 1
            return []
        if msg.get_srcSystem() == self.config.sysid:
            self.counters["own_sysid"] += 1
            return []
        # one counter per known type; pymavlink names unknown ids UNKNOWN_<id> (2^24 of
        # them), which would let a junk flood grow the counters without bound
        self.counters["unknown_msg" if mtype.startswith("UNKNOWN_") else f"rx:{mtype}"] += 1
        handler = self._handler_map.get(mtype)
        if handler is None:
            self.counters["ignored"] += 1
            return []
        if not self._for_us(msg):
            self.counters["wrong_target"] += 1
            return []
        if (
            mtype in _ENFORCED
            and self.params.get("SYSID_ENFORCE") >= 1
            and msg.get_srcSystem() != self._my_gcs()
        ):
            self.counters["sysid_enforced"] += 1
            return []
        return handler(msg, now_unix_s)

    def _my_gcs(self) -> int:
        return round(self.params.get("SYSID_MYGCS"))

    def _for_us(self, msg: Any) -> bool:
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        return ts in (0, self.config.sysid) and tc in (0, self.config.compid)

    def _handlers(self) -> dict[str, Callable[[Any, float], list[bytes]]]:
        return {
            "HEARTBEAT": self._on_heartbeat,
            "COMMAND_LONG": self._on_command_long,
            "COMMAND_INT": self._on_command_int,
            "SET_MODE": self._on_set_mode,
            "SET_POSITION_TARGET_LOCAL_NED": self._on_position_target,
            "PARAM_REQUEST_LIST": self._on_param_request_list,
            "PARAM_REQUEST_READ": self._on_param_request_read,
            "PARAM_SET": self._on_param_set,
            "TIMESYNC": self._on_timesync,
            "PING": self._on_ping,
            "FILE_TRANSFER_PROTOCOL": self._on_ftp,
            "SETUP_SIGNING": self._on_setup_signing,
            **{
                name: functools.partial(self._on_mission, handler)
                for name, handler in self.missions.handlers().items()
            },
        }

    # --------------------------------------------------------------- handlers

    def _on_mission(
        self, handler: Callable[[Any], list[Any]], msg: Any, now_unix_s: float
    ) -> list[bytes]:
        return [self._pack(m) for m in handler(msg)]

    def _on_heartbeat(self, msg: Any, now_unix_s: float) -> list[bytes]:
        if msg.type != M.MAV_TYPE_GCS:
            return []
        if self.config.kind == "ardupilot" and msg.get_srcSystem() != self._my_gcs():
            self.counters["gcs_heartbeat_not_mygcs"] += 1
            return []
        self.autopilot.gcs_heartbeat()
        return []

    def _on_setup_signing(self, msg: Any, now_unix_s: float) -> list[bytes]:
        """SETUP_SIGNING: new key and initial timestamp, or all zeros to turn signing off.

        It only gets here unsigned while signing is off, else verified with the
        current key (see module notes). No reply: ArduPilot sends none.
        """
        if msg.target_system != self.config.sysid:  # never a broadcast key change
            self.counters["wrong_target"] += 1
            return []
        if msg.get_srcSystem() != self._my_gcs():
            self.counters["setup_signing_refused"] += 1
            log.warning(
                "sysid %d: SETUP_SIGNING from sysid %d (not SYSID_MYGCS) refused",
                self.config.sysid,
                msg.get_srcSystem(),
            )
            return []
        key = bytes(bytearray(msg.secret_key))
        timestamp = int(msg.initial_timestamp)
        if len(key) != KEY_LEN:
            self.counters["bad_data"] += 1
            return []
        if key == bytes(KEY_LEN):
            if timestamp != 0:
                self.counters["setup_signing_refused"] += 1
                log.warning(
                    "sysid %d: SETUP_SIGNING with an all-zero key refused", self.config.sysid
                )
                return []
            self._set_signing_key(None)
            self.counters["setup_signing_off"] += 1
            self.status.signing(False)
            log.info("sysid %d: signing turned off by SETUP_SIGNING", self.config.sysid)
            return []
        self._set_signing_key(key, timestamp)
        self.counters["setup_signing_on"] += 1
        self.status.signing(True)
        log.info(
            "sysid %d: signing key %s set by SETUP_SIGNING (initial timestamp %d, clock %d)",
            self.config.sysid,
            key_id(key),
            timestamp,
            signing_timestamp(now_unix_s),
        )
        return []

    def _on_timesync(self, msg: Any, now_unix_s: float) -> list[bytes]:
        if msg.tc1 != 0:  # a reply to someone's request, not a request
            return []
        # tc1 = our clock in ns (simulation time, as a SITL's boot clock), ts1 echoed
        return [self._pack(M.MAVLink_timesync_message(self._time_ns(), msg.ts1))]

    def _on_ping(self, msg: Any, now_unix_s: float) -> list[bytes]:
        if msg.target_system != 0:  # a response to a ping we never sent
            return []
        return [
            self._pack(
                M.MAVLink_ping_message(
                    msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent()
                )
            )
        ]

    def _on_ftp(self, msg: Any, now_unix_s: float) -> list[bytes]:
        """NAK every MAVLink FTP request, so tools fall back to the parameter protocol at once.

        Header layout (https://mavlink.io/en/services/ftp.html): seq u16, session u8,
        opcode u8, size u8, req_opcode u8, burst_complete u8, padding u8, offset u32.
        """
        payload = bytes(msg.payload)
        if len(payload) < _FTP_HEADER.size:
            self.counters["bad_data"] += 1
            return []
        seq, session, opcode, *_ = _FTP_HEADER.unpack_from(payload)
        if opcode in (_FTP_NAK, _FTP_ACK):
            return []
        error = _FTP_ERR_FILE_NOT_FOUND if opcode in (3, 4) else _FTP_ERR_UNKNOWN_COMMAND
        header = _FTP_HEADER.pack((seq + 1) & 0xFFFF, session, _FTP_NAK, 1, opcode, 0, 0, 0)
        body = list(header + bytes([error]))
        body += [0] * (251 - len(body))
        return [
            self._pack(
                M.MAVLink_file_transfer_protocol_message(
                    0, msg.get_srcSystem(), msg.get_srcComponent(), body
                )
            )
        ]

    def _on_set_mode(self, msg: Any, now_unix_s: float) -> list[bytes]:
        mode = decode_mode(self.config.kind, msg.base_mode, msg.custom_mode)
        result = CommandResult.UNSUPPORTED if mode is None else self.autopilot.set_mode(mode)
        return [
            self._ack(
                M.MAV_CMD_DO_SET_MODE, int(result), msg.get_srcSystem(), msg.get_srcComponent()
            )
        ]

    def _on_command_long(self, msg: Any, now_unix_s: float) -> list[bytes]:
        cmd = _Cmd.of(msg, msg.param5, msg.param6, msg.param7, M.MAV_FRAME_GLOBAL, is_int=False)
        return self._on_command(cmd, now_unix_s)

    def _on_command_int(self, msg: Any, now_unix_s: float) -> list[bytes]:
        cmd = _Cmd.of(msg, float(msg.x), float(msg.y), msg.z, msg.frame, is_int=True)
        return self._on_command(cmd, now_unix_s)

    def _on_command(self, cmd: _Cmd, now_unix_s: float) -> list[bytes]:
        extra: list[bytes] = []
        result = self._run_command(cmd, extra, now_unix_s)
        # ACK first, then what was requested (MAV_CMD_REQUEST_MESSAGE semantics)
        return [self._ack(cmd.command, int(result), cmd.src_sys, cmd.src_comp), *extra]

    def _run_command(self, cmd: _Cmd, extra: list[bytes], now_unix_s: float) -> int:
        p1, p2, p3, _p4 = cmd.params
        ap = self.autopilot
        c = cmd.command
        if c == M.MAV_CMD_COMPONENT_ARM_DISARM:
            if p1 >= 0.5:
                result = ap.arm()
                if result is CommandResult.DENIED:
                    on_ground = ap.landed_state is LandedState.ON_GROUND
                    self.status.arm_refused("battery empty" if on_ground else "vehicle in the air")
                return int(result)
            return int(ap.disarm(force=_finite(p2) and round(p2) == FORCE_ARM_MAGIC))
        if c == M.MAV_CMD_NAV_TAKEOFF:
            return int(ap.takeoff(self._takeoff_alt_m(cmd)))
        if c == M.MAV_CMD_NAV_LAND:
            return int(ap.land())
        if c == M.MAV_CMD_NAV_LOITER_UNLIM:
            return int(ap.hold())
        if c == M.MAV_CMD_DO_SET_MODE:
            mode = decode_do_set_mode(self.config.kind, p1, p2, p3)
            return int(CommandResult.UNSUPPORTED if mode is None else ap.set_mode(mode))
        if c == M.MAV_CMD_DO_REPOSITION:
            pos = self._reposition_target(cmd)
            return int(CommandResult.DENIED if pos is None else ap.reposition(pos))
        if c == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            msg_id = int(p1) if _finite(p1) else -1
            if msg_id not in self._builder_map or not _finite(p2):
                return int(
                    CommandResult.UNSUPPORTED
                    if msg_id not in self._builder_map
                    else CommandResult.DENIED
                )
            self._set_interval(msg_id, float(p2))
            return int(CommandResult.ACCEPTED)
        if c == M.MAV_CMD_GET_MESSAGE_INTERVAL:
            msg_id = int(p1) if _finite(p1) else -1
            if msg_id not in self._builder_map:
                return int(CommandResult.UNSUPPORTED)
            iv = self._interval_s[msg_id]
            interval_us = -1 if iv is None else round(iv * 1e6)
            extra.append(self._pack(M.MAVLink_message_interval_message(msg_id, interval_us)))
            return int(CommandResult.ACCEPTED)
        if c == M.MAV_CMD_REQUEST_MESSAGE:
            msg_id = int(p1) if _finite(p1) else -1
            built = self._build(msg_id, now_unix_s)
            if built is None:
                return int(CommandResult.UNSUPPORTED)
            extra.append(self._pack(built))
            return int(CommandResult.ACCEPTED)
        if c == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            extra.append(self._pack(self._autopilot_version()))
            return int(CommandResult.ACCEPTED)
        self.counters["unsupported_command"] += 1
        return int(CommandResult.UNSUPPORTED)

    def _takeoff_alt_m(self, cmd: _Cmd) -> float | None:
        """Takeoff altitude above home, m, or None for the default.

        PX4 reads param7 as AMSL altitude; ArduCopter as altitude above home.
        """
        z = cmd.z
        if not _finite(z):
            return None
        if cmd.is_int and cmd.frame in _RELATIVE_ALT_FRAMES:
            return float(z)
        if self.config.kind == "px4":
            alt = float(z) - self.config.home.alt_m
            return alt if alt > 0 else None
        return float(z) if z > 0 else None

    def _reposition_target(self, cmd: _Cmd) -> np.ndarray | None:
        """NED position of a MAV_CMD_DO_REPOSITION (NaN/absent fields keep the current value)."""
        body_pos = np.asarray(self.autopilot.body.pos_ned_m, dtype=float)
        scale = 1e-7 if cmd.is_int else 1.0
        if cmd.is_int and ((cmd.x == 0 and cmd.y == 0) or _INT32_MAX in (cmd.x, cmd.y)):
            lat = lon = math.nan  # "no change" (MAVLink: INT32_MAX, or 0/0 from older GCSs)
        else:
            lat, lon = cmd.x * scale, cmd.y * scale
        home = self.config.home
        cur_lat, cur_lon, cur_alt = ned_to_global(body_pos, home)
        lat = lat if _finite(lat) else cur_lat
        lon = lon if _finite(lon) else cur_lon
        if not (-90 <= lat <= 90 and -180 <= lon <= 180):
            return None
        if not _finite(cmd.z):
            alt_amsl = cur_alt
        elif cmd.frame in _RELATIVE_ALT_FRAMES:
            alt_amsl = home.alt_m + float(cmd.z)
        elif cmd.frame in _AMSL_FRAMES:
            alt_amsl = float(cmd.z)
        else:
            return None
        return global_to_ned(lat, lon, alt_amsl, home)

    def _on_position_target(self, msg: Any, now_unix_s: float) -> list[bytes]:
        if msg.coordinate_frame not in _LOCAL_FRAMES:
            self.counters["bad_setpoint"] += 1
            return []
        mask = int(msg.type_mask)
        pos = None if mask & IGNORE_POS == IGNORE_POS else np.array([msg.x, msg.y, msg.z])
        vel = None if mask & IGNORE_VEL == IGNORE_VEL else np.array([msg.vx, msg.vy, msg.vz])
        acc = None if mask & IGNORE_ACC == IGNORE_ACC else np.array([msg.afx, msg.afy, msg.afz])
        yaw = None if mask & IGNORE_YAW else float(msg.yaw)
        yaw_rate = None if mask & IGNORE_YAW_RATE else float(msg.yaw_rate)
        if mask & FORCE_SET:  # a force setpoint is not something we fly
            acc = None
        vectors = [v for v in (pos, vel, acc) if v is not None]
        scalars = [v for v in (yaw, yaw_rate) if v is not None]
        if (
            not vectors
            or not all(np.all(np.isfinite(v)) for v in vectors)
            or not all(math.isfinite(s) for s in scalars)
        ):
            self.counters["bad_setpoint"] += 1
            return []
        if pos is not None and msg.coordinate_frame == M.MAV_FRAME_LOCAL_OFFSET_NED:
            pos = pos + np.asarray(self.autopilot.body.pos_ned_m, dtype=float)
        self.autopilot.set_position_target(
            PositionTarget(
                pos_ned_m=pos,
                vel_ned_m_s=vel,
                acc_ned_m_s2=acc,
                yaw_rad=yaw,
                yaw_rate_rad_s=yaw_rate,
            )
        )
        return []

    def _on_param_request_list(self, msg: Any, now_unix_s: float) -> list[bytes]:
        return [self._param_value(i) for i in range(self.params.count)]

    def _on_param_request_read(self, msg: Any, now_unix_s: float) -> list[bytes]:
        index = int(msg.param_index)
        if index < 0:
            found = self.params.index_of(_param_id(msg.param_id))
            if found is None:
                self.counters["unknown_param"] += 1
                return []
            index = found
        if index >= self.params.count:
            self.counters["unknown_param"] += 1
            return []
        return [self._param_value(index)]

    def _on_param_set(self, msg: Any, now_unix_s: float) -> list[bytes]:
        name = _param_id(msg.param_id)
        index = self.params.index_of(name)
        if index is None:
            self.counters["unknown_param"] += 1
            return []
        if not self.params.set(name, float(msg.param_value)):
            self.counters["param_rejected"] += 1
        return [self._param_value(index)]

    # ---------------------------------------------------------------- streams

    def poll(self, now_unix_s: float) -> list[bytes]:
        """Stream messages due at the autopilot's current time, packed ([] if SIM_TELEM_OFF)."""
        self._now_unix_s = now_unix_s
        if self.params.get("SIM_TELEM_OFF") >= 0.5:
            return []
        t = self.autopilot.time_s
        out: list[bytes] = []
        for msg_id, interval in self._interval_s.items():
            if interval is None or t < self._next_due_s[msg_id]:
                continue
            nxt = self._next_due_s[msg_id] + interval
            self._next_due_s[msg_id] = nxt if nxt > t else t + interval
            built = self._build(msg_id, now_unix_s)
            if built is not None:
                out.append(self._pack(built))
        for severity, text in self.status.observe(self.autopilot):
            out.append(self._pack(M.MAVLink_statustext_message(severity, text.encode(), 0, 0)))
        return out

    def poll_traffic(
        self, traffic: Sequence[Traffic], now_unix_s: float | None = None
    ) -> list[bytes]:
        """ADSB_VEHICLE reports of ``traffic`` due now, packed (SIM_ADSB_OUT, SIM_ADSB_HZ).

        [] unless SIM_ADSB_OUT is 1, or when SIM_TELEM_OFF silences the vehicle.
        ``now_unix_s`` (wall clock, s) stamps signed frames; None: the last one given.
        """
        if now_unix_s is not None:
            self._now_unix_s = now_unix_s
        if self.params.get("SIM_ADSB_OUT") < 0.5 or self.params.get("SIM_TELEM_OFF") >= 0.5:
            return []
        msgs = self._adsb_out.poll(
            self.autopilot.time_s, self.params.get("SIM_ADSB_HZ"), traffic, self.config.home
        )
        return [self._pack(m) for m in msgs]

    def _set_interval(self, msg_id: int, interval_us: float) -> None:
        """MAV_CMD_SET_MESSAGE_INTERVAL semantics: -1 off, 0 default, > 0 interval in µs."""
        if interval_us == 0:
            rate = self.config.rates_hz.get(msg_id, 0.0)
            interval = 1.0 / rate if rate > 0 else None
        elif interval_us < 0:
            interval = None
        else:
            interval = interval_us * 1e-6
        self._interval_s[msg_id] = interval
        self._next_due_s[msg_id] = self.autopilot.time_s

    def _ack(self, command: int, result: int, target_sys: int, target_comp: int) -> bytes:
        return self._pack(
            M.MAVLink_command_ack_message(command, result, 0, 0, target_sys, target_comp)
        )

    def _param_value(self, index: int) -> bytes:
        """PARAM_VALUE of the parameter at ``index``, of its declared type; the value as a
        float (C cast, as ArduPilot: MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT)."""
        name = self.params.name_at(index)
        kind = M.MAV_PARAM_TYPE_INT32 if self.params.is_integer(index) else M.MAV_PARAM_TYPE_REAL32
        return self._pack(
            M.MAVLink_param_value_message(
                name.encode("ascii"),
                self.params.get(name),
                kind,
                self.params.count,
                index,
            )
        )

    def _pack(self, msg: Any) -> bytes:
        if self._verifier is not None:
            # pymavlink adds one per frame; keep the signing timestamp on the wall clock
            advance_outgoing(self._tx, self._now_unix_s)
        buf = bytes(msg.pack(self._tx))
        self._tx.seq = (self._tx.seq + 1) % 256  # pack() does not advance the sequence
        return buf


def _msg_id(frame: bytes) -> int:
    """Message id from a complete frame's header (MAVLink 2: 24 bits at 7..9; 1: byte 5)."""
    if frame[0] == 0xFD:
        return frame[7] | (frame[8] << 8) | (frame[9] << 16)
    return frame[5]


def _finite(v: float) -> bool:
    return math.isfinite(float(v))


def _param_id(raw: Any) -> str:
    s = raw.decode("ascii", "replace") if isinstance(raw, bytes | bytearray) else str(raw)
    return s.split("\x00", 1)[0]
