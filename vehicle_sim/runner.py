"""Runs simulated vehicles on asyncio: physics on the simulation clock, one UDP socket each.

Timing (all in simulation seconds, ``t_sim = (loop.time() - t0) * speedup``):

* physics: every vehicle's :meth:`Autopilot.step` runs at
  ``airframe.physics_rate_hz`` (400 Hz) of simulation time, in lockstep; the
  loop wakes every few milliseconds of wall time and catches up. If the
  machine cannot keep up, the clock is slowed (re-anchored) rather than
  letting physics fall behind telemetry, as ArduPilot SITL does at high
  speed-ups;
* streams: :meth:`VehicleEndpoint.poll` after each batch of ticks;
* links: each vehicle has an uplink (GCS -> vehicle, applied before the
  endpoint sees a datagram) and a downlink :class:`~vehicle_sim.latency.DelayLine`
  in simulation time, so ``--speedup`` scales injected delays with everything
  else; their configuration follows the vehicle's SIM_LAT_*/JITTER/LOSS
  parameters at run time; a downlink packet gets one delay/loss draw shared by
  all its destinations;
* truth: one :func:`~vehicle_sim.truth.truth_record` per vehicle every
  ``physics_rate_hz / truth_rate_hz`` ticks.

Addressing (ARCHITECTURE.md "MAVLink"): each vehicle sends its traffic to the GCS
address (default 127.0.0.1:14550) and to every peer that sent it a datagram
within the last ``peer_timeout_s``; it answers whoever talks to it. With
MAVLink 2 signing on (``SimConfig.signing_key``; every vehicle of the run uses
the key) a peer counts only after a datagram of it passed the signature check,
so a foreign sender gets neither replies nor a telemetry stream.
"""

from __future__ import annotations

import asyncio
import dataclasses
import logging
import math
import socket
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from gcs import thesis
from gcs.geo import Home
from gcs.link.framing import Framing, is_gcs_heartbeat
from gcs.link.signing import KEY_LEN
from vehicle_sim.adsb import Traffic
from vehicle_sim.airframe import Airframe
from vehicle_sim.autopilot import Autopilot, AutopilotConfig, FlightMode
from vehicle_sim.endpoint import EndpointConfig, VehicleEndpoint
from vehicle_sim.fanout import live_destinations, send_each
from vehicle_sim.intruder import IntruderBehaviour
from vehicle_sim.latency import AsyncDelayLine, DelayLine
from vehicle_sim.modes import AutopilotKind, setpoint_timeout_s
from vehicle_sim.params import ParamStore
from vehicle_sim.truth import TruthWriter, truth_record

log = logging.getLogger(__name__)

MAX_DATAGRAM_BYTES = 65507
"""Largest UDP payload over IPv4, bytes (65535 less the 8-byte UDP and 20-byte IP headers)."""

Addr = tuple[str, int]
Role = Literal["controlled", "intruder"]


MAX_PEERS = 8
"""Ground stations a simulated vehicle streams to besides its configured GCS."""


@dataclass(frozen=True, kw_only=True)
class VehicleSpec:
    """One vehicle to simulate.

    Attributes
    ----------
    sysid : int
        MAVLink system id (1..255; unique in the run), its SYSID_THISMAV.
    role : {"controlled", "intruder"}
        Controlled vehicles follow the GCS; intruders fly their own path.
    kind : {"px4", "ardupilot"}
        Firmware flavour of its MAVLink side.
    port : int
        Local UDP port (0 = any free port).
    start_pos_ned_m : tuple of 3 floats
        Start position, NED m (controlled: on the ground, d = 0).
    params : mapping of str to float
        Start values of its parameters (see :mod:`vehicle_sim.params`).
    intruder_index : int
        Intruders only: its place among the run's intruders (0, 1, ...), which
        picks its path when ``SIM_INTR_PATH`` = 2 (multi).
    """

    sysid: int
    role: Role
    kind: AutopilotKind = "px4"
    port: int = 0
    start_pos_ned_m: tuple[float, float, float]
    params: Mapping[str, float] = field(default_factory=dict)
    intruder_index: int = 0

    def __post_init__(self) -> None:
        if self.role not in ("controlled", "intruder"):
            raise ValueError(f"role must be 'controlled' or 'intruder', got {self.role!r}")
        if not 0 <= self.port <= 65535:
            raise ValueError(f"port out of range: {self.port}")


