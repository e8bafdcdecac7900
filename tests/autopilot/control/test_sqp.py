import numpy as np
import pytest
from scipy.optimize import minimize

from autopilot.control.presets import cartpole_objective, cartpole_problem
from autopilot.control.problem import Objective, PlannerProblem, PlannerSettings
from autopilot.control.rollout import HoverPlanner, rollout
from autopilot.control.sqp import SqpPlanner
from sim.reference_models import CartPoleModel

TIGHT = PlannerSettings(qp_tol=1e-10, qp_gap_tol=1e-10, step_tol=1e-10, defect_tol=1e-12, qp_max_iter=100)


class LinearModel:
    """x_{t+1} = Ad x_t + Bd a_t: the test double with the planner's model interface."""

    def __init__(self, Ad, Bd):
        self.Ad, self.Bd = np.asarray(Ad, float), np.asarray(Bd, float)

    def predict(self, X, A):
        return X @ self.Ad.T + A @ self.Bd.T

    def linearize(self, X, A):
        T = len(X)
        return np.tile(self.Ad, (T, 1, 1)), np.tile(self.Bd, (T, 1, 1)), self.predict(X, A)

    def jacobian_pattern(self):
        return np.concatenate([self.Ad, self.Bd], axis=1) != 0


def double_integrator(dt=0.1):
    return LinearModel([[1.0, dt], [0.0, 1.0]], [[0.5 * dt**2], [dt]])


def riccati_actions(Ad, Bd, W, R, x0, T):
    """Finite-horizon LQR by the backward Riccati recursion; cost sum_{t=1..T} x'Wx + sum_{t<T} a'Ra."""
    P = W.copy()
    gains = []
    for _ in range(T):
        K = np.linalg.solve(R + Bd.T @ P @ Bd, Bd.T @ P @ Ad)
        gains.append(K)
        P = W + Ad.T @ P @ (Ad - Bd @ K)
    gains.reverse()
    x, actions = x0.copy(), []
    for K in gains:
        a = -K @ x
        actions.append(a)
        x = Ad @ x + Bd @ a
    return np.array(actions)


def test_unconstrained_lq_equals_riccati():
    rng = np.random.default_rng(0)
    Ad = np.eye(3) + 0.1 * rng.normal(size=(3, 3))
    Bd = rng.normal(size=(3, 2)) * 0.2
    model = LinearModel(Ad, Bd)
    T = 30
    w, r = np.array([1.0, 0.5, 2.0]), np.array([0.3, 0.1])
    problem = PlannerProblem(("a_m", "b_m", "c_m"), ("u_n", "v_n"), horizon=T)
    planner = SqpPlanner(problem, model, TIGHT)
    x0 = np.array([1.0, -0.5, 0.3])
    plan = planner.plan(x0, Objective(np.zeros(3), w, action_weights=r))
    expected = riccati_actions(Ad, Bd, np.diag(w), np.diag(r), x0, T)
    assert plan.status == "optimal"
    assert np.max(np.abs(plan.actions - expected)) < 1e-6
    assert np.allclose(plan.states, rollout(model, x0, plan.actions), atol=1e-6)


def test_constrained_double_integrator_matches_independent_qp_solution():
    model = double_integrator()
    T = 12
    problem = PlannerProblem(
        ("x_m", "v_mps"),
        ("acc_mps2",),
        horizon=T,
        state_lower=[-np.inf, -0.5],
        state_upper=[np.inf, 0.5],
        action_lower=[-1.0],
        action_upper=[1.0],
    )
    objective = Objective([1.0, 0.0], [1.0, 0.0], action_weights=[0.01], rate_weights=[0.05])
    planner = SqpPlanner(problem, model, TIGHT)
    x0 = np.array([0.0, 0.2])
    plan = planner.plan(x0, objective)

    # independent: the same QP condensed onto the actions, solved by SLSQP
    def cost(a):
        X = rollout(model, x0, a[:, None])
        da = np.diff(np.concatenate([[0.0], a]))
        return np.sum((X[1:, 0] - 1.0) ** 2) + 0.01 * np.sum(a**2) + 0.05 * np.sum(da**2)

    cons = [
        {"type": "ineq", "fun": lambda a: 0.5 - rollout(model, x0, a[:, None])[1:, 1]},
        {"type": "ineq", "fun": lambda a: 0.5 + rollout(model, x0, a[:, None])[1:, 1]},
    ]
    ref = minimize(
        cost,
        np.zeros(T),
        method="SLSQP",
        bounds=[(-1, 1)] * T,
        constraints=cons,
        options={"ftol": 1e-15, "maxiter": 1000},
    )
    assert ref.success
    assert np.max(np.abs(plan.actions[:, 0] - ref.x)) < 1e-4
    assert cost(plan.actions[:, 0]) <= ref.fun + 1e-8
    assert np.all(np.abs(plan.states[1:, 1]) <= 0.5 + 1e-6)
    assert np.all(np.abs(plan.actions) <= 1.0 + 1e-6)
    assert np.any(np.isclose(np.abs(plan.states[1:, 1]), 0.5, atol=1e-6))  # the box is active


