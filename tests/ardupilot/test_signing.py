"""MAVLink 2 signing with the real ArduCopter firmware, through the fuzz proxy (tests/hostile.py)."""

import subprocess
import sys

import pytest

from autopilot.companion.flight import fly
from autopilot.companion.missions import Fence, Mission
from autopilot.companion.settings import FlightSettings
from autopilot.experiments.ardupilot import FENCE_BOX_M
from autopilot.experiments.pipeline import RECTANGLE
from autopilot.link.codec import read_signing_key
from logs.metrics import flight_metrics
from sim.ardupilot import arducopter_process
from tests.ardupilot.test_rectangle import JSBSIM_DATA
from tests.hostile import HostileLink
from tests.sitl.conftest import ROOT, free_udp_port

pytestmark = pytest.mark.ardupilot


def test_with_signing_the_fuzz_is_refused_unsigned_and_changes_nothing_else(
    arducopter_binary, instance, tmp_path, trained
):
    """`autopilot signing setup` gives ArduCopter a new key over its TCP port (SERIAL0, channel 0: the
    trusted link, where ArduPilot also accepts unsigned frames); the companion then flies the rectangle
    with the key over SERIAL1 (UDP) through the hostile hop. The hop's 20 000 unsigned frames are refused
    as unsigned before anything reads them: no trip, no hold, no other refusal; by SIM_STATE every
    waypoint inside the box and the fence. The firmware flies our physics, free-running at real time
    (the companion's link does not pass the lockstep router; at twice real time on a loaded 2-core
    machine the companion's 16 ms cycles were 32 ms of vehicle time late, and the speed overshot)."""
    model, key_file = trained(JSBSIM_DATA), tmp_path / "companion.key"
    companion_port = free_udp_port()
    with HostileLink(companion_port, frames=20_000) as link:
        serial1 = ["--serial1", f"udpclient:127.0.0.1:{link.vehicle_port}"]
        process = dict(physics="jsbsim", speedup=1.0, extra_args=serial1)
        with arducopter_process(instance=instance, log_path=tmp_path / "arducopter.log", **process) as ac:
            setup = [sys.executable, "-m", "autopilot.cli", "signing", "setup", "--connect", ac.url]
            done = subprocess.run(
                setup + ["--key-file", str(key_file)], cwd=ROOT, capture_output=True, text=True, timeout=60
            )
            assert done.returncode == 0 and "signs with the key" in done.stdout, done.stdout + done.stderr
            mission = Mission(RECTANGLE, Fence.box(*FENCE_BOX_M))
            log = tmp_path / "signed.mcap"
            url, key = f"udpin:127.0.0.1:{companion_port}", read_signing_key(key_file)
            summary, _ = fly(url, FlightSettings(), model, mission, log, key=key)
    assert link.sent == 20_000
    m = flight_metrics(log)
    print(m)
    assert summary.result == "complete" and m["truth_source"] == "SIM_STATE"
    assert m["waypoints_reached"] == 4 and m["safety_trips"] == []
    assert m["max_speed_mps"] <= 1.05 and m["fence_breach_m"] == 0.0
    c = m["counters"]
    assert c["bad_signature"] > 5_000  # the fuzz's frames, refused unsigned
    # garbage that is no frame (bad_frames) and ids no dialect knows (unknown_messages: their signature
    # cannot be checked) are counted as without signing; nothing else may move
    untouched = {k: v for k, v in c.items() if k not in ("bad_signature", "bad_frames", "unknown_messages") and v}
    assert untouched == {}, untouched
