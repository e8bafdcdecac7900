"""The approach bound (control.presets.approach_speed_margin): known answers, and a closed loop on
a double integrator whose plan must arrive slow enough to stop, flown against the same loop
without it."""

import numpy as np
import pytest

from autopilot.control.presets import approach_speed_margin
from autopilot.control.problem import Objective, PlannerProblem
from autopilot.control.sqp import SqpPlanner
from tests.autopilot.control.test_sqp import TIGHT, double_integrator

DT = 0.1


def test_the_bound_is_the_braking_speed_at_each_distance():
    positions = np.array([[2.0, 3.0], [2.1, 3.0], [2.0, 0.0], [-1.0, 3.0]])  # 0, 0.1, 3, 3 m from (2, 3)
    m = approach_speed_margin(positions, (2.0, 3.0), speed_bound_mps=0.92, decel_mps2=0.4, end_speed_mps=0.05)
    allowed = np.sqrt(0.05**2 + 0.8 * np.array([0.0, 0.1, 3.0, 3.0]))
    np.testing.assert_allclose(m, np.clip(0.92 - allowed, 0.0, None))
    assert m[0] == pytest.approx(0.87) and m[2] == m[3] == 0.0  # on the waypoint 0.05 m/s; far: the box
    # handed over 0.1 m out: v_end there and inside, the braking curve beyond
    m = approach_speed_margin(positions[:2] + [[0.0, 0.05], [0.2, 0.0]], (2.0, 3.0), 0.92, 0.4, 0.15, 0.1)
    np.testing.assert_allclose(m, 0.92 - np.sqrt(0.15**2 + 0.8 * np.array([0.0, 0.2])))


def fly_to(target_m: float, decel_mps2: float | None, steps: int = 120):
    """x from 0 to the target under |v| <= 1, a position-only objective (no damping): returns the
    true states."""
    model = double_integrator(DT)
    T = 40
    problem = PlannerProblem(
        ("x_m", "v_mps"), ("a_mps2",), horizon=T, dt_s=DT, state_lower=[-10, -1.0], state_upper=[10, 1.0],
        action_lower=[-2.0], action_upper=[2.0],
    )  # fmt: skip
    objective = Objective(target_state=[target_m, 0.0], state_weights=[1.0, 0.0], action_weights=[0.01])
    planner = SqpPlanner(problem, model, TIGHT)
    x, xs, plan_xy = np.zeros(2), [], None
    for _ in range(steps):
        margin = None
        if decel_mps2 is not None and plan_xy is not None:
            m = approach_speed_margin(plan_xy, (target_m, 0.0), 1.0, decel_mps2, 0.05)
            margin = np.zeros((T, 2))
            margin[:, 1] = m
        plan = planner.plan(x, objective, state_margin=margin)
        if margin is not None:  # the plan keeps the bound it was given
            assert np.all(np.abs(plan.states[1:, 1]) <= 1.0 - margin[:, 1] + 1e-6)
        S = plan.states
        # stages 1..T of the next cycle are 2..T of this one (the controller's shift)
        plan_xy = np.column_stack([np.append(S[2:, 0], S[-1, 0]), np.zeros(T)])
        x = model.predict(x[None], plan.action[None])[0]
        xs.append(x)
    return np.array(xs)


def test_with_the_bound_the_vehicle_enters_the_waypoint_slowly():
    with_bound, without = fly_to(2.0, 0.4), fly_to(2.0, None)
    speed_at_tolerance = lambda X: abs(X[np.argmax(X[:, 0] > 2.0 - 0.1), 1])  # noqa: E731
    # braking at 0.4 m/s^2 from 0.1 m out: sqrt(0.05^2 + 0.08) = 0.29 m/s (one step of slack)
    assert speed_at_tolerance(with_bound) < 0.29 + 0.4 * DT
    assert speed_at_tolerance(without) > 0.4  # the plain plan brakes hard at the last moment
    assert with_bound[:, 0].max() < 2.0 + 0.01 and abs(with_bound[-1, 0] - 2.0) < 0.01