def test_cartpole_sqp_converges_and_keeps_constraints():
    model = CartPoleModel()
    planner = SqpPlanner(cartpole_problem(), model)
    objective = cartpole_objective()
    x = np.array([0.8, 0.0, np.deg2rad(8.0), 0.0])
    statuses = []
    for _ in range(200):
        plan = planner.plan(x, objective)
        statuses.append(plan.status)
        x = model.predict(x[None], plan.action[None])[0]
        assert abs(x[0]) < 2.4 and abs(x[2]) < np.deg2rad(12.0)
    assert abs(x[0]) < 0.01 and abs(x[2]) < 0.01
    assert statuses.count("fallback") == 0


def speed_box_problem() -> PlannerProblem:
    """The double integrator's speed within +-0.5 m/s and its acceleration within +-1 m/s^2, T = 40."""
    return PlannerProblem(
        ("x_m", "v_mps"),
        ("acc_mps2",),
        horizon=40,
        state_lower=[-np.inf, -0.5],
        state_upper=[np.inf, 0.5],
        action_lower=[-1.0],
        action_upper=[1.0],
    )


def test_start_outside_the_box_gives_relaxed_plan_that_returns_inside():
    model = double_integrator()
    problem = speed_box_problem()
    planner = SqpPlanner(problem, model)
    plan = planner.plan(np.array([0.0, 0.8]), Objective([3.0, 0.0], [1.0, 0.0]))
    assert plan.status == "relaxed" and plan.relaxed_stages >= 1 and plan.violating_stages >= 1
    v = plan.states[1:, 1]
    first_inside = int(np.argmax(v <= 0.5 + 1e-6))
    assert first_inside <= plan.relaxed_stages
    assert np.all(v[first_inside:] <= 0.5 + 1e-6)
    assert np.allclose(plan.states, rollout(model, plan.states[0], plan.actions), atol=1e-6)


def test_after_the_first_block_could_not_stay_inside_the_next_cycles_start_relaxed_and_plan_as_hard_ones():
    """A cycle that had to relax its first block (here: it starts outside the box) leaves the next
    `block` cycles starting with it relaxed; with the exact penalty their plans are those of the
    hard QP (an independent planner's from the same state), in one solve each."""
    model = double_integrator()
    problem = speed_box_problem()
    objective = Objective([3.0, 0.0], [1.0, 0.0])
    planner = SqpPlanner(problem, model, TIGHT)
    assert planner.plan(np.array([0.0, 0.8]), objective).status == "relaxed"
    assert planner._relax_hold == planner.block == 2
    x = np.array([0.1, 0.45])  # inside, accelerating to the bound: the hard QP is feasible, its bound active
    for _ in range(planner.block):
        held = planner.plan(x, objective)
        hard = SqpPlanner(problem, model, TIGHT).plan(x, objective)
        assert held.status == hard.status == "optimal" and held.qp_solves == 1
        assert np.allclose(held.actions, hard.actions, atol=1e-6)
        assert np.max(held.states[1:, 1]) <= 0.5 + 1e-6
        x = held.states[1]
    assert planner._relax_hold == 0


