"""Fixtures of the SITL tests: the SITL as a child process (sim.process) with a pymavlink ground station,
and an in-process vehicle on fake links for the seams."""

import asyncio
import os
import time

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from autopilot.link import mavlink  # noqa: E402
from autopilot.link.address import parse_link_url  # noqa: E402
from autopilot.link.codec import MavCodec  # noqa: E402
from sim import sitl  # noqa: E402
from sim.process import sitl_process  # noqa: E402

SPEEDUP = 8.0  # vehicle seconds per wall second in the process tests (every wait is in vehicle time)
POSITION_DELAY_S = 1.0  # vehicle seconds from boot to the position estimate
HOME_ALT_M = 488.0  # the airframe's home altitude (AMSL)
TAKEOFF_ALT_M = 5.0
GUIDED, ACCEPTED = 4, 0


class GroundStation:
    """A pymavlink GCS (255/190) talking to the SITL process; timeouts are wall seconds."""

    def __init__(self, conn, process=None):
        self.conn, self.process = conn, process

    def command(self, command, *params, timeout=3.0):
        """COMMAND_LONG to the vehicle; its COMMAND_ACK's result."""
        p = list(params) + [0.0] * (7 - len(params))
        self.conn.mav.command_long_send(1, 1, command, 0, *p)
        ack = self.wait_for("COMMAND_ACK", lambda m: m.command == command, timeout)
        if ack is None:
            raise TimeoutError(f"no COMMAND_ACK for command {command}")
        return ack.result

    def set_interval(self, msg_id, hz):
        return self.command(511, msg_id, 1e6 / hz if hz > 0 else -1)

    def receive(self, kind, timeout=3.0):
        """The next message of `kind` (others are discarded)."""
        msg = self.conn.recv_match(type=kind, blocking=True, timeout=timeout)
        if msg is None:
            raise TimeoutError(f"no {kind}")
        return msg

    def receive_n(self, kind, n, timeout=10.0):
        """The next `n` messages of `kind`: at a known rate, a span of vehicle time."""
        return [self.receive(kind, timeout) for _ in range(n)]

    def receive_until(self, kind, count, timeout=10.0):
        """Every message up to and including the `count`-th of `kind`."""
        seen, deadline = [], time.monotonic() + timeout
        while sum(m.get_type() == kind for m in seen) < count:
            msg = self.conn.recv_match(blocking=True, timeout=max(0.0, deadline - time.monotonic()))
            if msg is None:
                raise TimeoutError(f"{count} {kind} did not arrive")
            seen.append(msg)
        return seen

    def wait_for(self, kind, predicate, timeout):
        """The first message of `kind` that satisfies `predicate`, or None after `timeout`."""
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            msg = self.conn.recv_match(type=kind, blocking=True, timeout=min(left, 0.5))
            if msg is not None and predicate(msg):
                return msg
        return None

    def drain(self):
        while self.conn.recv_match(blocking=False) is not None:
            pass

    def wait_position_estimate(self):
        """ArduCopter sends LOCAL_POSITION_NED only once it has a position estimate."""
        assert self.set_interval(32, 10) == ACCEPTED
        self.receive("LOCAL_POSITION_NED", timeout=10)
        assert self.set_interval(32, 0) == ACCEPTED

    def arm_in_guided(self):
        self.wait_position_estimate()
        assert self.command(176, 1, GUIDED) == ACCEPTED
        assert self.command(400, 1) == ACCEPTED

    def take_off(self, altitude_m=TAKEOFF_ALT_M):
        """GUIDED, armed, climbed to `altitude_m`; SIM_STATE (the truth) streams at 10 Hz."""
        self.arm_in_guided()
        assert self.command(22, 0, 0, 0, 0, 0, 0, altitude_m) == ACCEPTED
        assert self.set_interval(108, 10) == ACCEPTED
        assert self.wait_for("SIM_STATE", lambda m: m.alt - HOME_ALT_M > altitude_m - 0.2, 15) is not None


@pytest.fixture
def gcs():
    """A fresh SITL process (free-running at SPEEDUP) and a ground station that has heard its heartbeat."""
    conn = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=255, source_component=190)
    port = conn.port.getsockname()[1]  # the GCS listens first, so the vehicle's first datagram arrives
    args = ["--position-delay", str(POSITION_DELAY_S)]
    try:
        with sitl_process(args, speedup=SPEEDUP, lockstep=False, link=f"udpout:127.0.0.1:{port}") as process:
            assert process.url == f"udpin:127.0.0.1:{port}"
            assert conn.wait_heartbeat(timeout=10) is not None
            yield GroundStation(conn, process)
    finally:
        conn.close()


@pytest.fixture
def flying(gcs):
    """The ground station of a vehicle hovering at TAKEOFF_ALT_M in GUIDED."""
    gcs.take_off()
    return gcs


class FakeLink:
    """A `Link` without a wire: `deliver` queues messages from a peer; `sent` holds the frames sent."""

    def __init__(self, url, source=(1, 1), key=None):
        self.address = parse_link_url(url)
        self.local_address = (self.address.host, self.address.port)
        self.codec = MavCodec(source, key)
        self.inbox, self.sent = [], []
        self._decoder = MavCodec((1, 1))

    def deliver(self, build, source=(255, 190)):
        """Queue the message `build(mav)` as peer `source` sends it."""
        peer = mavlink.MAVLink(None, srcSystem=source[0], srcComponent=source[1])
        self.inbox.extend(self._decoder.decode(build(peer).pack(peer)))

    def send(self, msg):
        data = self.codec.encode(msg)
        self.sent.append(data)
        return data

    def send_bytes(self, data):
        self.sent.append(bytes(data))

    def recv_nowait(self):
        return self.inbox.pop(0) if self.inbox else None

    def received(self):
        """The messages sent on this link since the last call, decoded."""
        frames, self.sent = self.sent, []
        return [m for frame in frames for m in self._decoder.decode(frame)]

    async def close(self):
        pass


@pytest.fixture
def fake_vehicle(monkeypatch):
    """A started SitlVehicle (position estimate at once) on two FakeLinks; step it by hand."""

    async def fake_open_link(url, source=(255, 190), key=None):
        return FakeLink(url, source, key)

    monkeypatch.setattr(sitl, "open_link", fake_open_link)
    settings = sitl.SitlSettings(links=("udpin:127.0.0.1:0", "udpin:127.0.0.1:0"), position_estimate_delay_s=0.0)
    vehicle = sitl.SitlVehicle(settings)
    asyncio.run(vehicle.start())
    return vehicle
