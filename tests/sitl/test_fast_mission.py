"""A fast mission on our SITL: the 3 m/s box over a 20 x 30 m rectangle (the fence 1 m outside it),
collected with fast runs, trained, flown in lockstep; judged by SIM_STATE."""

import pytest

from autopilot.companion.settings import FlightSettings
from autopilot.experiments.pipeline import rectangle, run_pipeline
from logs import topics
from logs.reader import read_log

pytestmark = pytest.mark.sitl


def test_the_3_mps_box_over_a_20_by_30_m_rectangle(tmp_path):
    waypoints, fence = rectangle(10.0, 15.0)
    settings = FlightSettings(speed_limit_mps=3.0)
    r = run_pipeline(tmp_path, 200.0, 3, 2, waypoints=waypoints, fence=fence, settings=settings)
    m = r["metrics"]
    print(m)  # shown when an assertion fails
    assert r["flight"]["result"] == "complete" and m["truth_source"] == "SIM_STATE"
    assert m["waypoints_reached"] == m["waypoints_total"] == 4
    assert m["max_speed_mps"] <= 3.1 and m["max_speed_flight_mps"] <= 3.1
    assert m["max_speed_mps"] >= 2.5  # it flew fast, not crept
    assert m["fence_breach_m"] == 0.0 and m["fallbacks"] == 0
    assert m["leg_time_ratio_max"] <= 1.35
    # the fast runs flew inside the autopilot's own fence around their field, restored after landing
    events = [r.data for r in read_log(r["logs"]["collect"], topics=[topics.MISSION])]
    fences = [e for e in events if e["event"] == "vehicle_fence"]
    assert fences and fences[0]["params"]["FENCE_ENABLE"] == 1
    texts = [r.data["text"] for r in read_log(r["logs"]["collect"], topics=[topics.LOG])]
    assert "the vehicle's previous fence is restored" in texts