def test_objective_change_takes_effect_next_cycle_without_rebuilding():
    model = double_integrator()
    problem = PlannerProblem(("x_m", "v_mps"), ("acc_mps2",), horizon=50, action_lower=[-1.0], action_upper=[1.0])
    planner = SqpPlanner(problem, model)
    x = np.zeros(2)
    go_right = Objective([2.0, 0.0], [1.0, 0.1])
    planner.plan(x, go_right)
    solver = planner.qp.solver
    for _ in range(3):
        plan = planner.plan(x, go_right)
        x = model.predict(x[None], plan.action[None])[0]
    assert plan.action[0] > 0 and not plan.new_objective
    plan = planner.plan(x, Objective([-2.0, 0.0], [1.0, 0.1]))
    assert plan.new_objective and plan.action[0] < 0 and plan.states[-1, 0] < 0
    assert planner.qp.solver is solver  # same Clarabel instance: data updated, pattern kept


def test_nan_input_is_refused_and_planner_stays_usable():
    model = double_integrator()
    problem = PlannerProblem(("x_m", "v_mps"), ("acc_mps2",), horizon=20, action_lower=[-1.0], action_upper=[1.0])
    planner = SqpPlanner(problem, model)
    objective = Objective([1.0, 0.0], [1.0, 0.0])
    planner.plan(np.zeros(2), objective)
    kept = planner._X
    with pytest.raises(ValueError, match="NaN"):
        planner.plan(np.array([np.nan, 0.0]), objective)
    assert planner._X is kept  # the refused call left the warm start as it was

    class BrokenModel(LinearModel):
        def linearize(self, X, A):
            Fx, Fa, f = super().linearize(X, A)
            f[3, 0] = np.nan
            return Fx, Fa, f

    broken = SqpPlanner(problem, BrokenModel(model.Ad, model.Bd))
    with pytest.raises(ValueError, match="model"):
        broken.plan(np.zeros(2), objective)
    again = planner.plan(np.zeros(2), objective)
    assert again.status == "optimal" and not again.new_objective and np.all(np.isfinite(again.actions))


def test_deadline_and_fallback_plans_satisfy_dynamics_and_bounds():
    model = CartPoleModel()
    problem = cartpole_problem()
    planner = SqpPlanner(problem, model)
    x0 = np.array([0.5, 0.0, 0.05, 0.0])
    plan = planner.plan(x0, Objective(np.zeros(4), [1.0, 0, 0, 0]), deadline_s=0.0)
    assert plan.status == "fallback" and plan.deadline_hit
    for p in (plan, HoverPlanner(problem, model).plan(x0)):
        assert p.status == "fallback"
        assert np.all(p.actions >= -10.0) and np.all(p.actions <= 10.0)
        assert np.allclose(p.states, rollout(model, x0, p.actions))
    # a real budget: the new objective's initial solve stops at the deadline and reports it
    planner.reset()
    timed = planner.plan(x0, Objective(np.zeros(4), [1.0, 0, 0, 0]), deadline_s=0.004)
    assert timed.total_s < 0.05
    assert timed.status != "fallback" or timed.deadline_hit  # a fallback here can only be the deadline
    assert np.all(np.abs(timed.actions) <= 10.0 + 1e-9)


def test_a_cycle_that_raised_does_not_leave_its_objective_behind():
    model = double_integrator()
    problem = PlannerProblem(("x_m", "v_mps"), ("acc_mps2",), horizon=20, action_lower=[-1.0], action_upper=[1.0])
    planner = SqpPlanner(problem, model)
    plus = Objective([1.0, 0.0], [1.0, 0.0])
    assert planner.plan(np.zeros(2), plus).states[-1, 0] > 0

    class NanModel(LinearModel):
        def linearize(self, X, A):
            Fx, Fa, f = super().linearize(X, A)
            return Fx, Fa, f * np.nan

    planner.set_model(NanModel(model.Ad, model.Bd))
    with pytest.raises(ValueError):
        planner.plan(np.zeros(2), Objective([-1.0, 0.0], [1.0, 0.0]))
    planner.set_model(model)
    assert planner.plan(np.zeros(2), plus).states[-1, 0] > 0  # still flying towards +1


