"""Flight tests of the companion on our SITL: the SITL in a child process (`sim.process`), the
companion and, where a test needs one, a pymavlink ground station, over loopback sockets."""

import socket
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]
