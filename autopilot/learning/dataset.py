"""Training data as tables with named columns (npz or CSV), and transitions from them.

A table is a time series sampled every dt_s: one row per sample, one column per state or
action name (the names of the model's `DynamicsLayout`), plus an optional integer `episode`
column; transitions (x_t, a_t) -> x_{t+1} never cross from one episode into the next.
"""

from __future__ import annotations

import csv
import zipfile
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from autopilot.learning.dynamics import DynamicsLayout

EPISODE_COLUMN = "episode"


def load_table(path: str | Path) -> dict[str, NDArray]:
    """Read a table of named numeric columns from .npz (one 1-D array each) or .csv (header row).
    Flight logs (.mcap, .tlog) become tables in `logs.training_source`."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: no such data file")
    if path.suffix == ".npz":
        try:
            with np.load(path, allow_pickle=False) as z:
                table = {k: np.asarray(z[k], dtype=float) for k in z.files}
        except (zipfile.BadZipFile, ValueError, OSError, EOFError) as e:
            raise ValueError(f"{path}: cannot read as .npz of numeric columns: {e}") from None
    elif path.suffix == ".csv":
        table = _read_csv(path)
    else:
        raise ValueError(f"{path}: unknown data format {path.suffix!r} (use .npz, .csv, .mcap or .tlog)")
    check_table(table, path)
    return table


def check_table(table: dict[str, NDArray], where: str | Path) -> None:
    """Columns must be 1-D arrays of one length (ValueError naming `where` otherwise)."""
    lengths = {k: v.shape for k, v in table.items()}
    if not table or any(len(s) != 1 for s in lengths.values()) or len({s for s in lengths.values()}) != 1:
        raise ValueError(f"{where}: columns must be 1-D arrays of equal length, got {lengths}")


def _read_csv(path: Path) -> dict[str, NDArray]:
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    if not rows:
        raise ValueError(f"{path}: empty CSV file")
    header = [h.strip() for h in rows[0]]
    values = []
    for line_no, row in enumerate(rows[1:], start=2):
        if not row:
            continue
        if len(row) != len(header):
            raise ValueError(f"{path}:{line_no}: {len(row)} fields, header has {len(header)}")
        try:
            values.append([float(v) for v in row])
        except ValueError as e:
            raise ValueError(f"{path}:{line_no}: {e}") from None
    if not values:
        raise ValueError(f"{path}: the CSV has a header ({', '.join(header)}) but no data rows")
    arr = np.array(values, dtype=float).reshape(-1, len(header))
    return {name: arr[:, i] for i, name in enumerate(header)}


def concat_tables(tables: list[dict]) -> dict:
    """Stack tables row-wise, keeping the columns they all have; each table's episodes stay
    apart (episode ids are offset)."""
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


def save_table(table: dict[str, NDArray], path: str | Path) -> Path:
    """Write a table of named columns to .npz or .csv (by suffix)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix == ".csv":
        names = list(table)
        np.savetxt(path, np.column_stack([table[n] for n in names]), delimiter=",", header=",".join(names), comments="")
    else:
        np.savez(path, **{k: np.asarray(v, dtype=float) for k, v in table.items()})
    return path


def with_delays(table: dict[str, NDArray], layout: DynamicsLayout) -> dict[str, NDArray]:
    """The table with a column for each delay state of the layout it lacks: its source one row
    earlier within the episode (NaN where the episode has no such row yet: its first rows)."""
    out = dict(table)
    length = len(next(iter(table.values())))
    episode = table.get(EPISODE_COLUMN, np.zeros(length))
    first = np.r_[True, episode[1:] != episode[:-1]]
    for state, source in layout.delays:  # sources first: a copy of a copy follows its source
        if state in table or source not in out:
            continue  # given, or a source the table lacks (`transitions` names it)
        col = np.r_[np.nan, np.asarray(out[source], dtype=float)[:-1]]
        col[first] = np.nan
        out[state] = col
    return out


def transitions(table: dict[str, NDArray], layout: DynamicsLayout) -> tuple[NDArray, NDArray, NDArray]:
    """(X [n, p], A [n, q], X_next [n, p]) from consecutive rows within each episode (delay states
    derived from their sources where the table has no column for them: `with_delays`; the first
    rows of an episode, without that history, give no transition).

    Raises ValueError naming a missing column or the first row with a NaN or inf.
    """
    derived = {d for d, _ in layout.delays if d not in table}
    table = with_delays(table, layout)
    missing = [n for n in layout.state_names + layout.action_names if n not in table]
    if missing:
        has = sorted(n for n in table if n != EPISODE_COLUMN)  # `episode` is added when tables are joined
        raise ValueError(
            f"the data has no column(s) {', '.join(missing)}; it has {', '.join(has) or 'none'}. The model needs "
            f"{', '.join(layout.state_names + layout.action_names)}"
        )
    S = np.column_stack([table[n] for n in layout.state_names])
    U = np.column_stack([table[n] for n in layout.action_names])
    names = layout.state_names + layout.action_names
    measured = np.array([n not in derived for n in names])
    bad = ~np.isfinite(np.concatenate([S, U], axis=1)) & measured
    if bad.any():
        row, col = np.argwhere(bad)[0]
        raise ValueError(f"data row {row} has a NaN or inf in column {names[col]!r}")
    history = np.all(np.isfinite(S), axis=1)  # the derived delays exist from the episode's later rows
    episode = table.get(EPISODE_COLUMN, np.zeros(len(S)))
    same = (episode[1:] == episode[:-1]) & history[:-1] & history[1:]
    if not same.any():
        raise ValueError(f"data has no transitions (rows: {len(S)}; need two consecutive rows of one episode)")
    return S[:-1][same], U[:-1][same], S[1:][same]
