"""The Vehicle facade against the SITL vehicle, in one event loop, over loopback UDP."""

import asyncio
import math

import pytest

from autopilot.link import mavlink
from autopilot.vehicle import CommandRefused, Vehicle, VehicleError
from sim.sitl import SitlSettings
from tests.autopilot.vehicle.peer import sitl_vehicle


def test_vehicle_facade_flies_the_sitl():
    async def main():
        # udpin on the vehicle: the companion speaks first (Vehicle.connect sends the first heartbeat)
        settings = SitlSettings(links=("udpin:127.0.0.1:0",), speedup=3.0, position_estimate_delay_s=1.0)
        async with sitl_vehicle(settings) as (_, vehicle):
            assert vehicle.target_system == 1
            await vehicle.set_message_interval("ATTITUDE", 25)
            att = await vehicle.telemetry.next("ATTITUDE")
            assert abs(att.roll) < 0.01 and vehicle.time_s > 0
            with pytest.raises(CommandRefused, match="FAILED"):
                await vehicle.set_mode(77)
            with pytest.raises(ValueError, match="unknown ArduCopter mode"):
                await vehicle.set_mode("WARP")
            for _ in range(30):  # GUIDED and arming wait for the position estimate after boot
                try:
                    await vehicle.set_mode("GUIDED")
                    await vehicle.arm()
                    break
                except CommandRefused:
                    await asyncio.sleep(0.2)
            await vehicle.takeoff(2.0)
            await vehicle.set_message_interval("LOCAL_POSITION_NED", 10)
            for _ in range(200):
                pos = await vehicle.telemetry.next("LOCAL_POSITION_NED")
                if pos.z < -1.8:
                    break
            assert pos.z < -1.8
            with pytest.raises(ValueError, match="non-finite"):
                vehicle.offboard.set_attitude(math.nan, 0, 0)
            # a message from another system (e.g. forwarded by a router) is ignored
            other = mavlink.MAVLink(None, srcSystem=7, srcComponent=1)
            frame = other.heartbeat_encode(2, 3, 81, 9, 3).pack(other)
            intruder_msg = mavlink.MAVLink(None).parse_buffer(frame)[0]
            before = vehicle.telemetry.latest["HEARTBEAT"]
            vehicle._dispatch(intruder_msg)
            assert vehicle.ignored == 1 and vehicle.telemetry.latest["HEARTBEAT"] is before
            await vehicle.land()

    asyncio.run(asyncio.wait_for(main(), 60))


def test_connect_times_out_with_a_clear_error():
    async def main():
        with pytest.raises(VehicleError, match="no autopilot heartbeat"):
            await Vehicle.connect("udpin:127.0.0.1:0", timeout_s=0.5)

    asyncio.run(main())


def test_one_hostile_timestamp_cannot_move_the_vehicle_clock():
    """Vehicle time follows the autopilot's time_boot_ms; a single message far off (a broken or
    spoofed one) is not taken, a jump two messages agree on is (a reboot, a long outage)."""
    from pymavlink.dialects.v20 import ardupilotmega

    from autopilot.link import open_link

    async def main():
        link = await open_link("udpin:127.0.0.1:0")
        try:
            vehicle = Vehicle(link, 1)
            mav = ardupilotmega.MAVLink(None, srcSystem=1, srcComponent=1)

            def heard(t_ms):
                msg = mav.attitude_encode(t_ms, 0, 0, 0, 0, 0, 0)
                msg.pack(mav)
                vehicle._dispatch(msg)
                return vehicle.time_s

            assert heard(10_000) == 10.0
            assert heard(10_040) == 10.04
            assert heard(10_020) == 10.04  # a little out of order: the clock does not go back
            assert heard(3_461_071_276) == 10.04  # one spoofed timestamp: refused
            assert heard(10_080) == 10.08 and vehicle.clock_rejected == 1
            for _ in range(20):  # spoofed stamps that do not run on like a clock never confirm a jump
                assert heard(2**32 - 1) == 10.08
            assert heard(10_120) == 10.12
            assert heard(500) == 10.12  # the vehicle rebooted ...
            assert [heard(t) for t in (540, 580, 620, 660)] == [10.12] * 4
            assert heard(700) == 0.70  # ... confirmed by 0.2 s of messages on the new base
            assert [heard(t) for t in range(40_700, 40_900, 40)] == [0.70] * 5  # a 40 s outage ...
            assert heard(40_900) == 40.90  # ... confirmed the same way
        finally:
            await link.close()

    asyncio.run(main())
