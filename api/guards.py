"""Request guards in front of every route (an ASGI middleware): the Host allow-list and JSON
for state-changing requests.

* **Host.** A page on another site that rebinds its own name to 127.0.0.1 (DNS rebinding)
  reaches a loopback-only service with the attacker's name in ``Host:``. Only the names
  :meth:`api.settings.Settings.accepted_hosts` lists are answered (loopback names, the bind
  host, ``serve --allowed-host``; ``*`` for any); others get 400.
* **JSON.** A cross-site form or ``fetch`` without a preflight ("simple request") can POST
  only ``text/plain``, ``multipart/form-data`` or ``application/x-www-form-urlencoded``;
  a POST, PUT or PATCH must say ``Content-Type: application/json`` (bodyless ones too,
  ``POST /missions/{id}/stop``), else 415.
"""

from __future__ import annotations

import json
from collections.abc import Awaitable, Callable, MutableMapping
from typing import Any

Scope = MutableMapping[str, Any]
Message = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]
Asgi = Callable[[Scope, Receive, Send], Awaitable[None]]

STATE_CHANGING = frozenset({"POST", "PUT", "PATCH"})
"""Methods that must carry JSON (DELETE cannot be sent cross-site without a preflight)."""


def host_name(header: str) -> str:
    """The name of a ``Host:`` value, lower case, without its port (IPv6 without brackets)."""
    value = header.strip().lower()
    if value.startswith("["):
        return value[1:].partition("]")[0]
    name, sep, port = value.rpartition(":")
    return name if sep and port.isdigit() else value


class RequestGuards:
    """The ASGI middleware (module docstring).

    Parameters
    ----------
    app
        The application behind it.
    hosts : frozenset of str
        Accepted host names (:func:`host_name` form); ``"*"`` accepts any.
    """

    def __init__(self, app: Asgi, hosts: frozenset[str]) -> None:
        self.app = app
        self.hosts = hosts

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope["headers"]}
        host = host_name(headers.get("host", ""))
        if "*" not in self.hosts and host not in self.hosts:
            detail = f"Host {host!r} is not served here (serve --allowed-host NAME adds one)"
            await _reply(send, 400, detail)
            return
        if scope["method"] in STATE_CHANGING:
            ctype = headers.get("content-type", "").partition(";")[0].strip().lower()
            if ctype != "application/json":
                detail = f"{scope['method']} needs 'Content-Type: application/json'"
                await _reply(send, 415, detail)
                return
        await self.app(scope, receive, send)


async def _reply(send: Send, status: int, detail: str) -> None:
    body = json.dumps({"detail": detail}).encode()
    await send(
        {
            "type": "http.response.start",
            "status": status,
            "headers": [
                (b"content-type", b"application/json"),
                (b"content-length", b"%d" % len(body)),
            ],
        }
    )
    await send({"type": "http.response.body", "body": body})
