"""Training data from files (data tables and flight logs) and the quadrotor models trained on
flight logs: what `autopilot train`, `fly --episodes` and the pipeline share."""

from __future__ import annotations

import dataclasses
import logging
import time
from pathlib import Path

from autopilot.companion.model_check import check_model
from autopilot.learning.dataset import EPISODE_COLUMN, check_table, concat_tables, load_table, transitions
from autopilot.learning.dynamics import DynamicsLayout, DynamicsModel, mean_only, train_dynamics
from autopilot.learning.fitc import FitcSettings
from autopilot.learning.model_file import save_model
from autopilot.learning.presets import TRAINING_DEFAULTS, quadrotor_layout
from autopilot.learning.validation import split_episodes
from logs.training_source import median_state_age_s, samples_from_log

log = logging.getLogger(__name__)

FLIGHT_LOGS = (".mcap", ".tlog", ".bin")  # .BIN: an ArduPilot DataFlash log (logs.dataflash)


def load_training_table(path: str | Path) -> dict:
    """A table of named columns from a data file (.npz, .csv) or the samples of a flight log
    (.mcap of the companion, .tlog, an ArduPilot .BIN: one sample per control period, see
    logs.training_source)."""
    path = Path(path)
    if path.suffix.lower() not in FLIGHT_LOGS:
        return load_table(path)
    if not path.is_file():
        raise ValueError(f"{path}: no such data file")
    try:
        table = samples_from_log(path)
    except ValueError as e:
        raise ValueError(f"{path}: {e}") from None
    check_table(table, path)
    return table


def settings_for(preset: str | None, **overrides) -> FitcSettings:
    """FitcSettings with the preset's training defaults (objective, prior mean) and any overrides
    that are not None."""
    fields = dict(TRAINING_DEFAULTS.get(preset or "", {}))
    fields.update({k: v for k, v in overrides.items() if v is not None})
    return FitcSettings(**fields)


def train_and_check(
    table: dict,
    layout: DynamicsLayout,
    settings: FitcSettings,
    holdout: float = 0.2,
    progress=None,
    restart_progress=None,
    gp_off: bool = False,
    state_age_s: float | None = None,
) -> tuple[DynamicsModel, dict]:
    """Train on the first 1 - `holdout` of the rows, run the model check (held-out error on the
    rest) and return the model carrying its check report, and the held-out (states, actions).
    `gp_off`: the model checked and returned is the trained one's linear mean alone (`mean_only`).
    `state_age_s`: how old the data's states were when their targets arrived (`median_state_age_s`),
    recorded with the check: the latency compensation predicts forward only by the age beyond it."""
    if not 0.0 <= holdout < 1.0:
        raise ValueError(f"the held-out fraction must be in [0, 1), got {holdout}")
    n_rows = len(table[EPISODE_COLUMN])
    cut = int(round(n_rows * (1.0 - holdout)))
    train_part = {k: v[:cut] for k, v in table.items()}
    held_part = {k: v[cut:] for k, v in table.items()}
    X, A, Xn = transitions(train_part, layout)
    model = train_dynamics(layout, X, A, Xn, settings, progress=progress, restart_progress=restart_progress)
    if gp_off:
        model = mean_only(model)
    held = split_episodes(held_part, layout) if n_rows - cut >= 2 else ([], [])
    report = check_model(model, X, A, *held)
    report["training"] = {
        "objective": settings.objective,
        "prior_mean": settings.prior_mean,
        "transitions": len(X),
        "state_age_s": state_age_s,
    }
    return dataclasses.replace(model, check=report), {"states": held[0], "actions": held[1]}


def train_from_logs(
    logs: list[Path],
    out: Path,
    restarts: int = 10,
    seed: int = 0,
    restart_progress=None,
    target_history: bool = True,
    **overrides,
) -> DynamicsModel:
    """The quadrotor models (m = 40, ARD, `restarts` restarts, the preset's defaults unless
    `overrides` (FitcSettings fields) say otherwise) from flight logs, checked and saved to `out`.
    `restart_progress(state, k, n, nlml)` is called after every restart of every GP;
    `target_history`: the models carry the previous targets as states (`quadrotor_layout`)."""
    layout = quadrotor_layout(target_history)
    table = concat_tables([load_training_table(p) for p in logs])
    log.info("training the quadrotor GPs on %d samples (20 %% held out for the check) ...", len(table[EPISODE_COLUMN]))
    t0 = time.perf_counter()
    settings = settings_for("quadrotor", num_restarts=restarts, seed=seed, **overrides)
    age_s = median_state_age_s(logs)
    model, _ = train_and_check(table, layout, settings, restart_progress=restart_progress, state_age_s=age_s)
    save_model(model, out)
    log.info("trained in %.1f s; model %s; %s", time.perf_counter() - t0, out, check_summary(model.check))
    return model


def check_summary(check: dict) -> str:
    """One line: passed, or the reasons it failed."""
    if check["passed"]:
        return "model check passed"
    return "model check FAILED: " + "; ".join(check["reasons"])


def retrain(logs: list[str], out: str, seed: int, target_history: bool = True) -> str:
    """`train_from_logs` in a worker process (plain arguments); returns the model file."""
    train_from_logs([Path(p) for p in logs], Path(out), seed=seed, target_history=target_history)
    return out
