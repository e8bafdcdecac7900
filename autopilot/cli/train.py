"""`autopilot train`: fit a dynamics model from data files and report its accuracy."""

from __future__ import annotations

import json
import time
from pathlib import Path


def add_parser(sub) -> list[str]:
    train = sub.add_parser(
        "train",
        help="train a GP dynamics model from data files",
        description="Train a dynamics model (one FITC GP per learned rate) from tables of named columns "
        "(.npz of 1-D arrays or .csv with a header), one row per time step, an optional 'episode' column, "
        "or from flight logs (.mcap of the companion, .tlog). "
        "Column names are the layout's state and action names. Writes a portable .npz model and prints "
        "a validation report (multi-step prediction error on the held-out last part of the data).",
    )
    train.add_argument("data", nargs="+", type=Path, help="data files (.npz, .csv, .mcap or .tlog)")
    train.add_argument("--out", type=Path, required=True, help="model file to write (.npz)")
    group = train.add_mutually_exclusive_group()
    group.add_argument("--preset", default="cartpole", help="layout preset: cartpole, cartpole-manual, quadrotor")
    group.add_argument(
        "--layout", type=Path, help="layout JSON file (state_names, action_names, dt_s, learned, kinematics)"
    )
    train.add_argument("--inducing", type=int, default=None, help="inducing inputs m (default min(40, n))")
    train.add_argument("--restarts", type=int, default=10, help="random restarts (default 10)")
    train.add_argument(
        "--holdout", type=float, default=0.2, help="fraction of rows held out for validation (default 0.2)"
    )
    train.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    return ["train"]


def load_layout_arg(args):
    """The layout named by --preset or read from --layout."""
    from autopilot.learning.dynamics import DynamicsLayout
    from autopilot.learning.presets import PRESETS

    if args.layout is not None:
        try:
            return DynamicsLayout.from_dict(json.loads(args.layout.read_text()))
        except (OSError, json.JSONDecodeError, KeyError, TypeError) as e:
            raise ValueError(f"{args.layout}: not a valid layout file: {e}") from None
    if args.preset not in PRESETS:
        raise ValueError(f"unknown preset {args.preset!r}; choose from {sorted(PRESETS)}")
    return PRESETS[args.preset]()


def run(args) -> int:
    from autopilot.companion.training import load_training_table
    from autopilot.experiments.progress import Progress
    from autopilot.learning.dataset import EPISODE_COLUMN, concat_tables, transitions
    from autopilot.learning.dynamics import train_dynamics
    from autopilot.learning.fitc import FitcSettings
    from autopilot.learning.model_file import save_model
    from autopilot.learning.validation import format_rmse_table, multistep_rmse, split_episodes

    layout = load_layout_arg(args)
    if not 0.0 <= args.holdout < 1.0:
        raise ValueError(f"--holdout must be in [0, 1), got {args.holdout}")
    table = concat_tables([load_training_table(p) for p in args.data])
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
    return 0
