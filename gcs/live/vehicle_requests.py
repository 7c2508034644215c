r"""The request/answer protocols a mission runs with its vehicles over the ground link.

Commands acknowledged with retries (MAVLink's command protocol: COMMAND_LONG until a
COMMAND_ACK to us arrives, IN_PROGRESS extending the wait), parameters read and set
(PARAM_REQUEST_READ / PARAM_SET answered by PARAM_VALUE), the autopilot's guided-mode
limits set for a mission and put back (:mod:`gcs.live.guided`), and the waits of a
mission's setup: heartbeats, streams, a first position (an autopilot's EKF may take tens
of seconds), the origin that anchors each vehicle's frame (:mod:`gcs.link.world`).
:class:`VehicleRequests` is the base of :class:`gcs.live.runner.MissionRunner`, which
owns the state it reads.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import logging
from collections.abc import Awaitable, Callable
from typing import TypeVar

from pymavlink.dialects.v20 import common as mavlink2

from gcs.core.mission import MissionConfig
from gcs.link.events import encode_mode
from gcs.link.tracker import VehicleSnapshot
from gcs.live.config import RunnerConfig
from gcs.live.ground_link import OnGroundLink
from gcs.live.guided import ParamSetting, guided_limits

logger = logging.getLogger(__name__)

_STREAMS_HZ: tuple[tuple[int, float], ...] = (
    (mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 50.0),
    (mavlink2.MAVLINK_MSG_ID_ATTITUDE, 50.0),
    (mavlink2.MAVLINK_MSG_ID_SYSTEM_TIME, 2.0),
    (mavlink2.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED, 50.0),
)
"""Streams requested from every vehicle, Hz. The setpoint echo runs at 50 Hz: the
tracker's uplink estimate is late by up to one echo period (gcs.link.tracker (c))."""
_ORIGIN_STREAMS_HZ: tuple[tuple[int, float], ...] = (
    (mavlink2.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN, 1.0),
    (mavlink2.MAVLINK_MSG_ID_HOME_POSITION, 0.5),
)
"""What anchors a vehicle's local frame in the mission frame (:mod:`gcs.link.world`), asked
for as a stream and once now (MAV_CMD_REQUEST_MESSAGE), every second until it comes:
ArduPilot sends them once, when its EKF sets its origin, unless asked for a rate."""
_GLOBAL_HZ = 10.0
"""GLOBAL_POSITION_INT rate asked of an intruder that sends no LOCAL_POSITION_NED, Hz."""
_ORIGIN_WAIT_S = 10.0
"""How long a vehicle that reports positions may take to say where its frame is, s."""


_T = TypeVar("_T")


class SetupError(RuntimeError):
    """The vehicle could not be brought to the mission start (with the reason)."""


async def request_until_answered(
    send: Callable[[], object],
    answer: Callable[[float], _T | None],
    *,
    clock: Callable[[], float],
    wait_s: float,
    tries: int,
    poll_s: float = 0.01,
    sleep: Callable[[float], Awaitable[object]] = asyncio.sleep,
) -> _T | None:
    """Send a request and poll for its answer, ``tries`` times: the first non-None
    ``answer(sent_at)`` (``sent_at``: our clock at the try's send; an answer must have
    arrived after it), or None when no try was answered within ``wait_s``."""
    for _attempt in range(tries):
        sent_at = clock()
        send()
        deadline = sent_at + wait_s
        while clock() < deadline:
            got = answer(sent_at)
            if got is not None:
                return got
            await sleep(poll_s)
    return None


def same_param_value(a: float, b: float) -> bool:
    """Whether two PARAM_VALUE values are the same setting (float32 on the wire)."""
    return abs(a - b) <= 1e-6 * max(1.0, abs(b))


