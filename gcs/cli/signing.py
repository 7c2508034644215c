"""``delaygcs signing setup|remove|status``: give a vehicle its MAVLink 2 signing key.

::

    delaygcs signing setup --connect udpin:0.0.0.0:14550 --sysid 1 --signing-key-file new.key
    delaygcs signing setup --connect udpout:127.0.0.1:18570 --sysid 1 \\
        --signing-key-file new.key --current-key-file old.key        # rotate
    delaygcs signing remove --connect udpin:0.0.0.0:14550 --sysid 1 --current-key-file old.key
    delaygcs signing status --connect udpin:0.0.0.0:14550 --sysid 1 [--signing-key-file k] [--json]

A key file holds a passphrase; the key is its SHA-256, as MAVProxy's ``signing
setup PASSPHRASE`` derives it (:func:`gcs.link.signing.read_key_file`). Only the
key's :func:`~gcs.link.signing.key_id` is ever printed.

How it is done, the exit statuses and what crosses the link in clear:
:mod:`gcs.link.provisioning`, whose sans-I/O procedures this command moves over
one link (:func:`gcs.link.transport.open_link`).
"""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from gcs.link.provisioning import Outcome, Provisioner, StatusProbe

STATUS_HEARTBEATS = 3
"""Heartbeats ``status`` listens for before it reports, by default."""

_CURRENT_KEY_HELP = "passphrase of the key the vehicle signs with now"
_KEY_FILES: dict[str, tuple[tuple[str, bool, str], ...]] = {
    "setup": (
        ("--signing-key-file", True, "passphrase of the NEW key (key = its SHA-256, as MAVProxy)"),
        ("--current-key-file", False, _CURRENT_KEY_HELP),
    ),
    "remove": (("--current-key-file", True, _CURRENT_KEY_HELP),),
    "status": (
        (
            "--signing-key-file",
            False,
            "also check the signatures against this key (default: "
            "$DELAYGCS_SIGNING_KEY_FILE, else $DELAYGCS_SIGNING_KEY)",
        ),
    ),
}
"""Action -> its key-file options: (flag, required, help)."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``delaygcs signing``."""
    sub = parser.add_subparsers(dest="signing_action", metavar="ACTION")
    sub.required = True
    helps = {
        "setup": "give the vehicle a new key (SETUP_SIGNING), confirm it signs with it",
        "remove": "turn the vehicle's signing off (all-zero key), confirm it no longer signs",
        "status": "listen for heartbeats: does the vehicle sign, with the given key?",
    }
    for action, help_text in helps.items():
        p = sub.add_parser(action, help=help_text, description=help_text)
        p.add_argument(
            "--connect",
            required=True,
            metavar="ADDRESS",
            help="link address: udpin:HOST:PORT waits for the vehicle, "
            "udpout:HOST:PORT sends to its port (also udp:, tcp:, tcpin:)",
        )
        p.add_argument(
            "--sysid", type=int, required=True, metavar="N", help="the vehicle's MAVLink system id"
        )
        for flag, required, key_help in _KEY_FILES[action]:
            p.add_argument(flag, required=required, default=None, metavar="FILE", help=key_help)
        if action == "status":
            p.add_argument(
                "--heartbeats",
                type=int,
                default=STATUS_HEARTBEATS,
                metavar="K",
                help=f"report after K heartbeats (default {STATUS_HEARTBEATS}) or at the timeout",
            )
        p.add_argument("--timeout-s", type=float, default=5.0, help="give up after, s (default 5)")
        p.add_argument("--json", action="store_true", help="print the result as JSON")


def run(args: argparse.Namespace) -> int:
    """Run one action; 0 confirmed, 1 timeout or refused, 2 bad arguments or key file."""
    import asyncio
    import time

    from gcs import console
    from gcs.link.address import parse_address
    from gcs.link.provisioning import Provisioner, StatusProbe
    from gcs.link.signing import key_from_environment, read_key_file

    action: str = args.signing_action
    name = f"signing {action}"
    try:
        address = parse_address(args.connect)
        if action == "status":
            machine: Provisioner | StatusProbe = StatusProbe(
                sysid=args.sysid,
                key=key_from_environment(args.signing_key_file),
                start_s=time.time(),
                timeout_s=args.timeout_s,
                heartbeats=args.heartbeats,
            )
        else:
            new = None if action == "remove" else read_key_file(args.signing_key_file)
            current = (
                None if args.current_key_file is None else read_key_file(args.current_key_file)
            )
            machine = Provisioner(
                action="setup" if action == "setup" else "remove",
                sysid=args.sysid,
                new_key=new,
                current_key=current,
                start_s=time.time(),
                timeout_s=args.timeout_s,
            )
    except ValueError as exc:  # messages name the file or option, never the key
        console.emit(f"{name}: error: {exc}")
        return 2
    try:
        outcome = asyncio.run(_drive(machine, address, args.sysid))
    except OSError as exc:
        console.emit(f"{name}: error: cannot use {address}: {exc}")
        return 1
    if args.json:
        console.emit_json(
            {**outcome.report, "ok": outcome.exit_code == 0, "message": outcome.message}
        )
    else:
        console.emit(f"{name}: {outcome.message}")
    return outcome.exit_code


async def _drive(machine: Provisioner | StatusProbe, address: Any, sysid: int) -> Outcome:
    """Move ``machine``'s frames over one link until it has an outcome."""
    import asyncio
    import time

    from gcs.link.transport import open_link

    link = open_link(address)
    await link.start()
    try:
        out = machine.tick(time.time())
        while machine.outcome is None:
            for frame in out:
                link.send(sysid, frame)  # before a route is known (udpin) this is dropped
            try:
                dg = await asyncio.wait_for(link.recv(), timeout=0.05)
            except TimeoutError:
                out = []
            else:
                out = machine.feed(dg.data, rx_time_s=dg.rx_time_s, peer=dg.addr)
            out += machine.tick(time.time())
        assert machine.outcome is not None
        return machine.outcome
    finally:
        link.close()
