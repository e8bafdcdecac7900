"""The table of training samples that every log reader makes: named columns (the quadrotor's states
and actions), an episode number, the vehicle time."""

from __future__ import annotations

import numpy as np

from autopilot.vocabulary import QUAD_ACTIONS, QUAD_STATES

TIME_COLUMN = "t_vehicle_s"


def make_table(times, rows, dt_s: float) -> dict[str, np.ndarray]:
    """Columns from rows (QUAD_STATES + QUAD_ACTIONS); a step that is not dt +- 25 % starts a new episode."""
    names = QUAD_STATES + QUAD_ACTIONS
    if not rows:
        raise ValueError("no usable samples (in the air, armed, in a guided mode, with commands)")
    t = np.asarray(times, dtype=float)
    episode = np.zeros(len(t))
    steps = np.diff(t)
    breaks = np.abs(steps - dt_s) > 0.25 * dt_s
    episode[1:] = np.cumsum(breaks)
    data = np.asarray(rows, dtype=float)
    table = {n: data[:, i] for i, n in enumerate(names)}
    table["episode"] = episode
    table[TIME_COLUMN] = t
    return table
