"""Provision a vehicle's MAVLink 2 signing key: the sans-I/O procedures behind
``delaygcs signing`` (:mod:`gcs.cli.signing`).

A key file holds a passphrase; the key is its SHA-256, as MAVProxy's ``signing
setup PASSPHRASE`` derives it (:func:`gcs.link.signing.read_key_file`). Only the
key's :func:`~gcs.link.signing.key_id` is ever printed.

How it is done (MAVLink message-signing guide,
https://mavlink.io/en/guide/message_signing.html; ArduPilot's
``GCS_MAVLINK::handle_setup_signing``; MAVProxy's ``mavproxy_signing.py``)
--------------------------------------------------------------------------
1. Wait for a HEARTBEAT from the vehicle's autopilot (``--sysid``, component 1)
   and check it against the keys given. Nothing is sent to the vehicle
   before: a vehicle that signs with a key we do not hold is left alone
   (exit 1, "nothing sent").
2. ``setup``: SETUP_SIGNING (message 256) with the new key and
   ``initial_timestamp`` = our signing timestamp now, laid out as MAVProxy's
   ``cmd_signing_setup`` (:meth:`gcs.link.codec.MavlinkCodec.setup_signing`).
   It is sent unsigned to a vehicle that does not sign (a vehicle with
   signing off accepts it so), signed with ``--current-key-file`` to a
   vehicle whose heartbeats verify with that key (one that signs accepts it
   only so). ``remove``: the all-zero key with timestamp 0 (MAVProxy's
   ``cmd_signing_remove``), signed with the current key; the vehicle turns
   signing off.
3. Confirm: ``setup`` waits for a heartbeat that verifies with the new key
   (:class:`gcs.link.signing.SignatureVerifier`, replay rules included),
   ``remove`` for an unsigned one. The vehicle sends no reply to
   SETUP_SIGNING, and UDP may drop it, so it is re-sent every
   ``RETRY_INTERVAL_S`` (at most ``MAX_SENDS`` times) until confirmed or
   ``--timeout-s``. A re-send that arrives after the vehicle switched is
   refused by it (wrong signature) or repeats the same change: harmless.

Meanwhile a GCS HEARTBEAT goes out once a second, signed with the key the
vehicle is expected to hold: a vehicle that answers whoever talks to it
(``udpout:``, the simulator, ArduPilot) then keeps sending to us.

The key crosses the link in clear inside SETUP_SIGNING: provision over a link
you trust. Exit status: 0 confirmed (or nothing to do), 1 timeout or a vehicle
that signs with another key, 2 bad arguments or an unreadable key file.

The procedures (:class:`Provisioner`, :class:`StatusProbe`) take datagrams and
times and return the bytes to send; :mod:`gcs.cli.signing` moves them over one
link (:func:`gcs.link.transport.open_link`).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Final, Literal

from pymavlink.dialects.v20 import common as mavlink2

from gcs.link.codec import MavlinkCodec
from gcs.link.events import Heartbeat
from gcs.link.framing import split_frames
from gcs.link.signing import KEY_LEN, SignatureVerifier, Verdict, is_signed, key_id

RETRY_INTERVAL_S: Final = 1.0
"""Seconds between SETUP_SIGNING sends while unconfirmed (vehicles send HEARTBEAT at 1 Hz)."""
MAX_SENDS: Final = 4
"""SETUP_SIGNING sends at most, the first included."""
GCS_HEARTBEAT_PERIOD_S: Final = 1.0
"""Our GCS HEARTBEAT period, s."""
AUTOPILOT_COMPID: Final = 1
"""MAV_COMP_ID_AUTOPILOT1: whose heartbeats are checked, and SETUP_SIGNING's target component."""
NO_HEARTBEAT_HINT: Final = (
    "a vehicle that signs talks only to whoever sent it a frame signed "
    "with its key: over udpout give that key, or listen with udpin on "
    "the port it sends to"
)
"""Added to a no-heartbeat timeout: the likely reason over ``udpout:``."""

