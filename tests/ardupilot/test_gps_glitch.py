"""A GPS glitch mid-mission on the real ArduCopter firmware, judged by SIM_STATE."""

import pytest

from logs.inspect import format_summary, summarize
from logs.reader import read_log
from sim.ardupilot import arducopter_process
from tests.ardupilot.test_rectangle import JSBSIM_DATA, LOCKSTEP
from tests.gps_glitch import assert_descended_inside_the_box_and_fence, fly_through_a_glitch

pytestmark = pytest.mark.ardupilot


def test_a_gps_glitch_mid_mission_brakes_and_lands_inside_the_box_and_fence(
    arducopter_binary, instance, tmp_path, trained
):
    """At the first waypoint (2, 3) the GPS jumps 3 m north for 10 s (SIM_GPS1_GLTCH_X, from a second
    link). The EKF fuses it smoothly (no position step the gate could refuse) and says so in
    EKF_STATUS_REPORT; the companion descends on attitude targets, braking on velocity, and lands.
    By SIM_STATE: the true speed stays inside the box, the vehicle inside the fence. The firmware flies
    our physics in lockstep (its GPS, EKF and glitch are the firmware's own)."""
    with arducopter_process(instance=instance, log_path=tmp_path / "arducopter.log", **LOCKSTEP) as ac:
        side = f"tcp:127.0.0.1:{5762 + 10 * instance}"  # ArduCopter's SERIAL1
        model = trained(JSBSIM_DATA)
        summary, log, glitch = fly_through_a_glitch(ac.url, side, model, tmp_path / "glitch.mcap", lockstep=True)
    assert_descended_inside_the_box_and_fence(summary, log, glitch)
    texts = [r.data["text"] for r in read_log(log, topics=["/log"])]
    assert any("fence is restored" in t for t in texts)
    text = format_summary(summarize(log))
    assert "descend: the autopilot's position estimate is degraded" in text and "ekf innovations high at" in text
