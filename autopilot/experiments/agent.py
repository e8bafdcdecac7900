"""The RL-RCO agent (Algorithm 1): learn models between episodes, plan in real time within them.

For each episode: learn the dynamics models on all data gathered so far with (6), then, every
step, plan with the SQP planner through the learned model and apply the first action. Episode 0
is a bootstrap with sinusoid actions (the paper caps it to 30 interactions). The agent talks to
its environment only through the Gymnasium-shaped `reset(seed=...)` / `step(action)` interface,
so the same agent flies any system for which it is given a dynamics layout, a problem and an
objective.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from autopilot.control.problem import Objective, PlannerProblem, PlannerSettings
from autopilot.control.sqp import SqpPlanner
from autopilot.learning.dynamics import DynamicsLayout, DynamicsModel, train_dynamics
from autopilot.learning.fitc import FitcSettings
from autopilot.outcomes import PlanStatus


@dataclass(frozen=True)
class AgentSettings:
    """How the agent learns and acts."""

    bootstrap_steps: int = 30  # interactions of the sinusoid bootstrap episode (the paper's 30)
    bootstrap_amplitude: float = 0.5  # sinusoid amplitude, as a fraction of the action bound
    fitc: FitcSettings = FitcSettings()  # m = min(40, n), ARD, 10 restarts
    planner: PlannerSettings = PlannerSettings()  # 4 linearizations per step
    deadline_s: float | None = None  # planning budget per step (None: no limit)
    seed: int = 0  # seeds the bootstrap and the GP training

    def __post_init__(self) -> None:
        if self.bootstrap_steps < 2:
            raise ValueError("bootstrap_steps must be >= 2 (one transition at least)")


@dataclass
class EpisodeResult:
    """What one episode did."""

    episode: int
    steps: int
    failed: bool  # terminated by a constraint violation
    final_state: NDArray
    total_reward: float
    plan_s: list[float] = field(default_factory=list)  # planning time of each step
    statuses: dict[str, int] = field(default_factory=dict)
    fallback_reasons: dict[str, int] = field(default_factory=dict)  # the planner's message, counted
    learn_s: float = 0.0  # time spent learning before this episode


class RlRcoAgent:
    """Model-based RL with real-time constrained optimization (Andersson et al. 2015)."""

    def __init__(
        self, layout: DynamicsLayout, problem: PlannerProblem, objective: Objective, settings: AgentSettings
    ) -> None:
        if layout.state_names != problem.state_names or layout.action_names != problem.action_names:
            raise ValueError("the dynamics layout and the planning problem must name the same states and actions")
        self.layout, self.problem, self.objective, self.settings = layout, problem, objective, settings
        self.model: DynamicsModel | None = None
        self.planner: SqpPlanner | None = None
        self._X: list[NDArray] = []
        self._A: list[NDArray] = []
        self._Xn: list[NDArray] = []
        self.episodes = 0

    @property
    def num_transitions(self) -> int:
        return len(self._X)

    def record(self, x: NDArray, a: NDArray, x_next: NDArray) -> None:
        """Add one transition (x_t, a_t) -> x_{t+1} to the history H."""
        self._X.append(np.asarray(x, float))
        self._A.append(np.asarray(a, float))
        self._Xn.append(np.asarray(x_next, float))

    def learn(self) -> float:
        """Algorithm 1 line 2: learn the models on all data so far; returns the time it took."""
        t = time.perf_counter()
        fitc = FitcSettings(**{**self.settings.fitc.__dict__, "seed": self.settings.seed + self.episodes})
        self.model = train_dynamics(self.layout, np.array(self._X), np.array(self._A), np.array(self._Xn), fitc)
        if self.planner is None:
            self.planner = SqpPlanner(self.problem, self.model, self.settings.planner)
        else:
            self.planner.set_model(self.model)
        return time.perf_counter() - t

    def bootstrap_episode(self, env, seed: int | None = None) -> EpisodeResult:
        """Episode 0: sinusoid actions for at most `bootstrap_steps` interactions."""
        rng = np.random.default_rng(self.settings.seed)
        lo, hi = self.problem.action_lower, self.problem.action_upper
        amp = self.settings.bootstrap_amplitude * np.where(np.isfinite(hi - lo), (hi - lo) / 2, 1.0)
        omega = rng.uniform(2.0, 8.0, self.problem.q)
        phase = rng.uniform(0, 2 * np.pi, self.problem.q)
        result = EpisodeResult(self.episodes, 0, False, None, 0.0)
        sinusoid = lambda t, x: amp * np.sin(omega * t * self.problem.dt_s + phase)  # noqa: E731
        return self._episode(env, seed, sinusoid, result, self.settings.bootstrap_steps)

    def run_episode(self, env, seed: int | None = None) -> EpisodeResult:
        """Algorithm 1 lines 2-15: learn, then plan and act every step until the episode ends."""
        learn_s = self.learn()
        self.planner.reset()
        result = EpisodeResult(self.episodes, 0, False, None, 0.0, learn_s=learn_s)

        def act(t: int, x: NDArray) -> NDArray:
            plan = self.planner.plan(x, self.objective, deadline_s=self.settings.deadline_s)
            result.plan_s.append(plan.total_s)
            result.statuses[plan.status] = result.statuses.get(plan.status, 0) + 1
            if plan.status == PlanStatus.FALLBACK:
                result.fallback_reasons[plan.message] = result.fallback_reasons.get(plan.message, 0) + 1
            return plan.action

        return self._episode(env, seed, act, result, None)

    def _episode(self, env, seed, policy, result: EpisodeResult, max_steps: int | None) -> EpisodeResult:
        """Run `policy(t, x) -> a` in `env` until it terminates, truncates or `max_steps` pass,
        recording every transition."""
        x, _ = env.reset(seed=seed)
        while max_steps is None or result.steps < max_steps:
            a = policy(result.steps, x)
            x_next, reward, terminated, truncated, _ = env.step(a)
            self.record(x, a, x_next)
            result.steps += 1
            result.total_reward += reward
            x = x_next
            if terminated or truncated:
                result.failed = terminated
                break
        result.final_state = x
        self.episodes += 1
        return result
