"""`autopilot train`: fit a dynamics model from data files and report its accuracy."""

from __future__ import annotations

import time

import numpy as np

from autopilot.learning.dataset import EPISODE_COLUMN, load_table, transitions
from autopilot.learning.dynamics import train_dynamics
from autopilot.learning.fitc import FitcSettings
from autopilot.learning.model_file import save_model
from autopilot.learning.validation import format_rmse_table, multistep_rmse, split_episodes
from autopilot.progress import Progress


def concat_tables(tables: list[dict]) -> dict:
    """Stack tables row-wise; each file's episodes stay apart (episode ids are offset)."""
    names = set(tables[0])
    for t in tables[1:]:
        names &= set(t)
    out, offset = {n: [] for n in names if n != EPISODE_COLUMN}, 0.0
    episodes = []
    for t in tables:
        length = len(next(iter(t.values())))
        ep = t.get(EPISODE_COLUMN, np.zeros(length))
        episodes.append(ep - ep.min() + offset)
        offset = episodes[-1].max() + 1.0
        for n in out:
            out[n].append(t[n])
    table = {n: np.concatenate(v) for n, v in out.items()}
    table[EPISODE_COLUMN] = np.concatenate(episodes)
    return table


def run_train(args) -> None:
    from autopilot.cli import load_layout_arg

    layout = load_layout_arg(args)
    if not 0.0 <= args.holdout < 1.0:
        raise ValueError(f"--holdout must be in [0, 1), got {args.holdout}")
    table = concat_tables([load_table(p) for p in args.data])
    n_rows = len(table[EPISODE_COLUMN])
    cut = int(round(n_rows * (1.0 - args.holdout)))
    train_part = {k: v[:cut] for k, v in table.items()}
    held_part = {k: v[cut:] for k, v in table.items()}
    X, A, Xn = transitions(train_part, layout)
    settings = FitcSettings(num_inducing=args.inducing, num_restarts=args.restarts, seed=args.seed)
    print(f"training on {len(X)} transitions from {len(args.data)} file(s); {n_rows - cut} rows held out")
    t0 = time.perf_counter()
    with Progress(len(layout.learned), "training GP for") as bar:
        model = train_dynamics(layout, X, A, Xn, settings, progress=lambda i, n, s: bar.update(s))
    path = save_model(model, args.out)
    print(f"trained in {time.perf_counter() - t0:.1f} s; wrote {path}")
    for r, gp in zip(layout.learned, model.gps):
        failed = gp.info.restarts_failed if gp.info else 0
        print(f"  d({r.state})/dt: {len(r.inputs)} inputs, noise std {gp.noise_std:.3g}, {failed} failed restarts")
    if n_rows - cut >= 2:
        S, U = split_episodes(held_part, layout.state_names, layout.action_names)
        print("held-out open-loop RMSE after k steps:")
        print(format_rmse_table(multistep_rmse(model, S, U)))