def test_a_long_lived_planner_keeps_its_budget_despite_clarabels_clock():
    """Clarabel's `time_limit` clock keeps some time from every earlier solve (Clarabel.rs #233):
    after some thousand solves an uncompensated solver ends every solve with MaxTime at once, which
    lost the cart pole in late episodes. Age the planner's solver, then plan on a budget that the
    real solve fits easily but the accumulated clock does not."""
    model = double_integrator()
    problem = PlannerProblem(("x_m", "v_mps"), ("acc_mps2",), horizon=20, action_lower=[-1.0], action_upper=[1.0])
    planner = SqpPlanner(problem, model)
    objective = Objective([1.0, 0.0], [1.0, 0.0])
    assert planner.plan(np.zeros(2), objective).status == "optimal"
    for _ in range(25_000):
        sol = planner.qp.solver.solve()  # the same solver object, aged as a long flight ages it
    real_solve_s = 1e-3  # generous: this QP solves in about 0.1 ms
    assert sol.solve_time > 3 * real_solve_s, "Clarabel's clock no longer accumulates: the compensation can go"
    statuses = []
    for _ in range(20):
        planner.reset()
        statuses.append(planner.plan(np.zeros(2), objective, deadline_s=3 * real_solve_s).status)
    assert statuses.count("optimal") >= 15, statuses


def test_one_preempted_fallback_does_not_make_the_next_cycles_fall_back():
    """The budget keeps time free for a fallback rollout, measured on earlier fallbacks. One rollout
    the computer preempted (0.2 s here) once made that reserve larger than the budget, and every
    cycle after it fell back: on a loaded machine, 10 fallbacks in a row and a safety hold."""
    time_s = __import__("time")

    class PreemptedOnce(LinearModel):
        slow = True

        def rollout(self, x0, A, disturbance=None):
            if self.slow:
                self.slow = False
                time_s.sleep(0.2)  # the computer was busy elsewhere during this rollout
            return rollout(LinearModel(self.Ad, self.Bd), x0, A, disturbance)

    base = double_integrator()
    model = PreemptedOnce(base.Ad, base.Bd)
    problem = PlannerProblem(("x_m", "v_mps"), ("acc_mps2",), horizon=20, action_lower=[-1.0], action_upper=[1.0])
    planner = SqpPlanner(problem, model)
    objective = Objective([1.0, 0.0], [1.0, 0.0])
    assert planner.plan(np.zeros(2), objective, deadline_s=0.0).status == "fallback"  # the preempted one
    statuses = [planner.plan(np.zeros(2), objective, deadline_s=0.05).status for _ in range(5)]
    assert statuses == ["optimal"] * 5, statuses  # this QP solves in about 1 ms


def planar_double_integrator(dt=0.1):
    """States x, y, vx, vy; actions ax, ay."""
    Ad = np.eye(4)
    Ad[0, 2] = Ad[1, 3] = dt
    Bd = np.zeros((4, 2))
    Bd[0, 0] = Bd[1, 1] = 0.5 * dt**2
    Bd[2, 0] = Bd[3, 1] = dt
    return LinearModel(Ad, Bd)


