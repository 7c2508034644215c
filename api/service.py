"""The GCS process behind the API: one link, one vehicle tracker, the missions flying on them.

The service owns what lives as long as the process: the MAVLink links
(:class:`gcs.link.transport.LinkSet`), the codec and the
:class:`gcs.link.tracker.VehicleTracker` fed by every datagram, the GCS
heartbeat, the delay settings of ``/link`` and the mission store. A mission
is one :class:`gcs.live.runner.MissionRunner` flown on *these* links and this
tracker (:meth:`GcsService._fly`), so several missions in a row -- or at once,
on different controlled vehicles -- share one listening socket. The API routes
only read snapshots from here and call its coroutines; no math is done here.

Started from the HTTP server, the links, tracker, heartbeat and mission runners
live on their own thread and event loop (:class:`LinkLoop`, the *link loop*), so a
burst of HTTP requests on uvicorn's loop cannot hold back a control step.
The service's coroutines run themselves on the link loop
(:meth:`GcsService.on_link`); the routes' hot reads (``/predictions``, the event
stream) touch only values the link loop swaps whole -- a mission's newest step
record, the ``active`` map -- and event subscribers are fed through their own
loop's :meth:`asyncio.loop.call_soon_threadsafe`.

Per mission, every datagram in and out goes to ``<data_dir>/missions/<id>/mission.tlog``
and every control step to ``steps.jsonl`` (:mod:`gcs.steplog`) as the runner
writes it; the same step record feeds ``/predictions`` and the event stream.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import dataclasses
import logging
import math
import threading
import time
from collections.abc import AsyncIterator, Callable, Coroutine, Mapping
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

import gcs
from api import schemas
from api.forwarding import Forwarder, ForwardPolicy
from api.links import ApiLinks, LinkRefused
from api.settings import Settings
from api.store import MissionRecord, MissionStore
from gcs.geo import Home
from gcs.link.codec import Decoded
from gcs.link.tlog import TlogWriter
from gcs.link.transport import Datagram
from gcs.live.config import MissionSummary, RunnerConfig
from gcs.live.ground_link import VIEW_STREAMS_HZ, GroundLink, OnGroundLink
from gcs.live.outcome import violation_of
from gcs.live.records import StepRecord
from gcs.live.runner import MissionRunner
from gcs.live.vehicle_requests import request_until_answered
from gcs.steplog import StepLogWriter

logger = logging.getLogger(__name__)
_T = TypeVar("_T")

LINK_FIELDS: tuple[str, ...] = (
    "uplink_ms",
    "downlink_ms",
    "jitter_ms",
    "loss_up_pct",
    "loss_down_pct",
)
SIM_PARAMS: Mapping[str, str] = {
    "uplink_ms": "SIM_LAT_UP_MS",
    "downlink_ms": "SIM_LAT_DN_MS",
    "jitter_ms": "SIM_JITTER_MS",
    "loss_up_pct": "SIM_LOSS_UP",
    "loss_down_pct": "SIM_LOSS_DN",
}
"""``/link`` field -> the simulator's parameter (:mod:`vehicle_sim.params`)."""
PROGRESS_KEPT = 20
"""Progress lines kept per mission (``metrics.progress``)."""
_END_STATUS: Mapping[str, str] = {
    "goal_reached": "completed",
    "completed": "completed",
    "stopped": "stopped",
    "infeasible_hold": "infeasible",
    "vehicle_lost": "failed",
    "vehicle_failsafe": "failed",
    "mode_changed": "stopped",
    "timeout": "failed",
    "setup_failed": "failed",
}
"""The runner's :data:`gcs.live.runner.MissionStatus` -> the API's mission status."""


class ServiceError(Exception):
    """A request the service refuses; ``status_code`` is the HTTP status it maps to."""

    def __init__(self, status_code: int, message: str, *, loc: tuple[str, ...] = ()) -> None:
        super().__init__(message)
        self.status_code = status_code
        self.message = message
        self.loc = loc
        """Where in the request the problem is (422 only, FastAPI's ``loc``)."""


