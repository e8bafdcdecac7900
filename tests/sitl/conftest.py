"""SITL flight tests: the real `autopilot sim` process, a pymavlink ground station, loopback UDP."""

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class GroundStation:
    """A pymavlink GCS (255/190) talking to the SITL process."""

    def __init__(self, conn):
        self.conn = conn

    def command(self, command, *params, timeout=3.0):
        p = list(params) + [0.0] * (7 - len(params))
        self.conn.mav.command_long_send(1, 1, command, 0, *p)
        deadline = time.time() + timeout
        while time.time() < deadline:
            ack = self.conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.5)
            if ack is not None and ack.command == command:
                return ack.result
        raise TimeoutError(f"no COMMAND_ACK for command {command}")

    def set_interval(self, msg_id, hz):
        return self.command(511, msg_id, 1e6 / hz)

    def latest(self, kind, timeout=3.0):
        msg = self.conn.recv_match(type=kind, blocking=True, timeout=timeout)
        if msg is None:
            raise TimeoutError(f"no {kind}")
        return msg

    def drain(self):
        while self.conn.recv_match(blocking=False) is not None:
            pass

    def wait_for(self, kind, predicate, timeout):
        deadline = time.time() + timeout
        while time.time() < deadline:
            msg = self.conn.recv_match(type=kind, blocking=True, timeout=0.5)
            if msg is not None and predicate(msg):
                return msg
        return None


@pytest.fixture(scope="module")
def sitl():
    port = free_udp_port()
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)
    proc = subprocess.Popen(
        [sys.executable, "-m", "autopilot.cli", "sim", "--link", f"udpout:127.0.0.1:{port}", "--position-delay", "2"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        line = proc.stdout.readline()
        assert "serving" in line, line
        hb = conn.wait_heartbeat(timeout=10)
        assert hb is not None
        yield GroundStation(conn), proc, port
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
        conn.close()
