"""A fast mission on the real ArduCopter firmware over our JSBSim quadrotor, in lockstep: the 3 m/s
box over a 20 x 30 m rectangle (the fence 1 m outside it), trained on a committed collection of
fast runs on the same firmware and physics (tests/data/README.md), flown; and the same mission on a
model wrong in sign, which the monitor must keep inside the fence. Judged by SIM_STATE. (Our SITL's
fast mission, tests/sitl/test_fast_mission.py, collects for itself.)"""

from dataclasses import replace
from pathlib import Path

import pytest

from autopilot.companion.flight import fly
from autopilot.companion.missions import Mission
from autopilot.companion.settings import FlightSettings
from autopilot.companion.training import settings_for, train_and_check
from autopilot.experiments.ardupilot import run_ardupilot_rectangle
from autopilot.experiments.pipeline import rectangle
from autopilot.learning.dataset import load_table
from autopilot.learning.model_file import save_model
from autopilot.learning.presets import quadrotor_layout
from logs.metrics import flight_metrics
from sim.ardupilot import arducopter_process, reserve_instance

pytestmark = pytest.mark.ardupilot

SETTINGS = FlightSettings(speed_limit_mps=3.0)
WAYPOINTS, FENCE = rectangle(10.0, 15.0)
FAST_DATA = Path(__file__).resolve().parents[1] / "data" / "arducopter_jsbsim_fast_excitation.npz"


@pytest.fixture(scope="module")
def fast_flight(arducopter_binary, tmp_path_factory):
    """Train on the committed 200 s of fast runs, fly the rectangle: (the runner's result, its directory)."""
    out = tmp_path_factory.mktemp("fast")
    model, _ = train_and_check(load_table(FAST_DATA), quadrotor_layout(), settings_for("quadrotor", num_restarts=3))
    save_model(model, out / "model.npz")
    with reserve_instance() as instance:
        r = run_ardupilot_rectangle(
            out,
            4,
            instance=instance,
            model=out / "model.npz",
            physics="jsbsim",
            settings=SETTINGS,
            waypoints=WAYPOINTS,
            fence=FENCE,
        )
    return r, out


def test_the_3_mps_box_over_a_20_by_30_m_rectangle_on_the_firmware(fast_flight):
    r, _ = fast_flight
    m = r["passes"][0]
    print(m)  # shown when an assertion fails
    assert r["result"] == "complete" and m["truth_source"] == "SIM_STATE"
    assert m["waypoints_reached"] == m["waypoints_total"] == 4
    assert m["max_speed_mps"] <= 3.1 and m["max_speed_flight_mps"] <= 3.1
    assert m["max_speed_mps"] >= 2.5  # it flew fast, not crept
    assert m["fence_breach_m"] == 0.0 and m["fallback_fraction"] == 0.0
    assert m["leg_time_ratio_max"] <= 1.35


def test_the_monitor_keeps_a_wrong_model_inside_the_fence_at_3_mps(arducopter_binary, instance, tmp_path):
    """The pitch target's effect negated in the fast data (fly --force): the model speeds the vehicle
    towards the fence at up to 4 m/s over the ground. The monitor holds (the stopping point keeps the
    tilt's acceleration), the mission resumes, the second trip holds to a stop and only then lands:
    before, LAND taking over at 3.8 m/s stopped 0.94 m outside the companion's fence."""
    table = load_table(FAST_DATA)
    table["pitch_target_rad"] = -table["pitch_target_rad"]
    model, _ = train_and_check(table, quadrotor_layout(), settings_for("quadrotor", num_restarts=1))
    assert not model.check["passed"]
    with arducopter_process(
        instance, 20.0, log_path=tmp_path / "arducopter.log", physics="jsbsim", lockstep=True
    ) as ac:
        settings = replace(SETTINGS, lockstep=True)
        summary, log = fly(ac.url, settings, model, Mission(WAYPOINTS, FENCE), tmp_path / "wrong.mcap", force=True)
    m = flight_metrics(log)
    print(m)  # shown when an assertion fails
    assert m["truth_source"] == "SIM_STATE" and summary.result == "safety"
    assert m["fence_breach_m"] == 0.0  # SIM_STATE, the whole flight: the holds and the landing too
    actions = [t["action"] for t in m["safety_trips"]]
    assert actions == ["hold", "hold", "land"]
    assert "holding, then landing" in m["safety_trips"][1]["reason"]
    assert m["safety_trips"][2]["reason"].startswith("stopped (")
