"""A GPS glitch mid-mission on the real ArduCopter firmware, judged by SIM_STATE."""

import pytest

from autopilot.companion.flight import fly
from autopilot.companion.missions import Fence, Mission
from autopilot.companion.settings import FlightSettings
from autopilot.experiments.ardupilot import FENCE_BOX_M
from autopilot.experiments.pipeline import RECTANGLE
from logs.inspect import format_summary, summarize
from logs.metrics import flight_metrics
from logs.reader import read_log
from sim.ardupilot import arducopter_process
from tests.ardupilot.test_rectangle import trained
from tests.gps_glitch import GpsGlitcher

pytestmark = pytest.mark.ardupilot


def test_a_gps_glitch_mid_mission_brakes_and_lands_inside_the_box_and_fence(arducopter_binary, tmp_path):
    """At the first waypoint (2, 3) the GPS jumps 3 m north for 10 s (SIM_GPS1_GLTCH_X, from a second
    link). The EKF fuses it smoothly (no position step the gate could refuse) and says so in
    EKF_STATUS_REPORT; the companion descends on attitude targets, braking on velocity, and lands.
    By SIM_STATE: the true speed stays inside the box, the vehicle inside the fence."""
    instance = 16
    with arducopter_process(instance=instance, speedup=1.0, log_path=tmp_path / "arducopter.log") as ac:
        glitch = GpsGlitcher(
            f"tcp:127.0.0.1:{5762 + 10 * instance}", (RECTANGLE[0].north_m, RECTANGLE[0].east_m), 3.0, 10.0
        )
        glitch.start()
        try:
            mission = Mission(RECTANGLE, Fence.box(*FENCE_BOX_M))
            summary, log = fly(ac.url, FlightSettings(), trained(), mission, tmp_path / "glitch.mcap")
        finally:
            glitch.stop.set()
            glitch.join(5)
    assert glitch.error is None and glitch.on_ms is not None, glitch.error
    m = flight_metrics(log)
    print(m)
    assert m["truth_source"] == "SIM_STATE"
    assert summary.result == "safety"
    trips = m["safety_trips"]
    assert len(trips) == 1 and trips[0]["action"] == "descend" and "EKF horizontal position" in trips[0]["reason"]
    assert trips[0]["t_vehicle_s"] - glitch.on_ms / 1000 <= 1.0  # seen within a second
    assert m["max_speed_mps"] <= 1.05
    assert m["fence_breach_m"] == 0.0
    events = [r.data for r in read_log(log, topics=["/mission"])]
    kinds = [e["event"] for e in events]
    verdicts = [e["verdict"] for e in events if e["event"] == "estimator" and e["source"] == "ekf"]
    assert verdicts[:2] == ["healthy", "innovations high"]  # the EKF's report of the glitch, in the log
    assert kinds.index("vehicle_fence_report_only") > kinds.index("safety_trip")
    texts = [r.data["text"] for r in read_log(log, topics=["/log"])]
    assert "landed and disarmed" in texts and any("fence is restored" in t for t in texts)
    text = format_summary(summarize(log))
    assert "descend: the autopilot's position estimate is degraded" in text and "ekf innovations high at" in text
