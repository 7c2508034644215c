"""ArduCopter SITL for the autopilot tests: the process, its ground truth and the EKF wait.

What it relies on (measured on this SITL build, ArduCopter at upstream commit 90700977c553):

* ``DELAYGCS_ARDUPILOT_SITL`` names the ``arducopter`` binary, ``DELAYGCS_ARDUPILOT_DEFAULTS``
  its defaults file (else ``copter.parm`` beside the binary); without the first the tests
  that need it are skipped with that reason (:func:`sitl_paths_from_env`).
* ``-I N`` shifts every port by 10 N: SERIAL0 tcp 5760 + 10 N (the simulation does not run
  until a client has connected to it), SERIAL1 5762 + 10 N, SERIAL2 5763 + 10 N. ``N`` is
  picked so those three are free on 127.0.0.1 (:func:`free_instance`); SITL binds every
  interface, we connect through 127.0.0.1 only.
* SITL exits when its parent does, so it is a child of the pytest process
  (``subprocess.Popen``) and is stopped by its PID (SIGTERM, then kill) whatever happens.
* Ground truth comes from SIM_STATE (msg 108) on SERIAL1, read by :class:`TruthRecorder`
  in its own thread as a GCS of sysid 254 (not 255: it must not look like the GCS under
  test). Its ``lat``/``lon`` float fields hold degE7 as float32 (0.57 m steps in east),
  so the int32 extensions ``lat_int``/``lon_int`` are used.
* The EKF has an origin (GPS_GLOBAL_ORIGIN) about 20 s after start and a local position
  (LOCAL_POSITION_NED) about 42 s after start in simulated time; SITL starts
  :data:`START_SPEEDUP` times faster than real time (about 5 s of ours) and is set back to
  real time (``SIM_SPEEDUP`` 1) before the GCS under test connects; :class:`ArduCopterSitl` waits
  for both and for SYS_STATUS's pre-arm bit (bounded), so that the GCS under test does not
  wait inside its own setup timeouts (it gives LOCAL_POSITION_NED 10 s after the heartbeat)
  and its arming is not refused.

Everything runs on 127.0.0.1.
"""

from __future__ import annotations

import contextlib
import functools
import math
import os
import queue
import socket
import subprocess
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from bench.stack import LOCALHOST, stop_process
from gcs.geo import Home, global_to_ned

ENV_SITL = "DELAYGCS_ARDUPILOT_SITL"
"""Names the ``arducopter`` SITL binary; the ArduCopter tests are skipped without it."""
ENV_DEFAULTS = "DELAYGCS_ARDUPILOT_DEFAULTS"
"""Names its defaults file (default: ``copter.parm`` beside the binary)."""

SITL_HOME = Home(lat_deg=-35.363261, lon_deg=149.165230, alt_m=584.0)
"""The home SITL is started at (and our simulator's ``--home`` in the same tests)."""
SITL_HOME_HEADING_DEG = 353.0
"""SITL's heading at start, deg (the fourth number of its ``--home``)."""

TRUTH_SYSID = 254
"""The truth recorder's MAVLink identity: a GCS, but not sysid 255 (the GCS under test)."""
TRUTH_COMPID = mavlink2.MAV_COMP_ID_MISSIONPLANNER

SERIAL0_OFFSET, SERIAL1_OFFSET, SERIAL2_OFFSET = 0, 2, 3
"""TCP ports of SERIAL0/1/2 from ``5760 + 10 N``."""

EKF_WAIT_S = 90.0
"""Bound on the wait for the EKF's local position (measured: about 42 s after start at
speedup 1, about 5 s at :data:`START_SPEEDUP`)."""

START_SPEEDUP = 10
"""SITL runs this many times faster than real time until the EKF is ready (``--speedup``),
then at real time (``SIM_SPEEDUP`` 1, set on SERIAL1 and read back) before the GCS under
test connects: the EKF's 42 s of simulated start-up take about 5 s of the suite."""

PARAM_WAIT_S = 5.0
"""Bound on the wait for a PARAM_VALUE answering the recorder's PARAM_SET, s."""