Action = Literal["setup", "remove"]


@dataclass(frozen=True, kw_only=True, slots=True)
class HeartbeatSeen:
    """One autopilot HEARTBEAT of the target, with its signature checked.

    Attributes
    ----------
    rx_time_s : float
        Receive time, Unix s.
    signed : bool
        The frame carries a signature (checked or not).
    verdicts : Mapping[str, Verdict]
        Per key role (``"new"``, ``"current"``, ``"given"``): the verdict of
        that key's :class:`~gcs.link.signing.SignatureVerifier` on the frame.
    """

    rx_time_s: float
    signed: bool
    verdicts: Mapping[str, Verdict]

    def verifies(self, role: str) -> bool:
        """Whether the key of ``role`` was given and verified this heartbeat."""
        return self.verdicts.get(role) == "ok"


class HeartbeatWatch:
    """Finds the autopilot heartbeats of one sysid in datagrams and checks them against keys.

    A keyless :class:`~gcs.link.codec.MavlinkCodec` decodes each frame (it
    checks the CRC and accepts signed and unsigned frames alike); each
    heartbeat frame is then checked by one verifier per key, so the replay
    rules apply per key.

    Parameters
    ----------
    sysid : int
        The vehicle's system id.
    keys : Mapping[str, bytes]
        Role -> 32-byte key.
    """

    def __init__(self, sysid: int, keys: Mapping[str, bytes]) -> None:
        self.sysid = sysid
        self._codec = MavlinkCodec()
        self._verifiers = {role: SignatureVerifier(k) for role, k in keys.items()}

    def feed(self, data: bytes, *, rx_time_s: float, peer: Any) -> list[HeartbeatSeen]:
        """The target's heartbeats in one datagram (or TCP chunk), oldest first."""
        out: list[HeartbeatSeen] = []
        spans, _ = split_frames(data)
        for start, end, is_frame in spans:
            if not is_frame:
                continue
            frame = data[start:end]
            decoded = self._codec.decode_datagram(frame, rx_time_s=rx_time_s, peer=peer)
            if not any(
                isinstance(e, Heartbeat)
                and e.sysid == self.sysid
                and e.compid == AUTOPILOT_COMPID
                and not e.is_gcs
                for e in decoded.events
            ):
                continue
            verdicts = {r: v.check(frame, rx_time_s) for r, v in self._verifiers.items()}
            out.append(
                HeartbeatSeen(rx_time_s=rx_time_s, signed=is_signed(frame), verdicts=verdicts)
            )
        return out


@dataclass(frozen=True, kw_only=True, slots=True)
class Outcome:
    """How a procedure ended: exit status, one human line, a JSON-able report."""

    exit_code: int
    message: str
    report: Mapping[str, Any]


def _describe(hb: HeartbeatSeen | None) -> str:
    if hb is None:
        return "none seen"
    if not hb.signed:
        return "unsigned"
    return "signed (" + ", ".join(f"{r} key: {v}" for r, v in sorted(hb.verdicts.items())) + ")"


class _Procedure:
    """What :class:`Provisioner` and :class:`StatusProbe` share: fed time, deadline, heartbeat.

    There is no clock: time is what their ``feed`` and ``tick`` are given (Unix s).
    """

    def __init__(self, *, sysid: int, start_s: float, timeout_s: float) -> None:
        if not 1 <= sysid <= 254:
            raise ValueError(f"--sysid must be in 1..254, got {sysid}")
        if not timeout_s > 0:
            raise ValueError(f"--timeout-s must be > 0, got {timeout_s}")
        self.sysid = sysid
        self.timeout_s = timeout_s
        self._now_s = start_s
        self._deadline_s = start_s + timeout_s
        self._next_heartbeat_s = start_s
        self.outcome: Outcome | None = None

    def _advance(self, now_s: float) -> bool:
        """Move the time up to ``now_s``; False once done (at the deadline: done now)."""
        self._now_s = max(self._now_s, now_s)
        if self.outcome is not None:
            return False
        if self._now_s >= self._deadline_s:
            self.outcome = self._at_deadline()
            return False
        return True

    def _at_deadline(self) -> Outcome:
        """The outcome when the time runs out."""
        raise NotImplementedError

    def _heartbeat_due(self) -> bool:
        """Whether our GCS HEARTBEAT is due now; if so, the next one is scheduled."""
        if self._now_s < self._next_heartbeat_s:
            return False
        self._next_heartbeat_s = self._now_s + GCS_HEARTBEAT_PERIOD_S
        return True


