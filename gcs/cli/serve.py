"""``delaygcs serve``: the GCS (MAVLink link) and the HTTP API + live viewer in one process.

Settings come from ``DELAYGCS_*`` environment variables (:mod:`api.settings`);
the flags below override them. Prints ``serve: ready http://HOST:PORT/ listen=...``
once the link is open and the server accepts connections.

One instance per data dir: ``serve`` locks it (:class:`api.store.DataDirLock`) before
anything else and exits 2 when another instance holds it; only then, once its HTTP port
is bound, it marks the missions a previous process left flying ``aborted``. A port it
cannot bind is one ``serve: error: ...`` line and exit 2.
"""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``delaygcs serve`` (defaults: the environment, then the settings' defaults)."""
    parser.add_argument(
        "--listen",
        default=None,
        metavar="ADDR",
        help="MAVLink link address (default udpin:0.0.0.0:14550)",
    )
    parser.add_argument("--host", default=None, help="HTTP bind address (default 127.0.0.1)")
    parser.add_argument("--port", type=int, default=None, help="HTTP port (default 8000)")
    parser.add_argument(
        "--data-dir",
        type=Path,
        default=None,
        help="mission logs and the SQLite store (default ./data)",
    )
    parser.add_argument(
        "--db",
        type=Path,
        default=None,
        dest="db_path",
        help="SQLite file (default DATA_DIR/missions.sqlite3)",
    )
    parser.add_argument(
        "--forward",
        action="append",
        default=None,
        metavar="udpout:HOST:PORT",
        help="forward the vehicles' MAVLink to this ground station (QGroundControl, MAVProxy) "
        "and what it sends to the vehicles; repeatable (default: $DELAYGCS_FORWARD, none)",
    )
    parser.add_argument(
        "--forward-learn",
        action="store_true",
        default=None,
        help="also forward to ground stations that send their HEARTBEAT to the GCS's port "
        "(at most 4; they share the vehicles' bytes)",
    )
    parser.add_argument(
        "--allow-connect",
        action="append",
        default=None,
        metavar="HOST|NETWORK",
        help="POST /vehicles may open links to (or listen on) this host name, IP or CIDR "
        "network too; repeatable (default: $DELAYGCS_ALLOW_CONNECT; loopback only)",
    )
    parser.add_argument(
        "--max-links",
        type=int,
        default=None,
        metavar="N",
        help="links POST /vehicles may have open at once (default 16)",
    )
    parser.add_argument(
        "--public-reads",
        action="store_true",
        default=None,
        help="with a token (DELAYGCS_API_TOKEN), let anyone read (GET routes, the logs); "
        "default: reads need the token too",
    )
    parser.add_argument(
        "--insecure-no-token",
        action="store_true",
        default=None,
        help="serve on a non-loopback --host without a token (refused otherwise): anyone "
        "who reaches the port may fly the vehicles",
    )
    parser.add_argument(
        "--allowed-host",
        action="append",
        default=None,
        metavar="NAME",
        help="answer requests whose Host header names NAME too ('*': any); repeatable "
        "(default: loopback names and the --host)",
    )
    parser.add_argument(
        "--max-missions",
        type=int,
        default=None,
        metavar="N",
        help="missions flying at once; more are refused with 429 (default 4)",
    )
    parser.add_argument(
        "--signing-key-file",
        type=Path,
        default=None,
        metavar="FILE",
        help="MAVLink 2 signing: FILE holds a passphrase, the key is its SHA-256 (as "
        "MAVProxy's 'signing setup'); sign everything sent, accept and forward only frames "
        "signed with it (default: $DELAYGCS_SIGNING_KEY_FILE, else the passphrase in "
        "$DELAYGCS_SIGNING_KEY, else no signing)",
    )


def run(args: argparse.Namespace) -> int:
    """Serve until SIGINT/SIGTERM."""
    import asyncio

    import uvicorn
    from pydantic import ValidationError

    from api.main import create_app
    from api.settings import load_settings
    from api.store import DataDirLock, DataDirLockedError
    from gcs import console
    from gcs.link.signing import key_id

    try:
        settings = load_settings(
            listen=args.listen,
            host=args.host,
            port=args.port,
            data_dir=args.data_dir,
            db_path=args.db_path,
            signing_key_file=getattr(args, "signing_key_file", None),
            forward=getattr(args, "forward", None),
            forward_learn=getattr(args, "forward_learn", None),
            allow_connect=getattr(args, "allow_connect", None),
            max_links=getattr(args, "max_links", None),
            public_reads=getattr(args, "public_reads", None),
            insecure_no_token=getattr(args, "insecure_no_token", None),
            allowed_hosts=getattr(args, "allowed_host", None),
            max_missions=getattr(args, "max_missions", None),
        )
        signing_key = settings.signing_secret()
        settings.forward_addresses()  # host names resolve, or a clear error now
        refused = settings.open_bind_refused()
        if refused is not None:
            raise ValueError(refused)
    except ValidationError as exc:
        console.emit(f"serve: error: {exc}")
        return 2
    except ValueError as exc:  # names the key file or variable, never the key
        console.emit(f"serve: error: {exc}")
        return 2
    try:
        lock = DataDirLock(settings.data_dir)
    except (DataDirLockedError, OSError) as exc:
        console.emit(f"serve: error: {exc}")
        return 2
    try:
        bind_error = _cannot_bind(settings.host, settings.port)
        if bind_error is not None:
            console.emit(f"serve: error: HTTP {settings.host}:{settings.port}: {bind_error}")
            return 2
        app = create_app(settings, defer_abort=True)
        config = uvicorn.Config(app, host=settings.host, port=settings.port, log_level="warning")
        server = uvicorn.Server(config)

        async def main() -> None:
            task = asyncio.create_task(server.serve())
            while not server.started and not task.done():
                await asyncio.sleep(0.05)
            if server.started:
                aborted = app.state.service.store.abort_running()
                if aborted:
                    console.emit(f"serve: {aborted} mission(s) of a previous run marked aborted")
                if settings.api_token is None and settings.insecure_no_token:
                    console.emit(
                        f"serve: warning: HTTP on {settings.host} without a token "
                        "(--insecure-no-token): anyone who reaches it may fly the vehicles"
                    )
                listen = " ".join(app.state.service.listen_addresses())
                if signing_key is not None:
                    console.emit(f"serve: MAVLink signing on (key id {key_id(signing_key)})")
                console.emit(
                    f"serve: ready http://{settings.host}:{settings.port}/ listen={listen}"
                )
            await task

        try:
            asyncio.run(main())
        except OSError as exc:
            console.emit(f"serve: error: {exc}")
            return 2
        except SystemExit:  # uvicorn exits when it cannot start (it logged why)
            console.emit(f"serve: error: HTTP server on {settings.host}:{settings.port} failed")
            return 2
        return 0 if server.started else 2
    finally:
        lock.release()


def _cannot_bind(host: str, port: int) -> str | None:
    """Why an HTTP server could not bind ``host:port`` now (None: it can; port 0 always can)."""
    import socket

    if port == 0:
        return None
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except OSError as exc:
        return str(exc)
    family, _, _, _, addr = infos[0]
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as uvicorn binds
        try:
            s.bind(addr)
        except OSError as exc:
            return exc.strerror or str(exc)
    return None
