"""`autopilot train`: fit a dynamics model from data files and report its accuracy."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

MIN_ROWS = 2000  # fewer training rows than this (80 s at 25 Hz) get a warning


def add_parser(sub) -> list[str]:
    train = sub.add_parser(
        "train",
        help="train a GP dynamics model from data files",
        description="Train a dynamics model (one FITC GP per learned rate) from tables of named columns "
        "(.npz of 1-D arrays or .csv with a header), one row per time step, an optional 'episode' column, "
        "or from flight logs (.mcap of the companion, .tlog, an ArduPilot DataFlash .BIN). "
        "Column names are the layout's state and action names. Writes a portable .npz model and prints "
        "a validation report (multi-step prediction error on the held-out last part of the data) and the "
        "model check that `autopilot fly` requires (control effectiveness, length-scales, held-out error, "
        "and for the quadrotor a closed-loop flight of the planner against the model), stored in the model file.",
    )
    train.add_argument(
        "data", nargs="+", type=Path, help="data files (.npz, .csv, .mcap, .tlog or an ArduPilot DataFlash .BIN)"
    )
    train.add_argument("--out", type=Path, required=True, help="model file to write (.npz)")
    group = train.add_mutually_exclusive_group()
    group.add_argument(
        "--preset",
        default="cartpole",
        help="layout preset: cartpole, cartpole-manual, quadrotor (with the target history), "
        "quadrotor-no-history (the paper's 8 states) (default cartpole)",
    )
    group.add_argument(
        "--layout",
        type=Path,
        help="layout JSON file (state_names, action_names, dt_s, learned, kinematics; default: the preset's)",
    )
    train.add_argument("--inducing", type=int, default=None, help="inducing inputs m (default min(40, n))")
    train.add_argument("--restarts", type=int, default=10, help="random restarts (default 10)")
    train.add_argument(
        "--holdout",
        type=float,
        default=0.2,
        help="fraction of rows (the last ones) held out for validation and the check (default 0.2)",
    )
    train.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    train.add_argument(
        "--objective",
        choices=("fitc", "vfe"),
        default=None,
        help="hyperparameter objective: fitc (the paper's likelihood) or vfe (Titsias' bound) "
        "(default: the preset's, vfe for quadrotor, fitc for cartpole)",
    )
    train.add_argument(
        "--prior-mean",
        choices=("zero", "linear"),
        default=None,
        help="the GPs' prior mean: zero (the paper) or linear in the inputs (default: the preset's, "
        "linear for quadrotor, zero for cartpole)",
    )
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
    from autopilot.companion.training import (
        check_summary,
        load_training_table,
        median_state_age_s,
        settings_for,
        train_and_check,
    )
    from autopilot.experiments.progress import Progress
    from autopilot.learning.dataset import EPISODE_COLUMN, concat_tables
    from autopilot.learning.model_file import save_model
    from autopilot.learning.validation import format_rmse_table, multistep_rmse

    layout = load_layout_arg(args)
    if not 0.0 <= args.holdout < 1.0:
        raise ValueError(f"--holdout must be in [0, 1), got {args.holdout}")
    table = concat_tables([load_training_table(p) for p in args.data])
    n_rows = len(table[EPISODE_COLUMN])
    preset = None if args.layout is not None else args.preset
    settings = settings_for(
        preset,
        num_inducing=args.inducing,
        num_restarts=args.restarts,
        seed=args.seed,
        objective=args.objective,
        prior_mean=args.prior_mean,
    )
    held_rows = n_rows - int(round(n_rows * (1.0 - args.holdout)))
    if n_rows - held_rows < MIN_ROWS:
        print(
            f"warning: only {n_rows - held_rows} rows to train on (a 480 s collection gives 12 000); the models "
            "will know little and the model check may fail: collect longer",
            file=sys.stderr,
        )
    print(
        f"training on {n_rows - held_rows} rows from {len(args.data)} file(s) ({settings.objective}, "
        f"{settings.prior_mean} prior mean); {held_rows} rows held out"
    )
    t0 = time.perf_counter()
    with Progress(len(layout.learned) * settings.num_restarts, "training") as bar:

        def restart(state: str, k: int, n: int, nlml: float) -> None:
            bar.update(f"d({state})/dt restart {k}/{n}, -log likelihood per point {nlml:.3f}")

        model, held = train_and_check(
            table, layout, settings, args.holdout, restart_progress=restart, state_age_s=median_state_age_s(args.data)
        )
    path = save_model(model, args.out)
    print(f"trained and checked in {time.perf_counter() - t0:.1f} s; wrote {path}")
    for r, gp in zip(layout.learned, model.gps):
        failed = gp.info.restarts_failed if gp.info else 0
        ls = ", ".join(f"{n} {v:.3g}" for n, v in zip(r.inputs, gp.kernel.lengthscales))
        print(
            f"  d({r.state})/dt: noise std {gp.noise_std:.3g}, length-scales (data stds) {ls}; {failed} failed restarts"
        )
    if held["states"]:
        print("held-out open-loop RMSE after k steps:")
        print(format_rmse_table(multistep_rmse(model, held["states"], held["actions"])))
    check = model.check
    for name, e in check["effectiveness"].items():
        print(
            f"  {name}: expected sign at {e['sign_ok_fraction']:.1%} of the training points, median {e['median']:.3g}"
        )
    if "closed_loop" in check:
        c = check["closed_loop"]
        print(
            f"  planner against the model: {c['waypoints_reached']}/{c['waypoints_total']} waypoints, "
            f"max speed {c['max_speed_mps']:.3f} m/s, outside the fence by {c['fence_breach_m']:.2f} m"
        )
    print(check_summary(check))
    return 0
