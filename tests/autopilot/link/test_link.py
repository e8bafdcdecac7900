import asyncio
import os
import random

import pytest

from autopilot.link import mavlink, open_link, parse_link_url
from autopilot.link.codec import signing_key


def heartbeat(link, custom_mode=0):
    return link.codec.mav.heartbeat_encode(
        mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, custom_mode, mavlink.MAV_STATE_ACTIVE
    )


@pytest.mark.parametrize(
    "url, kind, host, port",
    [
        ("udpin:127.0.0.1:14550", "udpin", "127.0.0.1", 14550),
        ("udp:0.0.0.0:14550", "udpin", "0.0.0.0", 14550),
        ("udpout:localhost:14551", "udpout", "localhost", 14551),
        ("tcp:127.0.0.1:5760", "tcp", "127.0.0.1", 5760),
        ("tcpin:[::1]:5760", "tcpin", "::1", 5760),
    ],
)
def test_parse_network_urls(url, kind, host, port):
    a = parse_link_url(url)
    assert (a.kind, a.host, a.port) == (kind, host, port)


def test_parse_serial_urls_and_errors():
    a = parse_link_url("/dev/ttyUSB0,921600")
    assert (a.kind, a.device, a.baud) == ("serial", "/dev/ttyUSB0", 921600)
    assert parse_link_url("serial:/dev/ttyACM0:115200").baud == 115200
    for bad, msg in [
        ("", "empty"),
        ("udpin", "no scheme"),
        ("ftp:1.2.3.4:5", "unknown link kind"),
        ("udpin:127.0.0.1:x", "not a number"),
        ("tcp:1.2.3.4:70000", "out of range"),
        ("udpout::14550", "HOST:PORT"),
        ("/dev/ttyS0,fast", "baud"),
    ]:
        with pytest.raises(ValueError, match=msg):
            parse_link_url(bad)


def run(coro):
    return asyncio.run(asyncio.wait_for(coro, 20))


def test_udp_round_trip_and_garbage_is_counted_not_fatal():
    async def main():
        server = await open_link("udpin:127.0.0.1:0", source=(1, 1))
        port = server.local_address[1]
        client = await open_link(f"udpout:127.0.0.1:{port}", source=(255, 190))
        client.send_bytes(random.Random(1).randbytes(300))
        client.send_bytes(b"\xfd\x09\x00\x00")  # a truncated frame start
        client.send(heartbeat(client, custom_mode=7))
        msg = await server.recv(timeout=5)
        assert msg.get_type() == "HEARTBEAT" and msg.custom_mode == 7 and msg.get_srcSystem() == 255
        assert server.stats.bad_data + server.stats.unknown > 0
        server.send(heartbeat(server, custom_mode=4))  # the reply goes to the peer heard from
        reply = await client.recv(timeout=5)
        assert reply.custom_mode == 4 and reply.get_srcSystem() == 1
        await client.close()
        await server.close()

    run(main())


def test_tcp_server_with_two_clients():
    async def main():
        server = await open_link("tcpin:127.0.0.1:0", source=(1, 1))
        port = server.local_address[1]
        a = await open_link(f"tcp:127.0.0.1:{port}")
        b = await open_link(f"tcp:127.0.0.1:{port}")
        a.send(heartbeat(a, 1))
        b.send(heartbeat(b, 2))
        got = sorted([(await server.recv(timeout=5)).custom_mode for _ in range(2)])
        assert got == [1, 2] and len(server.peers) == 2
        server.send(heartbeat(server, 9))
        assert (await a.recv(timeout=5)).custom_mode == 9
        assert (await b.recv(timeout=5)).custom_mode == 9
        await a.close()
        await b.close()
        await server.close()

    run(main())


def test_signed_link_drops_unsigned_and_wrongly_signed_frames():
    async def main():
        key = signing_key("secret")
        server = await open_link("udpin:127.0.0.1:0", source=(1, 1), key=key)
        port = server.local_address[1]
        unsigned = await open_link(f"udpout:127.0.0.1:{port}")
        wrong = await open_link(f"udpout:127.0.0.1:{port}", key=signing_key("other"))
        right = await open_link(f"udpout:127.0.0.1:{port}", key=key)
        unsigned.send(heartbeat(unsigned, 1))
        wrong.send(heartbeat(wrong, 2))
        right.send(heartbeat(right, 3))
        msg = await server.recv(timeout=5)
        assert msg.custom_mode == 3
        await asyncio.sleep(0.1)
        assert server.recv_nowait() is None
        assert server.stats.bad_signature + server.stats.bad_data >= 2
        for link in (unsigned, wrong, right, server):
            await link.close()

    run(main())


def test_serial_link_over_a_pseudo_terminal():
    async def main():
        master, slave = os.openpty()
        link = await open_link(f"{os.ttyname(slave)},115200", source=(1, 1))
        peer = mavlink.MAVLink(None, srcSystem=42, srcComponent=1)
        os.write(master, peer.heartbeat_encode(2, 3, 81, 5, 3).pack(peer))
        msg = await link.recv(timeout=5)
        assert msg.get_srcSystem() == 42 and msg.custom_mode == 5
        link.send(heartbeat(link, 6))
        await asyncio.sleep(0.05)
        decoded = peer.parse_buffer(os.read(master, 1024))
        assert decoded and decoded[0].custom_mode == 6
        await link.close()
        os.close(master)
        os.close(slave)

    run(main())


def test_interoperates_with_pymavlink_mavutil():
    from pymavlink import mavutil

    async def main():
        server = await open_link("udpin:127.0.0.1:0", source=(1, 1))
        port = server.local_address[1]
        conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255, source_component=190)
        conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        msg = await server.recv(timeout=5)
        assert msg.get_type() == "HEARTBEAT" and msg.get_srcComponent() == 190
        server.send(server.codec.mav.heartbeat_encode(2, 3, 217, 4, 4))
        reply = await asyncio.to_thread(conn.recv_match, type="HEARTBEAT", blocking=True, timeout=5)
        assert reply is not None and reply.base_mode == 217 and reply.custom_mode == 4
        conn.close()
        await server.close()

    run(main())