@dataclass(frozen=True, kw_only=True)
class SimConfig:
    """A simulation run.

    Attributes
    ----------
    vehicles : tuple of VehicleSpec
        Vehicles, each with its own socket.
    bind_host : str
        Address the vehicles' sockets bind to.
    gcs_addr : (host, port) or None
        Where telemetry goes before any peer has talked to us.
    speedup : float
        Simulation seconds per wall second (> 0).
    home : Home
        Shared geodetic origin of every vehicle's LOCAL_NED.
    truth_path : str or None
        JSON Lines ground-truth file, or None.
    truth_rate_hz : float
        Ground-truth samples per simulation second per vehicle.
    seed : int
        Seed of every random generator of the run.
    peer_timeout_s : float
        Forget a peer that has been silent this long (wall s).
    wake_period_s : float
        Wall-clock period of the physics/stream loop, s.
    signing_key : bytes or None
        32-byte MAVLink 2 signing key of every vehicle (None: unsigned until a
        SETUP_SIGNING provisions a vehicle). Kept out of ``repr``.
    """

    vehicles: tuple[VehicleSpec, ...]
    bind_host: str = "127.0.0.1"
    gcs_addr: Addr | None = ("127.0.0.1", 14550)
    speedup: float = 1.0
    home: Home = field(default_factory=Home)
    truth_path: str | None = None
    truth_rate_hz: float = 50.0
    seed: int = 0
    peer_timeout_s: float = 10.0
    wake_period_s: float = 0.004
    signing_key: bytes | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if self.signing_key is not None and len(self.signing_key) != KEY_LEN:
            raise ValueError(f"signing_key must be {KEY_LEN} bytes")
        if not self.vehicles:
            raise ValueError("at least one vehicle is needed")
        sysids = [v.sysid for v in self.vehicles]
        if len(set(sysids)) != len(sysids):
            raise ValueError(f"duplicate sysids: {sysids}")
        if not (math.isfinite(self.speedup) and self.speedup > 0):
            raise ValueError(f"speedup must be > 0, got {self.speedup!r}")
        if not self.truth_rate_hz > 0 or not self.wake_period_s > 0:
            raise ValueError("truth_rate_hz and wake_period_s must be > 0")