def test_a_speed_cone_matches_an_independent_solution_and_holds_the_norm_not_the_box():
    """|(vx, vy)| <= 0.5 as a second-order cone, towards a diagonal target: the same problem with the
    norm as a nonlinear constraint, solved by SLSQP, agrees; the per-axis box lets |v| reach 0.5 sqrt 2."""
    model, T = planar_double_integrator(), 15
    names, actions = ("x_m", "y_m", "vx_mps", "vy_mps"), ("ax_mps2", "ay_mps2")
    limits = dict(action_lower=[-2.0, -2.0], action_upper=[2.0, 2.0])
    cone = PlannerProblem(names, actions, horizon=T, speed_cone=("vx_mps", "vy_mps"), speed_cone_limit=0.5, **limits)
    box = PlannerProblem(names, actions, horizon=T, state_lower=[-np.inf] * 2 + [-0.5] * 2,
                         state_upper=[np.inf] * 2 + [0.5] * 2, **limits)  # fmt: skip
    objective = Objective([2.0, 2.0, 0, 0], [1.0, 1.0, 0, 0], action_weights=[0.01, 0.01], rate_weights=[0.05, 0.05])
    x0 = np.zeros(4)
    plan = SqpPlanner(cone, model, TIGHT).plan(x0, objective)
    speeds = np.hypot(plan.states[1:, 2], plan.states[1:, 3])
    assert plan.status == "optimal" and speeds.max() <= 0.5 + 1e-6 and speeds.max() > 0.5 - 1e-4  # active
    boxed = SqpPlanner(box, model, TIGHT).plan(x0, objective)
    assert np.hypot(boxed.states[1:, 2], boxed.states[1:, 3]).max() > 0.69  # the box's corner, 0.707

    def cost(a):
        A = a.reshape(T, 2)
        X = rollout(model, x0, A)
        dA = np.diff(np.vstack([np.zeros(2), A]), axis=0)
        return np.sum((X[1:, :2] - 2.0) ** 2) + 0.01 * np.sum(A**2) + 0.05 * np.sum(dA**2)

    def norm_slack(a):
        X = rollout(model, x0, a.reshape(T, 2))
        return 0.25 - X[1:, 2] ** 2 - X[1:, 3] ** 2

    ref = minimize(
        cost,
        np.zeros(2 * T),
        method="SLSQP",
        bounds=[(-2, 2)] * (2 * T),
        constraints=[{"type": "ineq", "fun": norm_slack}],
        options={"ftol": 1e-14, "maxiter": 2000},
    )
    assert ref.success
    assert np.max(np.abs(plan.actions.ravel() - ref.x)) < 1e-3
    assert cost(plan.actions.ravel()) <= ref.fun + 1e-6


def test_a_start_outside_the_speed_cone_is_relaxed_and_returns_inside():
    model, T = planar_double_integrator(), 20
    names, actions = ("x_m", "y_m", "vx_mps", "vy_mps"), ("ax_mps2", "ay_mps2")
    problem = PlannerProblem(names, actions, horizon=T, speed_cone=("vx_mps", "vy_mps"), speed_cone_limit=0.5,
                             action_lower=[-1.0, -1.0], action_upper=[1.0, 1.0])  # fmt: skip
    plan = SqpPlanner(problem, model).plan(np.array([0, 0, 0.6, 0.6]), Objective(np.zeros(4), [1.0, 1.0, 0, 0]))
    speeds = np.hypot(plan.states[:, 2], plan.states[:, 3])
    assert plan.status in ("relaxed", "optimal") and speeds[0] > 0.8
    assert speeds[-5:].max() <= 0.5 + 1e-4  # back inside once the actions can get it there
    with pytest.raises(ValueError, match="speed_cone"):
        PlannerProblem(names, actions, speed_cone=("vx_mps", "vz_mps"), speed_cone_limit=0.5)


class DelayedDoubleIntegrator(LinearModel):
    """The double integrator driven by the action of the step before, carried as the state
    acc_prev_mps2 (x_{t+1}[acc_prev] = a_t: a delay, as the quadrotor's target history)."""

    names = ("x_m", "v_mps", "acc_prev_mps2")

    def __init__(self, dt=0.1, with_layout=True):
        super().__init__([[1.0, dt, 0.5 * dt**2], [0.0, 1.0, dt], [0.0, 0.0, 0.0]], [[0.0], [0.0], [1.0]])
        if with_layout:
            joint = self.names + ("acc_mps2",)
            self.layout = type(
                "Layout",
                (),
                {"state_names": self.names, "delays": (("acc_prev_mps2", "acc_mps2"),), "index": joint.index},
            )()


