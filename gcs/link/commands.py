"""Commands -> bytes: the GCS's MAVLink messages, packed with its identity (and signed).

:class:`CommandEncoder` is the encoding half of :class:`gcs.link.codec.MavlinkCodec`:
one pymavlink ``MAVLink`` object for our identity and sequence numbers, and, with
a signing key, every frame signed with its timestamp moved up to the clock
(:func:`gcs.link.signing.advance_outgoing`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from gcs.link.framing import GCS_COMPID, GCS_SYSID
from gcs.link.signing import (
    KEY_LEN,
    advance_outgoing,
    configure_outgoing,
    signing_timestamp,
)


class CommandEncoder:
    """Packs the GCS's messages with its identity; signs them when given a key.

    Parameters
    ----------
    own_sysid, own_compid : int
        Our identity in outgoing frames (255/190 like MAVProxy and QGC).
    signing_key : bytes, optional
        32-byte MAVLink 2 signing key: sign everything packed.
    signing_link_id : int
        Link id in our signatures (0..255).
    signing_clock : callable
        Unix-time clock, s, read by :meth:`pack` when it is given no ``now_unix_s``.
    """

    def __init__(
        self,
        *,
        own_sysid: int = GCS_SYSID,
        own_compid: int = GCS_COMPID,
        signing_key: bytes | None = None,
        signing_link_id: int = 0,
        signing_clock: Callable[[], float] = time.time,
    ) -> None:
        if not 1 <= own_sysid <= 255 or not 0 <= own_compid <= 255:
            raise ValueError(f"bad own identity {own_sysid}/{own_compid}")
        self.own_sysid = own_sysid
        self.own_compid = own_compid
        self._tx = mavlink2.MAVLink(None, srcSystem=own_sysid, srcComponent=own_compid)
        self._signing_clock = signing_clock
        self._signs = signing_key is not None
        if signing_key is not None:
            configure_outgoing(
                self._tx, signing_key, link_id=signing_link_id, now_unix_s=signing_clock()
            )

    def pack(
        self, msg: Any, *, force_mavlink1: bool = False, now_unix_s: float | None = None
    ) -> bytes:
        """Serialise a pymavlink message with our identity and the next sequence number.

        With a signing key the frame is signed, its timestamp first moved up to
        ``now_unix_s`` (Unix s; default: the codec's ``signing_clock``).
        """
        if self._signs:
            if force_mavlink1:
                raise ValueError("a signing codec cannot send MAVLink 1 (it has no signature)")
            advance_outgoing(self._tx, self._signing_clock() if now_unix_s is None else now_unix_s)
        buf = bytes(msg.pack(self._tx, force_mavlink1=force_mavlink1))
        self._tx.seq = (self._tx.seq + 1) % 256
        return buf

    def setup_signing(
        self,
        target_sysid: int,
        key: bytes,
        *,
        now_unix_s: float,
        target_compid: int = 1,
    ) -> bytes:
        """SETUP_SIGNING (256) giving ``target_sysid`` the 32-byte ``key``, as MAVProxy does.

        MAVProxy's ``signing setup`` (``mavproxy_signing.py``) sends the key and
        ``initial_timestamp`` = its own signing timestamp now (10 µs units since
        2015-01-01), then signs with the key itself. The frame is signed only if
        this codec already is (a vehicle without a key accepts it either way).
        The key crosses the link in clear: set it up on a link you trust.
        """
        if not isinstance(key, bytes | bytearray) or len(key) != KEY_LEN:
            raise ValueError(f"a signing key is {KEY_LEN} bytes")
        return self.pack(
            self._tx.setup_signing_encode(
                target_sysid, target_compid, bytes(key), signing_timestamp(now_unix_s)
            ),
            now_unix_s=now_unix_s,
        )

    def heartbeat(self) -> bytes:
        """The GCS HEARTBEAT: type MAV_TYPE_GCS, autopilot MAV_AUTOPILOT_INVALID, state ACTIVE.

        Send at 1 Hz: ArduPilot's and PX4's GCS-loss failsafes watch it.
        """
        return self.pack(
            self._tx.heartbeat_encode(
                mavlink2.MAV_TYPE_GCS,
                mavlink2.MAV_AUTOPILOT_INVALID,
                0,
                0,
                mavlink2.MAV_STATE_ACTIVE,
            )
        )

    def command_long(
        self,
        target_sysid: int,
        command: int,
        params: Sequence[float] = (),
        *,
        target_compid: int = 1,
        confirmation: int = 0,
    ) -> bytes:
        """COMMAND_LONG with up to 7 params (missing ones are 0; NaN means "default" to PX4);
        ``confirmation`` 0-255 (the resend count, MAVLink's command protocol)."""
        p = _padded_params(params, 7, "COMMAND_LONG has 7 params")
        if not 0 <= confirmation <= 255:
            raise ValueError(f"confirmation must be 0-255, got {confirmation}")
        return self.pack(
            self._tx.command_long_encode(target_sysid, target_compid, command, confirmation, *p)
        )

    def command_int(
        self,
        target_sysid: int,
        command: int,
        *,
        frame: int = mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        params: Sequence[float] = (),
        x: int = 0,
        y: int = 0,
        z: float = 0.0,
        target_compid: int = 1,
    ) -> bytes:
        """COMMAND_INT: params 1-4, ``x``/``y`` as integers (degE7 for global frames), ``z``."""
        p = _padded_params(params, 4, "COMMAND_INT has 4 float params")
        return self.pack(
            self._tx.command_int_encode(
                target_sysid, target_compid, frame, command, 0, 0, *p, int(x), int(y), float(z)
            )
        )

    def arm(
        self, target_sysid: int, armed: bool, *, force: bool = False, confirmation: int = 0
    ) -> bytes:
        """MAV_CMD_COMPONENT_ARM_DISARM (param2 = 21196 forces it, as in ArduPilot/PX4).

        ``confirmation``, here and in the other command builders: 0 on the first send, one
        more on each resend of the same command (MAVLink's command protocol)."""
        return self.command_long(
            target_sysid,
            mavlink2.MAV_CMD_COMPONENT_ARM_DISARM,
            (1.0 if armed else 0.0, 21196.0 if force else 0.0),
            confirmation=confirmation,
        )

    def takeoff(self, target_sysid: int, altitude_m: float, *, confirmation: int = 0) -> bytes:
        """MAV_CMD_NAV_TAKEOFF to ``altitude_m`` above home (param7)."""
        if not math.isfinite(altitude_m) or altitude_m <= 0:
            raise ValueError(f"takeoff altitude must be > 0 m, got {altitude_m}")
        nan = math.nan
        return self.command_long(
            target_sysid,
            mavlink2.MAV_CMD_NAV_TAKEOFF,
            (0, 0, 0, nan, nan, nan, altitude_m),
            confirmation=confirmation,
        )

    def land(self, target_sysid: int) -> bytes:
        """MAV_CMD_NAV_LAND at the current position."""
        nan = math.nan
        return self.command_long(target_sysid, mavlink2.MAV_CMD_NAV_LAND, (0, 0, 0, nan, nan, nan))

    def set_mode(self, target_sysid: int, base_mode: int, custom_mode: int) -> bytes:
        """The SET_MODE message (see :func:`gcs.link.events.encode_mode` for the numbers)."""
        return self.pack(self._tx.set_mode_encode(target_sysid, base_mode, custom_mode))

    def do_set_mode(
        self, target_sysid: int, base_mode: int, custom_mode: int, *, confirmation: int = 0
    ) -> bytes:
        """MAV_CMD_DO_SET_MODE as COMMAND_LONG (acknowledged, unlike SET_MODE).

        PX4 takes the main mode in param2 and the sub mode in param3, so its
        custom_mode ``(main << 16) | (sub << 24)`` is split here; ArduPilot
        takes its mode number in param2.
        """
        main = (custom_mode >> 16) & 0xFF
        sub = (custom_mode >> 24) & 0xFF
        if main or sub:  # PX4 encoding
            params: tuple[float, ...] = (float(base_mode), float(main), float(sub))
        else:
            params = (float(base_mode), float(custom_mode))
        return self.command_long(
            target_sysid, mavlink2.MAV_CMD_DO_SET_MODE, params, confirmation=confirmation
        )

    def set_position_target_local_ned(
        self,
        target_sysid: int,
        *,
        time_boot_ms: int,
        pos_ned_m: Sequence[float] | None = None,
        vel_ned_m_s: Sequence[float] | None = None,
        acc_ned_m_s2: Sequence[float] | None = None,
        yaw_rad: float | None = None,
        yaw_rate_rad_s: float | None = None,
        target_compid: int = 1,
    ) -> bytes:
        """SET_POSITION_TARGET_LOCAL_NED in MAV_FRAME_LOCAL_NED, with the matching type_mask.

        The mask sets the *ignore* bit of every group not given (1|2|4
        position, 8|16|32 velocity, 64|128|256 acceleration, 1024 yaw, 2048
        yaw rate; force 512 never): position only gives 0x0DF8, velocity only
        0x0DC7, position + velocity 0x0DC0 -- ArduCopter's masks. See
        :func:`setpoint_type_mask`.
        """
        mask = setpoint_type_mask(
            pos=pos_ned_m is not None,
            vel=vel_ned_m_s is not None,
            acc=acc_ned_m_s2 is not None,
            yaw=yaw_rad is not None,
            yaw_rate=yaw_rate_rad_s is not None,
        )
        p = _vec3_or_zero("pos_ned_m", pos_ned_m)
        v = _vec3_or_zero("vel_ned_m_s", vel_ned_m_s)
        a = _vec3_or_zero("acc_ned_m_s2", acc_ned_m_s2)
        yaw = _finite_or_zero("yaw_rad", yaw_rad)
        yaw_rate = _finite_or_zero("yaw_rate_rad_s", yaw_rate_rad_s)
        if not 0 <= time_boot_ms <= 0xFFFFFFFF:
            raise ValueError(f"time_boot_ms must fit uint32, got {time_boot_ms}")
        return self.pack(
            self._tx.set_position_target_local_ned_encode(
                int(time_boot_ms),
                target_sysid,
                target_compid,
                mavlink2.MAV_FRAME_LOCAL_NED,
                mask,
                *p,
                *v,
                *a,
                yaw,
                yaw_rate,
            )
        )

    def timesync_reply(self, ts1_ns: int, now_s: float) -> bytes:
        """TIMESYNC answering a peer's request: ``tc1`` our clock (ns), ``ts1`` echoed
        (MAVLink's time synchronisation protocol, as QGroundControl answers)."""
        return self.pack(self._tx.timesync_encode(round(now_s * 1e9), ts1_ns))

    def timesync_request(self, now_s: float) -> tuple[bytes, int]:
        """TIMESYNC request: ``tc1 = 0``, ``ts1 = now`` in ns; returns (bytes, ts1_ns).

        The reply echoes ts1, so round trip = reply receive time - ts1 (give
        ``ts1_ns`` to :meth:`gcs.link.tracker.VehicleTracker.timesync_sent`).
        """
        ts1_ns = round(now_s * 1e9)
        return self.pack(self._tx.timesync_encode(0, ts1_ns)), ts1_ns

    def param_set(
        self,
        target_sysid: int,
        name: str,
        value: float,
        *,
        param_type: int = mavlink2.MAV_PARAM_TYPE_REAL32,
        target_compid: int = 1,
    ) -> bytes:
        """PARAM_SET of one parameter (name <= 16 ASCII characters)."""
        return self.pack(
            self._tx.param_set_encode(
                target_sysid, target_compid, _param_id(name), float(value), param_type
            )
        )

    def param_request_read(
        self, target_sysid: int, name: str = "", *, index: int = -1, target_compid: int = 1
    ) -> bytes:
        """PARAM_REQUEST_READ by name (index -1) or by index."""
        return self.pack(
            self._tx.param_request_read_encode(target_sysid, target_compid, _param_id(name), index)
        )

    def param_request_list(self, target_sysid: int, *, target_compid: int = 1) -> bytes:
        """PARAM_REQUEST_LIST: the vehicle answers with every PARAM_VALUE."""
        return self.pack(self._tx.param_request_list_encode(target_sysid, target_compid))

    def request_message(self, target_sysid: int, msgid: int, *, target_compid: int = 1) -> bytes:
        """MAV_CMD_REQUEST_MESSAGE (512): ask for one instance of message ``msgid``."""
        return self.command_long(
            target_sysid,
            mavlink2.MAV_CMD_REQUEST_MESSAGE,
            (float(msgid),),
            target_compid=target_compid,
        )

    def set_message_interval(
        self,
        target_sysid: int,
        msgid: int,
        rate_hz: float,
        *,
        target_compid: int = 1,
        confirmation: int = 0,
    ) -> bytes:
        """MAV_CMD_SET_MESSAGE_INTERVAL (511): stream ``msgid`` at ``rate_hz``.

        ``rate_hz > 0`` sends interval ``1e6 / rate_hz`` µs; 0 disables the
        stream (interval -1).
        """
        if not math.isfinite(rate_hz) or rate_hz < 0:
            raise ValueError(f"rate_hz must be >= 0, got {rate_hz}")
        interval_us = -1.0 if rate_hz == 0 else 1e6 / rate_hz
        return self.command_long(
            target_sysid,
            mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL,
            (float(msgid), interval_us),
            target_compid=target_compid,
            confirmation=confirmation,
        )


def setpoint_type_mask(
    *, pos: bool, vel: bool, acc: bool, yaw: bool = False, yaw_rate: bool = False
) -> int:
    """SET_POSITION_TARGET_* ``type_mask``: ignore bits of the groups *not* used."""
    if not (pos or vel or acc):
        raise ValueError("a setpoint needs at least one of position, velocity, acceleration")
    mask = 0
    if not pos:
        mask |= 0x007
    if not vel:
        mask |= 0x038
    if not acc:
        mask |= 0x1C0
    if not yaw:
        mask |= 0x400
    if not yaw_rate:
        mask |= 0x800
    return mask


def _padded_params(params: Sequence[float], n: int, limit: str) -> list[float]:
    """``params`` as floats padded with 0.0 to ``n``; more than ``n``: ValueError(``limit``)."""
    p = [float(x) for x in params]
    if len(p) > n:
        raise ValueError(f"{limit}, got {len(p)}")
    return p + [0.0] * (n - len(p))


def _vec3_or_zero(name: str, value: Sequence[float] | None) -> tuple[float, float, float]:
    if value is None:
        return (0.0, 0.0, 0.0)
    vals = tuple(float(x) for x in value)
    if len(vals) != 3 or not all(math.isfinite(x) for x in vals):
        raise ValueError(f"{name} must be 3 finite numbers, got {value!r}")
    return (vals[0], vals[1], vals[2])


def _finite_or_zero(name: str, value: float | None) -> float:
    if value is None:
        return 0.0
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value}")
    return float(value)


def _param_id(name: str) -> bytes:
    raw = name.encode("ascii")
    if len(raw) > 16:
        raise ValueError(f"parameter name {name!r} is longer than 16 characters")
    return raw
