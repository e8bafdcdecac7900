"""The attitude response of a vehicle to the same attitude-target sequence: our SITL next to ArduCopter.

`response_sequence(seed)` is a fixed, zero-mean sequence of roll and pitch targets at 25 Hz: three
doublets per axis (+a for 0.8 s, -a for 0.8 s, level for 1.2 s; a = 0.15 rad), then random doublets
(amplitude and duration from `seed`) on both axes. Zero mean, so the vehicle drifts little. It is
flown open loop by `ScriptedTargets` (the companion's loop, altitude held).

`response_metrics(log)` per axis, from the log's ATTITUDE messages (50 Hz) against the targets sent
(/command), both on a 0.01 s grid:
- lag_s: the delay maximizing the correlation of angle with target;
- gain: the least-squares slope of angle on the target delayed by lag_s;
- corr: that correlation;
- step_t63_s: over the step doublets, the median time from a target step to 63 % of the change.
"""

from __future__ import annotations

import numpy as np

from autopilot.outcomes import FlightResult
from autopilot.vocabulary import QUAD_DT_S
from logs import topics
from logs.reader import read_log

AMPLITUDE_RAD = 0.15
DOUBLET_S = (0.8, 0.8, 1.2)


def response_sequence(seed: int = 0, random_s: float = 12.0) -> np.ndarray:
    """[N, 2] roll and pitch targets, one row per 0.04 s control cycle."""
    rows: list = []

    def hold(roll, pitch, seconds):
        rows.extend([(roll, pitch)] * int(round(seconds / QUAD_DT_S)))

    hold(0.0, 0.0, 1.0)
    for axis in (0, 1):
        for _ in range(3):
            for sign, seconds in zip((1.0, -1.0, 0.0), DOUBLET_S):
                v = sign * AMPLITUDE_RAD
                hold(v if axis == 0 else 0.0, v if axis == 1 else 0.0, seconds)
    rng = np.random.default_rng(seed)
    t = 0.0
    while t < random_s:
        a, d = rng.uniform(0.05, AMPLITUDE_RAD, 2) * rng.choice([-1, 1], 2), rng.uniform(0.3, 1.0)
        hold(a[0], a[1], d)
        hold(-a[0], -a[1], d)
        t += 2 * d
    hold(0.0, 0.0, 1.0)
    return np.asarray(rows)


class ScriptedTargets:
    """A Controller flying a fixed target sequence, one row per cycle, then done."""

    def __init__(self, sequence: np.ndarray, altitude_m: float) -> None:
        self.sequence, self.altitude_m = sequence, altitude_m
        self.k, self.done, self.result = 0, False, FlightResult.COMPLETE

    def step(self, state, cycle):
        roll, pitch = self.sequence[min(self.k, len(self.sequence) - 1)]
        self.k += 1
        self.done = self.k >= len(self.sequence)
        return (float(roll), float(pitch)), None

    def resume(self) -> None:
        pass

    def pop_events(self) -> list:
        return []


def response_metrics(log) -> dict:
    """{"roll": {...}, "pitch": {...}} as described above."""
    att_t, att = [], []
    cmd_t, cmd = [], []
    for m in read_log(log, topics=[topics.MAVLINK_IN, topics.COMMAND]):
        d = m.data
        if m.topic == topics.MAVLINK_IN and d.get("type") == "ATTITUDE":
            f = d["fields"]
            att_t.append(f["time_boot_ms"] / 1000.0)
            att.append((f["roll"], f["pitch"]))
        elif m.topic == topics.COMMAND and d.get("kind") == "attitude_target":
            cmd_t.append(d["t_vehicle_s"])
            cmd.append((d["fields"]["roll_target_rad"], d["fields"]["pitch_target_rad"]))
    att_t, att, cmd_t, cmd = map(np.asarray, (att_t, att, cmd_t, cmd))
    order = np.argsort(att_t)
    att_t, att = att_t[order], att[order]
    grid = np.arange(cmd_t[0], min(cmd_t[-1], att_t[-1]), 0.01)
    # the target in force at each grid time (zero-order hold), the angle interpolated
    held = cmd[np.clip(np.searchsorted(cmd_t, grid, side="right") - 1, 0, len(cmd) - 1)]
    out = {}
    for k, axis in enumerate(("roll", "pitch")):
        u, y = held[:, k], np.interp(grid, att_t, att[:, k])
        best = max(range(0, 60), key=lambda s: np.corrcoef(u[: len(u) - s], y[s:])[0, 1])
        uu, yy = u[: len(u) - best], y[best:]
        gain = float(np.polyfit(uu, yy, 1)[0])
        out[axis] = {
            "lag_s": best * 0.01,
            "gain": gain,
            "corr": float(np.corrcoef(uu, yy)[0, 1]),
            "step_t63_s": _t63(grid, u, y),
        }
    return out


def _t63(grid: np.ndarray, u: np.ndarray, y: np.ndarray) -> float | None:
    """Median time from a target step of the doublets' size to 63 % of the angle's change."""
    steps = np.flatnonzero(np.abs(np.diff(u)) > 0.9 * AMPLITUDE_RAD) + 1
    times = []
    for i in steps:
        before, after = y[i - 1], u[i]
        goal = before + 0.63 * (after - before)
        window = y[i : i + 100]
        crossed = np.flatnonzero((window - goal) * np.sign(after - before) >= 0)
        if len(crossed):
            times.append(crossed[0] * 0.01)
    return float(np.median(times)) if times else None
