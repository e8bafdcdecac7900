"""Several links with their own stream rates; parameters; MAVFTP NAK; REQUEST_DATA_STREAM; in process."""

import asyncio

import numpy as np

from autopilot.link import mavlink as M  # noqa: N812  (the dialect as ArduPilot code calls it)
from autopilot.link import open_link
from sim.sitl import SitlSettings, SitlVehicle


async def count(link, kind, seconds):
    n, end = 0, asyncio.get_running_loop().time() + seconds
    while (left := end - asyncio.get_running_loop().time()) > 0:
        try:
            msg = await link.recv(timeout=left)
        except TimeoutError:
            break
        n += msg.get_type() == kind
    return n


def test_per_link_rates_params_and_ftp_nak():
    async def main():
        vehicle = SitlVehicle(SitlSettings(links=("udpin:127.0.0.1:0", "tcpin:127.0.0.1:0"), speedup=1.0))
        await vehicle.start()
        udp_port = vehicle.links[0].link.local_address[1]
        tcp_port = vehicle.links[1].link.local_address[1]
        gcs = await open_link(f"udpout:127.0.0.1:{udp_port}")
        companion = await open_link(f"tcp:127.0.0.1:{tcp_port}", source=(1, 191))
        runner = asyncio.create_task(vehicle.run())
        gcs.send(gcs.codec.mav.heartbeat_encode(6, 8, 0, 0, 4))
        await asyncio.sleep(0.2)
        gcs.send(gcs.codec.mav.command_long_encode(1, 1, 511, 0, 30, 1e6 / 20, 0, 0, 0, 0, 0))  # 20 Hz here
        companion.send(companion.codec.mav.request_data_stream_encode(1, 1, M.MAV_DATA_STREAM_EXTRA1, 5, 1))
        n_gcs, n_comp = await asyncio.gather(count(gcs, "ATTITUDE", 2.0), count(companion, "ATTITUDE", 2.0))
        assert 34 <= n_gcs <= 44 and 8 <= n_comp <= 12  # 20 Hz on one link, 5 Hz on the other

        gcs.send(gcs.codec.mav.param_set_encode(1, 1, b"GUID_TIMEOUT", 2.5, M.MAV_PARAM_TYPE_REAL32))
        value = None
        for _ in range(100):
            msg = await gcs.recv(timeout=2)
            if msg.get_type() == "PARAM_VALUE" and msg.param_id == "GUID_TIMEOUT":
                value = msg
                break
        assert value is not None and abs(value.param_value - 2.5) < 1e-6
        assert vehicle.fc.params["GUID_TIMEOUT"] == 2.5

        payload = [0] * 251
        payload[0], payload[3] = 7, 3  # seq 7, OpenFileRO
        gcs.send(gcs.codec.mav.file_transfer_protocol_encode(0, 1, 1, payload))
        nak = None
        for _ in range(200):
            msg = await gcs.recv(timeout=2)
            if msg.get_type() == "FILE_TRANSFER_PROTOCOL":
                nak = bytes(msg.payload)
                break
        assert nak is not None and nak[3] == 129 and nak[5] == 3 and nak[0] == 8

        vehicle.stopped.set()
        await runner
        await gcs.close()
        await companion.close()
        await vehicle.close()

    asyncio.run(asyncio.wait_for(main(), 30))


