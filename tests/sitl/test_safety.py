"""The safety monitor on our SITL with a deliberately wrong model (the pitch target's effect
learned with the wrong sign), judged by the simulator's ground truth (SIM_STATE)."""

import pytest

from autopilot.companion.flight import collect, fly
from autopilot.companion.missions import Fence, Mission
from autopilot.companion.settings import FlightSettings
from autopilot.companion.training import load_training_table, settings_for, train_and_check
from autopilot.experiments.pipeline import RECTANGLE
from autopilot.learning.presets import quadrotor_layout
from logs.inspect import format_summary, summarize
from logs.metrics import flight_metrics
from logs.reader import read_log
from sim.process import sitl_process

pytestmark = pytest.mark.sitl


@pytest.fixture(scope="module")
def flipped_model(tmp_path_factory):
    out = tmp_path_factory.mktemp("flipped")
    with sitl_process() as sitl:
        summary, log = collect(sitl.url, FlightSettings(), 90.0, out / "collect.mcap", seed=2)
    assert summary.result == "complete"
    table = load_training_table(log)
    table["pitch_target_rad"] = -table["pitch_target_rad"]  # as if the pitch target were wired backwards
    model, _ = train_and_check(table, quadrotor_layout(), settings_for("quadrotor", num_restarts=2))
    assert not model.check["passed"]
    return model


def test_fly_refuses_the_wrong_model_without_force(flipped_model, tmp_path):
    with pytest.raises(ValueError, match="failed its check"):
        fly("tcp:127.0.0.1:9", FlightSettings(), flipped_model, Mission(RECTANGLE), tmp_path / "never.mcap")
    assert not (tmp_path / "never.mcap").exists()


def test_monitor_holds_a_vehicle_flown_on_a_wrong_model(flipped_model, tmp_path):
    fence = Fence.box(-3, 3, -4, 4)
    with sitl_process() as sitl:
        summary, log = fly(
            sitl.url,
            FlightSettings(lockstep=True),
            flipped_model,
            Mission(RECTANGLE, fence),
            tmp_path / "wrong.mcap",
            force=True,
        )
    m = flight_metrics(log)
    print(m)
    assert m["truth_source"] == "SIM_STATE"
    assert summary.safety_trips >= 1 and m["safety_trips"]
    assert m["max_speed_mps"] <= 1.5
    assert m["fence_breach_m"] <= 1.0
    assert m["vehicle_fence_gap_s"] <= 3.0  # the autopilot's own fence armed throughout (FENCE_STATUS)
    assert summary.result in ("safety", "complete")  # two trips land; a recovered mission completes
    holds = [r for r in read_log(log, topics=["/command"]) if r.data["kind"] == "hold_position"]
    assert holds and all(fence.contains(r.data["fields"]["north_m"], r.data["fields"]["east_m"]) for r in holds)
    text = format_summary(summarize(log))
    assert "monitor interventions" in text and "intervention at t =" in text
    assert "(armed throughout)" in text