@dataclasses.dataclass
class _ActiveMission:
    """The live side of a mission: its runner, task, newest step and event subscribers."""

    id: str
    request: schemas.MissionCreate
    runner: MissionRunner
    log_dir: Path
    task: asyncio.Task[None] | None = None
    latest: dict[str, Any] | None = None
    first_step: int | None = None
    steps: int = 0
    min_sep_m: float | None = None
    violation: str = "none"
    """The worst the measurements showed so far (:data:`gcs.live.outcome.Violation`)."""
    solve_ms: list[float] = dataclasses.field(default_factory=list)
    infeasible: int = 0
    stop_requested: bool = False
    shutdown: bool = False
    """Stopped because the service shuts down (ends ``aborted``, not ``stopped``)."""
    subscribers: dict[asyncio.Queue[dict[str, Any] | None], asyncio.AbstractEventLoop] = (
        dataclasses.field(default_factory=dict)
    )
    """Event-stream queues -> the loop each belongs to (guarded by ``sub_lock``)."""
    sub_lock: threading.Lock = dataclasses.field(default_factory=threading.Lock)
    ended: bool = False
    """The end (None) went to the subscribers: a new one gets it at once (``sub_lock``)."""
    encoded: tuple[dict[str, Any], bytes] | None = None
    """(step record, its ``/predictions`` JSON): encoded once per step for every reader."""
    progress: collections.deque[dict[str, Any]] = dataclasses.field(
        default_factory=lambda: collections.deque(maxlen=PROGRESS_KEPT)
    )
    """The runner's newest progress lines, ``{"t_unix", "text"}`` (setup waits, holds,
    resumes, violations)."""

    def metrics(self) -> dict[str, Any]:
        solve_ms = list(self.solve_ms)  # a copy: read from the HTTP thread too
        solve = np.array(solve_ms) if solve_ms else None
        return {
            "step": self.steps,
            "min_separation_m": self.min_sep_m,
            "violation": self.violation,
            "solve_ms_median": None if solve is None else float(np.median(solve)),
            "solve_ms_p99": None if solve is None else float(np.percentile(solve, 99)),
            "infeasible_steps": self.infeasible,
            "goal_reached": False,
            "progress": list(self.progress),
        }


class LinkLoop:
    """An asyncio event loop on its own thread: where links, tracker and runners live.

    The HTTP server keeps its own loop; a coroutine or call is handed over with
    :meth:`run` (:func:`asyncio.run_coroutine_threadsafe`), so nothing the HTTP
    loop does can hold back a timer or datagram on this one (the GIL aside: another
    thread may keep the interpreter for up to :func:`sys.getswitchinterval`).

    Parameters
    ----------
    name : str
        The thread's name.
    """

    def __init__(self, name: str = "delaygcs-link") -> None:
        self.loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self._serve, name=name, daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        asyncio.set_event_loop(self.loop)
        try:
            self.loop.run_forever()
        finally:
            self.loop.run_until_complete(self.loop.shutdown_asyncgens())
            self.loop.close()

    async def run(self, coro: Coroutine[Any, Any, _T]) -> _T:
        """Run ``coro`` on this loop and await its result from the caller's loop.

        Cancelling the caller does not cancel ``coro`` (a mission half started or
        a stop half sent would be worse than a late answer nobody reads).
        """
        fut = asyncio.wrap_future(asyncio.run_coroutine_threadsafe(coro, self.loop))
        return await asyncio.shield(fut)

    def stop(self, timeout_s: float = 10.0) -> None:
        """Stop the loop and wait for its thread (idempotent)."""
        if self._thread.is_alive():
            with contextlib.suppress(RuntimeError):  # already closed
                self.loop.call_soon_threadsafe(self.loop.stop)
            self._thread.join(timeout_s)


