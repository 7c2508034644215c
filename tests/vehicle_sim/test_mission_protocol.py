"""vehicle_sim/mission_protocol.py, sans-I/O: the mission, fence and rally lists a ground
station downloads, uploads and clears (issue 21)."""

from __future__ import annotations

from typing import Any

import pytest
from pymavlink.dialects.v20 import common as M

from vehicle_sim.mission_protocol import MAX_ITEMS, MissionProtocol

TYPES = (M.MAV_MISSION_TYPE_MISSION, M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY)


class Station:
    """A ground station's side: packs each message as sysid 255 sends it and hands the
    decoded message to the protocol, so replies name their target from the header."""

    def __init__(self, proto: MissionProtocol) -> None:
        self.proto = proto
        self.handlers = proto.handlers()
        self.tx = M.MAVLink(None, srcSystem=255, srcComponent=190)
        self.rx = M.MAVLink(None)

    def send(self, msg: Any) -> list[Any]:
        (decoded,) = self.rx.parse_buffer(msg.pack(self.tx))
        return self.handlers[decoded.get_type()](decoded)

    def upload(self, kind: int, items: list[tuple[int, int, int, int, float]]) -> list[Any]:
        """MISSION_COUNT then each requested MISSION_ITEM_INT (frame, command, lat, lon, alt)."""
        out = self.send(M.MAVLink_mission_count_message(1, 1, len(items), kind))
        replies = list(out)
        while out and out[-1].get_type() == "MISSION_REQUEST_INT":
            seq = out[-1].seq
            frame, command, x, y, z = items[seq]
            msg = M.MAVLink_mission_item_int_message(
                1, 1, seq, frame, command, 0, 1, 0, 0, 0, 0, x, y, z, kind
            )
            out = self.send(msg)
            replies += out
        return replies

    def download(self, kind: int) -> list[Any]:
        (count,) = self.send(M.MAVLink_mission_request_list_message(1, 1, kind))
        assert count.get_type() == "MISSION_COUNT" and count.mission_type == kind
        assert (count.target_system, count.target_component) == (255, 190)
        items = []
        for seq in range(count.count):
            (item,) = self.send(M.MAVLink_mission_request_int_message(1, 1, seq, kind))
            assert item.get_type() == "MISSION_ITEM_INT" and item.seq == seq
            items.append(item)
        return items


REL = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
WAYPOINTS = [
    (REL, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 10.0),
    (REL, M.MAV_CMD_NAV_WAYPOINT, -353_620_000, 1_491_650_000, 10.0),
    (REL, M.MAV_CMD_NAV_LAND, -353_625_000, 1_491_655_000, 0.0),
]


@pytest.mark.parametrize("kind", TYPES)
def test_an_empty_list_is_counted_zero(kind: int) -> None:
    assert Station(MissionProtocol()).download(kind) == []


def test_a_mission_uploaded_is_downloaded_as_it_was_sent() -> None:
    gs = Station(MissionProtocol())
    replies = gs.upload(M.MAV_MISSION_TYPE_MISSION, WAYPOINTS)
    assert [r.get_type() for r in replies] == ["MISSION_REQUEST_INT"] * 3 + ["MISSION_ACK"]
    assert replies[-1].type == M.MAV_MISSION_ACCEPTED
    got = gs.download(M.MAV_MISSION_TYPE_MISSION)
    assert [(i.frame, i.command, i.x, i.y, i.z) for i in got] == WAYPOINTS
    assert gs.download(M.MAV_MISSION_TYPE_FENCE) == []  # lists are per type
    assert gs.proto.mission_current().total == 3


