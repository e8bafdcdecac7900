"""Recording the SITL's full MAVLink stream for 3 simulated minutes at 20 times real time (about
8 000 messages per wall second, 20 times a real vehicle's; 1.4 million in all) loses nothing: every
frame received is in the MCAP log. (It recorded 10 simulated minutes until 2026-12-18: 30 s of wall
time and 49 s of CPU for the same rate.) (At 40 times, 16 000 a second, a loaded 2-core CI run once dropped 2 % of them:
the recorder's queue, sized for a real vehicle, filled while the writer thread waited for a core.)"""

import asyncio
import time

import pytest

from autopilot.vehicle import Vehicle
from logs.reader import read_log
from logs.recorder import Recorder
from sim.process import sitl_process

pytestmark = pytest.mark.sitl
DURATION_S = 180.0  # simulated

STREAMS_HZ = {  # everything the SITL sends, at ArduPilot's highest usual rates
    "ATTITUDE": 50,
    "ATTITUDE_QUATERNION": 50,
    "LOCAL_POSITION_NED": 50,
    "GLOBAL_POSITION_INT": 50,
    "SIM_STATE": 50,
    "HIGHRES_IMU": 50,
    "SCALED_IMU": 50,
    "SYS_STATUS": 5,
    "BATTERY_STATUS": 2,
    "EXTENDED_SYS_STATE": 5,
    "HOME_POSITION": 1,
}


def test_three_simulated_minutes_of_the_full_stream_with_zero_drops(tmp_path):
    path = tmp_path / "stream.mcap"

    async def record(url):
        vehicle = await Vehicle.connect(url)
        rec = Recorder(path)
        received = {"n": 0}

        def observe(direction, msg):
            if direction == "in":
                received["n"] += 1
            rec.record_mavlink(direction, msg, vehicle.time_s or None)

        vehicle.taps.append(observe)
        for name, hz in STREAMS_HZ.items():
            await vehicle.set_message_interval(name, hz)
        t_start = vehicle.time_s
        wall = time.monotonic()
        while vehicle.time_s - t_start < DURATION_S:
            assert time.monotonic() - wall < 300, "the simulator stalled"
            await asyncio.sleep(0.1)
        await vehicle.close()
        rec.close()
        return rec, received["n"], vehicle.time_s - t_start, time.monotonic() - wall

    with sitl_process(speedup=20.0, lockstep=False) as sitl:
        url = sitl.url
        rec, received, sim_s, wall_s = asyncio.run(record(url))
    assert sim_s >= DURATION_S
    assert rec.dropped == 0 and rec.error is None
    stored = sum(1 for _ in read_log(path, topics=["/mavlink/in"]))
    assert stored == received and received > DURATION_S * 300  # ~400 messages per simulated second
