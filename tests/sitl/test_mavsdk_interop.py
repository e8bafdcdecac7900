"""Interoperability with a real third-party client: MAVSDK (the 4.x binding, no server binary)."""

import asyncio
import subprocess
import sys

import pytest
from mavsdk.asyncio import Autopilot, ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

from tests.sitl.conftest import ROOT, free_udp_port

pytestmark = pytest.mark.sitl


async def first(gen, timeout=10.0):
    async def take():
        async for item in gen:
            return item

    return await asyncio.wait_for(take(), timeout)


def test_mavsdk_discovers_ardupilot_gets_telemetry_arms_and_takes_off():
    port = free_udp_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "autopilot.cli", "sim", "--link", f"udpout:127.0.0.1:{port}", "--position-delay", "1"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )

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
            await asyncio.sleep(1.5)  # the position estimate
            await action.arm()
            await action.set_takeoff_altitude(3.0)
            await action.takeoff()
            for _ in range(80):
                pos = await first(telemetry.subscribe_position())
                if pos.relative_altitude_m > 2.7:
                    break
                await asyncio.sleep(0.1)
            assert pos.relative_altitude_m > 2.7
            assert await first(telemetry.subscribe_in_air())

    try:
        assert "serving" in proc.stdout.readline()
        asyncio.run(asyncio.wait_for(fly(), 60))
    finally:
        proc.terminate()
        proc.wait(timeout=10)