def test_a_delayed_state_out_of_the_qp_gives_the_plan_of_the_full_qp():
    """The planner takes the delayed state out of the QP (its step is the previous action's); the same
    problem with the delay as an ordinary row of the dynamics (no layout) is the reference."""
    T = 15
    problem = PlannerProblem(
        DelayedDoubleIntegrator.names,
        ("acc_mps2",),
        horizon=T,
        state_lower=[-np.inf, -0.5, -np.inf],
        state_upper=[np.inf, 0.5, np.inf],
        action_lower=[-1.0],
        action_upper=[1.0],
    )
    objective = Objective([1.0, 0.0, 0.0], [1.0, 0.0, 0.0], action_weights=[0.01], rate_weights=[0.05])
    x0 = np.array([0.0, 0.2, 0.7])  # the action of the step before: 0.7 m/s^2, still acting
    eliminated = SqpPlanner(problem, DelayedDoubleIntegrator(), TIGHT)
    full = SqpPlanner(problem, DelayedDoubleIntegrator(with_layout=False), TIGHT)
    assert eliminated.qp.nx == T * (2 + 1) and full.qp.nx == T * (3 + 1)
    a, b = eliminated.plan(x0, objective), full.plan(x0, objective)
    assert a.status == b.status == "optimal"
    assert np.max(np.abs(a.actions - b.actions)) < 1e-6
    assert np.max(np.abs(a.states - b.states)) < 1e-6
    np.testing.assert_allclose(a.states[1:, 2], a.actions[:, 0], atol=1e-12)  # the delay holds exactly
    assert np.any(np.isclose(np.abs(a.states[1:, 1]), 0.5, atol=1e-6))  # the box is active
    for _ in range(3):  # warm-started cycles too
        x0 = a.states[1]
        a, b = eliminated.plan(x0, objective), full.plan(x0, objective)
        assert np.max(np.abs(a.actions - b.actions)) < 1e-6


def test_a_delayed_state_cannot_be_bounded_or_weighted():
    model = DelayedDoubleIntegrator()
    bounded = PlannerProblem(model.names, ("acc_mps2",), horizon=5, state_upper=[np.inf, np.inf, 1.0])
    with pytest.raises(ValueError, match="cannot be bounded"):
        SqpPlanner(bounded, model)
    planner = SqpPlanner(PlannerProblem(model.names, ("acc_mps2",), horizon=5), model)
    with pytest.raises(ValueError, match="cannot carry a state weight"):
        planner.plan(np.zeros(3), Objective([0.0, 0.0, 0.0], [1.0, 0.0, 1.0]))


BLOCKS = PlannerSettings(
    qp_tol=1e-10, qp_gap_tol=1e-10, step_tol=1e-10, defect_tol=1e-12, qp_max_iter=100,
    blocks_after_step=5, block_steps=3,
)  # fmt: skip


def blocked_reference(model, x0, steps, w, w_T, r, s, v_max, a_max):
    """The condensed problem solved independently: one action per stage held over its steps (SLSQP
    over those), the state cost and the speed bound at each stage's end (the cost weighted by its
    steps), the action and rate costs on every step."""
    steps = np.asarray(steps)
    ends = np.cumsum(steps)
    W = steps[:, None] * w
    W[-1] = (steps[-1] - 1) * w + w_T

    def traj(u):
        return rollout(model, x0, np.repeat(u, steps)[:, None])

    def cost(u):
        a = np.repeat(u, steps)
        X = traj(u)[ends]
        return (
            np.sum(W * (X - np.array([1.0] + [0.0] * (len(x0) - 1))) ** 2)
            + r * np.sum(a**2)
            + s * np.sum(np.diff(np.concatenate([[0.0], a])) ** 2)
        )

    cons = [{"type": "ineq", "fun": lambda u: v_max - np.abs(traj(u)[ends][:, 1])}]
    ref = minimize(cost, np.zeros(len(steps)), method="SLSQP", bounds=[(-a_max, a_max)] * len(steps),
                   constraints=cons, options={"ftol": 1e-15, "maxiter": 2000})  # fmt: skip
    assert ref.success
    return np.repeat(ref.x, steps), cost


class TwoStepDelayDoubleIntegrator(LinearModel):
    """The double integrator driven by the mean of the two actions before (two delayed copies,
    a target history of two steps: the quadrotor's layout)."""

    names = ("x_m", "v_mps", "acc_1_mps2", "acc_2_mps2")

    def __init__(self, dt=0.1, with_layout=True):
        h = 0.5 * dt
        Ad = [[1.0, dt, 0.5 * h * dt, 0.5 * h * dt], [0.0, 1.0, h, h], [0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]]
        super().__init__(Ad, [[0.0], [0.0], [1.0], [0.0]])
        if with_layout:
            joint = self.names + ("acc_mps2",)
            delays = (("acc_1_mps2", "acc_mps2"), ("acc_2_mps2", "acc_1_mps2"))
            self.layout = type("Layout", (), {"state_names": self.names, "delays": delays, "index": joint.index})()


