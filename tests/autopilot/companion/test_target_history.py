"""The quadrotor models' target history (issue 28, item 1): derived from the data's targets for
training, filled by the controller from what it sent when flying."""

import numpy as np
import pytest

from autopilot.companion.controllers import WaypointController
from autopilot.companion.estimate import QuadState
from autopilot.companion.missions import Waypoint
from autopilot.companion.planning import planner_for
from autopilot.learning.dataset import transitions, with_delays
from autopilot.learning.dynamics import train_dynamics
from autopilot.learning.fitc import FitcSettings
from autopilot.learning.presets import quadrotor_layout
from autopilot.vocabulary import QUAD_ACTIONS, QUAD_STATES, QUAD_TARGET_HISTORY


def table(rows: int = 6, episodes=(0, 0, 0, 1, 1, 1)):
    t = {n: np.arange(rows, dtype=float) + 10 * i for i, n in enumerate(QUAD_STATES)}
    t["roll_target_rad"] = np.arange(rows, dtype=float) * 0.01
    t["pitch_target_rad"] = -np.arange(rows, dtype=float) * 0.01
    t["episode"] = np.asarray(episodes, dtype=float)
    return t


def test_the_history_is_the_targets_one_and_two_rows_earlier_within_each_episode():
    t = with_delays(table(), quadrotor_layout())
    prev, prev2 = t["roll_target_prev_rad"], t["roll_target_prev2_rad"]
    np.testing.assert_array_equal(prev, [np.nan, 0.0, 0.01, np.nan, 0.03, 0.04])
    np.testing.assert_array_equal(prev2, [np.nan, np.nan, 0.0, np.nan, np.nan, 0.03])
    np.testing.assert_array_equal(t["pitch_target_prev_rad"][[1, 2]], [0.0, -0.01])


def test_transitions_start_where_an_episode_has_its_history():
    """A row needs the target two periods before: an episode's first two rows start no transition,
    and none crosses into the next episode. Of 4 rows per episode, only rows 2 -> 3 remain."""
    layout = quadrotor_layout()
    t = table(8, (0, 0, 0, 0, 1, 1, 1, 1))
    X, A, Xn = transitions(t, layout)
    # episode 0: rows 2 -> 3 only; episode 1: rows 6 -> 7 only
    assert X.shape == (2, 12) and A.shape == (2, 2) and Xn.shape == (2, 12)
    np.testing.assert_allclose(X[:, QUAD_STATES.index("x_m")], [62.0, 66.0])
    np.testing.assert_allclose(X[:, 8], [0.01, 0.05])  # the roll target one row earlier
    np.testing.assert_allclose(Xn[:, 8], A[:, 0])  # ... which is the shift the model knows
    # a table that has the history columns (a log that recorded them) is taken as it is
    given = with_delays(t, layout)
    given = {k: np.nan_to_num(v) for k, v in given.items()}
    assert len(transitions(given, layout)[0]) == 6
    # the 8-state layout needs none of it
    assert len(transitions(t, quadrotor_layout(target_history=False))[0]) == 6


def test_a_broken_measured_value_is_still_refused():
    t = table()
    t["vx_mps"][1] = np.nan
    with pytest.raises(ValueError, match="row 1 has a NaN or inf in column 'vx_mps'"):
        transitions(t, quadrotor_layout())


@pytest.fixture(scope="module")
def controller_model():
    rng = np.random.default_rng(0)
    X, A = rng.normal(size=(80, 12)) * 0.2, rng.normal(size=(80, 2)) * 0.2
    X[:, 4:6] *= 5.0
    Xn = X + 0.01 * rng.normal(size=X.shape)
    Xn[:, 8:10], Xn[:, 10:12] = A, X[:, 8:10]
    return train_dynamics(quadrotor_layout(), X, A, Xn, FitcSettings(num_restarts=1, num_inducing=8))


def test_the_controller_fills_the_history_with_what_it_sent_and_forgets_it_after_a_hold(controller_model):
    planner = planner_for(controller_model, 0.0, None)
    c = WaypointController(planner, [Waypoint(2.0, 3.0)], 0.0, 2.0, budget_s=None, model=controller_model)
    x = np.zeros(8)
    x[0], x[1] = 0.05, -0.02  # the attitude the vehicle holds before the first target
    assert np.allclose(c.model_state(x)[8:], [0.05, -0.02, 0.05, -0.02])
    (r0, p0), _ = c.step(QuadState(0.0, x, 2.0, 0.0, 0.0), 0)
    np.testing.assert_allclose(c.model_state(x)[8:], [r0, p0, 0.05, -0.02])
    (r1, p1), _ = c.step(QuadState(0.04, x, 2.0, 0.0, 0.0), 1)
    np.testing.assert_allclose(c.model_state(x)[8:], [r1, p1, r0, p0])
    c.resume()  # the autopilot flew a hold: its targets were not ours
    x[0], x[1] = 0.0, 0.01
    np.testing.assert_allclose(c.model_state(x)[8:], [0.0, 0.01, 0.0, 0.01])
    assert c.problem.state_names == QUAD_STATES + QUAD_TARGET_HISTORY and c.problem.action_names == QUAD_ACTIONS
    # a state of the model's own size (the model check flies the model against itself) is taken as it is
    full = np.arange(12.0) * 0.01
    np.testing.assert_array_equal(c.model_state(full), full)


def test_latency_compensation_predicts_the_state_through_the_targets_already_sent(controller_model):
    """The state two periods old when its target arrives is the model's prediction through the two
    targets sent since it was measured (the older first), from x with the targets before it as its
    history; half a period more is halfway to the next prediction. The age the training data had
    is not compensated (the model learned it), nor a state of no age."""
    planner = planner_for(controller_model, 0.0, None)
    c = WaypointController(planner, [Waypoint(2.0, 3.0)], 0.0, 2.0, budget_s=None, model=controller_model)
    x = np.zeros(8)
    x[4], x[6] = 0.3, 0.5  # pitching forward at 0.5 m/s
    sent = [np.array([0.01, -0.02]), np.array([0.03, -0.05]), np.array([0.02, -0.08]), np.array([0.0, -0.1])]
    for u in sent:  # the oldest first
        c._sent_actions.appendleft(u)
    model = controller_model

    def f(z, u):
        return model.predict(z[None, :], u[None, :])[0]

    z0 = np.concatenate([x, sent[1], sent[0]])  # x's history: the targets before the two since
    two = f(f(z0, sent[2]), sent[3])
    got = c.compensated(x, 0.08)
    np.testing.assert_allclose(got[:8], two[:8], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(got[8:], np.concatenate([sent[3], sent[2]]))  # then: the latest targets
    z0 = np.concatenate([x, sent[0], np.zeros(2)])  # three periods back: the oldest stands in for itself...
    z0[10:] = x[0:2]  # ... and before it, the measured attitude
    second = f(f(z0, sent[1]), sent[2])
    expected = second + 0.5 * (f(second, sent[3]) - second)
    np.testing.assert_allclose(c.compensated(x, 0.10)[:8], expected[:8], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(c.compensated(x, 0.0), c.model_state(x))
    c._trained_age_s = 0.08  # the data had this latency: only what is beyond it
    np.testing.assert_allclose(c.compensated(x, 0.08), c.model_state(x))
    assert c.compensated_steps(0.12) == pytest.approx(1.0) and c.compensated_steps(5.0) == pytest.approx(5.0)