_PREARM_BIT = mavlink2.MAV_SYS_STATUS_PREARM_CHECK
"""SYS_STATUS health bit that ArduPilot sets while its pre-arm checks pass."""

_TRUTH_STREAMS_HZ: tuple[tuple[int, float], ...] = (
    (mavlink2.MAVLINK_MSG_ID_SIM_STATE, 50.0),
    (mavlink2.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN, 1.0),
    (mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 10.0),
    (mavlink2.MAVLINK_MSG_ID_SYS_STATUS, 2.0),
)
"""Streams the recorder asks SERIAL1 for (SET_MESSAGE_INTERVAL is per channel in
ArduPilot: the GCS under test on SERIAL0 is not affected), Hz."""


@dataclass(frozen=True, kw_only=True)
class SitlPaths:
    """The SITL binary and the defaults file it starts from."""

    binary: Path
    defaults: Path


def sitl_paths_from_env() -> SitlPaths | str:
    """The SITL files named by ``DELAYGCS_ARDUPILOT_SITL`` (and ``_DEFAULTS``), or why not."""
    name = os.environ.get(ENV_SITL)
    if not name:
        return f"{ENV_SITL} is not set (it names the ArduCopter SITL binary)"
    binary = Path(name)
    if not (binary.is_file() and os.access(binary, os.X_OK)):
        return f"{ENV_SITL}={name} is not an executable file"
    defaults = Path(os.environ.get(ENV_DEFAULTS) or binary.with_name("copter.parm"))
    if not defaults.is_file():
        return f"no defaults file {defaults} (set {ENV_DEFAULTS})"
    return SitlPaths(binary=binary, defaults=defaults)


def instance_ports(instance: int) -> tuple[int, int, int]:
    """TCP ports of SERIAL0, SERIAL1 and SERIAL2 of SITL instance ``-I instance``."""
    base = 5760 + 10 * instance
    return (base + SERIAL0_OFFSET, base + SERIAL1_OFFSET, base + SERIAL2_OFFSET)


def _tcp_port_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind((LOCALHOST, port))
        except OSError:
            return False
    return True


def free_instance(skip: frozenset[int] = frozenset(), count: int = 60) -> int:
    """An instance number whose three TCP ports were free on 127.0.0.1 a moment ago.

    The search starts at an offset taken from our PID, so parallel pytest workers seldom
    pick the same one (a clash shows as SITL exiting at once; :class:`ArduCopterSitl`
    then tries another).
    """
    start = os.getpid() % count
    for i in range(count):
        n = 1 + (start + i) % count
        if n not in skip and all(_tcp_port_free(p) for p in instance_ports(n)):
            return n
    raise RuntimeError(f"no SITL instance among 1..{count} has free ports")


