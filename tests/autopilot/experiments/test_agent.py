import numpy as np
import pytest

from autopilot.control.presets import cartpole_objective, cartpole_problem, quadrotor_problem
from autopilot.experiments.agent import AgentSettings, RlRcoAgent
from autopilot.experiments.cartpole import run_cartpole
from autopilot.learning.fitc import FitcSettings
from autopilot.learning.presets import cartpole_layout
from sim.cartpole import CartPoleEnv


class CountingEnv:
    """A Gymnasium-shaped wrapper that records every call the agent makes."""

    def __init__(self):
        self.env, self.calls = CartPoleEnv(), []

    def reset(self, *, seed=None):
        self.calls.append("reset")
        return self.env.reset(seed=seed)

    def step(self, action):
        self.calls.append("step")
        return self.env.step(action)


def test_agent_completes_an_episode_by_its_third_learning_episode_through_the_gym_interface():
    env = CountingEnv()
    settings = AgentSettings(seed=1, fitc=FitcSettings(num_restarts=3))
    agent = RlRcoAgent(cartpole_layout("ard"), cartpole_problem(), cartpole_objective(), settings)
    boot = agent.bootstrap_episode(env, seed=10)
    assert boot.steps <= 30 and agent.num_transitions == boot.steps
    results = [agent.run_episode(env, seed=10 + e) for e in range(1, 4)]
    assert set(env.calls) == {"reset", "step"}
    assert any(not r.failed and r.steps == 200 for r in results)
    assert agent.num_transitions == boot.steps + sum(r.steps for r in results)


def test_seeds_reproduce():
    def run():
        settings = AgentSettings(seed=5, fitc=FitcSettings(num_restarts=2))  # no deadline: no timing in the loop
        agent = RlRcoAgent(cartpole_layout("manual"), cartpole_problem(), cartpole_objective(), settings)
        env = CartPoleEnv()
        agent.bootstrap_episode(env, seed=50)
        r = agent.run_episode(env, seed=51)
        return r.steps, r.final_state

    (steps_a, x_a), (steps_b, x_b) = run(), run()
    assert steps_a == steps_b and np.array_equal(x_a, x_b)


def test_run_record_is_json_ready_and_uses_the_same_starts_for_both_modes():
    a = run_cartpole("manual", 1, seed=3)
    b = run_cartpole("ard", 1, seed=3)
    ep = a["episodes"][0]
    assert set(ep) >= {"success", "final_distance_m", "plan_ms_p99", "learn_s", "steps"}
    assert a["bootstrap_steps"] == b["bootstrap_steps"]
    assert len(ep["plan_ms"]) == ep["steps"]


def test_mismatched_layout_and_problem_are_refused():
    with pytest.raises(ValueError, match="same states"):
        RlRcoAgent(cartpole_layout(), quadrotor_problem(), cartpole_objective(), AgentSettings())
    with pytest.raises(ValueError):
        AgentSettings(bootstrap_steps=1)
    assert np.isfinite(AgentSettings().planner.num_linearizations)