def test_lockstep_releases_one_frame_per_attitude_target():
    async def main():
        vehicle = SitlVehicle(
            SitlSettings(links=("udpin:127.0.0.1:0",), speedup=5.0, lockstep=True, position_estimate_delay_s=0.0)
        )
        await vehicle.start()
        port = vehicle.links[0].link.local_address[1]
        gcs = await open_link(f"udpout:127.0.0.1:{port}")
        mav = gcs.codec.mav
        runner = asyncio.create_task(vehicle.run())
        gcs.send(mav.heartbeat_encode(6, 8, 0, 0, 4))
        gcs.send(mav.command_long_encode(1, 1, 176, 0, 1, 20, 0, 0, 0, 0, 0))  # GUIDED_NOGPS
        gcs.send(mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
        await asyncio.sleep(0.5)
        assert vehicle.fc.armed and vehicle.fc.mode == 20
        level = [1.0, 0.0, 0.0, 0.0]
        gcs.send(mav.set_attitude_target_encode(0, 1, 1, 0x07, level, 0, 0, 0, 0.5))
        await asyncio.sleep(0.3)
        t0 = vehicle.time_s
        await asyncio.sleep(0.5)  # no targets: time stands still
        assert vehicle.time_s == t0
        for _ in range(10):
            gcs.send(mav.set_attitude_target_encode(0, 1, 1, 0x07, level, 0, 0, 0, 0.5))
            await asyncio.sleep(0.05)
        assert abs(vehicle.time_s - t0 - 10 * 0.04) < 1e-6
        vehicle.stopped.set()
        await runner
        await gcs.close()
        await vehicle.close()

    asyncio.run(asyncio.wait_for(main(), 30))


def test_link_faults_and_sensor_noise():
    from sim.sitl import LinkFaults, SensorNoise

    async def main():
        settings = SitlSettings(
            links=("udpin:127.0.0.1:0", "udpin:127.0.0.1:0"),
            speedup=5.0,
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
        end = asyncio.get_running_loop().time() + 1.5
        while asyncio.get_running_loop().time() < end:
            try:
                msg = await lossy.recv(timeout=0.5)
            except TimeoutError:
                continue
            if msg.get_type() == "LOCAL_POSITION_NED":
                xs.append(msg.x)
            elif msg.get_type() == "SIM_STATE":
                truth_xs.append(msg.lat_int)
        assert dead.recv_nowait() is None and vehicle.links[1].lost > 0
        assert vehicle.links[0].lost > 0 and len(xs) > 20
        assert 0.3 < float(np.std(xs)) < 0.8  # a noisy estimate of a vehicle standing still
        assert len(set(truth_xs)) <= 2  # the truth is not noisy
        vehicle.stopped.set()
        await runner
        for link in (lossy, dead):
            await link.close()
        await vehicle.close()

    asyncio.run(asyncio.wait_for(main(), 30))


def test_mission_upload_and_download():
    async def main():
        vehicle = SitlVehicle(SitlSettings(links=("udpin:127.0.0.1:0",), speedup=5.0))
        await vehicle.start()
        gcs = await open_link(f"udpout:127.0.0.1:{vehicle.links[0].link.local_address[1]}")
        mav = gcs.codec.mav
        runner = asyncio.create_task(vehicle.run())

        async def expect(kind):
            for _ in range(500):
                msg = await gcs.recv(timeout=3)
                if msg.get_type() == kind:
                    return msg
            raise AssertionError(kind)

        waypoints = [(47.3977, 8.5456, 0.0), (47.3978, 8.5457, 5.0), (47.3979, 8.5455, 5.0)]
        gcs.send(mav.mission_count_encode(1, 1, len(waypoints), 0))
        for seq, (lat, lon, alt) in enumerate(waypoints):
            req = await expect("MISSION_REQUEST_INT")
            assert req.seq == seq
            gcs.send(
                mav.mission_item_int_encode(1, 1, seq, 6, 16, 0, 1, 0, 0, 0, 0, int(lat * 1e7), int(lon * 1e7), alt, 0)
            )
        assert (await expect("MISSION_ACK")).type == 0
        gcs.send(mav.mission_request_list_encode(1, 1, 0))
        assert (await expect("MISSION_COUNT")).count == 3
        gcs.send(mav.mission_request_int_encode(1, 1, 2, 0))
        item = await expect("MISSION_ITEM_INT")
        assert item.seq == 2 and item.x == int(47.3979 * 1e7) and abs(item.z - 5.0) < 1e-6
        vehicle.stopped.set()
        await runner
        await gcs.close()
        await vehicle.close()

    asyncio.run(asyncio.wait_for(main(), 30))
