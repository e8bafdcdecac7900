"""The offset-free estimate and the uncertainty tightening (control.disturbance), and the planner's
use of them, against independent references: a model with the bias built in, the bounds."""

import numpy as np
import pytest

from autopilot.control.disturbance import DisturbanceEstimator, UncertaintyMargins, uncertainty_margins
from autopilot.control.problem import Objective, PlannerProblem
from autopilot.control.sqp import SqpPlanner
from tests.autopilot.control.test_sqp import TIGHT, LinearModel, double_integrator

DT = 0.1


class BiasedModel(LinearModel):
    """The double integrator with a constant b added to every next state: the reference for d."""

    def __init__(self, base: LinearModel, b):
        super().__init__(base.Ad, base.Bd)
        self.b = np.asarray(b, float)

    def predict(self, X, A):
        return super().predict(X, A) + self.b


def feed(est, model, plant, x0, actions):
    x = np.asarray(x0, float)
    for a in actions:
        est.update(x)
        est.predicted(model.predict(x[None], a[None])[0])
        x = plant.predict(x[None], a[None])[0]
    return est.update(x), x


def test_estimate_converges_to_an_injected_bias_and_is_bounded():
    model = double_integrator(DT)
    b = np.array([0.0, 0.004])  # a steady push of 0.04 m/s^2 on the velocity
    tau = 0.5
    est = DisturbanceEstimator(2, [1], DT, time_constant_s=tau, bound=0.01)
    rng = np.random.default_rng(0)
    d, _ = feed(est, model, BiasedModel(model, b), [0.0, 0.0], rng.normal(0, 0.3, (int(8 * tau / DT), 1)))
    assert d[0] == 0.0  # only the chosen states
    assert d[1] == pytest.approx(b[1], rel=0.02)
    est.reset()
    assert not est.d.any()
    d, _ = feed(est, model, BiasedModel(model, [0.0, 1.0]), [0.0, 0.0], np.zeros((50, 1)))
    assert d[1] == pytest.approx(0.01)  # the bound


def test_estimate_ignores_a_broken_measurement_and_starts_after_reset():
    est = DisturbanceEstimator(2, [1], DT, bound=1.0)
    est.predicted(np.array([0.0, 0.0]))
    d = est.update(np.array([0.0, 0.5]))
    assert d[1] > 0
    est.predicted(np.array([0.0, 0.0]))
    assert np.array_equal(est.update(np.array([np.nan, 9.0])), d)  # kept, not flown on a NaN
    est.reset()
    assert not est.update(np.array([0.0, 5.0])).any()  # no prediction since the reset: nothing to compare


def test_planner_disturbance_equals_planning_on_the_biased_model():
    base = double_integrator(DT)
    b = np.array([0.001, -0.01])
    problem = PlannerProblem(
        ("x_m", "v_mps"), ("a_mps2",), horizon=30, dt_s=DT, state_lower=[-2, -0.5], state_upper=[2, 0.5],
        action_lower=[-1.0], action_upper=[1.0],
    )  # fmt: skip
    objective = Objective(target_state=[1.0, 0.0], state_weights=[1.0, 0.1], action_weights=[0.01])
    with_d = SqpPlanner(problem, base, TIGHT).plan(np.array([0.0, 0.0]), objective, disturbance=b)
    reference = SqpPlanner(problem, BiasedModel(base, b), TIGHT).plan(np.array([0.0, 0.0]), objective)
    np.testing.assert_allclose(with_d.actions, reference.actions, atol=1e-6)
    np.testing.assert_allclose(with_d.states, reference.states, atol=1e-6)


