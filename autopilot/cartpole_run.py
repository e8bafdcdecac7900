"""One run of the extended cart pole experiment: the RL-RCO agent over several episodes."""

from __future__ import annotations

import numpy as np

from autopilot.agent import AgentSettings, RlRcoAgent
from autopilot.control.presets import cartpole_objective, cartpole_problem
from autopilot.control.problem import PlannerSettings
from autopilot.learning.presets import cartpole_layout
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
        from autopilot.demo import random_force_episodes
        from autopilot.learning.validation import multistep_rmse

        agent.learn()  # the model of everything seen, including the last episode
        S, U = random_force_episodes(CartPoleEnv(), 10, seed=10_000 + seed)
        record["rmse"] = {str(h): v for h, v in multistep_rmse(agent.model, S, U, (1, 10, 25)).items()}
    return record
