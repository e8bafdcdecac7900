"""Interoperability with a real third-party client: MAVSDK (the 4.x binding, no server binary)."""

import asyncio
import time

import pytest
from mavsdk.asyncio import Autopilot, ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync, ActionError
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

from sim.process import sitl_process
from tests.sitl.conftest import free_udp_port

pytestmark = pytest.mark.sitl


async def first(gen, timeout=10.0):
    async def take():
        async for item in gen:
            return item

    return await asyncio.wait_for(take(), timeout)


def test_mavsdk_discovers_ardupilot_gets_telemetry_arms_and_takes_off():
    port = free_udp_port()

    async def fly():
        config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(config) as mavsdk:
            await mavsdk.add_any_connection(f"udpin://127.0.0.1:{port}")
            system = await mavsdk.first_autopilot(timeout_s=15)
            assert await system.autopilot_type() == Autopilot.ARDUPILOT
            telemetry, action = TelemetryAsync(system), ActionAsync(system)
            await telemetry.set_rate_position(10)
            await telemetry.set_rate_attitude_euler(10)
            pos = await first(telemetry.subscribe_position())
            assert abs(pos.latitude_deg - 47.397742) < 1e-4 and abs(pos.relative_altitude_m) < 0.2
            att = await first(telemetry.subscribe_attitude_euler())
            assert abs(att.roll_deg) < 1 and abs(att.pitch_deg) < 1
            deadline = time.monotonic() + 10
            while True:  # refused until the position estimate (1 s after boot here)
                try:
                    await action.arm()
                    break
                except ActionError:
                    if time.monotonic() > deadline:
                        raise
                    await asyncio.sleep(0.2)
            await action.set_takeoff_altitude(3.0)
            await action.takeoff()

            async def climbed():
                async for pos in telemetry.subscribe_position():
                    if pos.relative_altitude_m > 2.7:
                        return pos

            await asyncio.wait_for(climbed(), 20)
            assert await first(telemetry.subscribe_in_air())

    link = f"udpout:127.0.0.1:{port}"
    with sitl_process(["--position-delay", "1"], speedup=1.0, lockstep=False, link=link):
        asyncio.run(asyncio.wait_for(fly(), 60))