# ---------------------------------------------------------------------------------- truth
@dataclass(frozen=True, kw_only=True)
class TruthTrack:
    """SITL's true state (SIM_STATE) as received, with the EKF origin it is placed about.

    Attributes
    ----------
    t_unix : ndarray, shape (n,)
        Our clock (``time.time()``) when each SIM_STATE arrived, s, increasing.
    lat_deg, lon_deg : ndarray, shape (n,)
        From ``lat_int``/``lon_int`` (degE7).
    alt_m : ndarray, shape (n,)
        AMSL, m.
    vel_ned_m_s : ndarray, shape (n, 3)
        ``vn, ve, vd``, m/s.
    origin : Home
        GPS_GLOBAL_ORIGIN: the origin of the vehicle's LOCAL_POSITION_NED frame.
    """

    t_unix: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    alt_m: np.ndarray
    vel_ned_m_s: np.ndarray
    origin: Home

    def __post_init__(self) -> None:
        n = self.t_unix.shape[0]
        if n < 2:
            raise ValueError(f"TruthTrack: at least 2 samples are needed, got {n}")
        for name in ("lat_deg", "lon_deg", "alt_m"):
            if getattr(self, name).shape != (n,):
                raise ValueError(f"TruthTrack.{name} must have shape ({n},)")
        if self.vel_ned_m_s.shape != (n, 3):
            raise ValueError(f"TruthTrack.vel_ned_m_s must have shape ({n}, 3)")
        if np.any(np.diff(self.t_unix) < 0):
            raise ValueError("TruthTrack.t_unix must not decrease")

    @functools.cached_property
    def pos_ned_m(self) -> np.ndarray:
        """Every sample in the vehicle's local NED frame about :attr:`origin`, shape (n, 3), m.

        Flat earth about the origin (:func:`gcs.geo.global_to_ned`), as ArduPilot maps its
        own local frame.
        """
        return np.array(
            [
                global_to_ned(float(la), float(lo), float(al), self.origin)
                for la, lo, al in zip(self.lat_deg, self.lon_deg, self.alt_m, strict=True)
            ]
        )

    def span(self) -> tuple[float, float]:
        """First and last receive time, Unix s."""
        return float(self.t_unix[0]), float(self.t_unix[-1])

    def at(self, t_unix: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Position and velocity interpolated (linearly) at ``t_unix``.

        Parameters
        ----------
        t_unix : array_like, shape (m,)
            Unix s, each within :meth:`span`.

        Returns
        -------
        pos_ned_m, vel_ned_m_s : ndarray, shape (m, 3)
            About :attr:`origin`, m and m/s.
        """
        t = np.atleast_1d(np.asarray(t_unix, dtype=float))
        t0, t1 = self.span()
        if t.size and (t.min() < t0 or t.max() > t1):
            raise ValueError(
                f"TruthTrack.at: times {t.min():.3f}..{t.max():.3f} outside the truth "
                f"{t0:.3f}..{t1:.3f}"
            )
        pos = self.pos_ned_m
        cols = [np.interp(t, self.t_unix, pos[:, i]) for i in range(3)]
        vcols = [np.interp(t, self.t_unix, self.vel_ned_m_s[:, i]) for i in range(3)]
        return np.column_stack(cols), np.column_stack(vcols)


def origin_of(msg: mavlink2.MAVLink_gps_global_origin_message) -> Home:
    """GPS_GLOBAL_ORIGIN (degE7, mm) as a :class:`~gcs.geo.Home`."""
    return Home(
        lat_deg=msg.latitude * 1e-7, lon_deg=msg.longitude * 1e-7, alt_m=msg.altitude * 1e-3
    )


class TruthRecorder:
    """Reads SITL's SERIAL1 in a thread: truth, origin, EKF and pre-arm state, link round trip.

    It sends a GCS heartbeat (as :data:`TRUTH_SYSID`) and a TIMESYNC request every second,
    asks for :data:`_TRUTH_STREAMS_HZ` (again every 5 s until SIM_STATE flows) and keeps
    every SIM_STATE with our receive time.

    Parameters
    ----------
    port : int
        SERIAL1's TCP port on 127.0.0.1.
    connect_timeout_s : float
        Give up connecting after this long, s.
    clock : callable
        Our clock, Unix s.
    """

    def __init__(
        self,
        port: int,
        *,
        connect_timeout_s: float = 20.0,
        clock: Callable[[], float] = time.time,
    ) -> None:
        self.port = port
        self._connect_timeout_s = connect_timeout_s
        self._clock = clock
        self._mav = mavlink2.MAVLink(None, srcSystem=TRUTH_SYSID, srcComponent=TRUTH_COMPID)
        self._mav.robust_parsing = True
        self._lock = threading.Lock()
        self._rows: list[tuple[float, float, float, float, float, float, float]] = []
        self._stop = threading.Event()
        self._sock: socket.socket | None = None
        self.origin: Home | None = None
        """The newest GPS_GLOBAL_ORIGIN (None before the EKF has one)."""
        self.connected = threading.Event()
        self.heard = threading.Event()
        """A first message from the vehicle arrived (its main loop runs)."""
        self.local_position_seen = threading.Event()
        """A LOCAL_POSITION_NED arrived: the EKF has a local position."""
        self.origin_seen = threading.Event()
        self.prearm_ok = threading.Event()
        """SYS_STATUS says the pre-arm checks pass."""
        self.first_unix: dict[str, float] = {}
        """When each of ``origin``, ``local_position`` and ``prearm`` was first seen, Unix s."""
        self.rtt_s: list[float] = []
        """TIMESYNC round trips on SERIAL1, s."""
        self.error: BaseException | None = None
        self._outbox: queue.SimpleQueue[mavlink2.MAVLink_message] = queue.SimpleQueue()
        self._params: dict[str, float] = {}
        self._param_seen = threading.Condition(self._lock)
        self._thread = threading.Thread(target=self._run, name="sitl-truth", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        """End the thread and close the connection (idempotent)."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(5.0)

    def track(self) -> TruthTrack:
        """The truth received so far (needs the origin and two samples)."""
        with self._lock:
            rows = np.array(self._rows, dtype=float)
            origin = self.origin
        if origin is None:
            raise RuntimeError("TruthRecorder: no GPS_GLOBAL_ORIGIN received")
        if rows.shape[0] < 2:
            raise RuntimeError("TruthRecorder: fewer than 2 SIM_STATE received")
        return TruthTrack(
            t_unix=rows[:, 0],
            lat_deg=rows[:, 1],
            lon_deg=rows[:, 2],
            alt_m=rows[:, 3],
            vel_ned_m_s=rows[:, 4:7],
            origin=origin,
        )

    def samples(self) -> int:
        with self._lock:
            return len(self._rows)

    def set_param(self, name: str, value: float, timeout_s: float = PARAM_WAIT_S) -> None:
        """PARAM_SET ``name`` to ``value`` (sent from the recorder's thread, once a second)
        until a PARAM_VALUE reads it back; RuntimeError after ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        msg = mavlink2.MAVLink_param_set_message(
            1, 1, name.encode(), value, mavlink2.MAV_PARAM_TYPE_REAL32
        )
        with self._lock:
            self._params.pop(name, None)
            while self._params.get(name) != value:
                left = deadline - time.monotonic()
                if left <= 0 or self.error is not None:
                    raise RuntimeError(
                        f"SITL did not confirm {name} = {value:g}: {self._params.get(name)}"
                    )
                self._outbox.put(msg)
                self._param_seen.wait(min(1.0, left))

    def link_delay_ms(self) -> float | None:
        """The loopback link's own one-way delay: half the median TIMESYNC round trip, ms."""
        with self._lock:
            rtt = list(self.rtt_s)
        return None if not rtt else 0.5e3 * float(np.median(rtt))

    def wait_until(self, t_unix: float, timeout_s: float) -> bool:
        """Wait until a SIM_STATE received at or after ``t_unix`` is kept (or ``timeout_s``)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self._lock:
                if self._rows and self._rows[-1][0] >= t_unix:
                    return True
            if self._stop.wait(0.05):
                return False
        return False

    # ------------------------------------------------------------------ the thread
    def _send(self, msg: mavlink2.MAVLink_message) -> None:
        assert self._sock is not None
        self._sock.sendall(bytes(msg.pack(self._mav)))
        self._mav.seq = (self._mav.seq + 1) % 256

    def _connect(self) -> socket.socket:
        deadline = time.monotonic() + self._connect_timeout_s
        while True:
            try:
                return socket.create_connection((LOCALHOST, self.port), timeout=1.0)
            except OSError:
                if time.monotonic() > deadline or self._stop.wait(0.1):
                    raise

    def _request_streams(self) -> None:
        for msgid, hz in _TRUTH_STREAMS_HZ:
            self._send(
                mavlink2.MAVLink_command_long_message(
                    1,
                    1,
                    mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL,
                    0,
                    msgid,
                    1e6 / hz,
                    0,
                    0,
                    0,
                    0,
                    0,
                )
            )

    def _run(self) -> None:
        try:
            self._sock = self._connect()
            # no Nagle: a TIMESYNC written right after a heartbeat must not wait for its ACK
            self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._sock.settimeout(0.02)
            self.connected.set()
            self._loop()
        except BaseException as exc:  # the test reads it; the thread must not die silently
            self.error = exc
        finally:
            if self._sock is not None:
                with contextlib.suppress(OSError):
                    self._sock.close()

    def _loop(self) -> None:
        assert self._sock is not None
        next_beat = next_request = 0.0
        pending: dict[int, float] = {}  # TIMESYNC ts1 (ns) -> send time (s)
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= next_beat:
                next_beat = now + 1.0
                self._send(
                    mavlink2.MAVLink_heartbeat_message(
                        mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3
                    )
                )
                ts1 = time.time_ns()
                pending = {k: v for k, v in pending.items() if now - v < 5.0}
                pending[ts1] = now
                self._send(mavlink2.MAVLink_timesync_message(0, ts1))
            if now >= next_request and self.samples() == 0:
                next_request = now + 5.0
                self._request_streams()
            while not self._outbox.empty():
                self._send(self._outbox.get())
            try:
                data = self._sock.recv(65536)
            except TimeoutError:
                continue
            if not data:
                return  # SITL closed the connection (it exited)
            t_rx = self._clock()
            t_mono = time.monotonic()
            for msg in self._mav.parse_buffer(data) or []:
                self._on_message(msg, t_rx, t_mono, pending)

    def _seen(self, name: str, event: threading.Event, t_rx: float) -> None:
        if not event.is_set():
            self.first_unix[name] = t_rx
            event.set()

    def _on_message(
        self, msg: mavlink2.MAVLink_message, t_rx: float, t_mono: float, pending: dict[int, float]
    ) -> None:
        if msg.get_srcSystem() != 1:
            return  # other peers' traffic that ArduPilot routes to this port
        self.heard.set()
        kind = msg.get_type()
        if kind == "SIM_STATE":
            row = (
                t_rx,
                msg.lat_int * 1e-7,
                msg.lon_int * 1e-7,
                float(msg.alt),
                float(msg.vn),
                float(msg.ve),
                float(msg.vd),
            )
            if msg.lat_int != 0 or msg.lon_int != 0:
                with self._lock:
                    self._rows.append(row)
        elif kind == "GPS_GLOBAL_ORIGIN":
            with self._lock:
                self.origin = origin_of(msg)
            self._seen("origin", self.origin_seen, t_rx)
        elif kind == "LOCAL_POSITION_NED":
            self._seen("local_position", self.local_position_seen, t_rx)
        elif kind == "SYS_STATUS":
            if msg.onboard_control_sensors_health & _PREARM_BIT:
                self._seen("prearm", self.prearm_ok, t_rx)
        elif kind == "PARAM_VALUE":
            with self._lock:
                self._params[msg.param_id] = float(msg.param_value)
                self._param_seen.notify_all()
        elif kind == "TIMESYNC" and msg.tc1 != 0 and msg.ts1 in pending:
            with self._lock:
                self.rtt_s.append(t_mono - pending.pop(msg.ts1))


# ---------------------------------------------------------------------------------- SITL
class ArduCopterSitl:
    """One ArduCopter SITL child process with its :class:`TruthRecorder`, as a context manager.

    On entry: pick a free instance, start SITL in ``run_dir``, connect the recorder to
    SERIAL1, start the simulation (over TCP SERIAL0 it runs only once a client has
    connected, and waits again if that client leaves during start-up: a plain connection
    is held until the vehicle is heard on SERIAL1, then closed; the GCS under test connects
    later), and wait until the EKF has a local position and an origin and the pre-arm
    checks pass (bounded by ``ekf_wait_s``), SITL running :data:`START_SPEEDUP` times faster
    than real time until then and at real time after. On exit (always): the recorder stops, SITL is
    stopped by its PID (SIGTERM, then kill).

    Parameters
    ----------
    paths : SitlPaths
    run_dir : Path
        SITL's working folder (it writes ``eeprom.bin``, ``logs/``, ``terrain/``); its
        output goes to ``run_dir / "sitl.out"``.
    serial0 : str, optional
        SITL's ``--serial0`` (e.g. ``udpclient:127.0.0.1:PORT``); default TCP.
    ekf_wait_s : float
        Bound on the wait for the EKF, s.
    """

    def __init__(
        self,
        paths: SitlPaths,
        run_dir: Path,
        *,
        serial0: str | None = None,
        ekf_wait_s: float = EKF_WAIT_S,
    ) -> None:
        self.paths = paths
        self.run_dir = run_dir
        self.serial0 = serial0
        self.ekf_wait_s = ekf_wait_s
        self.instance: int | None = None
        self.proc: subprocess.Popen[str] | None = None
        self.recorder: TruthRecorder | None = None
        self.t_popen_unix: float | None = None
        self.ekf_ready_s: float | None = None
        """Seconds from start to the EKF (and pre-arm) being ready."""

    # ------------------------------------------------------------------ addresses
    @property
    def ports(self) -> tuple[int, int, int]:
        assert self.instance is not None
        return instance_ports(self.instance)

    @property
    def serial0_address(self) -> str:
        """Where the GCS under test connects (``tcp:127.0.0.1:PORT``; TCP SERIAL0 only)."""
        assert self.serial0 is None, "SERIAL0 is not TCP here"
        return f"tcp:{LOCALHOST}:{self.ports[0]}"

    def command(self, instance: int) -> list[str]:
        """SITL's command line for ``-I instance``."""
        home = SITL_HOME
        args = [
            str(self.paths.binary),
            "-w",
            "--model",
            "+",
            "--speedup",
            str(START_SPEEDUP),
            "--defaults",
            str(self.paths.defaults),
            "--home",
            f"{home.lat_deg:.6f},{home.lon_deg:.6f},{home.alt_m:g},{SITL_HOME_HEADING_DEG:g}",
            f"--sim-address={LOCALHOST}",
            f"-I{instance}",
        ]
        if self.serial0 is not None:
            args.append(f"--serial0={self.serial0}")
        return args

    def output(self, tail_chars: int = 4000) -> str:
        """The end of SITL's output."""
        path = self.run_dir / "sitl.out"
        return path.read_text(errors="replace")[-tail_chars:] if path.exists() else ""

    # ------------------------------------------------------------------ start / stop
    def __enter__(self) -> ArduCopterSitl:
        try:
            self._start()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def _start(self) -> None:
        self.run_dir.mkdir(parents=True, exist_ok=True)
        tried: set[int] = set()
        for _attempt in range(3):
            n = free_instance(frozenset(tried))
            tried.add(n)
            if self._launch(n):
                break
            self.close()
            self.proc = None
        else:
            raise RuntimeError(f"SITL did not start on instances {sorted(tried)}:\n{self.output()}")
        self._wait_ekf()
        self.truth.set_param("SIM_SPEEDUP", 1.0)

    def _launch(self, instance: int) -> bool:
        """Start SITL as ``-I instance``; False if it exits at once (ports taken)."""
        self.instance = instance
        out = (self.run_dir / "sitl.out").open("a", encoding="utf-8")
        try:
            self.t_popen_unix = time.time()
            self.proc = subprocess.Popen(
                self.command(instance),
                cwd=self.run_dir,
                stdin=subprocess.DEVNULL,
                stdout=out,
                stderr=subprocess.STDOUT,
                text=True,
            )
        finally:
            out.close()  # the child holds its own copy
        serial0, serial1, _ = self.ports
        deadline = time.monotonic() + 20.0
        kick: socket.socket | None = None
        if self.serial0 is None:
            # TCP SERIAL0: the simulation starts only once a client has connected, and a
            # client that leaves during start-up makes it wait again; so stay until the
            # vehicle is heard on SERIAL1 (its main loop runs), then leave to the GCS
            while kick is None:
                if self.proc.poll() is not None or time.monotonic() > deadline:
                    return False
                try:
                    kick = socket.create_connection((LOCALHOST, serial0), timeout=1.0)
                except OSError:
                    time.sleep(0.1)
        try:
            self.recorder = TruthRecorder(serial1)
            self.recorder.start()
            while not self.recorder.heard.wait(0.1):
                if (
                    self.proc.poll() is not None
                    or self.recorder.error is not None
                    or time.monotonic() > deadline
                ):
                    self.recorder.stop()
                    self.recorder = None
                    return False
        finally:
            if kick is not None:
                kick.close()
        return True

    def _wait_ekf(self) -> None:
        rec, proc = self.recorder, self.proc
        assert rec is not None and proc is not None and self.t_popen_unix is not None
        deadline = time.monotonic() + self.ekf_wait_s
        ready = (rec.local_position_seen, rec.origin_seen, rec.prearm_ok)
        while not all(e.is_set() for e in ready):
            if proc.poll() is not None:
                raise RuntimeError(f"SITL exited ({proc.returncode}):\n{self.output()}")
            if rec.error is not None:
                raise RuntimeError(f"truth recorder failed: {rec.error!r}")
            if time.monotonic() > deadline:
                state = {
                    "local_position": rec.local_position_seen.is_set(),
                    "origin": rec.origin_seen.is_set(),
                    "prearm": rec.prearm_ok.is_set(),
                    "sim_state_samples": rec.samples(),
                }
                raise RuntimeError(
                    f"EKF not ready after {self.ekf_wait_s:g} s: {state}\n{self.output()}"
                )
            time.sleep(0.1)
        self.ekf_ready_s = time.time() - self.t_popen_unix

    def describe(self) -> str:
        """One line: the instance and when the EKF and the pre-arm checks were ready."""
        rec, t0 = self.recorder, self.t_popen_unix
        if rec is None or t0 is None:
            return "SITL not started"
        firsts = sorted(rec.first_unix.items(), key=lambda kv: kv[1])
        seen = ", ".join(f"{k} {v - t0:.1f} s" for k, v in firsts)
        return f"SITL -I{self.instance} (serial0 {self.serial0 or 'tcp'}): after start {seen}"

    def close(self) -> None:
        """Stop the recorder and SITL (by PID: SIGTERM, then kill); idempotent."""
        if self.recorder is not None:
            self.recorder.stop()
        if self.proc is not None:
            stop_process(self.proc, timeout_s=5.0)

    @property
    def truth(self) -> TruthRecorder:
        assert self.recorder is not None
        return self.recorder


@pytest.fixture
def arducopter(tmp_path: Path) -> Iterator[Callable[..., ArduCopterSitl]]:
    """Factory of started ArduCopter SITLs (``arducopter(serial0=None)``), each run in its own
    folder under ``tmp_path``, after the EKF has a position; all stopped at teardown.

    Skips the test when :data:`ENV_SITL` does not name the binary (:func:`sitl_paths_from_env`).
    """
    paths = sitl_paths_from_env()
    if isinstance(paths, str):
        pytest.skip(paths)
    started: list[ArduCopterSitl] = []

    def start(*, serial0: str | None = None, ekf_wait_s: float = EKF_WAIT_S) -> ArduCopterSitl:
        sitl = ArduCopterSitl(
            paths, tmp_path / f"sitl{len(started)}", serial0=serial0, ekf_wait_s=ekf_wait_s
        )
        started.append(sitl)
        return sitl.__enter__()

    try:
        yield start
    finally:
        for sitl in started:
            sitl.close()


def home_arg(home: Home = SITL_HOME) -> str:
    """``LAT,LON,ALT`` as ``delaygcs sim --home`` takes it."""
    return f"{home.lat_deg:.7f},{home.lon_deg:.7f},{home.alt_m:g}"


def horizontal_speed_m_s(vel_ned_m_s: np.ndarray) -> np.ndarray:
    """``hypot(vn, ve)`` of each row, shape (n,), m/s."""
    v = np.asarray(vel_ned_m_s, dtype=float)
    return np.hypot(v[:, 0], v[:, 1])


def diagonal_cap_m_s(per_axis_m_s: float) -> float:
    """The horizontal speed a per-axis box ``|vn|, |ve| <= cap`` allows: ``sqrt(2) cap``."""
    return math.sqrt(2.0) * per_axis_m_s
