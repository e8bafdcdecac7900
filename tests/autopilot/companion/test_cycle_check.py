"""The start-up check of the planning cycle on this computer (`autopilot.companion.flight`)."""

import logging
from pathlib import Path

import numpy as np
import pytest

from autopilot.companion.flight import mpc_controller, planning_cycle_s, slow_cycle_warning, warn_if_slow
from autopilot.companion.missions import Fence, Mission, Waypoint
from autopilot.companion.settings import FlightSettings
from autopilot.companion.training import settings_for, train_and_check
from autopilot.learning.dataset import load_table
from autopilot.learning.presets import quadrotor_layout

DATA = Path(__file__).resolve().parents[2] / "data" / "arducopter_excitation.npz"


def test_the_warning_comes_only_when_the_p99_passes_half_the_period():
    assert slow_cycle_warning(0.005, 0.019, 0.04) is None
    assert slow_cycle_warning(0.005, 0.020, 0.04) is None
    text = slow_cycle_warning(0.012, 0.021, 0.04)
    assert "12.0 ms (median), 21.0 ms (p99)" in text and "40 ms control period" in text


def test_warn_if_slow_logs_a_warning_or_the_numbers(caplog):
    with caplog.at_level(logging.INFO, logger="autopilot"):
        warn_if_slow(0.004, 0.006, 0.04)
        warn_if_slow(0.030, 0.035, 0.04)
        warn_if_slow(0.030, 0.035, 0.04, lockstep=True)  # the simulator waits: no late targets
    levels = [(r.levelno, r.getMessage()) for r in caplog.records if r.name.startswith("autopilot")]
    assert levels[0] == (logging.INFO, "planning cycle on this computer: 4.0 ms median, 6.0 ms p99")
    assert levels[1][0] == logging.WARNING and "more than half of the 40 ms" in levels[1][1]
    assert levels[2] == (
        logging.INFO,
        "planning cycle on this computer: 30.0 ms median, 35.0 ms p99; the simulator waits for each (lockstep)",
    )


@pytest.mark.slow  # trains a model: a few seconds
def test_the_start_up_check_times_the_companions_cycle_on_a_learned_model():
    model, _ = train_and_check(load_table(DATA), quadrotor_layout(), settings_for("quadrotor", num_restarts=1))
    settings = FlightSettings()
    for mission in (Mission((Waypoint(2.0, 3.0), Waypoint(-2.0, 3.0)), Fence.box(-3, 3, -4, 4)), Mission(None)):
        median_s, p99_s = planning_cycle_s(model, settings, mission, cycles=20)
        assert np.isfinite(p99_s) and 0.0 < median_s <= p99_s < settings.planning_budget_s + 0.05
    # in lockstep the vehicle waits for each target: the planner has no wall-clock budget
    mission = Mission((Waypoint(2.0, 3.0),), Fence.box(-3, 3, -4, 4))
    for lockstep, budget_s in ((False, settings.planning_budget_s), (True, None)):
        controller = mpc_controller(model, FlightSettings(lockstep=lockstep), lambda c: c, 0.0, mission)
        assert controller.budget_s == budget_s
