r"""The MAVLink mission protocol of the simulated vehicle: mission, fence and rally lists.

Sans-I/O: :class:`MissionProtocol` takes decoded messages and returns the messages to send
back (the endpoint packs them). What a ground station does on connect -- QGroundControl
asks for all three lists, MAVProxy's ``wp list`` / ``fence list`` / ``rally list`` -- gets
the answers PX4 and ArduPilot give (MAVLink's mission microservice, ``common.xml``):

* download: MISSION_REQUEST_LIST(type) -> MISSION_COUNT(n, type) (0 when empty); each
  MISSION_REQUEST_INT(seq) -> MISSION_ITEM_INT (MISSION_REQUEST, the deprecated float
  form, -> MISSION_ITEM); the ground station's closing MISSION_ACK is taken silently;
* upload: MISSION_COUNT(n, type) -> MISSION_REQUEST_INT(0), each MISSION_ITEM_INT(seq)
  -> the next request, the last -> MISSION_ACK(ACCEPTED), the list stored per type;
  a count of 0 clears the type and is ACCEPTED at once; an item out of sequence is
  answered with the request of the expected one (MAVLink's retry), an item whose command
  the type cannot hold -> MISSION_ACK(MAV_MISSION_UNSUPPORTED) and the upload ends
  (the stored list is unchanged), an unsupported frame -> ``MAV_MISSION_UNSUPPORTED_FRAME``,
  a count above :data:`MAX_ITEMS` -> ``MAV_MISSION_NO_SPACE``;
* MISSION_CLEAR_ALL(type; ``MAV_MISSION_TYPE_ALL`` clears every list) -> MISSION_ACK
  (ACCEPTED); MISSION_SET_CURRENT(seq) -> MISSION_CURRENT (seq beyond the list:
  ``MAV_MISSION_INVALID_SEQUENCE``); MISSION_CURRENT is streamed by the endpoint.

Flying AUTO missions is not simulated: the lists are stored and returned, nothing more.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import common as M

MAX_ITEMS = 500
"""Most items one list may hold (larger counts are refused ``MAV_MISSION_NO_SPACE``)."""

_NAV_COMMANDS = frozenset(
    {
        M.MAV_CMD_NAV_WAYPOINT,
        M.MAV_CMD_NAV_LOITER_UNLIM,
        M.MAV_CMD_NAV_LOITER_TURNS,
        M.MAV_CMD_NAV_LOITER_TIME,
        M.MAV_CMD_NAV_RETURN_TO_LAUNCH,
        M.MAV_CMD_NAV_LAND,
        M.MAV_CMD_NAV_TAKEOFF,
        M.MAV_CMD_NAV_DELAY,
        M.MAV_CMD_DO_CHANGE_SPEED,
        M.MAV_CMD_DO_JUMP,
        M.MAV_CMD_DO_SET_HOME,
        M.MAV_CMD_CONDITION_DELAY,
        M.MAV_CMD_CONDITION_YAW,
    }
)
_SUPPORTED: dict[int, frozenset[int]] = {
    M.MAV_MISSION_TYPE_MISSION: _NAV_COMMANDS,
    M.MAV_MISSION_TYPE_FENCE: frozenset(
        {
            M.MAV_CMD_NAV_FENCE_RETURN_POINT,
            M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
            M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
            M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
            M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
        }
    ),
    M.MAV_MISSION_TYPE_RALLY: frozenset({M.MAV_CMD_NAV_RALLY_POINT}),
}
"""Item commands each list may hold (what the vehicle can store)."""
_FRAMES = frozenset(
    {
        M.MAV_FRAME_GLOBAL,
        M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
        M.MAV_FRAME_GLOBAL_INT,
        M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        M.MAV_FRAME_GLOBAL_TERRAIN_ALT,
        M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
        M.MAV_FRAME_MISSION,
        M.MAV_FRAME_LOCAL_NED,
    }
)
"""Frames an item may be given in."""


@dataclass(frozen=True, kw_only=True, slots=True)
class MissionItem:
    """One stored item, as MISSION_ITEM_INT carries it (``x``/``y`` degE7 in global frames,
    the frame as uploaded)."""

    frame: int
    command: int
    current: int
    autocontinue: int
    params: tuple[float, float, float, float]
    x: int
    y: int
    z: float


@dataclass
class _Upload:
    mission_type: int
    count: int
    peer: tuple[int, int]
    items: list[MissionItem] = field(default_factory=list)


class MissionProtocol:
    """Stored mission, fence and rally lists and the transfers of them (module notes)."""

    def __init__(self) -> None:
        self.lists: dict[int, list[MissionItem]] = {t: [] for t in _SUPPORTED}
        self.current_seq = 0
        self._upload: _Upload | None = None

    def handlers(self) -> dict[str, Callable[[Any], list[Any]]]:
        """Message type -> handler (each returns the messages to send back)."""
        return {
            "MISSION_REQUEST_LIST": self._on_request_list,
            "MISSION_REQUEST_INT": self._on_request_int,
            "MISSION_REQUEST": self._on_request,
            "MISSION_COUNT": self._on_count,
            "MISSION_ITEM_INT": self._on_item_int,
            "MISSION_ITEM": self._on_item,
            "MISSION_CLEAR_ALL": self._on_clear_all,
            "MISSION_SET_CURRENT": self._on_set_current,
            "MISSION_ACK": lambda _msg: [],  # a ground station's end of a download
        }

    def mission_current(self) -> Any:
        """The MISSION_CURRENT message for the stream."""
        n = len(self.lists[M.MAV_MISSION_TYPE_MISSION])
        return M.MAVLink_mission_current_message(self.current_seq, n, 0, 0)

    # ------------------------------------------------------------------ download
    def _on_request_list(self, msg: Any) -> list[Any]:
        kind = _type_of(msg)
        if kind not in self.lists:
            return [_ack(msg, M.MAV_MISSION_UNSUPPORTED, kind)]
        return [M.MAVLink_mission_count_message(*_peer(msg), len(self.lists[kind]), kind)]

    def _item(self, msg: Any) -> MissionItem | Any:
        """The requested item, or the MISSION_ACK refusing the request."""
        kind = _type_of(msg)
        items = self.lists.get(kind)
        if items is None:
            return _ack(msg, M.MAV_MISSION_UNSUPPORTED, kind)
        if not 0 <= msg.seq < len(items):
            return _ack(msg, M.MAV_MISSION_INVALID_SEQUENCE, kind)
        return items[msg.seq]

    def _on_request_int(self, msg: Any) -> list[Any]:
        it = self._item(msg)
        if not isinstance(it, MissionItem):
            return [it]
        return [
            M.MAVLink_mission_item_int_message(
                *_peer(msg), msg.seq, it.frame, it.command, int(msg.seq == self.current_seq),
                it.autocontinue, *it.params, it.x, it.y, it.z, _type_of(msg),
            )
        ]  # fmt: skip

    def _on_request(self, msg: Any) -> list[Any]:
        it = self._item(msg)
        if not isinstance(it, MissionItem):
            return [it]
        scale = 1e-7 if it.frame in _GLOBAL_FRAMES else 1.0
        return [
            M.MAVLink_mission_item_message(
                *_peer(msg), msg.seq, it.frame, it.command,
                int(msg.seq == self.current_seq), it.autocontinue, *it.params,
                it.x * scale, it.y * scale, it.z, _type_of(msg),
            )
        ]  # fmt: skip

    # -------------------------------------------------------------------- upload
    def _on_count(self, msg: Any) -> list[Any]:
        kind = _type_of(msg)
        if kind not in self.lists:
            return [_ack(msg, M.MAV_MISSION_UNSUPPORTED, kind)]
        if msg.count > MAX_ITEMS:
            return [_ack(msg, M.MAV_MISSION_NO_SPACE, kind)]
        if msg.count == 0:
            self.lists[kind] = []
            self._upload = None
            return [_ack(msg, M.MAV_MISSION_ACCEPTED, kind)]
        self._upload = _Upload(mission_type=kind, count=int(msg.count), peer=_peer(msg))
        return [self._request(0)]

    def _request(self, seq: int) -> Any:
        up = self._upload
        assert up is not None
        return M.MAVLink_mission_request_int_message(*up.peer, seq, up.mission_type)

    def _on_item_int(self, msg: Any) -> list[Any]:
        return self._take(msg, int(msg.x), int(msg.y))

    def _on_item(self, msg: Any) -> list[Any]:
        scale = 1e7 if msg.frame in _GLOBAL_FRAMES else 1.0
        return self._take(msg, round(msg.x * scale), round(msg.y * scale))

    def _take(self, msg: Any, x: int, y: int) -> list[Any]:
        up = self._upload
        kind = _type_of(msg)
        if up is None or up.mission_type != kind:
            return [_ack(msg, M.MAV_MISSION_DENIED, kind)]  # no upload of that list going on
        expected = len(up.items)
        if msg.seq != expected:
            return [self._request(expected)]  # ask again for the one we need
        if msg.command not in _SUPPORTED[kind]:
            self._upload = None
            return [_ack(msg, M.MAV_MISSION_UNSUPPORTED, kind)]
        if msg.frame not in _FRAMES:
            self._upload = None
            return [_ack(msg, M.MAV_MISSION_UNSUPPORTED_FRAME, kind)]
        params = (float(msg.param1), float(msg.param2), float(msg.param3), float(msg.param4))
        up.items.append(
            MissionItem(
                frame=int(msg.frame),
                command=int(msg.command),
                current=int(msg.current),
                autocontinue=int(msg.autocontinue),
                params=params,
                x=x,
                y=y,
                z=float(msg.z),
            )
        )
        if len(up.items) < up.count:
            return [self._request(len(up.items))]
        self.lists[kind] = up.items
        self._upload = None
        if kind == M.MAV_MISSION_TYPE_MISSION:
            self.current_seq = 0
        return [_ack(msg, M.MAV_MISSION_ACCEPTED, kind)]

    # ---------------------------------------------------------------- management
    def _on_clear_all(self, msg: Any) -> list[Any]:
        kind = _type_of(msg)
        if kind == M.MAV_MISSION_TYPE_ALL:
            for k in self.lists:
                self.lists[k] = []
        elif kind in self.lists:
            self.lists[kind] = []
        else:
            return [_ack(msg, M.MAV_MISSION_UNSUPPORTED, kind)]
        self.current_seq = 0
        return [_ack(msg, M.MAV_MISSION_ACCEPTED, kind)]

    def _on_set_current(self, msg: Any) -> list[Any]:
        n = len(self.lists[M.MAV_MISSION_TYPE_MISSION])
        if not 0 <= msg.seq < max(n, 1):
            return [_ack(msg, M.MAV_MISSION_INVALID_SEQUENCE, M.MAV_MISSION_TYPE_MISSION)]
        self.current_seq = int(msg.seq)
        return [self.mission_current()]


_GLOBAL_FRAMES = frozenset(
    {
        M.MAV_FRAME_GLOBAL,
        M.MAV_FRAME_GLOBAL_INT,
        M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
        M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        M.MAV_FRAME_GLOBAL_TERRAIN_ALT,
        M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
    }
)
"""Frames whose x/y are latitude/longitude: stored as degE7 (MISSION_ITEM_INT's), in
degrees in the float MISSION_ITEM; the frame is kept as given."""


def _type_of(msg: Any) -> int:
    return int(getattr(msg, "mission_type", M.MAV_MISSION_TYPE_MISSION))


def _peer(msg: Any) -> tuple[int, int]:
    """(target_system, target_component) of an answer: the sender of ``msg``."""
    return msg.get_srcSystem(), msg.get_srcComponent()


def _ack(msg: Any, result: int, kind: int) -> Any:
    return M.MAVLink_mission_ack_message(*_peer(msg), result, kind)