class VehicleRequests(OnGroundLink):
    """Commands, parameters and setup waits (module docstring), on the subclass's state."""

    config: RunnerConfig
    mission_config: MissionConfig
    _clock: Callable[[], float]
    _progress: Callable[[str], None]
    _stop: asyncio.Event
    _params: dict[str, dict[str, float | bool | None]]
    """Autopilot parameters set for the mission (``MissionSummary.autopilot_params``)."""
    _param_types: dict[str, int]

    def _send(self, sysid: int, data: bytes) -> bool:
        return self.ground.send(sysid, data)

    def _snap(self, sysid: int) -> VehicleSnapshot | None:
        try:
            return self.tracker.snapshot(sysid, self._clock())
        except KeyError:
            return None

    async def _command(
        self, sysid: int, command: int, make: Callable[[int], bytes], what: str
    ) -> int:
        """Send a command until a COMMAND_ACK to us newer than the send arrives; its MAV_RESULT.

        ``make(confirmation)`` packs the command; ``confirmation`` is 0 on the first send and
        one more on each resend (MAVLink's command protocol: an autopilot may tell a resend
        from a new command by it, and must not run a resent command twice).

        "To us": the ACK's target_system/target_component are our codec's identity (or 0:
        not filled), so another ground station's command of the same id never answers
        ours (:meth:`gcs.link.tracker.VehicleTracker.last_ack`). MAV_RESULT_IN_PROGRESS
        extends the wait.

        Raises :class:`SetupError` after ``ack_retries`` unanswered tries.
        """
        cfg = self.config
        wait_s = self._reply_wait_s
        own = (self.codec.own_sysid, self.codec.own_compid)
        for attempt in range(cfg.ack_retries):
            sent_at = self._clock()
            self._send(sysid, make(min(attempt, 255)))
            deadline = sent_at + wait_s
            while self._clock() < deadline:
                ack = self.tracker.last_ack(sysid, command, to=own)
                if ack is not None and ack.rx_time_s >= sent_at:
                    if ack.result == mavlink2.MAV_RESULT_IN_PROGRESS:
                        deadline = self._clock() + wait_s
                    else:
                        return int(ack.result)
                await asyncio.sleep(0.01)
            logger.info("%s: no COMMAND_ACK (try %d)", what, attempt + 1)
        raise SetupError(f"{what}: no COMMAND_ACK from sysid {sysid} after {cfg.ack_retries} tries")

    async def _accepted(
        self, sysid: int, command: int, make: Callable[[int], bytes], what: str
    ) -> None:
        result = await self._command(sysid, command, make, what)
        if result != mavlink2.MAV_RESULT_ACCEPTED:
            raise SetupError(f"{what}: refused by sysid {sysid} (MAV_RESULT {result})")

    async def _wait_for(self, cond: Callable[[], bool], timeout_s: float, what: str) -> None:
        deadline = self._clock() + timeout_s
        while not cond():
            if self._clock() > deadline:
                raise SetupError(f"timed out waiting for {what}")
            if self._stop.is_set():
                raise SetupError(f"stopped while waiting for {what}")
            await asyncio.sleep(0.02)

    @property
    def _reply_wait_s(self) -> float:
        """How long one try of a request waits for its answer, s: the configured wait plus
        twice the delay bounds (there and back, with room)."""
        cfg = self.config
        return cfg.ack_timeout_s + 2e-3 * (cfg.uplink_ms + cfg.downlink_ms)

    async def _read_param(self, sysid: int, name: str) -> float | None:
        """The vehicle's value of parameter ``name`` (PARAM_REQUEST_READ, retried), or None
        when it does not answer (it has no such parameter)."""

        def answer(sent_at: float) -> float | None:
            pv = self.tracker.param(sysid, name)
            if pv is None or pv.rx_time_s < sent_at:
                return None
            self._param_types[name] = pv.param_type
            return pv.param_value

        return await request_until_answered(
            lambda: self._send(sysid, self.codec.param_request_read(sysid, name)),
            answer,
            clock=self._clock,
            wait_s=self._reply_wait_s,
            tries=self.config.ack_retries,
        )

    async def _set_param(self, sysid: int, name: str, value: float) -> bool:
        """PARAM_SET until the vehicle's PARAM_VALUE says ``value`` (retried); whether it did."""
        ptype = self._param_types.get(name, mavlink2.MAV_PARAM_TYPE_REAL32)

        def answer(sent_at: float) -> bool | None:
            pv = self.tracker.param(sysid, name)
            if pv is None or pv.rx_time_s < sent_at:
                return None
            return True if same_param_value(pv.param_value, value) else None

        done = await request_until_answered(
            lambda: self._send(sysid, self.codec.param_set(sysid, name, value, param_type=ptype)),
            answer,
            clock=self._clock,
            wait_s=self._reply_wait_s,
            tries=self.config.ack_retries,
        )
        return done is not None

    async def _apply_guided_limits(self, sysid: int, autopilot: int) -> None:
        """Set the autopilot's guided-mode limits to the plan's (:mod:`gcs.live.guided`),
        remembering its own values for :meth:`_restore_guided_limits`.

        A parameter the vehicle does not have is skipped with a warning; one it does not
        take fails the setup (it would fly faster than the plan)."""
        settings: tuple[ParamSetting, ...] = guided_limits(
            autopilot, self.mission_config.mpc_config()
        )
        # asked all at once: a vehicle without them (a simulator) costs one wait, not seven
        olds = await asyncio.gather(*(self._read_param(sysid, ps.name) for ps in settings))
        for ps, old in zip(settings, olds, strict=True):
            if old is None:
                logger.warning("parameter %s: no answer from sysid %d; not set", ps.name, sysid)
                continue
            entry: dict[str, float | bool | None] = {
                "vehicle": old,
                "mission": ps.value,
                "restored": False,
            }
            self._params[ps.name] = entry
            if same_param_value(old, ps.value):
                entry["restored"] = True  # nothing to put back
                continue
            if not await self._set_param(sysid, ps.name, ps.value):
                raise SetupError(
                    f"parameter {ps.name} = {ps.value:g} {ps.unit} ({ps.why}) not taken by "
                    f"sysid {sysid}"
                )
            logger.info("%s %g -> %g %s (%s)", ps.name, old, ps.value, ps.unit, ps.why)

    async def _restore_guided_limits(self) -> None:
        """Put back the vehicle's own values of the parameters the mission set."""
        sysid = self.config.controlled_sysid
        for name, entry in self._params.items():
            if entry["restored"]:
                continue
            old = entry["vehicle"]
            assert isinstance(old, float)
            entry["restored"] = await self._set_param(sysid, name, old)
            if not entry["restored"]:
                logger.warning("parameter %s: could not put back %g on sysid %d", name, old, sysid)

    async def _set_mode(self, sysid: int, autopilot: int, name: str) -> None:
        base, custom = encode_mode(autopilot, name)
        await self._accepted(
            sysid,
            mavlink2.MAV_CMD_DO_SET_MODE,
            lambda n: self.codec.do_set_mode(sysid, base, custom, confirmation=n),
            f"mode {name}",
        )

    # ------------------------------------------------------------------ setup
    async def _bring_up(
        self, sysids: tuple[int, ...], wait_s: float, what: str, *, global_ok: bool = False
    ) -> None:
        """Wait for the heartbeats of ``sysids``, ask for their streams, wait for positions."""
        routes = self.links.routes

        def heard() -> bool:
            known = routes()
            return all(
                s in known and (snap := self._snap(s)) is not None and snap.autopilot is not None
                for s in sysids
            )

        await self._wait_for(heard, wait_s, f"heartbeats of the {what} (sysids {sysids})")
        for sysid in sysids:
            for msgid, hz in _STREAMS_HZ:
                try:
                    await self._command(
                        sysid,
                        mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL,
                        _bind(self.codec.set_message_interval, sysid, msgid, hz),
                        f"message interval {msgid}",
                    )
                except SetupError as exc:  # some peers only stream what they stream
                    logger.warning("%s", exc)
            self.ground.keep_streams(sysid, (*_STREAMS_HZ, *_ORIGIN_STREAMS_HZ))
        await self._wait_for_positions(sysids, what, global_ok=global_ok)
        await self._wait_for_origins(sysids, what, global_ok=global_ok)

    async def _wait_for_positions(
        self, sysids: tuple[int, ...], what: str, *, global_ok: bool = False
    ) -> None:
        """Wait up to ``position_wait_s`` for a LOCAL_POSITION_NED of each of ``sysids`` (or,
        ``global_ok``, a GLOBAL_POSITION_INT, asked for at :data:`_GLOBAL_HZ` after a
        second without a position: a vehicle without a local frame): an autopilot reports
        one only once its EKF has a position (ArduCopter about 42 s after boot), so a GCS
        started with it waits, saying so every 5 s."""
        t0 = self._clock()
        wait_s = self.config.position_wait_s
        said = 0
        asked_global: set[int] = set()
        while True:
            missing = [s for s in sysids if not self._has_position(s, global_ok=global_ok)]
            if not missing:
                return
            waited = self._clock() - t0
            if global_ok and waited >= 1.0:
                for sysid in set(missing) - asked_global:
                    msgid = mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
                    self._send(sysid, self.codec.set_message_interval(sysid, msgid, _GLOBAL_HZ))
                    self.ground.keep_streams(sysid, ((msgid, _GLOBAL_HZ),))
                    asked_global.add(sysid)
            if waited >= wait_s:
                raise SetupError(
                    f"timed out waiting for LOCAL_POSITION_NED of the {what} (sysids "
                    f"{tuple(missing)}) after {wait_s:g} s: no EKF position"
                )
            if self._stop.is_set():
                raise SetupError(f"stopped while waiting for LOCAL_POSITION_NED of the {what}")
            if waited >= 5.0 * (said + 1):
                said = int(waited // 5.0)
                self._progress(
                    f"waiting for a position of the {what} (sysids {tuple(missing)}, its EKF): "
                    f"{waited:.0f} s of {wait_s:g}"
                )
            await asyncio.sleep(0.05)

    def _anchored(self, sysids: tuple[int, ...]) -> bool:
        return all(self.tracker.origin(s) is not None for s in sysids)

    def _has_position(self, sysid: int, *, global_ok: bool) -> bool:
        if self.tracker.latest_position(sysid) is not None:
            return True
        return global_ok and self.tracker.latest_global(sysid) is not None

    async def _wait_for_origins(
        self, sysids: tuple[int, ...], what: str, *, global_ok: bool = False
    ) -> None:
        """A vehicle whose frame is not anchored cannot be placed in the mission frame: ask
        for what anchors it (:data:`_ORIGIN_STREAMS_HZ`, not waiting for the ACKs) every
        second, up to :data:`_ORIGIN_WAIT_S`. With ``global_ok`` a vehicle that reports
        GLOBAL_POSITION_INT needs none (the runner places it from WGS84)."""
        deadline = self._clock() + _ORIGIN_WAIT_S
        while True:
            missing = [
                s
                for s in sysids
                if self.tracker.origin(s) is None
                and not (global_ok and self.tracker.latest_global(s) is not None)
            ]
            if not missing:
                return
            if self._stop.is_set():
                raise SetupError(f"stopped while waiting for the origin of the {what}")
            if self._clock() >= deadline:
                raise SetupError(
                    f"no GPS_GLOBAL_ORIGIN or HOME_POSITION from the {what} (sysids "
                    f"{tuple(missing)}) within {_ORIGIN_WAIT_S:g} s: its frame is unknown"
                )
            for sysid in missing:
                for msgid, hz in _ORIGIN_STREAMS_HZ:
                    self._send(sysid, self.codec.set_message_interval(sysid, msgid, hz))
                    self._send(sysid, self.codec.request_message(sysid, msgid))
            with contextlib.suppress(SetupError):
                await self._wait_for(functools.partial(self._anchored, tuple(missing)), 1.0, what)


def _bind(fn: Callable[..., bytes], a: int, b: int, c: float) -> Callable[[int], bytes]:
    return lambda n: fn(a, b, c, confirmation=n)
