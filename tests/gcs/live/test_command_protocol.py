"""MAVLink's command protocol as the runner speaks it (issue 16 point 4): a command that gets
no COMMAND_ACK is resent with ``confirmation`` 0, 1, 2, ... and the mission ends with the
reason after the configured tries.

The vehicle is a stand-in for the outside world (an autopilot that loses ARM commands), on a
real UDP socket on 127.0.0.1; the runner is the real one.
"""

from __future__ import annotations

import asyncio
import socket

from bench.stack import free_port
from gcs.live.config import RunnerConfig
from gcs.live.runner import MissionRunner
from tests.helpers.fake_autopilot import FakeAutopilot


def test_an_unanswered_command_is_resent_with_a_growing_confirmation() -> None:
    gcs_port = free_port(socket.SOCK_DGRAM)
    config = RunnerConfig(
        listen=(f"udpin:127.0.0.1:{gcs_port}",),
        intruder_sysids=(),
        guided_limits=False,
        ack_timeout_s=0.3,
        timeout_s=30.0,
    )
    with FakeAutopilot(gcs_port) as vehicle:
        summary = asyncio.run(MissionRunner(config).run())
    assert summary.status == "setup_failed", summary
    assert "arm: no COMMAND_ACK from sysid 1 after 3 tries" in (summary.reason or ""), summary
    assert vehicle.arm_confirmations == [0, 1, 2]
