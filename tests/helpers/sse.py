"""Reading a mission's Server-Sent Events (``GET /missions/{id}/events``) in tests."""

from __future__ import annotations

import json
from typing import Any

import httpx


def mission_events(c: httpx.Client, mission_id: str, timeout_s: float) -> list[tuple[str, Any]]:
    """Every ``(event, data)`` of the mission's stream, up to and with its ``end``."""
    events: list[tuple[str, Any]] = []
    with c.stream("GET", f"/missions/{mission_id}/events", timeout=timeout_s) as resp:
        kind = None
        for line in resp.iter_lines():
            if line.startswith("event: "):
                kind = line.removeprefix("event: ")
            elif line.startswith("data: ") and kind is not None:
                events.append((kind, json.loads(line.removeprefix("data: "))))
                if kind == "end":
                    break
    return events