class Provisioner(_Procedure):
    """``setup`` or ``remove`` as a sans-I/O state machine (see the module notes).

    Feed it every received datagram (:meth:`feed`) and call :meth:`tick`
    regularly; both return the frames to send to the vehicle. :attr:`outcome`
    is set once it is done.

    Parameters
    ----------
    action : {"setup", "remove"}
    sysid : int
        The vehicle, 1..254.
    new_key : bytes or None
        The key to install (``setup`` only).
    current_key : bytes or None
        The key the vehicle signs with now, if it does (needed by ``remove``).
    start_s : float
        Unix time at the start, s.
    timeout_s : float
        Give up after, s (waiting for the first heartbeat included).
    """

    def __init__(
        self,
        *,
        action: Action,
        sysid: int,
        new_key: bytes | None,
        current_key: bytes | None,
        start_s: float,
        timeout_s: float,
    ) -> None:
        super().__init__(sysid=sysid, start_s=start_s, timeout_s=timeout_s)
        if action == "setup" and new_key is None:
            raise ValueError("setup needs the new key (--signing-key-file)")
        if action == "remove" and current_key is None:
            raise ValueError("remove needs the vehicle's key (--current-key-file)")
        if new_key is not None and new_key == bytes(KEY_LEN):
            raise ValueError("the all-zero key turns signing off: use 'delaygcs signing remove'")
        self.action = action
        self._new_key = new_key
        self._current_key = current_key
        clock = lambda: self._now_s  # noqa: E731 -- signing timestamps follow the fed time
        self._plain = MavlinkCodec(signing_clock=clock)
        self._with_current = (
            None
            if current_key is None
            else MavlinkCodec(signing_key=current_key, signing_clock=clock)
        )
        self._with_new = (
            None if new_key is None else MavlinkCodec(signing_key=new_key, signing_clock=clock)
        )
        keys = {r: k for r, k in (("new", new_key), ("current", current_key)) if k is not None}
        self._watch = HeartbeatWatch(sysid, keys)
        self._sender: MavlinkCodec | None = None  # packs SETUP_SIGNING, once decided
        # signed like the vehicle is expected to sign: one that signs answers only such frames
        self._heartbeat_codec = self._with_current or self._plain
        self._sends = 0
        self._last_send_s = start_s
        self._last: HeartbeatSeen | None = None
        self.heartbeats = 0

    # --------------------------------------------------------------- inputs
    def feed(self, data: bytes, *, rx_time_s: float, peer: Any) -> list[bytes]:
        """Handle one received datagram; returns the frames to send."""
        self._now_s = max(self._now_s, rx_time_s)
        out: list[bytes] = []
        for hb in self._watch.feed(data, rx_time_s=rx_time_s, peer=peer):
            if self.outcome is not None:
                break
            self.heartbeats += 1
            self._last = hb
            out += self._on_heartbeat(hb)
        return out

    def tick(self, now_s: float) -> list[bytes]:
        """Time passes: re-send, send our heartbeat, or time out; returns the frames to send."""
        if not self._advance(now_s):
            return []
        out: list[bytes] = []
        if (
            self._sender is not None
            and self._sends < MAX_SENDS
            and self._now_s - self._last_send_s >= RETRY_INTERVAL_S
        ):
            out.append(self._setup_frame())
        if self._heartbeat_due():
            out.append(self._heartbeat_codec.heartbeat())
        return out

    # --------------------------------------------------------------- states
    def _on_heartbeat(self, hb: HeartbeatSeen) -> list[bytes]:
        if self._confirmed(hb):
            self.outcome = self._done(already=self._sender is None)
            return []
        if self._sender is not None:  # sent; heartbeats still in the old state are in flight
            return []
        if not hb.signed:
            if self.action == "remove":  # _confirmed caught it; kept for clarity
                return []
            self._sender = self._plain
        elif hb.verifies("current"):
            assert self._with_current is not None
            self._sender = self._with_current
        else:
            self.outcome = self._refuse(hb)
            return []
        # from now on our heartbeats carry the key the vehicle is to hold
        self._heartbeat_codec = self._with_new or self._plain
        return [self._setup_frame()]

    def _confirmed(self, hb: HeartbeatSeen) -> bool:
        return hb.verifies("new") if self.action == "setup" else not hb.signed

    def _setup_frame(self) -> bytes:
        assert self._sender is not None
        self._sends += 1
        self._last_send_s = self._now_s
        if self.action == "setup":
            assert self._new_key is not None
            return self._sender.setup_signing(
                self.sysid, self._new_key, now_unix_s=self._now_s, target_compid=AUTOPILOT_COMPID
            )
        # MAVProxy's cmd_signing_remove: all-zero key, timestamp 0
        msg = mavlink2.MAVLink_setup_signing_message(
            self.sysid, AUTOPILOT_COMPID, bytes(KEY_LEN), 0
        )
        return self._sender.pack(msg, now_unix_s=self._now_s)

    # --------------------------------------------------------------- outcomes
    def _report(self, status: str) -> dict[str, Any]:
        return {
            "action": self.action,
            "sysid": self.sysid,
            "status": status,
            "key_id": None if self._new_key is None else key_id(self._new_key),
            "current_key_id": None if self._current_key is None else key_id(self._current_key),
            "setup_signing_sent": self._sends,
            "heartbeats": self.heartbeats,
        }

    def _done(self, *, already: bool) -> Outcome:
        if self.action == "setup":
            assert self._new_key is not None
            kid = key_id(self._new_key)
            text = (
                f"sysid {self.sysid} already signs with key_id {kid}; nothing sent"
                if already
                else f"sysid {self.sysid} now signs with key_id {kid} (confirmed by a "
                f"heartbeat verified with it; SETUP_SIGNING sent {self._sends}x)"
            )
        else:
            text = (
                f"sysid {self.sysid} does not sign; nothing to remove"
                if already
                else f"sysid {self.sysid} signing removed (confirmed by an unsigned "
                f"heartbeat; SETUP_SIGNING sent {self._sends}x)"
            )
        return Outcome(
            exit_code=0, message=text, report=self._report("unchanged" if already else "confirmed")
        )

    def _refuse(self, hb: HeartbeatSeen) -> Outcome:
        if self._current_key is None:
            why = (
                "it signs with a key other than the new one; give its key with "
                "--current-key-file to change it"
            )
        else:
            why = (
                f"its heartbeats do not verify with the current key "
                f"(key_id {key_id(self._current_key)}: {hb.verdicts.get('current')}); "
                "wrong --current-key-file?"
            )
        return Outcome(
            exit_code=1,
            message=f"sysid {self.sysid}: {why}; nothing sent, vehicle unchanged",
            report=self._report("refused"),
        )

    def _at_deadline(self) -> Outcome:
        if self.heartbeats == 0:
            text = (
                f"no heartbeat from sysid {self.sysid} within {self.timeout_s:g} s "
                f"({NO_HEARTBEAT_HINT})"
            )
            return Outcome(exit_code=1, message=text, report=self._report("no_heartbeat"))
        want = (
            f"heartbeat verified with key_id {key_id(self._new_key)}"
            if self._new_key is not None
            else "unsigned heartbeat"
        )
        text = (
            f"sysid {self.sysid} did not confirm within {self.timeout_s:g} s: no {want} "
            f"(SETUP_SIGNING sent {self._sends}x; last heartbeat {_describe(self._last)})"
        )
        return Outcome(exit_code=1, message=text, report=self._report("timeout"))