def test_offset_free_planning_removes_the_steady_offset():
    """A constant push the model does not know: the plain MPC settles off the target (its action
    cost pays for holding against a push it does not expect); with the estimate it settles on it."""
    model = double_integrator(DT)
    plant = BiasedModel(model, [0.0, -0.003])  # a headwind: -0.03 m/s^2
    problem = PlannerProblem(("x_m", "v_mps"), ("a_mps2",), horizon=30, dt_s=DT, action_lower=[-1], action_upper=[1])
    objective = Objective(target_state=[1.0, 0.0], state_weights=[1.0, 0.0], action_weights=[1.0])

    def fly(offset_free):
        planner = SqpPlanner(problem, model)
        est = DisturbanceEstimator(2, [1], DT, time_constant_s=0.5, bound=0.05) if offset_free else None
        x = np.zeros(2)
        for _ in range(300):
            d = est.update(x) if est else None
            a = planner.plan(x, objective, disturbance=d).action
            if est:
                est.predicted(model.predict(x[None], a[None])[0])
            x = plant.predict(x[None], a[None])[0]
        return x[0]

    plain, offset_free = fly(False), fly(True)
    assert abs(plain - 1.0) > 0.02  # the plain MPC's offset is real (3 cm)
    assert abs(offset_free - 1.0) < 0.3 * abs(plain - 1.0)  # what is left: the finite horizon


VEL = slice(1, 2)


def test_margins_are_the_floor_where_the_model_is_sure_and_widen_where_it_is_not():
    T = 50
    rules = UncertaintyMargins(k_sigma=2.0, speed_floor_mps=0.08, speed_cap_mps=0.3, fence_floor_m=0.1)
    sure = np.zeros((T, 2))
    m, rows = uncertainty_margins(sure, VEL, DT, np.array([[1.0]]), rules)
    assert not m.any() and not rows.any()  # within the data: the paper's fixed margins only
    unsure = np.zeros((T, 2))
    unsure[:, 1] = 0.02  # per step
    m, rows = uncertainty_margins(unsure, VEL, DT, np.array([[1.0]]), rules)
    expect = np.clip(2.0 * 0.02 * np.sqrt(np.arange(1, T + 1)) - 0.08, 0.0, 0.3)
    np.testing.assert_allclose(m[:, 1], expect)
    assert m[0, 1] == 0.0 and m[-1, 1] > 0.0 and np.all(np.diff(m[:, 1]) >= 0)  # grows along the horizon
    assert m[:, 0].max() == 0.0  # not on other states
    assert rows[0, 0] == 0.0 and rows[-1, 0] > 0.0 and rows.max() <= rules.fence_cap_m


def test_a_plan_never_exceeds_the_tightened_bounds():
    model = double_integrator(DT)
    T = 40
    problem = PlannerProblem(
        ("x_m", "v_mps"),
        ("a_mps2",),
        horizon=T,
        dt_s=DT,
        state_lower=[-10, -1.0],
        state_upper=[10, 1.0],
        action_lower=[-2.0],
        action_upper=[2.0],
        G_x=np.array([[1.0, 0.0]]),
        g=np.array([-3.0]),
    )  # fmt: skip  (a "fence" x <= 3)
    objective = Objective(target_state=[5.0, 0.0], state_weights=[1.0, 0.0], action_weights=[0.01])
    margin = np.zeros((T, 2))
    margin[:, 1] = np.linspace(0.0, 0.4, T)
    rows = np.linspace(0.0, 0.5, T)[:, None]
    planner = SqpPlanner(problem, model, TIGHT)
    x = np.zeros(2)
    for _ in range(60):
        plan = planner.plan(x, objective, state_margin=margin, row_margin=rows)
        assert np.all(plan.states[1:, 1] <= 1.0 - margin[:, 1] + 1e-6)
        assert np.all(plan.states[:-1, 0] <= 3.0 - rows[:, 0] + 1e-6)
        x = model.predict(x[None], plan.action[None])[0]
    loose = SqpPlanner(problem, model, TIGHT).plan(np.zeros(2), objective)
    assert loose.states[1:, 1].max() > 1.0 - margin[-1, 1] + 0.1  # without margins the plan uses the box


def test_bad_margins_are_refused():
    problem = PlannerProblem(("x_m", "v_mps"), ("a_mps2",), horizon=5, state_lower=[-1, -1], state_upper=[1, 1])
    planner = SqpPlanner(problem, double_integrator(DT))
    objective = Objective(target_state=[0.5, 0.0], state_weights=[1.0, 0.0])
    with pytest.raises(ValueError, match="state_margin"):
        planner.plan(np.zeros(2), objective, state_margin=-np.ones((5, 2)))
    with pytest.raises(ValueError, match="disturbance"):
        planner.plan(np.zeros(2), objective, disturbance=[np.nan, 0.0])
