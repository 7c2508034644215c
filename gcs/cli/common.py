"""What several subcommands share: argument types, options declared from a table, the
delay-line and signing options of ``delaygcs sim`` and ``delaygcs proxy``, their run until
SIGINT/SIGTERM, and stopping on those signals."""

from __future__ import annotations

import argparse
import asyncio
import signal
from collections.abc import Callable, Iterable
from typing import Any, Protocol, TypeVar

_S = TypeVar("_S", bound="Service")
_V = TypeVar("_V")

Option = tuple[str, Callable[[str], Any], Any, str | None]
"""One option of a table: (flag, type, default, help); see :func:`add_options`."""


def add_options(parser: argparse.ArgumentParser, options: Iterable[Option]) -> None:
    """Declare each ``(flag, type, default, help)`` of ``options``, in their order."""
    for flag, kind, default, help_text in options:
        parser.add_argument(flag, type=kind, default=default, help=help_text)


def parse_value(text: str, kind: Callable[[str], _V], error: str) -> _V:
    """``kind(text)``; its ``ValueError`` becomes ``argparse.ArgumentTypeError(error)``."""
    try:
        return kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(error) from None


def parse_lat_lon_alt(text: str) -> tuple[float, float, float]:
    """``LAT,LON,ALT`` (deg, deg, m AMSL), e.g. a ``--home`` or an ``--origin``."""
    parts = text.split(",")
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"expected LAT,LON,ALT, got {text!r}")
    lat, lon, alt = (parse_value(p, float, f"expected numbers in {text!r}") for p in parts)
    return lat, lon, alt


def parse_addr(text: str) -> tuple[str, int]:
    """``HOST:PORT`` -> (host, port); raises ``argparse.ArgumentTypeError``."""
    host, sep, port = text.rpartition(":")
    if not sep or not host:
        raise argparse.ArgumentTypeError(f"expected HOST:PORT, got {text!r}")
    p = parse_value(port, int, f"bad port in {text!r}")
    if not 0 <= p <= 65535:
        raise argparse.ArgumentTypeError(f"port out of range in {text!r}")
    return host, p


def nonneg_float(text: str) -> float:
    """A finite number >= 0 from the command line."""
    v = parse_value(text, float, f"expected a number, got {text!r}")
    if not (v >= 0 and v != float("inf")):
        raise argparse.ArgumentTypeError(f"must be finite and >= 0, got {text!r}")
    return v


def positive_float(text: str) -> float:
    """A finite number > 0 from the command line."""
    v = nonneg_float(text)
    if v <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text!r}")
    return v


ESTIMATORS = ("delayed_state", "delayed_output")
"""What ``--estimator`` takes: Algorithm 1 (delayed states) or Algorithm 2 (delayed
noisy position measurements, :mod:`gcs.core.prediction`)."""


def add_estimator_arguments(parser: argparse.ArgumentParser) -> None:
    """``--estimator`` and ``--position-noise-m`` (``run``, ``scenario``, ``campaign``)."""
    parser.add_argument(
        "--estimator",
        choices=ESTIMATORS,
        default="delayed_state",
        help="how intruder sets are predicted: delayed_state (Algorithm 1, exact position and "
        "velocity; the default) or delayed_output (Algorithm 2, positions with bounded noise)",
    )
    parser.add_argument(
        "--position-noise-m",
        type=positive_float,
        default=None,
        metavar="R",
        help="delayed_output: radius of the ball the position noise stays in, m (default "
        "0.05); a simulator with --param SIM_POS_NOISE=R is the matching pair",
    )


def estimator_fields(args: argparse.Namespace) -> dict[str, Any]:
    """The :class:`gcs.core.mission.MissionConfig` fields ``--estimator`` and
    ``--position-noise-m`` give: the estimator always, the noise bound only when given.

    Raises
    ------
    ValueError
        ``--position-noise-m`` without ``--estimator delayed_output`` (only that
        estimator has a noise bound).
    """
    fields: dict[str, Any] = {"estimator": args.estimator}
    if args.position_noise_m is not None:
        if args.estimator != "delayed_output":
            raise ValueError(
                "--position-noise-m is the noise bound of --estimator delayed_output; "
                f"--estimator {args.estimator} assumes exact states"
            )
        fields["position_noise_m"] = args.position_noise_m
    return fields


def add_intruder_model_argument(parser: argparse.ArgumentParser) -> None:
    """``--intruder-model``: how intruders are predicted (``run``, ``scenario``, ``campaign``)."""
    parser.add_argument(
        "--intruder-model",
        choices=("double_integrator", "quadrotor12"),
        default="double_integrator",
        help="the intruder's model: double_integrator (bounded acceleration; the default) or "
        "quadrotor12 (thesis Eq. 3.16, the linearised quadrotor with our airframe's input "
        "bounds: sound, but its sets grow so fast that the drone rarely finds a plan)",
    )


def add_terminal_argument(parser: argparse.ArgumentParser) -> None:
    """``--terminal none|stop``: the MPC's terminal set (``run``, ``scenario``, ``campaign``)."""
    parser.add_argument(
        "--terminal",
        choices=("none", "stop"),
        default="none",
        help="the MPC's terminal set (thesis Eq. 3.7): none (a terminal cost only; the "
        "default) or stop (at rest and level at the end of every plan: slower, "
        "and the horizon must hold a stop from the speed flown)",
    )


