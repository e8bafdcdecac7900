"""Training data from files (data tables and flight logs) and the quadrotor models trained on
flight logs: what `autopilot train`, `fly --episodes` and the pipeline share."""

from __future__ import annotations

import time
from pathlib import Path

from autopilot.learning.dataset import check_table, concat_tables, load_table, transitions
from autopilot.learning.dynamics import DynamicsModel, train_dynamics
from autopilot.learning.fitc import FitcSettings
from autopilot.learning.model_file import save_model
from autopilot.learning.presets import quadrotor_layout
from logs.training_source import samples_from_log

FLIGHT_LOGS = (".mcap", ".tlog")


def load_training_table(path: str | Path) -> dict:
    """A table of named columns from a data file (.npz, .csv) or the samples of a flight log
    (.mcap of the companion, .tlog: one sample per control cycle, see logs.training_source)."""
    path = Path(path)
    if path.suffix not in FLIGHT_LOGS:
        return load_table(path)
    if not path.is_file():
        raise ValueError(f"{path}: no such data file")
    try:
        table = samples_from_log(path)
    except ValueError as e:
        raise ValueError(f"{path}: {e}") from None
    check_table(table, path)
    return table


def train_from_logs(logs: list[Path], out: Path, restarts: int = 10, seed: int = 0, say=print) -> DynamicsModel:
    """The quadrotor models (m = 40, ARD, `restarts` restarts) from flight logs, saved to `out`."""
    layout = quadrotor_layout()
    X, A, Xn = transitions(concat_tables([load_training_table(p) for p in logs]), layout)
    say(f"training the quadrotor GPs on {len(X)} transitions ...")
    t0 = time.perf_counter()
    model = train_dynamics(layout, X, A, Xn, FitcSettings(num_restarts=restarts, seed=seed))
    save_model(model, out)
    say(f"trained in {time.perf_counter() - t0:.1f} s; model {out}")
    return model


def retrain(logs: list[str], out: str, seed: int) -> str:
    """`train_from_logs` in a worker process (plain arguments, quiet); returns the model file."""
    train_from_logs([Path(p) for p in logs], Path(out), seed=seed, say=lambda m: None)
    return out
