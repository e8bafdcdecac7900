"""`python -m sim` as a child process: its announcements, and the launcher `sim.process.sitl_process`."""

import json
import os
import re
import socket
import subprocess
import sys

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from sim.process import client_url, sitl_process  # noqa: E402


def start(*args):
    cmd = [sys.executable, "-m", "sim", "--link", "tcpin:127.0.0.1:0", *args]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def stopped(proc):
    """The rest of the child's stdout once SIGTERM has stopped it."""
    proc.terminate()
    out, _ = proc.communicate(timeout=10)
    assert proc.returncode == 0
    return out


@pytest.mark.sitl
def test_the_text_announcement_is_as_before():
    proc = start()
    line = proc.stdout.readline()
    assert re.fullmatch(r"SITL vehicle \(sysid 1\) serving tcpin:127\.0\.0\.1:\d+\n", line), line
    assert stopped(proc) == "SITL vehicle stopped\n"


@pytest.mark.sitl
def test_the_json_announcement_is_the_only_stdout_line():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as gcs:
        gcs.bind(("127.0.0.1", 0))
        port = gcs.getsockname()[1]
        proc = start("--announce", "json", "--link", f"udpout:127.0.0.1:{port}")
        announced = json.loads(proc.stdout.readline())
        assert announced["pid"] == proc.pid
        assert re.fullmatch(r"tcpin:127\.0\.0\.1:\d+", announced["serving"][0])
        assert announced["serving"][1:] == [f"udpout:127.0.0.1:{port}"]
        assert stopped(proc) == ""


@pytest.mark.sitl
def test_sitl_process_yields_the_client_url_and_stops_the_child():
    with sitl_process(speedup=2.0, lockstep=False) as sitl:
        assert sitl.url.startswith("tcp:127.0.0.1:") and sitl.served == (sitl.url.replace("tcp:", "tcpin:"),)
        conn = mavutil.mavlink_connection(sitl.url, source_system=255, source_component=190)
        try:
            assert conn.wait_heartbeat(timeout=10) is not None
        finally:
            conn.close()
    assert sitl.proc.returncode is not None


@pytest.mark.sitl
def test_sitl_process_raises_with_the_end_of_the_childs_stderr(tmp_path):
    log = tmp_path / "sitl.log"
    with pytest.raises(RuntimeError, match="exited with code 2 before announcing(.|\n)*unknown link kind 'ftp'"):
        with sitl_process(["--link", "ftp:1.2.3.4:5"], log_path=log):
            pass
    assert "unknown link kind" in log.read_text()


def test_client_urls():
    assert client_url("tcpin:127.0.0.1:5760") == "tcp:127.0.0.1:5760"
    assert client_url("udpin:0.0.0.0:14550") == "udpout:0.0.0.0:14550"
    assert client_url("udpout:127.0.0.1:14550") == "udpin:127.0.0.1:14550"  # the client listens
    assert client_url("/dev/ttyUSB0,57600") == "/dev/ttyUSB0,57600"
