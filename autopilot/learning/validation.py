"""Multi-step prediction accuracy of a dynamics model on held-out trajectories."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from autopilot.learning.dataset import EPISODE_COLUMN, with_delays
from autopilot.learning.dynamics import DynamicsLayout, DynamicsModel


def multistep_rmse(
    model: DynamicsModel, states: list[NDArray], actions: list[NDArray], horizons: tuple[int, ...] = (1, 10, 25)
) -> dict[int, dict[str, float]]:
    """Open-loop RMSE of each state after h model steps, for each horizon h.

    `states[e]` [L_e, p] and `actions[e]` [L_e, q] are held-out episodes (actions[e][t] applied
    at states[e][t]). Every start t with t + h < L_e is rolled out with the recorded actions.
    Returns {h: {state_name: rmse}}; horizons with no start in any episode are left out.
    """
    names = model.layout.state_names
    out: dict[int, dict[str, float]] = {}
    for h in horizons:
        errs = []
        for S, U in zip(states, actions):
            starts = np.arange(len(S) - h)
            if len(starts) == 0:
                continue
            X = S[starts].copy()
            for k in range(h):
                X = model.predict(X, U[starts + k])
            errs.append(X - S[starts + h])
        if errs:
            E = np.concatenate(errs)
            out[h] = {n: float(np.sqrt(np.mean(E[:, i] ** 2))) for i, n in enumerate(names)}
    return out


def split_episodes(table: dict[str, NDArray], layout: DynamicsLayout):
    """Split a table into per-episode (states [L, p], actions [L, q]) lists of the layout's names
    (its delay states derived where the table lacks them; an episode's first rows, without that
    history, are left out)."""
    table = with_delays(table, layout)
    S = np.column_stack([table[n] for n in layout.state_names])
    U = np.column_stack([table[n] for n in layout.action_names])
    ep = table.get(EPISODE_COLUMN, np.zeros(len(S)))
    keep = np.all(np.isfinite(S[:, [layout.index(d) for d, _ in layout.delays]]), axis=1)
    S, U, ep = S[keep], U[keep], ep[keep]
    cuts = np.flatnonzero(ep[1:] != ep[:-1]) + 1
    return np.split(S, cuts), np.split(U, cuts)


def format_rmse_table(rmse: dict[int, dict[str, float]]) -> str:
    """A small text table: one row per horizon, one column per state."""
    if not rmse:
        return "(no held-out trajectory long enough)"
    names = list(next(iter(rmse.values())))
    width = max(12, *(len(n) + 2 for n in names))
    lines = ["steps".ljust(8) + "".join(n.rjust(width) for n in names)]
    for h, row in rmse.items():
        lines.append(str(h).ljust(8) + "".join(f"{row[n]:{width}.4g}" for n in names))
    return "\n".join(lines)
