"""The extended cart pole experiment: one run of the RL-RCO agent over several episodes, and
episodes of random forces to validate a learned model on."""

from __future__ import annotations

import numpy as np

from autopilot.control.presets import cartpole_objective, cartpole_problem
from autopilot.control.problem import PlannerSettings
from autopilot.experiments.agent import AgentSettings, RlRcoAgent
from autopilot.learning.presets import cartpole_layout
from autopilot.learning.validation import multistep_rmse
from sim.cartpole import CartPoleEnv, CartPoleParams


def run_cartpole(
    selection: str,
    episodes: int,
    seed: int,
    deadline_s: float | None = 0.02,
    target_x_m: float = 0.0,
    validate: bool = False,
) -> dict:
    """Bootstrap episode, then `episodes` learning episodes; returns a JSON-ready record.

    With `validate`, the final model's open-loop k-step RMSE on 10 held-out episodes of random
    forces is added as `rmse`.

    Episode e of run `seed` starts from the state drawn with seed 1000 * seed + e, so both
    variable-selection modes see the same starts.
    """
    env = CartPoleEnv(CartPoleParams(target_x_m=target_x_m))
    agent = RlRcoAgent(
        cartpole_layout(selection),
        cartpole_problem(),
        cartpole_objective(target_x_m),
        AgentSettings(deadline_s=deadline_s, seed=seed, planner=PlannerSettings(relax_shortcut=True)),
    )
    boot = agent.bootstrap_episode(env, seed=1000 * seed)
    record = {"selection": selection, "seed": seed, "bootstrap_steps": boot.steps, "episodes": []}
    for e in range(1, episodes + 1):
        r = agent.run_episode(env, seed=1000 * seed + e)
        plan_ms = np.array(r.plan_s) * 1e3
        record["episodes"].append(
            {
                "episode": e,
                "steps": r.steps,
                "success": bool(not r.failed and r.steps == env.params.max_steps),
                "final_distance_m": float(abs(r.final_state[0] - target_x_m)),
                "total_reward": r.total_reward,
                "learn_s": r.learn_s,
                "plan_ms_median": float(np.median(plan_ms)),
                "plan_ms_p99": float(np.percentile(plan_ms, 99)),
                "plan_ms_max": float(plan_ms.max()),
                "plan_ms": plan_ms.round(3).tolist(),
                "statuses": r.statuses,
                "fallback_reasons": r.fallback_reasons,
                "transitions": agent.num_transitions,
            }
        )
    if validate:
        agent.learn()  # the model of everything seen, including the last episode
        S, U = random_force_episodes(CartPoleEnv(), 10, seed=10_000 + seed)
        record["rmse"] = {str(h): v for h, v in multistep_rmse(agent.model, S, U, (1, 10, 25)).items()}
    return record


def random_force_episodes(env: CartPoleEnv, episodes: int, seed: int) -> tuple[list, list]:
    """Run `episodes` episodes with smooth random forces (two sinusoids plus noise, like a
    bootstrap episode); returns per-episode states [L+1, 4] and actions [L+1, 1] (last unused)."""
    rng = np.random.default_rng(seed)
    states, actions = [], []
    for e in range(episodes):
        x, _ = env.reset(seed=seed * 1000 + e)
        amp, w, phase = rng.uniform(2, 10, 2), rng.uniform(1, 8, 2), rng.uniform(0, 2 * np.pi, 2)
        S, U = [x], []
        for t in range(env.params.max_steps):
            ts = t * env.params.dt_s
            force = float(np.clip((amp * np.sin(w * ts + phase)).sum() + rng.normal(0, 1), -10, 10))
            U.append([force])
            x, _, terminated, truncated, _ = env.step([force])
            S.append(x)
            if terminated or truncated:
                break
        U.append([0.0])
        states.append(np.array(S))
        actions.append(np.array(U))
    return states, actions
