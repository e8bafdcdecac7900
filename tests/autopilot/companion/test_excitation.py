"""The collection's pilot (`ExcitationPilot`) on a point-mass quadrotor: thrust tilted by theta
accelerates g tan(theta), with a linear drag, the attitude following its target in one period."""

import math

import numpy as np
import pytest

from autopilot.companion.controllers import ExcitationPilot
from autopilot.companion.estimate import QuadState
from autopilot.companion.settings import FlightSettings
from autopilot.geometry import GRAVITY_MPS2
from autopilot.vocabulary import PITCH, ROLL, VX, VY, X, Y

DRAG_PER_S = 0.15  # linear drag, 1/s (our JSBSim quadrotor's is about this at 3 m/s)


def fly(pilot: ExcitationPilot, seconds: float, dt: float = 0.04) -> np.ndarray:
    """The states [t, 8] the pilot flies the point mass through (until it is done, at most `seconds`)."""
    x, states = np.zeros(8), []
    for k in range(int(seconds / dt)):
        if pilot.done:
            break
        (roll, pitch), _ = pilot.step(QuadState(k * dt, x.copy(), 2.0, 0.0, 0.0), k)
        x[ROLL], x[PITCH] = roll, pitch
        accel = np.array([-math.tan(pitch), math.tan(roll)]) * GRAVITY_MPS2 - DRAG_PER_S * x[[VX, VY]]
        x[[VX, VY]] += accel * dt
        x[[X, Y]] += x[[VX, VY]] * dt
        states.append(x.copy())
    return np.array(states)


def test_the_fast_runs_reach_the_speed_limit_and_stay_in_their_field():
    states = fly(ExcitationPilot(300.0, 2.0, seed=3, max_speed_mps=3.0, field_m=10.5), 300.0)
    speed = np.abs(states[:, [VX, VY]])
    assert speed.max() >= 2.8  # the data reaches the 3 m/s box on both axes
    assert np.percentile(speed[:, 0], 99) >= 2.0 and np.percentile(speed[:, 1], 99) >= 2.0
    assert np.abs(states[:, [X, Y]]).max() <= 10.5 + 3.0  # braking into the end points, never far past


def test_after_the_fast_runs_the_pilot_flies_home_before_it_is_done():
    pilot = ExcitationPilot(60.0, 2.0, seed=1, max_speed_mps=3.0, field_m=10.5)
    states = fly(pilot, 200.0)
    assert pilot.done and 60.0 < len(states) * 0.04 < 60.0 + 60.0
    assert np.hypot(*states[-1, [X, Y]]) < 0.5 and np.hypot(*states[-1, [VX, VY]]) < 0.3
    assert np.hypot(*states[1400, [X, Y]]) > 2.0  # it had flown away from home (the test can fail)


def test_without_a_field_the_pilot_stays_near_home_below_the_slow_box():
    states = fly(ExcitationPilot(300.0, 2.0, seed=3), 300.0)
    assert np.abs(states[:, [VX, VY]]).max() <= 1.1 and np.abs(states[:, [X, Y]]).max() <= 6.0


def test_a_field_does_not_change_the_random_targets_of_a_seed():
    """The runs draw from their own generator: the attitude noise (OU) of seed 3 is the same."""
    a, b = ExcitationPilot(10.0, 2.0, seed=3), ExcitationPilot(10.0, 2.0, seed=3, field_m=5.0)
    for k in range(50):
        a.step(QuadState(0.04 * k, np.zeros(8), 2.0, 0.0, 0.0), k)
        b.step(QuadState(0.04 * k, np.zeros(8), 2.0, 0.0, 0.0), k)
    assert np.array_equal(a.ou, b.ou)


@pytest.mark.parametrize(
    ("speed_limit_mps", "field_m", "expected_m"),
    [(1.0, None, 0.0), (3.0, None, 10.5), (3.0, 0.0, 0.0), (1.0, 4.0, 4.0)],
)
def test_the_collection_field_follows_the_speed_limit_unless_given(speed_limit_mps, field_m, expected_m):
    settings = FlightSettings(speed_limit_mps=speed_limit_mps, excitation_field_m=field_m)
    assert settings.field_m == pytest.approx(expected_m)


@pytest.mark.parametrize(
    ("kwargs", "words"), [({"speed_limit_mps": 0.0}, "speed limit"), ({"excitation_field_m": -1.0}, "field")]
)
def test_impossible_speed_limits_and_fields_are_refused(kwargs, words):
    with pytest.raises(ValueError, match=words):
        FlightSettings(**kwargs)