def test_fence_and_rally_hold_their_own_items_only() -> None:
    gs = Station(MissionProtocol())
    fence = [(REL, M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, -353_620_000, 1_491_650_000, 0.0)]
    assert gs.upload(M.MAV_MISSION_TYPE_FENCE, fence)[-1].type == M.MAV_MISSION_ACCEPTED
    rally = [(REL, M.MAV_CMD_NAV_RALLY_POINT, -353_621_000, 1_491_651_000, 15.0)]
    assert gs.upload(M.MAV_MISSION_TYPE_RALLY, rally)[-1].type == M.MAV_MISSION_ACCEPTED
    assert len(gs.download(M.MAV_MISSION_TYPE_FENCE)) == 1
    assert len(gs.download(M.MAV_MISSION_TYPE_RALLY)) == 1
    # a waypoint is no rally point: refused with the proper result, the list unchanged
    bad = gs.upload(M.MAV_MISSION_TYPE_RALLY, WAYPOINTS[1:2])
    assert bad[-1].get_type() == "MISSION_ACK" and bad[-1].type == M.MAV_MISSION_UNSUPPORTED
    assert [i.command for i in gs.download(M.MAV_MISSION_TYPE_RALLY)] == [M.MAV_CMD_NAV_RALLY_POINT]


def test_refusals_name_their_reason() -> None:
    gs = Station(MissionProtocol())
    body = M.MAV_FRAME_BODY_FRD
    frame = gs.upload(M.MAV_MISSION_TYPE_MISSION, [(body, M.MAV_CMD_NAV_WAYPOINT, 0, 0, 1.0)])
    assert frame[-1].type == M.MAV_MISSION_UNSUPPORTED_FRAME
    (big,) = gs.send(M.MAVLink_mission_count_message(1, 1, MAX_ITEMS + 1, 0))
    assert big.type == M.MAV_MISSION_NO_SPACE
    (req,) = gs.send(M.MAVLink_mission_request_int_message(1, 1, 0, 0))
    assert req.get_type() == "MISSION_ACK" and req.type == M.MAV_MISSION_INVALID_SEQUENCE
    (stray,) = gs.send(
        M.MAVLink_mission_item_int_message(1, 1, 0, REL, 16, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0)
    )
    assert stray.type == M.MAV_MISSION_DENIED  # no upload going on


def test_an_item_out_of_sequence_is_asked_for_again() -> None:
    gs = Station(MissionProtocol())
    (first,) = gs.send(M.MAVLink_mission_count_message(1, 1, 2, 0))
    assert first.seq == 0
    ahead = M.MAVLink_mission_item_int_message(1, 1, 1, REL, 16, 0, 1, 0, 0, 0, 0, 0, 0, 5.0, 0)
    (again,) = gs.send(ahead)
    assert again.get_type() == "MISSION_REQUEST_INT" and again.seq == 0


def test_clear_all_and_set_current() -> None:
    gs = Station(MissionProtocol())
    gs.upload(M.MAV_MISSION_TYPE_MISSION, WAYPOINTS)
    (cur,) = gs.send(M.MAVLink_mission_set_current_message(1, 1, 2))
    assert cur.get_type() == "MISSION_CURRENT" and cur.seq == 2
    (bad,) = gs.send(M.MAVLink_mission_set_current_message(1, 1, 7))
    assert bad.type == M.MAV_MISSION_INVALID_SEQUENCE
    (ack,) = gs.send(M.MAVLink_mission_clear_all_message(1, 1, M.MAV_MISSION_TYPE_ALL))
    assert ack.type == M.MAV_MISSION_ACCEPTED
    assert all(gs.download(k) == [] for k in TYPES)
    # and a count of 0 clears one list at once
    gs.upload(M.MAV_MISSION_TYPE_MISSION, WAYPOINTS)
    assert gs.upload(M.MAV_MISSION_TYPE_MISSION, [])[-1].type == M.MAV_MISSION_ACCEPTED
    assert gs.download(M.MAV_MISSION_TYPE_MISSION) == []


def test_the_float_forms_carry_degrees() -> None:
    gs = Station(MissionProtocol())
    gs.upload(M.MAV_MISSION_TYPE_MISSION, WAYPOINTS)
    (item,) = gs.send(M.MAVLink_mission_request_message(1, 1, 1, 0))
    assert item.get_type() == "MISSION_ITEM"
    assert item.x == pytest.approx(-35.362) and item.y == pytest.approx(149.165)
