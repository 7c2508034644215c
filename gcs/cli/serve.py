"""``delaygcs serve``: the GCS (MAVLink link) and the HTTP API + live viewer in one process.

Settings come from ``DELAYGCS_*`` environment variables (:mod:`api.settings`);
the flags below override them. Prints ``serve: ready http://HOST:PORT/ listen=...``
once the link is open and the server accepts connections.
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
        )
        signing_key = settings.signing_secret()
    except ValidationError as exc:
        console.emit(f"serve: error: {exc}")
        return 2
    except ValueError as exc:  # names the key file or variable, never the key
        console.emit(f"serve: error: {exc}")
        return 2
    app = create_app(settings)
    config = uvicorn.Config(app, host=settings.host, port=settings.port, log_level="warning")
    server = uvicorn.Server(config)

    async def main() -> None:
        task = asyncio.create_task(server.serve())
        while not server.started and not task.done():
            await asyncio.sleep(0.05)
        if server.started:
            listen = " ".join(app.state.service.listen_addresses())
            if signing_key is not None:
                console.emit(f"serve: MAVLink signing on (key id {key_id(signing_key)})")
            console.emit(f"serve: ready http://{settings.host}:{settings.port}/ listen={listen}")
        await task

    try:
        asyncio.run(main())
    except OSError as exc:
        console.emit(f"serve: error: {exc}")
        return 1
    return 0 if server.started else 1