class GcsService(OnGroundLink):
    """The long-lived GCS: links, tracker, delay settings, missions (see the module docstring).

    Parameters
    ----------
    settings : Settings
    store : MissionStore
    clock : callable
        Our clock, Unix s (shared with links, tracker and runners).
    link_thread : bool
        :meth:`start` puts links, tracker and missions on their own :class:`LinkLoop`
        (default); False: they share the loop that calls :meth:`start`.
    """

    def __init__(
        self,
        settings: Settings,
        store: MissionStore,
        *,
        clock: Callable[[], float] = time.time,
        link_thread: bool = True,
    ) -> None:
        self.settings = settings
        self._link_thread = link_thread
        self._link: LinkLoop | None = None
        self.store = store
        self.clock = clock
        self.started_unix = clock()
        self.signing_key = settings.signing_secret()
        """MAVLink 2 signing key (None: off); codec, links and forwarding use it."""
        self.ground = GroundLink(
            (settings.listen,),
            clock=clock,
            signing_key=self.signing_key,
            greet_streams=VIEW_STREAMS_HZ,
        )
        """The links, codec, tracker and heartbeat every mission flies on."""
        self.ground.subscribe(self._on_traffic)
        self.forwarder = Forwarder(
            ForwardPolicy(
                named=tuple(settings.forward_addresses()),
                learn=settings.forward_learn,
                max_learnt=settings.forward_max_learnt,
            ),
            signing=self.signing_key is not None,
        )
        """MAVLink forwarding to other ground stations (:mod:`api.forwarding`)."""
        self._forward_task: asyncio.Task[None] | None = None
        self.roles: dict[int, schemas.Role] = {}
        self.api_links = ApiLinks(self.ground, settings.connect_policy())
        """Links opened through ``POST /vehicles`` (:mod:`api.links`)."""
        self.link_config: dict[str, float] = dict.fromkeys(LINK_FIELDS, 0.0)
        self.link_per_sysid: dict[int, dict[str, float]] = {}
        self.last_applied: list[schemas.LinkApplied] = []
        self.active: dict[str, _ActiveMission] = {}
        self.last_snapshot: dict[str, dict[str, Any]] = {}
        """Newest step record of missions that ended in this process (for the viewer)."""

    # ------------------------------------------------------------ lifecycle
    async def on_link(self, coro: Coroutine[Any, Any, _T]) -> _T:
        """Await ``coro`` run on the link loop (here, if there is none or this is it)."""
        link = self._link
        if link is None or asyncio.get_running_loop() is link.loop:
            return await coro
        return await link.run(coro)

    async def call(self, fn: Callable[..., _T], *args: Any) -> _T:
        """``fn(*args)`` run on the link loop: reads of what only the link loop changes."""

        async def _call() -> _T:
            return fn(*args)

        return await self.on_link(_call())

    async def start(self) -> None:
        """Open the link and start the GCS heartbeat (on a new link loop, see the class)."""
        if self._link_thread and self._link is None:
            self._link = LinkLoop()
        try:
            await self.on_link(self._start())
        except BaseException:
            self._stop_link()
            raise

    async def _start(self) -> None:
        await self.ground.start()
        self._forward_task = asyncio.create_task(self.forwarder.run())

    def _stop_link(self) -> None:
        if self._link is not None:
            self._link.stop()
            self._link = None

    async def close(self) -> None:
        """Stop every mission (their vehicles left holding), then close the link."""
        try:
            await self.on_link(self._close())
        finally:
            self._stop_link()

    async def _close(self) -> None:
        for run in list(self.active.values()):
            run.stop_requested = run.shutdown = True
            run.runner.stop()
        pending = [r.task for r in self.active.values() if r.task is not None]
        if pending:
            _, late = await asyncio.wait(pending, timeout=5.0)
            for t in late:  # still settling: end them now, while the store is open
                t.cancel()
            for t in late:
                with contextlib.suppress(BaseException):
                    await t
        if self._forward_task is not None:
            self._forward_task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._forward_task
        await self.ground.close()

    def listen_addresses(self) -> list[str]:
        """Every link, as ``kind:host:port`` (the bound port for port 0)."""
        out = []
        for link in self.links.links:
            a = link.address
            if a.listening and a.port == 0:
                with contextlib.suppress(RuntimeError):
                    host, port = link.local_address
                    out.append(f"{a.kind}:{host}:{port}")
                    continue
            out.append(str(a))
        return out

    def _on_traffic(self, dg: Datagram, dec: Decoded) -> None:
        if self.settings.forward_mavlink:
            self.forwarder.offer(
                dg, dec.verified_frames, self.links.links, self.tracker.other_gcs()
            )

    # ------------------------------------------------------------ vehicles
    def vehicles(self) -> list[schemas.VehiclePublic]:
        """Every system seen on the link, newest state."""
        now = self.clock()
        routes = self.links.routes()
        users = self._mission_of_sysid()
        out = []
        for snap in self.tracker.snapshots(now):
            route = routes.get(snap.sysid)
            out.append(
                schemas.VehiclePublic(
                    sysid=snap.sysid,
                    role=self.roles.get(snap.sysid),
                    autopilot=_enum_name("MAV_AUTOPILOT", snap.autopilot),
                    mode=snap.mode_name,
                    armed=snap.armed,
                    stale=snap.stale,
                    link=None if route is None else f"{route[0]} <- {route[1][0]}:{route[1][1]}",
                    pos_ned_m=_list(snap.pos_ned_m),
                    vel_ned_m_s=_list(snap.vel_ned_m_s),
                    measurement_age_s=_finite(snap.state_age_s),
                    downlink_ms=_ms(snap.downlink_delay_s),
                    uplink_ms=_ms(snap.uplink_delay_s),
                    rtt_ms=_ms(snap.rtt_s),
                    loss_pct=100.0 * snap.counters.loss_ratio,
                    in_mission=users.get(snap.sysid),
                    signing=self._signing_public(snap.sysid),
                    spoof_suspected=snap.spoof_suspected,
                    implausible_reports=snap.counters.implausible,
                    clock_ahead_reports=snap.counters.clock_ahead,
                    off_route_heartbeats=snap.counters.off_route,
                    unconfirmed_modes=snap.counters.unconfirmed_modes,
                )
            )
        return out

    def _mission_of_sysid(self) -> dict[int, str]:
        """sysid -> id of the flying mission that uses it (controlled or intruder)."""
        return {
            s: run.id
            for run in self.active.values()
            for s in (run.request.controlled_sysid, *run.request.intruder_sysids)
        }

    def _signing_public(self, sysid: int) -> schemas.SigningPublic:
        st = self.codec.signing_status(sysid)
        return schemas.SigningPublic(
            enabled=st.enabled,
            key_id=st.key_id,
            vehicle_signed=st.vehicle_signed,
            last_frame_signed=st.last_accepted_signed,
            frames_verified=st.frames_verified,
            rejected=dict(st.rejected),
        )

    async def connect(self, address: str) -> str:
        """Open one more link (``tcp:127.0.0.1:5760``, ``udpout:...``) by the connect policy
        (:mod:`api.links`) and keep it."""
        return await self.on_link(self._connect(address))

    async def _connect(self, address: str) -> str:
        try:
            return await self.api_links.open(address)
        except ValueError as exc:
            raise ServiceError(422, str(exc), loc=("body", "address")) from exc
        except LinkRefused as exc:
            loc = ("body", "address") if exc.status_code == 422 else ()
            raise ServiceError(exc.status_code, exc.message, loc=loc) from exc

    async def remove_vehicle(self, sysid: int) -> schemas.VehicleRemovedPublic:
        """Forget ``sysid`` (routes, tracker, role) and close the API links only it used."""
        return await self.on_link(self._remove_vehicle(sysid))

    async def _remove_vehicle(self, sysid: int) -> schemas.VehicleRemovedPublic:
        mission = self._mission_of_sysid().get(sysid)
        if mission is not None:
            raise ServiceError(409, f"sysid {sysid} is in mission {mission}: stop it first")
        if sysid not in self.tracker.sysids() and self.links.route_of(sysid) is None:
            raise ServiceError(404, f"no vehicle with sysid {sysid}")
        closed = self.api_links.remove(sysid)
        self.tracker.forget(sysid)
        self.roles.pop(sysid, None)
        return schemas.VehicleRemovedPublic(sysid=sysid, closed_links=closed)

    # ------------------------------------------------------------ link settings
    def effective_link(self, sysid: int) -> dict[str, float]:
        """The delay settings of one vehicle: global values, per-sysid values on top."""
        return {**self.link_config, **self.link_per_sysid.get(sysid, {})}

    def planner_bounds(self, controlled: int, intruders: list[int]) -> tuple[float, float]:
        """(uplink, downlink) bounds in ms: configured delays plus the jitter on top."""
        own = self.effective_link(controlled)
        up = own["uplink_ms"] + own["jitter_ms"]
        down = max(
            self.effective_link(s)["downlink_ms"] + self.effective_link(s)["jitter_ms"]
            for s in (controlled, *intruders)
        )
        return up, down

    def link_public(self) -> schemas.LinkPublic:
        """What ``GET /link`` shows."""
        known = sorted(set(self.tracker.sysids()) | set(self.link_per_sysid))
        planner = {}
        for s in known:
            up, down = self.planner_bounds(s, [o for o in known if o != s] or [s])
            planner[s] = schemas.PlannerBounds(uplink_ms=up, downlink_ms=down)
        return schemas.LinkPublic(
            configured=schemas.LinkConfigPublic(**self.link_config),
            per_sysid={
                s: schemas.LinkConfigPublic(**self.effective_link(s))
                for s in sorted(self.link_per_sysid)
            },
            applied=list(self.last_applied),
            planner=planner,
        )

    async def update_link(self, update: schemas.LinkUpdate) -> schemas.LinkPublic:
        """Store the settings, PARAM_SET them on every vehicle heard and read them back."""
        return await self.on_link(self._update_link(update))

    async def _update_link(self, update: schemas.LinkUpdate) -> schemas.LinkPublic:
        old = {s: self.effective_link(s) for s in self.tracker.sysids()}
        given = update.model_dump(include=set(LINK_FIELDS), exclude_none=True)
        self.link_config.update(given)
        for sysid, values in update.per_sysid.items():
            vals = values.model_dump(exclude_none=True)
            self.link_per_sysid.setdefault(sysid, {}).update(vals)
        self._update_running_floors()
        heard = set(self.links.routes())
        # only what the request names is set on a vehicle: its other SIM_* stay as they are
        named = {s: set(given) for s in heard} if given else {}
        for sysid, values in update.per_sysid.items():
            named.setdefault(sysid, set(given)).update(values.model_dump(exclude_none=True))
        results = await asyncio.gather(
            *(
                self._apply_link(s, old.get(s, self.effective_link(s)), s in heard, named[s])
                for s in sorted(named)
                if named[s]
            )
        )
        self.last_applied = list(results)
        return self.link_public()

    def _update_running_floors(self) -> None:
        """Give every flying mission the planner bounds of the new settings as its floors.

        A mission started with explicit ``uplink_ms``/``downlink_ms`` keeps them
        as a lower limit. Applied before the PARAM_SETs go out: an increase is
        planned for before the simulator injects it (conservative); the
        measured delays raise the floors every step (:func:`gcs.live.grid.delay_steps`).
        """
        for run in self.active.values():
            req = run.request
            up, down = self.planner_bounds(req.controlled_sysid, list(req.intruder_sysids))
            if req.uplink_ms is not None:
                up = max(up, req.uplink_ms)
            if req.downlink_ms is not None:
                down = max(down, req.downlink_ms)
            run.runner.set_delay_floors(uplink_ms=up, downlink_ms=down)

    async def _apply_link(
        self, sysid: int, old: dict[str, float], heard: bool, fields: set[str]
    ) -> schemas.LinkApplied:
        """PARAM_SET the SIM_* of ``fields`` on ``sysid`` and read them back."""
        if not heard:
            return schemas.LinkApplied(
                sysid=sysid, simulated=False, params={}, error="not heard on the link"
            )
        new = self.effective_link(sysid)
        worst_ms = (
            max(old["uplink_ms"], new["uplink_ms"])
            + max(old["downlink_ms"], new["downlink_ms"])
            + 2 * max(old["jitter_ms"], new["jitter_ms"])
        )
        wait_s = self.settings.param_timeout_s + 1e-3 * worst_ms
        want = {SIM_PARAMS[f]: new[f] for f in LINK_FIELDS if f in fields}
        got: dict[str, float] = {}

        def send_missing() -> None:  # every try re-sends only what is not read back yet
            for name, value in want.items():
                if name not in got:
                    self.links.send(sysid, self.codec.param_set(sysid, name, value))

        def read_back(sent_at: float) -> bool | None:
            for name in want:
                pv = self.tracker.param(sysid, name)
                if name not in got and pv is not None and pv.rx_time_s >= sent_at:
                    got[name] = float(pv.param_value)
            return True if len(got) == len(want) else None

        await request_until_answered(
            send_missing, read_back, clock=self.clock, wait_s=wait_s, tries=3, poll_s=0.02
        )
        if not got:
            return schemas.LinkApplied(
                sysid=sysid,
                simulated=False,
                params={},
                error="no PARAM_VALUE for the SIM_* parameters: delays are planner bounds only",
            )
        off = [
            n for n, v in want.items() if n not in got or not math.isclose(got[n], v, abs_tol=1e-3)
        ]
        return schemas.LinkApplied(
            sysid=sysid,
            simulated=True,
            params=got,
            error=None if not off else f"not taken: {', '.join(off)}",
        )

    # ------------------------------------------------------------ missions
    def public(self, rec: MissionRecord) -> schemas.MissionPublic:
        """The API view of a stored mission, with live metrics if it is flying."""
        run = self.active.get(rec.id)
        metrics = run.metrics() if run is not None else rec.metrics
        return schemas.MissionPublic(
            id=rec.id,
            kind=rec.kind,  # type: ignore[arg-type]
            status=rec.status,  # type: ignore[arg-type]
            reason=rec.reason,
            controlled_sysid=rec.controlled_sysid,
            intruder_sysids=rec.intruder_sysids,
            created_unix=rec.created_unix,
            started_unix=rec.started_unix,
            ended_unix=rec.ended_unix,
            uplink_ms=rec.uplink_ms,
            downlink_ms=rec.downlink_ms,
            request=schemas.MissionCreate(**rec.request),
            metrics=schemas.MissionMetrics(**metrics),
            log_dir=_relative_log_dir(rec, Path(self.settings.data_dir)),
        )

    def get(self, mission_id: str) -> MissionRecord:
        """The stored mission; ServiceError 404 if unknown."""
        rec = self.store.get(mission_id)
        if rec is None:
            raise ServiceError(404, f"no mission {mission_id!r}")
        return rec

    async def start_mission(self, req: schemas.MissionCreate) -> MissionRecord:
        """Check, store (``pending``) and launch a mission; 409 if its vehicle is busy/unseen."""
        return await self.on_link(self._start_mission(req))

    async def _start_mission(self, req: schemas.MissionCreate) -> MissionRecord:
        cap = self.settings.max_missions
        if len(self.active) >= cap:
            raise ServiceError(
                429, f"at most {cap} mission(s) fly at once (max_missions): try again later"
            )
        for run in self.active.values():
            if run.request.controlled_sysid == req.controlled_sysid:
                raise ServiceError(
                    409, f"mission {run.id} is already flying sysid {req.controlled_sysid}"
                )
        heard = set(self.links.routes())
        unseen = [s for s in (req.controlled_sysid, *req.intruder_sysids) if s not in heard]
        if unseen:
            raise ServiceError(409, f"sysids {unseen} not heard on the link")
        up, down = self.planner_bounds(req.controlled_sysid, req.intruder_sysids)
        up = req.uplink_ms if req.uplink_ms is not None else up
        down = req.downlink_ms if req.downlink_ms is not None else down
        seq = self.store.next_seq()
        mission_id = f"m{seq}"
        log_dir = Path(self.settings.data_dir) / "missions" / mission_id
        runner = MissionRunner(
            RunnerConfig(
                mission=req.mission_config(),
                allow_short_horizon=req.allow_short_horizon,
                listen=(self.settings.listen,),
                controlled_sysid=req.controlled_sysid,
                intruder_sysids=tuple(req.intruder_sysids),
                uplink_ms=up,
                downlink_ms=down,
                timeout_s=req.timeout_s,
                duration_s=req.duration_s,
                log_dir=log_dir,
                adsb_intruders=req.adsb_intruders,
                stale_limit_s=req.stale_limit_s,
                position_wait_s=req.position_wait_s,
                origin=None
                if req.origin is None
                else Home(
                    lat_deg=req.origin.lat_deg,
                    lon_deg=req.origin.lon_deg,
                    alt_m=req.origin.alt_amsl_m,
                ),
                setpoint=req.setpoint,
                velocity_lead_steps=req.velocity_lead_steps,
                guided_limits=req.guided_limits,
                goto_start=req.goto_start,
            ),
            clock=self.clock,
            ground=self.ground,
            progress=lambda text: self._on_progress(mission_id, text),
        )
        rec = MissionRecord(
            id=mission_id,
            seq=seq,
            kind=req.kind,
            status="pending",
            reason="setting up",
            controlled_sysid=req.controlled_sysid,
            intruder_sysids=list(req.intruder_sysids),
            created_unix=self.clock(),
            started_unix=None,
            ended_unix=None,
            uplink_ms=up,
            downlink_ms=down,
            request=req.model_dump(mode="json"),
            metrics=schemas.MissionMetrics().model_dump(),
            log_dir=str(log_dir),
        )
        self.store.add(rec)
        run = _ActiveMission(id=mission_id, request=req, runner=runner, log_dir=log_dir)
        self.active = {**self.active, mission_id: run}  # swapped whole: HTTP reads it
        for s in req.intruder_sysids:
            self.roles.setdefault(s, "intruder")
        self.roles.setdefault(req.controlled_sysid, "controlled")
        run.task = asyncio.create_task(self._fly(run), name=f"mission {mission_id}")
        return rec

    async def stop_mission(self, mission_id: str, wait_s: float = 10.0) -> MissionRecord:
        """Stop a flying mission and wait until it ended (vehicle holding); 409 if not flying."""
        return await self.on_link(self._stop_mission(mission_id, wait_s))

    async def _stop_mission(self, mission_id: str, wait_s: float) -> MissionRecord:
        rec = self.get(mission_id)
        run = self.active.get(mission_id)
        if run is None:
            raise ServiceError(409, f"mission {mission_id} is {rec.status}, not flying")
        run.stop_requested = True
        run.runner.stop()
        if run.task is not None:
            await asyncio.wait({run.task}, timeout=wait_s)
        return self.get(mission_id)

    def _on_progress(self, mission_id: str, text: str) -> None:
        """A progress line of a mission's runner (on the link loop): kept in its metrics,
        the reason of a mission still setting up ("waiting for a position ... 20 s of 90"),
        and an SSE ``progress`` event."""
        run = self.active.get(mission_id)
        if run is None:
            return
        item = {"t_unix": self.clock(), "text": text}
        run.progress.append(item)
        if run.first_step is None:
            self.store.update(run.id, reason=text, metrics=run.metrics())
        _publish(run, {"progress": item})

    def _on_record(self, run: _ActiveMission, record: StepRecord, line: dict[str, Any]) -> None:
        """One control step of ``run`` was logged: metrics, live snapshot, subscribers."""
        if run.first_step is None:
            run.first_step = record.step
            self.store.update(run.id, status="running", reason=None, started_unix=record.t_unix)
        run.steps = record.step - run.first_step + 1
        run.latest = line
        run.solve_ms.append(record.solve_time_ms)
        if not record.solver_ok:
            run.infeasible += 1
        sep = record.separation_m
        if sep is not None:
            run.min_sep_m = sep if run.min_sep_m is None else min(run.min_sep_m, sep)
            run.violation = violation_of(run.min_sep_m, run.request.safety_radius_m)
        if run.steps % 10 == 0:
            self.store.update(run.id, metrics=run.metrics())
        _publish(run, line)

    async def _fly(self, run: _ActiveMission) -> None:
        """Fly ``run`` on the service's links (``MissionRunner.run`` of gcs.live.runner minus
        the sockets)."""
        runner = run.runner
        steplog = StepLogWriter(run.log_dir / "steps.jsonl")
        tlog = TlogWriter(run.log_dir / "mission.tlog")
        self.ground.tlog.attach(tlog)
        status, reason = "failed", "internal error"
        summary: MissionSummary | None = None
        try:
            summary = await runner.fly(
                steplog=steplog, on_record=lambda rec, line: self._on_record(run, rec, line)
            )
            if summary.status == "setup_failed":
                status = "stopped" if run.stop_requested else "failed"
                reason = f"setup: {summary.reason}"
                summary = None
            else:
                if summary.status == "stopped":
                    await self._settle(run.request.controlled_sysid)
                status = _END_STATUS.get(summary.status, "failed")
                reason = summary.reason
                if summary.violation != "none" and status == "completed":
                    status = "completed_with_violation"  # never a plain success
                    reason = f"{reason}; measured {summary.violation.replace('_', ' ')} violation"
        except asyncio.CancelledError:
            status, reason = "aborted", "the service stopped"
            raise
        except Exception as exc:
            logger.exception("mission %s failed", run.id)
            status, reason = "failed", f"{type(exc).__name__}: {exc}"
        finally:
            steplog.close()
            self.ground.tlog.detach(tlog)
            tlog.close()
            if run.shutdown:
                status, reason = "aborted", "the service shut down (vehicle left holding)"
            metrics = run.metrics()
            if summary is not None:
                metrics.update(
                    step=summary.steps,
                    min_separation_m=summary.min_separation_m,
                    solve_ms_median=summary.solve_ms_median,
                    solve_ms_p99=summary.solve_ms_p99,
                    infeasible_steps=summary.infeasible_steps,
                    goal_reached=summary.goal_reached,
                    setpoint=summary.setpoint,
                    velocity_lead_steps=summary.velocity_lead_steps,
                    tracking=summary.tracking,
                    autopilot_params=summary.autopilot_params,
                    spoof_suspected=summary.spoof_suspected,
                    violation=summary.violation,
                    estimator_resets=summary.estimator_resets,
                    solver_fallbacks=summary.solver_fallbacks,
                    separation=summary.separation,
                )
            self.store.update(
                run.id, status=status, reason=reason, ended_unix=self.clock(), metrics=metrics
            )
            if run.latest is not None:
                self.last_snapshot[run.id] = run.latest
            self.active = {k: v for k, v in self.active.items() if k != run.id}
            _publish(run, None)

    async def _settle(
        self, sysid: int, *, speed_m_s: float = 0.1, still_s: float = 0.5, timeout_s: float = 8.0
    ) -> None:
        """Keep the hold setpoint streaming until the vehicle is at rest (``stop`` means held).

        At rest: measured speed below ``speed_m_s`` for ``still_s``; gives up after ``timeout_s``.
        """
        t_end = self.clock() + timeout_s
        still_since: float | None = None
        while (now := self.clock()) < t_end:
            pos = self.tracker.latest_position(sysid)
            moving = pos is None or float(np.linalg.norm(pos.vel_ned_m_s)) >= speed_m_s
            if moving:
                still_since = None
            elif still_since is None:
                still_since = now
            elif now - still_since >= still_s:
                return
            await asyncio.sleep(0.05)
        logger.warning("sysid %d still moving %.0f s after the stop", sysid, timeout_s)

    # ------------------------------------------------------------ predictions and events
    def predictions(self, mission_id: str) -> schemas.PredictionsPublic:
        """The newest step snapshot of a flying mission (404 without one)."""
        rec = self.get(mission_id)
        run = self.active.get(mission_id)
        latest = run.latest if run is not None else self.last_snapshot.get(mission_id)
        if latest is None:
            raise ServiceError(404, f"mission {mission_id} ({rec.status}) has no step snapshot")
        goal = schemas.MissionCreate(**rec.request).goal_ned_m
        return snapshot_public(mission_id, rec.status, latest, goal)

    def predictions_json(self, mission_id: str) -> bytes:
        """:meth:`predictions` as the encoded JSON body, built once per control step.

        A flying mission's newest step is encoded at the first request after the step
        and shared by every further request (and event-stream frame) until the next
        one, with no store read (a flying mission with a step is ``running``,
        :meth:`_on_record`): 50 clients polling at 10 Hz cost one encoding per step,
        not 50, and no request holds the event loop -- which the control loop shares
        -- for longer than a dictionary lookup.
        """
        run = self.active.get(mission_id)
        if run is None or run.latest is None:
            return self.predictions(mission_id).model_dump_json().encode()
        return self._encoded(run, run.latest)

    def _encoded(self, run: _ActiveMission, rec: dict[str, Any]) -> bytes:
        if run.encoded is not None and run.encoded[0] is rec:
            return run.encoded[1]
        body = snapshot_public(run.id, "running", rec, run.request.goal_ned_m)
        data = body.model_dump_json().encode()
        if rec is run.latest:
            run.encoded = (rec, data)
        return data

    def snapshot_event(self, mission_id: str, rec: dict[str, Any]) -> bytes:
        """One step record as the event stream's ``snapshot`` frame (SSE), pre-encoded.

        Every subscriber of a flying mission gets the bytes of :meth:`predictions_json`
        (encoded once per step); a record of a mission that has ended is encoded here
        with its stored status.
        """
        run = self.active.get(mission_id)
        if run is not None and run.first_step is not None:
            data = self._encoded(run, rec)
        else:
            stored = self.get(mission_id)
            goal = schemas.MissionCreate(**stored.request).goal_ned_m
            data = snapshot_public(mission_id, stored.status, rec, goal).model_dump_json().encode()
        return b"event: snapshot\ndata: " + data + b"\n\n"

    async def events(self, mission_id: str) -> AsyncIterator[dict[str, Any] | None]:
        """Step records of a mission as they come; None once it ended. 404 if unknown."""
        self.get(mission_id)
        run = self.active.get(mission_id)
        if run is None:
            yield None
            return
        q: asyncio.Queue[dict[str, Any] | None] = asyncio.Queue(maxsize=64)
        with run.sub_lock:
            run.subscribers[q] = asyncio.get_running_loop()
            if run.ended:
                q.put_nowait(None)
            elif run.latest is not None:
                q.put_nowait(run.latest)
        try:
            hb = self.settings.event_heartbeat_s
            last: dict[str, Any] | None = None
            while True:
                try:
                    item = await asyncio.wait_for(q.get(), hb)
                except TimeoutError:
                    yield {}
                    continue
                if item is not None and item is last:
                    continue  # the newest step, queued above and published as we joined
                if item is not None and "progress" in item:
                    yield item  # not a step: does not count as the newest
                    continue
                last = item
                yield item
                if item is None:
                    return
        finally:
            with run.sub_lock:
                run.subscribers.pop(q, None)