class StatusProbe(_Procedure):
    """``status``: listen for heartbeats of one sysid and tell whether they are signed.

    Parameters
    ----------
    sysid : int
        The vehicle, 1..254.
    key : bytes or None
        Also check the signatures against this key.
    start_s, timeout_s : float
        Unix time at the start and how long to listen at most, s.
    heartbeats : int
        Report after this many heartbeats.
    """

    def __init__(
        self,
        *,
        sysid: int,
        key: bytes | None,
        start_s: float,
        timeout_s: float,
        heartbeats: int,
    ) -> None:
        super().__init__(sysid=sysid, start_s=start_s, timeout_s=timeout_s)
        if heartbeats < 1:
            raise ValueError(f"--heartbeats must be >= 1, got {heartbeats}")
        self._key = key
        self._wanted = heartbeats
        clock = lambda: self._now_s  # noqa: E731
        # our heartbeat is signed with the key given, so a signing vehicle answers us
        self._codec = MavlinkCodec(signing_key=key, signing_clock=clock)
        self._watch = HeartbeatWatch(sysid, {} if key is None else {"given": key})
        self._seen: list[HeartbeatSeen] = []

    def feed(self, data: bytes, *, rx_time_s: float, peer: Any) -> list[bytes]:
        """Handle one received datagram (nothing is sent in reply)."""
        self._now_s = max(self._now_s, rx_time_s)
        if self.outcome is None:
            self._seen += self._watch.feed(data, rx_time_s=rx_time_s, peer=peer)
            if len(self._seen) >= self._wanted:
                self.outcome = self._result()
        return []

    def tick(self, now_s: float) -> list[bytes]:
        """Time passes: our 1 Hz heartbeat, or the report at the deadline."""
        if not self._advance(now_s):
            return []
        return [self._codec.heartbeat()] if self._heartbeat_due() else []

    def _at_deadline(self) -> Outcome:
        return self._result()

    def _result(self) -> Outcome:
        n = len(self._seen)
        signed = sum(hb.signed for hb in self._seen)
        verdicts = Counter(hb.verdicts["given"] for hb in self._seen if "given" in hb.verdicts)
        report: dict[str, Any] = {
            "sysid": self.sysid,
            "heartbeats": n,
            "signed_heartbeats": signed,
            "signs": None if n == 0 else signed == n,
            "key_id": None if self._key is None else key_id(self._key),
            "verifies": None if self._key is None or n == 0 else verdicts.get("ok", 0) == n,
            "verdicts": dict(verdicts),
        }
        if n == 0:
            return Outcome(
                exit_code=1,
                report=report,
                message=f"no heartbeat from sysid {self.sysid} ({NO_HEARTBEAT_HINT})",
            )
        if signed == 0:
            text = f"sysid {self.sysid} does not sign ({n} unsigned heartbeats)"
        elif signed < n:
            text = f"sysid {self.sysid} signs {signed} of {n} heartbeats"
        else:
            text = f"sysid {self.sysid} signs ({n} signed heartbeats)"
        if self._key is not None and signed:
            ok = verdicts.get("ok", 0)
            text += (
                f"; they verify with key_id {key_id(self._key)}"
                if ok == n
                else f"; {ok} of {n} verify with key_id {key_id(self._key)} ({dict(verdicts)})"
            )
        return Outcome(exit_code=0, message=text, report=report)


# ------------------------------------------------------------------- command line
