"""Several links with their own stream rates; parameters; MAVFTP NAK; lockstep; faults; missions; in process."""

import asyncio

import numpy as np

from autopilot.link import mavlink as M  # noqa: N812  (the dialect as ArduPilot code calls it)
from autopilot.link import open_link
from sim.sitl import LinkFaults, SensorNoise, SitlSettings, SitlVehicle


async def expect(link, kind, predicate=lambda m: True, timeout_s=3.0):
    """The next message of `kind` on `link` that satisfies `predicate`."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout_s
    while True:
        msg = await link.recv(timeout=max(0.0, deadline - loop.time()))
        if msg.get_type() == kind and predicate(msg):
            return msg


async def count_in_vehicle_time(link, kind, seconds):
    """How many `kind` messages arrive in `seconds` of vehicle time (their time_boot_ms)."""
    first_ms = (await expect(link, kind)).time_boot_ms
    n = 1
    while (await expect(link, kind)).time_boot_ms < first_ms + seconds * 1000:
        n += 1
    return n


async def until(condition, timeout_s=5.0):
    """Wait (in the vehicle's event loop) until `condition()` holds."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout_s
    while not condition():
        assert loop.time() < deadline, "condition not met in time"
        await asyncio.sleep(0.001)


async def stop(vehicle, runner, *links):
    vehicle.stopped.set()
    await runner
    for link in links:
        await link.close()
    await vehicle.close()


def test_per_link_rates_params_and_ftp_nak():
    async def main():
        vehicle = SitlVehicle(SitlSettings(links=("udpin:127.0.0.1:0", "tcpin:127.0.0.1:0"), speedup=5.0))
        await vehicle.start()
        udp_port = vehicle.links[0].link.local_address[1]
        tcp_port = vehicle.links[1].link.local_address[1]
        gcs = await open_link(f"udpout:127.0.0.1:{udp_port}")
        companion = await open_link(f"tcp:127.0.0.1:{tcp_port}", source=(1, 191))
        runner = asyncio.create_task(vehicle.run())
        gcs.send(gcs.codec.mav.heartbeat_encode(6, 8, 0, 0, 4))
        gcs.send(gcs.codec.mav.command_long_encode(1, 1, 511, 0, 30, 1e6 / 20, 0, 0, 0, 0, 0))  # 20 Hz here
        companion.send(companion.codec.mav.request_data_stream_encode(1, 1, M.MAV_DATA_STREAM_EXTRA1, 5, 1))
        n_gcs, n_comp = await asyncio.gather(
            count_in_vehicle_time(gcs, "ATTITUDE", 2.0), count_in_vehicle_time(companion, "ATTITUDE", 2.0)
        )
        assert 39 <= n_gcs <= 41 and 9 <= n_comp <= 11  # 20 Hz on one link, 5 Hz on the other (+-1 ms stamps)

        gcs.send(gcs.codec.mav.param_set_encode(1, 1, b"GUID_TIMEOUT", 2.5, M.MAV_PARAM_TYPE_REAL32))
        value = await expect(gcs, "PARAM_VALUE", lambda m: m.param_id == "GUID_TIMEOUT")
        assert abs(value.param_value - 2.5) < 1e-6
        assert vehicle.fc.params["GUID_TIMEOUT"] == 2.5

        payload = [0] * 251
        payload[0], payload[3] = 7, 3  # seq 7, OpenFileRO
        gcs.send(gcs.codec.mav.file_transfer_protocol_encode(0, 1, 1, payload))
        nak = bytes((await expect(gcs, "FILE_TRANSFER_PROTOCOL")).payload)
        assert nak[3] == 129 and nak[5] == 3 and nak[0] == 8
        await stop(vehicle, runner, gcs, companion)

    asyncio.run(asyncio.wait_for(main(), 30))


def test_lockstep_releases_one_frame_per_attitude_target():
    async def main():
        settings = SitlSettings(
            links=("udpin:127.0.0.1:0",),
            speedup=5.0,
            lockstep=True,
            position_estimate_delay_s=0.0,
            lockstep_timeout_s=30.0,  # no frame runs for want of a target during the test
        )
        vehicle = SitlVehicle(settings)
        await vehicle.start()
        port = vehicle.links[0].link.local_address[1]
        gcs = await open_link(f"udpout:127.0.0.1:{port}")
        mav = gcs.codec.mav
        runner = asyncio.create_task(vehicle.run())
        gcs.send(mav.heartbeat_encode(6, 8, 0, 0, 4))
        gcs.send(mav.command_long_encode(1, 1, 176, 0, 1, 20, 0, 0, 0, 0, 0))  # GUIDED_NOGPS
        assert (await expect(gcs, "COMMAND_ACK", lambda m: m.command == 176)).result == 0
        gcs.send(mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
        assert (await expect(gcs, "COMMAND_ACK", lambda m: m.command == 400)).result == 0
        assert vehicle.fc.armed and vehicle.fc.mode == 20
        level = [1.0, 0.0, 0.0, 0.0]
        gcs.send(mav.set_attitude_target_encode(0, 1, 1, 0x07, level, 0, 0, 0, 0.5))
        await until(lambda: vehicle.lockstep_engaged() and not vehicle.lockstep.released)  # its frame ran
        t0 = vehicle.time_s
        await asyncio.sleep(0.5)  # no targets: time stands still
        assert vehicle.time_s == t0
        for i in range(1, 11):
            gcs.send(mav.set_attitude_target_encode(0, 1, 1, 0x07, level, 0, 0, 0, 0.5))
            await until(lambda i=i: vehicle.time_s >= t0 + i * 0.04 - 1e-6)
        assert abs(vehicle.time_s - t0 - 10 * 0.04) < 1e-6
        await stop(vehicle, runner, gcs)

    asyncio.run(asyncio.wait_for(main(), 30))


def test_link_faults_and_sensor_noise():
    async def main():
        settings = SitlSettings(
            links=("udpin:127.0.0.1:0", "udpin:127.0.0.1:0"),
            speedup=5.0,
            position_estimate_delay_s=0.0,
            link_faults=(LinkFaults(loss=0.5), LinkFaults(outage_start_s=0.0, outage_s=1e9)),
            noise=SensorNoise(position_m=0.5),
            seed=3,
        )
        vehicle = SitlVehicle(settings)
        await vehicle.start()
        lossy = await open_link(f"udpout:127.0.0.1:{vehicle.links[0].link.local_address[1]}")
        dead = await open_link(f"udpout:127.0.0.1:{vehicle.links[1].link.local_address[1]}")
        runner = asyncio.create_task(vehicle.run())
        for link in (lossy, dead):
            for _ in range(5):
                link.send(link.codec.mav.heartbeat_encode(6, 8, 0, 0, 4))
                link.send(link.codec.mav.command_long_encode(1, 1, 511, 0, 32, 1e6 / 50, 0, 0, 0, 0, 0))
                link.send(link.codec.mav.command_long_encode(1, 1, 511, 0, 108, 1e6 / 50, 0, 0, 0, 0, 0))
        xs, truth_xs = [], []
        while len(xs) < 40:
            msg = await lossy.recv(timeout=3)
            if msg.get_type() == "LOCAL_POSITION_NED":
                xs.append(msg.x)
            elif msg.get_type() == "SIM_STATE":
                truth_xs.append(msg.lat_int)
        assert dead.recv_nowait() is None and vehicle.links[1].lost > 0
        assert vehicle.links[0].lost > 0
        assert 0.3 < float(np.std(xs)) < 0.8  # a noisy estimate of a vehicle standing still
        assert len(truth_xs) > 10 and len(set(truth_xs)) <= 2  # the truth is not noisy
        await stop(vehicle, runner, lossy, dead)

    asyncio.run(asyncio.wait_for(main(), 30))


def test_mission_upload_and_download():
    async def main():
        vehicle = SitlVehicle(SitlSettings(links=("udpin:127.0.0.1:0",), speedup=5.0))
        await vehicle.start()
        gcs = await open_link(f"udpout:127.0.0.1:{vehicle.links[0].link.local_address[1]}")
        mav = gcs.codec.mav
        runner = asyncio.create_task(vehicle.run())

        waypoints = [(47.3977, 8.5456, 0.0), (47.3978, 8.5457, 5.0), (47.3979, 8.5455, 5.0)]
        gcs.send(mav.mission_count_encode(1, 1, len(waypoints), 0))
        for seq, (lat, lon, alt) in enumerate(waypoints):
            req = await expect(gcs, "MISSION_REQUEST_INT")
            assert req.seq == seq
            gcs.send(
                mav.mission_item_int_encode(1, 1, seq, 6, 16, 0, 1, 0, 0, 0, 0, int(lat * 1e7), int(lon * 1e7), alt, 0)
            )
        assert (await expect(gcs, "MISSION_ACK")).type == 0
        gcs.send(mav.mission_request_list_encode(1, 1, 0))
        assert (await expect(gcs, "MISSION_COUNT")).count == 3
        gcs.send(mav.mission_request_int_encode(1, 1, 2, 0))
        item = await expect(gcs, "MISSION_ITEM_INT")
        assert item.seq == 2 and item.x == int(47.3979 * 1e7) and abs(item.z - 5.0) < 1e-6
        await stop(vehicle, runner, gcs)

    asyncio.run(asyncio.wait_for(main(), 30))