def add_solver_argument(parser: argparse.ArgumentParser) -> None:
    """``--solver clarabel|daqp``: the MPC's QP solver (``run``, ``scenario``, ``campaign``)."""
    parser.add_argument(
        "--solver",
        choices=("clarabel", "daqp"),
        default="clarabel",
        help="the MPC's QP solver: clarabel (interior point; the default) or daqp (dual "
        "active set, warm-started, about 4-5x faster a step in the benchmarks; Clarabel "
        "solves again any step DAQP does not, and the run counts them)",
    )


def add_mission_arguments(parser: argparse.ArgumentParser) -> None:
    """What a mission command (``run``, ``scenario`` but ``prediction``, ``campaign``) takes
    of the mission: the estimator and its noise bound, the terminal set, the intruder model,
    the QP solver (:func:`mission_fields` reads them back)."""
    add_estimator_arguments(parser)
    add_terminal_argument(parser)
    add_intruder_model_argument(parser)
    add_solver_argument(parser)


def mission_fields(args: argparse.Namespace) -> dict[str, Any]:
    """The :class:`gcs.core.mission.MissionConfig` fields :func:`add_mission_arguments`'
    options give (raises ``ValueError`` as :func:`estimator_fields`)."""
    return estimator_fields(args) | {
        "terminal": args.terminal,
        "intruder_model": args.intruder_model,
        "solver": args.solver,
    }


_DELAY_LINE_OPTIONS = (
    ("--uplink-ms", "GCS->vehicle delay"),
    ("--downlink-ms", "vehicle->GCS delay"),
    ("--jitter-ms", "extra uniform delay U[0, J] per datagram, both directions"),
    ("--loss-up", "uplink loss, percent"),
    ("--loss-down", "downlink loss, percent"),
)
"""The delay lines' numbers (all >= 0, default 0): (flag, help)."""


def add_delay_arguments(parser: argparse.ArgumentParser) -> None:
    """The delay-line options shared by ``delaygcs sim`` and ``delaygcs proxy``."""
    for flag, help_text in _DELAY_LINE_OPTIONS:
        parser.add_argument(flag, type=nonneg_float, default=0.0, help=help_text)
    parser.add_argument("--reorder", action="store_true", help="let jitter reorder datagrams")
    parser.add_argument(  # one of the numbers, listed after --reorder as it always was
        "--dup-pct",
        type=nonneg_float,
        default=0.0,
        help="datagram duplication, percent, both directions",
    )


def add_signing_argument(parser: argparse.ArgumentParser) -> None:
    """``--signing-key-file`` (shared by ``delaygcs sim`` and ``delaygcs proxy``)."""
    parser.add_argument(
        "--signing-key-file",
        default=None,
        metavar="FILE",
        help="MAVLink 2 signing passphrase file (key = SHA-256 of the "
        "passphrase, as MAVProxy); default $DELAYGCS_SIGNING_KEY_FILE, "
        "then $DELAYGCS_SIGNING_KEY",
    )


def signing_key(args: argparse.Namespace) -> bytes | None:
    """The signing key the arguments and environment give (None: signing off).

    Raises
    ------
    ValueError
        An unreadable file or a bad passphrase (message names the source, never the key).
    """
    from gcs.link.signing import key_from_environment

    return key_from_environment(getattr(args, "signing_key_file", None))


def on_stop_signals(stop: Callable[[], object]) -> None:
    """Call ``stop`` on SIGINT or SIGTERM (handlers of the running event loop; what it
    returns is ignored)."""
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop)


class Service(Protocol):
    """What ``delaygcs sim`` and ``delaygcs proxy`` run: bind its sockets, then serve."""

    async def start(self) -> Any:
        """Bind; returns the addresses bound."""
        ...

    async def run(self, stop: asyncio.Event) -> None:
        """Serve until ``stop`` is set, then close."""
        ...


def run_service(
    name: str,
    build: Callable[[], _S],
    started: Callable[[_S, Any], None],
    stats: Callable[[_S], dict[str, Any]],
) -> int:
    """Build a service, bind it and serve until SIGINT/SIGTERM; the exit status.

    Parameters
    ----------
    name : str
        The subcommand, first word of its error lines.
    build : callable
        Makes the service; a ``ValueError`` is a bad configuration.
    started : callable
        Called with the service and what its ``start()`` bound, before serving (the
        start-up lines).
    stats : callable
        The service's counters, printed as one JSON line once it has stopped.

    Returns
    -------
    int
        2 for a bad configuration, 1 when it cannot bind (each after an error line
        ``NAME: error: ...``), else 0.
    """
    from gcs.console import emit, emit_json

    try:
        service = build()
    except ValueError as exc:
        emit(f"{name}: error: {exc}")
        return 2

    async def main() -> int:
        try:
            bound = await service.start()
        except OSError as exc:
            emit(f"{name}: error: cannot bind: {exc}")
            return 1
        stop = asyncio.Event()
        on_stop_signals(stop.set)
        started(service, bound)
        await service.run(stop)
        emit_json(stats(service))
        return 0

    return asyncio.run(main())