def _publish(run: _ActiveMission, rec: dict[str, Any] | None) -> None:
    """Hand a step record (None: the end) to every event subscriber, on its own loop.

    Called on the link loop; one :meth:`~asyncio.loop.call_soon_threadsafe` per
    subscriber loop, not per subscriber.
    """
    by_loop: dict[asyncio.AbstractEventLoop, list[asyncio.Queue[dict[str, Any] | None]]] = {}
    with run.sub_lock:
        if rec is None:
            run.ended = True
        for q, loop in run.subscribers.items():
            by_loop.setdefault(loop, []).append(q)
    for loop, queues in by_loop.items():
        with contextlib.suppress(RuntimeError):  # that loop is closed: nobody reads
            loop.call_soon_threadsafe(_offer, queues, rec)


def _offer(queues: list[asyncio.Queue[dict[str, Any] | None]], rec: dict[str, Any] | None) -> None:
    for q in queues:
        if q.full():
            with contextlib.suppress(asyncio.QueueEmpty):
                q.get_nowait()  # a slow reader gets the newest snapshots (and the end)
        q.put_nowait(rec)


def snapshot_public(
    mission_id: str, status: str, rec: Mapping[str, Any], goal_ned_m: tuple[float, float, float]
) -> schemas.PredictionsPublic:
    """A step record (:mod:`gcs.live.runner`'s step log line) as the ``/predictions`` body."""
    halfspaces = rec.get("halfspaces") or []
    plan = (rec.get("plan") or {}).get("pos_ned_m")
    order: list[int] = []
    horizon = []
    for p in rec.get("predicted_sets") or []:
        if p["sysid"] not in order:
            order.append(p["sysid"])
        k = order.index(p["sysid"])
        j = int(p["plan_index"])
        normal = offset = None
        if k < len(halfspaces) and 1 <= j <= len(halfspaces[k]["offsets"]):
            normal = halfspaces[k]["normals"][j - 1]
            offset = halfspaces[k]["offsets"][j - 1]
        horizon.append(
            schemas.HorizonStep(
                sysid=p["sysid"],
                plan_index=j,
                target_step=p["target_step"],
                t_unix=p["t_unix"],
                center_ned_m=p["center_ned_m"],
                shape_m2=p["shape_m2"],
                halfspace_normal=normal,
                halfspace_offset_m=offset,
                plan_pos_ned_m=plan[j] if plan is not None and j < len(plan) else None,
            )
        )
    solver = rec.get("solver") or {}
    return schemas.PredictionsPublic(
        mission_id=mission_id,
        status=status,  # type: ignore[arg-type]
        step=rec["step"],
        t_unix=rec["t_unix"],
        own=_measurement(rec["own"]),
        intruders=[_measurement(i) for i in rec.get("intruders") or []],
        horizon=horizon,
        own_predicted_pos_ned_m=(rec.get("own_predicted") or {}).get("pos_ned_m"),
        command_pos_ned_m=(rec.get("command") or {}).get("pos_ned_m"),
        goal_ned_m=list(goal_ned_m),
        solver_status=solver.get("status"),
        solve_time_ms=solver.get("solve_time_ms"),
        uplink_steps=(rec.get("delays") or {}).get("uplink_steps"),
        frame=rec.get("frame"),
        spoof_suspected=rec.get("spoof_suspected") or [],
        separation_m=rec.get("separation_m"),
        below_safety_radius=rec.get("below_safety_radius") or [],
    )


def _measurement(m: Mapping[str, Any]) -> schemas.Measurement:
    return schemas.Measurement(
        sysid=m["sysid"],
        pos_ned_m=m["pos_ned_m"],
        vel_ned_m_s=m["vel_ned_m_s"],
        t_unix=m["t_unix"],
        age_s=m["age_s"],
    )


def _relative_log_dir(rec: MissionRecord, data_dir: Path) -> str:
    """The mission's log folder relative to the data dir: no server path in a response."""
    try:
        return Path(rec.log_dir).relative_to(data_dir).as_posix()
    except ValueError:  # stored by a server with another data dir
        return f"missions/{rec.id}"


def _enum_name(enum: str, value: int | None) -> str | None:
    if value is None:
        return None
    entry = mavlink2.enums.get(enum, {}).get(value)
    return str(value) if entry is None else str(entry.name)


def _list(a: np.ndarray | None) -> list[float] | None:
    return None if a is None else [float(x) for x in a]


def _finite(v: float | None) -> float | None:
    return None if v is None or not math.isfinite(v) else float(v)


def _ms(v: float | None) -> float | None:
    f = _finite(v)
    return None if f is None else 1e3 * f


VERSION: str = getattr(gcs, "__version__", "0.1.0")