def scenario_vehicles(
    roles: tuple[Role, ...],
    *,
    first_sysid: int = 1,
    kind: AutopilotKind = "px4",
    first_port: int = 0,
    params: Mapping[str, float] | None = None,
) -> tuple[VehicleSpec, ...]:
    """The thesis geometry (gcs.thesis) for vehicles with the given roles.

    sysids ``first_sysid, first_sysid + 1, ...`` and ports ``first_port + i``
    (all 0 if ``first_port`` is 0) in order. The controlled vehicle starts on
    the ground below CONTROLLED_START_NED_M, the intruder in the air at
    INTRUDER_START_NED_M; further vehicles of the same role are placed 3 m
    east of the previous one. With ``SIM_INTR_PATH`` = 1 (tracking) in
    ``params`` the controlled vehicle starts below
    :func:`tracking_controlled_start` instead, behind the intruder as in the
    offline tracking scenario. With ``SIM_INTR_PATH`` = 2 (multi) the i-th
    intruder starts where :func:`vehicle_sim.scenarios.multi_intruder_specs` puts
    intruder ``i % 3`` (3 m further east per round) and flies its path.
    """
    out: list[VehicleSpec] = []
    seen: dict[str, int] = {}
    path = ParamStore(params).intruder_path()
    tracking = path == "tracking"
    for i, role in enumerate(roles):
        k = seen.get(role, 0)
        seen[role] = k + 1
        if role == "controlled":
            n, e, _ = tracking_controlled_start() if tracking else thesis.CONTROLLED_START_NED_M
            start = (n, e + 3.0 * k, 0.0)
        elif path == "multi":
            n, e, d = _multi_spec(k).start_pos_ned_m
            start = (n, e + 3.0 * (k // 3), d)
        else:
            n, e, d = thesis.INTRUDER_START_NED_M
            start = (n, e + 3.0 * k, d)
        out.append(
            VehicleSpec(
                sysid=first_sysid + i,
                role=role,
                kind=kind,
                port=first_port + i if first_port else 0,
                start_pos_ned_m=start,
                params=dict(params or {}),
                intruder_index=k if role == "intruder" else 0,
            )
        )
    return tuple(out)


def tracking_controlled_start() -> tuple[float, float, float]:
    """Controlled start of the tracking scenario, NED m: behind the intruder's first leg.

    :data:`vehicle_sim.scenarios.TRACKING_START_GAP_M` behind
    INTRUDER_START_NED_M, against the direction of the first tracking waypoint
    (the same placement as the offline tracking run).
    """
    from vehicle_sim.scenarios import TRACKING_BEHAVIOUR_WAYPOINTS, TRACKING_START_GAP_M

    start = np.array(thesis.INTRUDER_START_NED_M)
    leg = np.array(TRACKING_BEHAVIOUR_WAYPOINTS[0]) - start
    own = start - TRACKING_START_GAP_M * leg / float(np.linalg.norm(leg))
    return (float(own[0]), float(own[1]), float(own[2]))


def _multi_spec(index: int) -> Any:
    """Intruder ``index % 3`` of the offline multi-intruder scenario (lazy: it pulls in the MPC)."""
    from vehicle_sim.scenarios import MAX_BUILTIN_INTRUDERS, multi_intruder_specs

    return multi_intruder_specs(MAX_BUILTIN_INTRUDERS)[index % MAX_BUILTIN_INTRUDERS]


def _intruder_behaviour(params: ParamStore, seed: int, index: int = 0) -> IntruderBehaviour:
    """The intruder's path from SIM_INTR_KIND / SIM_INTR_PATH / SIM_INTR_SPEED."""
    kind = params.intruder_kind()
    speed = params.get("SIM_INTR_SPEED")
    if params.intruder_path() == "multi":
        beh = _multi_spec(index).behaviour
        return dataclasses.replace(beh, kind=kind, cruise_m_s=min(speed, beh.cruise_m_s), seed=seed)
    if params.intruder_path() == "tracking":
        # lazy: the offline scenario module pulls in the MPC, only needed for this path
        from vehicle_sim.scenarios import TRACKING_BEHAVIOUR_WAYPOINTS, TRACKING_CRUISE_M_S

        return IntruderBehaviour(
            kind=kind,  # type: ignore[arg-type]
            waypoints_ned_m=TRACKING_BEHAVIOUR_WAYPOINTS,
            cruise_m_s=min(speed, TRACKING_CRUISE_M_S),
            seed=seed,
        )
    return IntruderBehaviour(kind=kind, cruise_m_s=speed, seed=seed)  # type: ignore[arg-type]


def build_params(spec: VehicleSpec, speedup: float) -> ParamStore:
    """The vehicle's parameter store: spec overrides on top of per-firmware defaults."""
    values: dict[str, float] = {
        "SYSID_THISMAV": spec.sysid,
        "SIM_SPEEDUP": speedup,
        "FS_SP_TIMEOUT": setpoint_timeout_s(spec.kind),
    }
    values.update(spec.params)
    values["SYSID_THISMAV"] = spec.sysid
    return ParamStore(values)


def build_autopilot(
    spec: VehicleSpec, params: ParamStore, rng: np.random.Generator, *, seed: int = 0
) -> Autopilot:
    """The vehicle's autopilot, configured from its start-up parameters."""
    intruder = None
    if spec.role == "intruder":
        intruder = _intruder_behaviour(params, seed, spec.intruder_index)
    config = AutopilotConfig(
        role=spec.role,
        setpoint_timeout_s=params.get("FS_SP_TIMEOUT"),
        gcs_heartbeat_timeout_s=params.get("FS_GCS_TIMEOUT"),
        failsafe_land_after_s=params.get("FS_GCS_LAND_S"),
        intruder=intruder,
        start_in_air=spec.role == "intruder",
        guided_on_ground=spec.kind == "ardupilot",
    )
    autopilot = Autopilot(config, Airframe(), np.asarray(spec.start_pos_ned_m, dtype=float), rng)
    if spec.role == "intruder" and params.get("SIM_INTR_DELAY_S") > 0:
        autopilot.hold()  # hovers at its start; SimRunner switches it to AUTO when due
    return autopilot


class SimClock:
    """Simulation time from the loop's clock: ``(loop.time() - t0) * speedup``.

    :meth:`hold_back` re-anchors ``t0`` so the clock never runs ahead of what
    physics has computed by more than a bound.
    """

    def __init__(self, loop: asyncio.AbstractEventLoop, speedup: float) -> None:
        self._loop = loop
        self.speedup = speedup
        self._t0 = loop.time()
        self._unix0 = time.time() - (loop.time() - self._t0)

    def now(self) -> float:
        """Simulation time, s."""
        return (self._loop.time() - self._t0) * self.speedup

    def unix_of(self, t_sim_s: float) -> float:
        """Wall-clock Unix time at which simulation time ``t_sim_s`` is (was) due, s."""
        return self._unix0 + t_sim_s / self.speedup

    def hold_back(self, t_sim_s: float) -> None:
        """Re-anchor so that :meth:`now` equals ``t_sim_s`` (only ever slows the clock)."""
        shift = self.now() - t_sim_s
        if shift > 0:
            self._t0 += shift / self.speedup
            self._unix0 += shift / self.speedup


class SimVehicle:
    """One vehicle of a run: autopilot, endpoint, socket and its two delay lines."""

    def __init__(self, spec: VehicleSpec, config: SimConfig, rng: np.random.Generator) -> None:
        self.spec = spec
        self.params = build_params(spec, config.speedup)
        self.autopilot = build_autopilot(spec, self.params, rng, seed=config.seed + spec.sysid)
        self.endpoint = VehicleEndpoint(
            config=EndpointConfig(sysid=spec.sysid, kind=spec.kind, home=config.home),
            autopilot=self.autopilot,
            params=self.params,
            rng=rng,
            signing_key=config.signing_key,
        )
        self._gcs_addr = config.gcs_addr
        self._peer_timeout_s = config.peer_timeout_s
        self.peers: dict[Addr, float] = {}
        """Ground stations heard (their GCS HEARTBEAT) -> when, loop clock; at most
        :data:`MAX_PEERS`."""
        self.peers_refused = 0
        """Address -> loop time of its last datagram."""
        self.uplink: DelayLine[tuple[bytes, Addr]] = DelayLine(self.params.uplink_config(), rng)
        self.downlink: DelayLine[tuple[bytes, tuple[Addr, ...]]] = DelayLine(
            self.params.downlink_config(), rng
        )
        self._params_version = self.params.version
        self._transport: asyncio.DatagramTransport | None = None
        self._up: AsyncDelayLine[tuple[bytes, Addr]] | None = None
        self._down: AsyncDelayLine[tuple[bytes, tuple[Addr, ...]]] | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self.local_addr: Addr | None = None
        self.tx_datagrams = 0
        self.rx_datagrams = 0
        delay_s = self.params.get("SIM_INTR_DELAY_S")
        self.intruder_release_s: float | None = (
            delay_s if spec.role == "intruder" and delay_s > 0 else None
        )
        """Simulation time at which a held intruder starts its path (None: flying / none)."""

    def release_intruder_if_due(self) -> None:
        """Switch a held intruder to AUTO once its SIM_INTR_DELAY_S has passed."""
        due = self.intruder_release_s
        if due is not None and self.autopilot.time_s >= due - 1e-9:
            self.intruder_release_s = None
            self.autopilot.set_mode(FlightMode.AUTO)
            log.info("sysid %d: intruder starts its path at t=%.2f s", self.spec.sysid, due)

    async def open(self, loop: asyncio.AbstractEventLoop, clock: SimClock, host: str) -> None:
        """Bind the socket and attach the delay lines to ``loop``."""
        self._loop = loop
        self._up = AsyncDelayLine(
            self.uplink, self._on_uplink, loop, clock=clock.now, time_scale=clock.speedup
        )
        self._down = AsyncDelayLine(
            self.downlink, self._on_downlink, loop, clock=clock.now, time_scale=clock.speedup
        )
        transport, _ = await loop.create_datagram_endpoint(
            lambda: _VehicleProtocol(self), local_addr=(host, self.spec.port)
        )
        self._transport = transport
        sock_addr = transport.get_extra_info("sockname")
        self.local_addr = (str(sock_addr[0]), int(sock_addr[1]))
        if self._gcs_addr is not None:
            # Resolve a host name once: peers are matched by IP, and a name would also
            # cost a lookup per datagram.
            gcs_host, gcs_port = self._gcs_addr
            try:
                infos = await loop.getaddrinfo(
                    gcs_host, gcs_port, family=socket.AF_INET, type=socket.SOCK_DGRAM
                )
            except OSError as exc:
                log.warning("cannot resolve GCS address %s: %s (kept as given)", gcs_host, exc)
            else:
                self._gcs_addr = (str(infos[0][4][0]), int(infos[0][4][1]))

    def close(self) -> None:
        """Close the socket and drop queued datagrams."""
        for line in (self._up, self._down):
            if line is not None:
                line.close()
        if self._transport is not None:
            self._transport.close()
            self._transport = None

    def on_socket_datagram(self, data: bytes, addr: Addr) -> None:
        """Queue a received datagram into the uplink delay line."""
        self.rx_datagrams += 1
        if self._up is not None:
            self._up.push((bytes(data), (str(addr[0]), int(addr[1]))))

    def _on_uplink(self, item: tuple[bytes, Addr]) -> None:
        data, addr = item
        assert self._loop is not None
        ep = self.endpoint
        signed, before = ep.signing_enabled, ep.counters["sign_ok"]
        replies = ep.receive(data, time.time())
        # a peer (sent every stream) only by a ground station's HEARTBEAT, as an autopilot's
        # telemetry goes to its GCS; capped, and signed when signing is on
        verified = not signed or ep.counters["sign_ok"] > before
        if verified and any(is_gcs_heartbeat(f) for f in Framing.of(data).frames(data)):
            if addr in self.peers or len(self.peers) < MAX_PEERS:
                self.peers[addr] = self._loop.time()
            else:
                self.peers_refused += 1
        for pkt in replies:  # answers go to whoever asked too (one reply per request)
            self.send(pkt, also=addr)
        if self.params.version != self._params_version:
            self._params_version = self.params.version
            self.uplink.set_config(self.params.uplink_config())
            self.downlink.set_config(self.params.downlink_config())
            log.info(
                "sysid %d link now up %s down %s",
                self.spec.sysid,
                self.uplink.config,
                self.downlink.config,
            )

    def destinations(self) -> tuple[Addr, ...]:
        """GCS address plus live peers."""
        assert self._loop is not None
        return live_destinations(
            self._gcs_addr, self.peers, self._loop.time(), self._peer_timeout_s
        )

    def send(self, pkt: bytes, also: Addr | None = None) -> None:
        """Queue one packet into the downlink delay line, for every destination (and
        ``also``, the sender of the request it answers)."""
        if self._down is not None:
            dests = self.destinations()
            if also is not None and also not in dests:
                dests = (*dests, also)
            self._down.push((pkt, dests))

    def _on_downlink(self, item: tuple[bytes, tuple[Addr, ...]]) -> None:
        pkt, dests = item
        if self._transport is not None:
            self.tx_datagrams += send_each(self._transport, pkt, dests)

    def poll_streams(self, unix_of: Callable[[float], float] | None = None) -> None:
        """Send every stream message due now.

        ``unix_of`` maps simulation time to Unix time (:meth:`SimClock.unix_of`):
        SYSTEM_TIME then pairs the vehicle's boot time with the Unix time of that
        same instant, as the truth log does, even when physics runs late.
        """
        now = time.time() if unix_of is None else unix_of(self.autopilot.time_s)
        for pkt in self.endpoint.poll(now):
            self.send(pkt)

    def stats(self) -> dict[str, Any]:
        """Counters of this vehicle (for logs, the CLI's exit report and tests)."""
        return {
            "sysid": self.spec.sysid,
            "rx_datagrams": self.rx_datagrams,
            "tx_datagrams": self.tx_datagrams,
            "peers": len(self.peers),
            "peers_refused": self.peers_refused,
            "uplink": dataclasses.asdict(self.uplink.stats),
            "downlink": dataclasses.asdict(self.downlink.stats),
            "endpoint": dict(self.endpoint.counters),
            "signing_key_id": self.endpoint.signing_key_id,
        }


class _VehicleProtocol(asyncio.DatagramProtocol):
    def __init__(self, vehicle: SimVehicle) -> None:
        self._vehicle = vehicle

    def datagram_received(self, data: bytes, addr: Any) -> None:
        try:
            self._vehicle.on_socket_datagram(data, addr)
        except Exception:  # nothing a peer sends may stop the simulator
            log.exception("dropping datagram from %s", addr)

    def error_received(self, exc: Exception) -> None:
        # e.g. ICMP port unreachable when no GCS listens yet: normal for UDP
        log.debug("socket error: %s", exc)


class SimRunner:
    """The simulation of :class:`SimConfig` (see module notes).

    Use ``await runner.start()`` (binds sockets), then ``await runner.run(stop)``
    until the event is set; ``run`` closes everything on the way out.
    """

    def __init__(self, config: SimConfig) -> None:
        self.config = config
        seeds = np.random.SeedSequence(config.seed).spawn(len(config.vehicles))
        self.vehicles = [
            SimVehicle(spec, config, np.random.default_rng(s))
            for spec, s in zip(config.vehicles, seeds, strict=True)
        ]
        self._dt_s = 1.0 / Airframe().physics_rate_hz
        self._ticks = 0
        self._truth: TruthWriter | None = None
        self._clock: SimClock | None = None
        self.lag_events = 0

    @property
    def ticks(self) -> int:
        """Physics ticks done so far."""
        return self._ticks

    def vehicle(self, sysid: int) -> SimVehicle:
        """The vehicle with ``sysid`` (KeyError if none)."""
        for v in self.vehicles:
            if v.spec.sysid == sysid:
                return v
        raise KeyError(sysid)

    async def start(self) -> list[tuple[int, Addr]]:
        """Bind every vehicle's socket; returns ``[(sysid, (host, port)), ...]``."""
        loop = asyncio.get_running_loop()
        self._clock = SimClock(loop, self.config.speedup)
        try:
            for v in self.vehicles:
                await v.open(loop, self._clock, self.config.bind_host)
        except OSError:
            self.close()
            raise
        if self.config.truth_path:
            self._truth = TruthWriter(self.config.truth_path)
        out = []
        for v in self.vehicles:
            assert v.local_addr is not None
            out.append((v.spec.sysid, v.local_addr))
        return out

    def step_to(self, t_sim_s: float, *, max_ticks: int) -> int:
        """Step all vehicles in lockstep to simulation time ``t_sim_s`` (<= ``max_ticks`` ticks)."""
        target = math.floor(t_sim_s / self._dt_s + 1e-9)
        n = max(0, min(target - self._ticks, max_ticks))
        every = max(1, round(1.0 / (self.config.truth_rate_hz * self._dt_s)))
        held = [v for v in self.vehicles if v.intruder_release_s is not None]
        for _ in range(n):
            for v in self.vehicles:
                v.autopilot.step()
            if held:
                for v in held:
                    v.release_intruder_if_due()
                held = [v for v in held if v.intruder_release_s is not None]
            self._ticks += 1
            if self._truth is not None and self._ticks % every == 0:
                self._write_truth()
        return n

    def poll_traffic(self) -> None:
        """Send the ADS-B reports due now: each controlled vehicle with SIM_ADSB_OUT = 1
        reports every other vehicle's truth (:mod:`vehicle_sim.adsb`) on its own downlink."""
        for v in self.vehicles:
            if v.spec.role != "controlled" or v.params.get("SIM_ADSB_OUT") < 0.5:
                continue
            traffic = [
                Traffic(
                    sysid=o.spec.sysid,
                    pos_ned_m=o.autopilot.body.pos_ned_m,
                    vel_ned_m_s=o.autopilot.body.vel_ned_m_s,
                )
                for o in self.vehicles
                if o is not v
            ]
            for pkt in v.endpoint.poll_traffic(traffic, time.time()):
                v.send(pkt)

    def _write_truth(self) -> None:
        assert self._truth is not None and self._clock is not None
        for v in self.vehicles:
            t_sim = v.autopilot.time_s
            t_unix = self._clock.unix_of(t_sim)
            self._truth.write(
                truth_record(
                    t_unix=t_unix,
                    t_sim=t_sim,
                    sysid=v.spec.sysid,
                    body=v.autopilot.body,
                    origin=self.config.home,
                ),
                now_unix_s=time.time(),
            )

    async def run(self, stop: asyncio.Event) -> None:
        """Run until ``stop`` is set, then close sockets and the truth file."""
        if self._clock is None:
            await self.start()
        assert self._clock is not None
        clock = self._clock
        # at most 0.25 s of simulation per wake-up; beyond that slow the clock down
        max_ticks = max(1, round(0.25 / self._dt_s))
        try:
            while not stop.is_set():
                self.step_to(clock.now(), max_ticks=max_ticks)
                behind_s = clock.now() - self._ticks * self._dt_s
                if behind_s > 0.25:
                    self.lag_events += 1
                    if self.lag_events == 1 or self.lag_events % 100 == 0:
                        log.warning("physics %.2f s behind the clock: slowing down", behind_s)
                    clock.hold_back(self._ticks * self._dt_s)
                for v in self.vehicles:
                    v.poll_streams(clock.unix_of)
                self.poll_traffic()
                await asyncio.sleep(self.config.wake_period_s)
        finally:
            self.close()

    def close(self) -> None:
        """Close sockets and the truth file (idempotent)."""
        for v in self.vehicles:
            v.close()
        if self._truth is not None:
            self._truth.close()
            self._truth = None

    def stats(self) -> list[dict[str, Any]]:
        """Per-vehicle counters."""
        return [v.stats() for v in self.vehicles]
