"""Command lines of ``delaygcs run``, ``sim`` and ``proxy`` as the live tests start them (and the
in-process runner's :func:`runner_config`), a simulator joined to a peer (:func:`connect`), the
flight those tests fly (:class:`LiveFlight`), and ``delaygcs`` commands run to their end."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from gcs import thesis
from gcs.live.config import RunnerConfig
from tests.conftest import LOCALHOST, REPO_ROOT, DelaygcsProcess, MavPeer, SimProcess, free_udp_port

Option = str | int | float | Path | None


def cli_options(**options: Option) -> list[str]:
    """``--name value`` for each option that is not None, in the order given.

    A ``_`` in a name is written ``-`` (``log_dir`` is ``--log-dir``); a float is written
    ``%g`` (``100.0`` is ``100``), anything else as ``str``.
    """
    args: list[str] = []
    for name, value in options.items():
        if value is not None:
            text = f"{value:g}" if isinstance(value, float) else str(value)
            args += [f"--{name.replace('_', '-')}", text]
    return args


def local_addr(port: int) -> str:
    """``127.0.0.1:PORT``, an address as the CLI takes it."""
    return f"{LOCALHOST}:{port}"


def run_args(
    mission: str,
    gcs_port: int,
    *,
    uplink_ms: float = 100,
    downlink_ms: float = 100,
    intruders: str = "2",
    log_dir: Path | None = None,
    timeout_s: float | None = None,
    extra: Sequence[str] = (),
) -> list[str]:
    """``run MISSION`` listening on 127.0.0.1:``gcs_port`` for sysid 1 against ``intruders``."""
    options = cli_options(
        listen=f"udpin:{local_addr(gcs_port)}",
        controlled=1,
        intruder=intruders,
        uplink_ms=uplink_ms,
        downlink_ms=downlink_ms,
        log_dir=log_dir,
        timeout_s=timeout_s,
    )
    return ["run", mission, *options, *extra]


def runner_config(gcs_port: int, **fields: Any) -> RunnerConfig:
    """The in-process runner's :func:`run_args`: listening on 127.0.0.1:``gcs_port`` for sysid 1
    against intruder 2; ``fields``: more :class:`~gcs.live.config.RunnerConfig` fields."""
    return RunnerConfig(listen=(f"udpin:{local_addr(gcs_port)}",), intruder_sysids=(2,), **fields)


def sim_args(
    gcs_port: int,
    *,
    truth: Path | None = None,
    uplink_ms: float = 100,
    downlink_ms: float = 100,
    vehicles: str | None = "controlled,intruder",
    sysid: int = 1,
    extra: Sequence[str] = (),
) -> list[str]:
    """``sim`` of ``vehicles`` (None: one controlled vehicle) from ``sysid`` on, sending to
    127.0.0.1:``gcs_port``, with the delays injected."""
    options = cli_options(
        vehicles=vehicles,
        sysid=sysid,
        port=0,
        gcs=local_addr(gcs_port),
        uplink_ms=uplink_ms,
        downlink_ms=downlink_ms,
        truth=truth,
    )
    return [*options, *extra]


def connect(
    start_sim: Callable[..., SimProcess], mav_peer: Callable[..., MavPeer], *args: str
) -> tuple[SimProcess, MavPeer]:
    """A sim (``args``: more of its options) sending to a fresh peer, once the peer heard a
    heartbeat; the peer targets vehicle sysid 1 (or the first)."""
    peer = mav_peer()
    sim = start_sim(*cli_options(port=0, gcs=local_addr(peer.port)), *args)
    peer.target = (LOCALHOST, sim.ports[min(sim.ports)])
    assert peer.wait_for("HEARTBEAT", 10.0) is not None
    return sim, peer


def proxy_args(
    listen_port: int,
    gcs_port: int,
    vehicle_port: int | None = None,
    gcs_bind_port: int | None = None,
    **options: Option,
) -> list[str]:
    """``proxy`` listening for the vehicle on 127.0.0.1:``listen_port`` and forwarding to the
    GCS at 127.0.0.1:``gcs_port``; the vehicle's port (None: learnt from its datagrams), the
    port the GCS sends to (None: any) and more ``options`` (:func:`cli_options`) if given."""
    ports = {
        "listen": listen_port,
        "vehicle": vehicle_port,
        "gcs": gcs_port,
        "gcs_bind": gcs_bind_port,
    }
    addrs = {name: None if port is None else local_addr(port) for name, port in ports.items()}
    return cli_options(**addrs, **options)


def proxy_stats(proxy: SimProcess) -> dict[str, Any]:
    """Stop a ``delaygcs proxy`` and return the ``proxy_stats`` it prints on exit."""
    assert proxy.stop() == 0
    time.sleep(0.2)
    line = next(ln for ln in proxy.lines if "proxy_stats" in ln)
    stats: dict[str, Any] = json.loads(line)["proxy_stats"]
    return stats


def summary_of(run: DelaygcsProcess, timeout_s: float) -> dict[str, Any]:
    """Wait for ``delaygcs run --json`` to end and return its summary."""
    run.proc.wait(timeout=timeout_s)
    run.stop()
    out: dict[str, Any] = json.loads(run.lines[-1])
    return out


def wait_steps(path: Path, n: int, timeout_s: float) -> None:
    """Wait until the step log at ``path`` holds ``n`` steps (fail after ``timeout_s``)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if path.exists() and sum(1 for _ in path.open()) >= n:
            return
        time.sleep(0.05)
    raise AssertionError(f"{path}: fewer than {n} steps after {timeout_s} s")


