"""A fast mission on the real ArduCopter firmware over our JSBSim quadrotor, in lockstep: the 3 m/s
box over a 20 x 30 m rectangle (the fence 1 m outside it), collected with fast runs, trained, flown;
judged by SIM_STATE."""

import pytest

from autopilot.companion.settings import FlightSettings
from autopilot.experiments.ardupilot import run_ardupilot_rectangle
from autopilot.experiments.pipeline import rectangle

pytestmark = pytest.mark.ardupilot


def test_the_3_mps_box_over_a_20_by_30_m_rectangle_on_the_firmware(arducopter_binary, tmp_path):
    waypoints, fence = rectangle(10.0, 15.0)
    settings = FlightSettings(speed_limit_mps=3.0)
    r = run_ardupilot_rectangle(
        tmp_path,
        4,
        200.0,
        instance=19,
        restarts=3,
        physics="jsbsim",
        settings=settings,
        waypoints=waypoints,
        fence=fence,
    )
    m = r["passes"][0]
    print(m)  # shown when an assertion fails
    assert r["result"] == "complete" and m["truth_source"] == "SIM_STATE"
    assert m["waypoints_reached"] == m["waypoints_total"] == 4
    assert m["max_speed_mps"] <= 3.1 and m["max_speed_flight_mps"] <= 3.1
    assert m["max_speed_mps"] >= 2.5  # it flew fast, not crept
    assert m["fence_breach_m"] == 0.0 and m["fallback_fraction"] == 0.0
    assert m["leg_time_ratio_max"] <= 1.35
