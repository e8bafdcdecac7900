"""`autopilot demo`: the most complete thing the project does so far.

Now: collect cart pole data with random smooth forces, learn its dynamics as FITC GPs (ARD,
m = 40, 10 restarts) and report the multi-step prediction accuracy on held-out episodes.
"""

from __future__ import annotations

import json
import time

import numpy as np

from autopilot.learning.dynamics import train_dynamics
from autopilot.learning.fitc import FitcSettings
from autopilot.learning.presets import cartpole_layout
from autopilot.learning.validation import format_rmse_table, multistep_rmse
from autopilot.progress import Progress
from sim.cartpole import CartPoleEnv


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


def run_demo(episodes: int = 40, holdout: int = 10, seed: int = 0, as_json: bool = False) -> dict:
    layout = cartpole_layout("ard")
    env = CartPoleEnv()
    states, actions = random_force_episodes(env, episodes + holdout, seed)
    train_S, train_U = states[:episodes], actions[:episodes]
    X = np.concatenate([S[:-1] for S in train_S])
    A = np.concatenate([U[:-1] for U in train_U])
    Xn = np.concatenate([S[1:] for S in train_S])
    print(f"collected {len(X)} cart pole transitions in {episodes} episodes (+{holdout} held out)")
    t0 = time.perf_counter()
    with Progress(len(layout.learned), "training GP for") as bar:
        model = train_dynamics(layout, X, A, Xn, FitcSettings(seed=seed), progress=lambda i, n, s: bar.update(s))
    train_s = time.perf_counter() - t0
    rmse = multistep_rmse(model, states[episodes:], actions[episodes:], horizons=(1, 10, 25))
    print(f"trained {len(model.gps)} FITC GPs (m = 40, ARD, 10 restarts) in {train_s:.1f} s")
    for r, gp in zip(layout.learned, model.gps):
        ls = ", ".join(f"{n}={v:.3g}" for n, v in zip(r.inputs, gp.lengthscales))
        print(f"  d({r.state})/dt: noise std {gp.noise_std:.3g}, length-scales {ls}")
    print("held-out open-loop RMSE after k steps (0.02 s each):")
    print(format_rmse_table(rmse))
    result = {"train_transitions": int(len(X)), "train_s": train_s, "rmse": rmse}
    if as_json:
        print(json.dumps(result))
    return result