@pytest.mark.parametrize("model_cls", [LinearModel, TwoStepDelayDoubleIntegrator])
def test_condensed_blocks_give_the_plan_of_an_independent_solution_of_the_blocked_problem(model_cls):
    """Blocks of 3 steps after 5 single ones (PlannerSettings.blocks_after_step): the plan is the
    blocked problem's optimum (SLSQP over one action per stage), every step of it follows the model,
    and the speed bound holds at every stage's end. With the target history out of the QP, its two
    copies of one block's action share one column."""
    if model_cls is LinearModel:
        model, p = double_integrator(), 2
        names = ("x_m", "v_mps")
    else:
        model, p = TwoStepDelayDoubleIntegrator(), 4
        names = TwoStepDelayDoubleIntegrator.names
    T, v_max, a_max = 20, 0.3, 1.0
    w = np.array([1.0] + [0.0] * (p - 1))
    problem = PlannerProblem(
        names, ("acc_mps2",), horizon=T, state_lower=[-np.inf, -v_max] + [-np.inf] * (p - 2),
        state_upper=[np.inf, v_max] + [np.inf] * (p - 2), action_lower=[-a_max], action_upper=[a_max],
    )  # fmt: skip
    objective = Objective([1.0] + [0.0] * (p - 1), w, terminal_weights=5 * w, action_weights=[0.01],
                          rate_weights=[0.05])  # fmt: skip
    planner = SqpPlanner(problem, model, BLOCKS)
    assert planner.stage_steps == (1,) * 5 + (3,) * 5 and planner.qp.T == 10
    x0 = np.zeros(p)
    x0[1] = 0.1
    plan = planner.plan(x0, objective)
    expected, cost = blocked_reference(model, x0, planner.stage_steps, w, 5 * w, 0.01, 0.05, v_max, a_max)
    assert plan.status == "optimal"
    assert np.max(np.abs(plan.actions[:, 0] - expected)) < 1e-4
    np.testing.assert_allclose(plan.states, rollout(model, x0, plan.actions), atol=1e-6)  # inner steps too
    ends = np.cumsum(planner.stage_steps)
    assert np.all(np.abs(plan.states[ends, 1]) <= v_max + 1e-6)
    assert np.any(np.isclose(np.abs(plan.states[ends, 1]), v_max, atol=1e-6))  # the bound is active
    if model_cls is TwoStepDelayDoubleIntegrator:  # the same problem with the delays as ordinary rows
        full = SqpPlanner(problem, TwoStepDelayDoubleIntegrator(with_layout=False), BLOCKS)
        assert planner.qp.nx == 10 * (2 + 1) and full.qp.nx == 10 * (4 + 1)
        np.testing.assert_allclose(full.plan(x0, objective).actions, plan.actions, atol=1e-6)
    for _ in range(3):  # warm-started, shifted cycles: the blocks no longer line up with the old plan
        x0 = plan.states[1]
        plan = planner.plan(x0, objective)
        np.testing.assert_allclose(plan.states, rollout(model, x0, plan.actions), atol=1e-6)
        assert np.all(np.abs(plan.states[ends, 1]) <= v_max + 1e-6)


def test_blocks_must_leave_the_relaxed_stages_single():
    settings = PlannerSettings(blocks_after_step=5)
    assert settings.stage_steps(12) == (1,) * 5 + (3, 3, 1)
    problem = PlannerProblem(("x_m", "v_mps"), ("acc_mps2",), horizon=100)
    with pytest.raises(ValueError, match="relaxed stages"):
        SqpPlanner(problem, double_integrator(), settings)  # 10 relaxed stages at most, 5 single
    with pytest.raises(ValueError, match="blocks_after_step"):
        PlannerSettings(blocks_after_step=-1)
