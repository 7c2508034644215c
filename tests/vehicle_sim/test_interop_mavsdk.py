"""MAVSDK (PyPI ``mavsdk`` 4.x, ctypes binding) flies ``delaygcs sim`` as a PX4 vehicle."""

from __future__ import annotations

import asyncio
import math
from collections.abc import AsyncIterator, Callable
from typing import Any, TypeVar

import pytest

from tests.helpers.runs import cli_options, local_addr

mavsdk = pytest.importorskip("mavsdk.asyncio")

pytestmark = [pytest.mark.interop, pytest.mark.integration]

T = TypeVar("T")
LOCALHOST = "127.0.0.1"


async def first(gen: AsyncIterator[T], timeout_s: float = 10.0) -> T:
    async def get() -> T:
        async for item in gen:
            return item
        raise AssertionError("stream ended")

    return await asyncio.wait_for(get(), timeout_s)


async def wait_until(gen: AsyncIterator[T], pred: Callable[[T], bool], timeout_s: float) -> T:
    async def get() -> T:
        async for item in gen:
            if pred(item):
                return item
        raise AssertionError("stream ended")

    return await asyncio.wait_for(get(), timeout_s)


def test_mavsdk_telemetry_arm_offboard_position_and_stop_holds(
    start_sim: Callable[..., Any], udp_port: Callable[[], int]
) -> None:
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.offboard import OffboardAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
    from mavsdk.plugins.offboard import PositionNedYaw
    from mavsdk.plugins.telemetry import FlightMode

    port = udp_port()
    speedup = 2.0
    start_sim(*cli_options(port=0, gcs=local_addr(port), autopilot="px4", speedup=speedup))

    async def main() -> None:
        cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(cfg) as sdk:
            await sdk.add_any_connection(f"udpin://{LOCALHOST}:{port}")
            system = await sdk.first_autopilot(timeout_s=15)
            assert system is not None, "MAVSDK found no autopilot"
            tel = TelemetryAsync(system)
            action = ActionAsync(system)
            offboard = OffboardAsync(system)

            pv = await first(tel.subscribe_position_velocity_ned())
            assert pv.position.north_m == pytest.approx(-2.0, abs=0.1)
            assert pv.position.east_m == pytest.approx(8.0, abs=0.1)
            assert abs(pv.velocity.north_m_s) < 0.1
            att = await first(tel.subscribe_attitude_euler())
            assert abs(att.roll_deg) < 2 and abs(att.pitch_deg) < 2
            assert await first(tel.subscribe_flight_mode()) == FlightMode.POSCTL

            await action.arm()
            await wait_until(tel.subscribe_armed(), bool, 5)
            await action.takeoff()
            await wait_until(
                tel.subscribe_position_velocity_ned(), lambda p: p.position.down_m < -9.5, 30
            )

            pv = await first(tel.subscribe_position_velocity_ned())
            goal = (pv.position.north_m + 5.0, pv.position.east_m, -10.0)
            await offboard.set_position_ned(PositionNedYaw(*goal, 0.0))
            await offboard.start()
            await wait_until(tel.subscribe_flight_mode(), lambda m: m == FlightMode.OFFBOARD, 5)

            def dist(p: Any) -> float:
                return math.dist((p.position.north_m, p.position.east_m, p.position.down_m), goal)

            def speed(p: Any) -> float:
                v = p.velocity
                return math.hypot(v.north_m_s, v.east_m_s, v.down_m_s)

            await wait_until(tel.subscribe_position_velocity_ned(), lambda p: dist(p) < 0.5, 30)
            # settled at the target
            await wait_until(
                tel.subscribe_position_velocity_ned(),
                lambda p: dist(p) < 0.3 and speed(p) < 0.1,
                30,
            )

            await offboard.stop()
            await wait_until(tel.subscribe_flight_mode(), lambda m: m == FlightMode.HOLD, 5)
            await asyncio.sleep(3.0 / speedup)
            pv = await first(tel.subscribe_position_velocity_ned())
            assert dist(pv) < 0.5 and speed(pv) < 0.2  # holds where offboard left it
            assert await first(tel.subscribe_flight_mode()) == FlightMode.HOLD

    asyncio.run(main())