def delaygcs_output(*args: str, timeout_s: float = 120) -> str:
    """Run ``delaygcs ARGS`` to its end in the repository; its stdout, once it exited with 0."""
    proc = subprocess.run(
        [sys.executable, "-m", "gcs.cli", *args],
        cwd=REPO_ROOT,
        capture_output=True,
        text=True,
        timeout=timeout_s,
        check=False,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return proc.stdout


def evaluate(steps: Path, truths: list[Path], downlink_ms: float) -> dict[str, Any]:
    """``delaygcs evaluate --json`` on a step log and truth logs."""
    truth_args = [a for t in truths for a in ("--truth", str(t))]
    out = delaygcs_output(
        "evaluate",
        "--log",
        str(steps),
        *truth_args,
        "--downlink-ms",
        str(downlink_ms),
        "--json",
        timeout_s=60,
    )
    result: dict[str, Any] = json.loads(out.strip().splitlines()[-1])
    return result


def assert_safe(metrics: dict[str, Any]) -> None:
    """What the method guarantees of a flight, against the simulator's truth (:func:`evaluate`):
    every predicted set held the intruder, no collision, separation >= the safety radius."""
    assert metrics["steps_evaluated"] > 100
    assert metrics["containment_rate"] == 1.0
    assert metrics["collision"] is False
    assert metrics["min_separation_m"] >= thesis.SAFETY_RADIUS_M


@dataclasses.dataclass(frozen=True)
class LiveFlight:
    """One mission of a live test: real ``delaygcs run`` and ``delaygcs sim`` processes on
    127.0.0.1 (the ``flight`` fixture's; stopped at the test's end).

    Parameters
    ----------
    dir : Path
        Where the flight logs: the simulator's truth in ``truth.jsonl``, the GCS in ``log/``.
    gcs_port : int
        The UDP port the GCS listens on.
    start_sim, delaygcs
        The ``start_sim`` and ``delaygcs`` fixtures' factories of processes.
    """

    dir: Path
    gcs_port: int
    start_sim: Callable[..., SimProcess]
    delaygcs: Callable[..., DelaygcsProcess]

    @property
    def truth(self) -> Path:
        return self.dir / "truth.jsonl"

    @property
    def log_dir(self) -> Path:
        return self.dir / "log"

    @property
    def steps(self) -> Path:
        """The GCS's step log."""
        return self.log_dir / "steps.jsonl"

    def run(self, mission: str, **run_kw: Any) -> DelaygcsProcess:
        """``delaygcs run MISSION`` logging to :attr:`log_dir`; ``run_kw`` as :func:`run_args`."""
        return self.delaygcs(*run_args(mission, self.gcs_port, log_dir=self.log_dir, **run_kw))

    def sim(self, *, truth: Path | None = None, **sim_kw: Any) -> SimProcess:
        """``delaygcs sim`` writing its truth to ``truth`` (None: :attr:`truth`); ``sim_kw`` as
        :func:`sim_args`."""
        return self.start_sim(*sim_args(self.gcs_port, truth=truth or self.truth, **sim_kw))

    def again(self, name: str) -> LiveFlight:
        """Another flight in the same test: a new GCS port, logging under ``dir / name``."""
        (self.dir / name).mkdir()
        return dataclasses.replace(self, dir=self.dir / name, gcs_port=free_udp_port())
