"""`autopilot sim --firmware arducopter`: the real firmware over our JSBSim quadrotor, from the command line."""

import json
import signal
import subprocess
import sys

import pytest

from logs.metrics import flight_metrics
from tests.sitl.conftest import ROOT

pytestmark = pytest.mark.ardupilot


def test_autopilot_sim_with_the_firmware_serves_a_lockstep_vehicle_collect_flies(arducopter_binary, instance, tmp_path):
    """The firmware in lockstep over our physics, in 2 m/s wind from the north with gusts; `autopilot
    collect` through the CLI flies 30 s of excitation on it; SIGINT stops both children cleanly."""
    sim = [sys.executable, "-m", "autopilot.cli", "sim", "--firmware", "arducopter", "--instance", str(instance)]
    sim += ["--lockstep", "--speedup", "20", "--wind", "-2,0", "--gust", "0.5", "--announce", "json"]
    proc = subprocess.Popen(sim, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        url = json.loads(proc.stdout.readline())["serving"][0]
        log = tmp_path / "collect.mcap"
        cmd = [sys.executable, "-m", "autopilot.cli", "collect", "--connect", url, "--duration", "30", "--lockstep"]
        out = subprocess.run(cmd + ["--log", str(log)], cwd=ROOT, capture_output=True, text=True, timeout=240)
        assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-2000:]
    finally:
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err[-2000:]
    m = flight_metrics(log)
    assert m["truth_source"] == "SIM_STATE"
    from autopilot.companion.training import load_training_table

    table = load_training_table(log)
    assert len(table["episode"]) >= 0.9 * 30 / 0.04  # every control cycle of the 30 s became a sample


def test_the_firmware_refuses_our_flight_controllers_options():
    """Options that only our own flight controller has are refused with a line, before anything starts."""
    cmd = [sys.executable, "-m", "autopilot.cli", "sim", "--firmware", "arducopter", "--loss", "0.1"]
    out = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert out.returncode == 2
    assert "--loss, --latency, --outage: our flight controller's, not with --firmware arducopter" in out.stderr
