"""Flight logs as training data: one sample per control cycle, named columns like a data table.

From an ArduPilot DataFlash log (.BIN) of a hand-flown or SYSID flight: `logs.dataflash`.
From an MCAP log of the companion: each /state message (cycle k) is paired with the /command
sent in the same cycle k (the action in force over [t_k, t_k + dt]). From a MAVProxy / pymavlink
`.tlog`: ATTITUDE, LOCAL_POSITION_NED and SET_ATTITUDE_TARGET are resampled on a dt grid of
vehicle time (the latest of each at every grid point), in the heading frame of the targets' yaw.

Left out: samples on the ground (not in the air), outside GUIDED / GUIDED_NOGPS, or disarmed.
Irregular timing: a sample whose vehicle time is not dt +- 25 % after the previous one starts a
new episode (a link gap, a skipped cycle), so no transition spans a gap; `autopilot train`
never makes a transition across episodes.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from autopilot.geometry import quaternion_to_euler, to_heading_frame
from autopilot.link import mavlink
from autopilot.link.modes import COPTER_MODE_NAMES, GUIDED_MODES
from autopilot.link.tlog import read_tlog
from autopilot.vocabulary import QUAD_ACTIONS, QUAD_DT_S, QUAD_STATES
from logs import topics
from logs.dataflash import samples_from_bin
from logs.reader import read_log
from logs.samples import make_table

GUIDED = {COPTER_MODE_NAMES[m] for m in GUIDED_MODES}
ARMED_FLAG = mavlink.MAV_MODE_FLAG_SAFETY_ARMED  # in HEARTBEAT.base_mode


def samples_from_mcap(path: str | Path, dt_s: float = QUAD_DT_S) -> dict[str, np.ndarray]:
    """The table of samples of a companion flight log (see the module docstring)."""
    states, commands = {}, {}
    for m in read_log(path, topics=[topics.STATE, topics.COMMAND]):
        d = m.data
        cycle = d.get("cycle")
        if cycle is None:
            continue
        if m.topic == topics.STATE:
            states[cycle] = d
        elif d.get("kind") == "attitude_target":
            commands[cycle] = d.get("fields", {})
    times, rows = [], []
    for cycle in sorted(states):
        s, c = states[cycle], commands.get(cycle)
        if c is None or not s.get("armed") or not s.get("in_air") or s.get("mode") not in GUIDED:
            continue
        v = dict(zip(s.get("names", []), s.get("values", [])))
        try:
            row = [float(v[n]) for n in QUAD_STATES] + [float(c[n]) for n in QUAD_ACTIONS]
        except (KeyError, TypeError, ValueError):
            continue
        if not all(math.isfinite(x) for x in row):
            continue
        times.append(float(s["t_vehicle_s"]))
        rows.append(row)
    return make_table(times, rows, dt_s)


def samples_from_tlog(path: str | Path, dt_s: float = QUAD_DT_S) -> dict[str, np.ndarray]:
    """Samples from a .tlog: ATTITUDE, LOCAL_POSITION_NED, SET_ATTITUDE_TARGET and HEARTBEAT."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: no such log file")
    att = pos = target = hb = None
    t_next = None
    times, rows = [], []
    for msg in read_tlog(path, ["ATTITUDE", "LOCAL_POSITION_NED", "SET_ATTITUDE_TARGET", "HEARTBEAT"]):
        kind = msg.get_type()
        if kind == "HEARTBEAT" and msg.get_srcComponent() == 1:
            hb = msg
        elif kind == "SET_ATTITUDE_TARGET":
            target = msg
        elif kind == "ATTITUDE":
            att = msg
        elif kind == "LOCAL_POSITION_NED":
            pos = msg
            t = msg.time_boot_ms / 1000.0
            if t_next is None:
                t_next = t
            if t + 1e-6 < t_next - 0.3 * dt_s or None in (att, target, hb):
                continue
            t_next = t + dt_s
            if not (hb.base_mode & ARMED_FLAG) or hb.custom_mode not in GUIDED_MODES or -pos.z < 0.3:
                continue
            roll_t, pitch_t, yaw_t = quaternion_to_euler(np.array(target.q, dtype=float))
            x, y = to_heading_frame(pos.x, pos.y, yaw_t)
            vx, vy = to_heading_frame(pos.vx, pos.vy, yaw_t)
            row = [att.roll, att.pitch, att.rollspeed, att.pitchspeed, vx, vy, x, y, roll_t, pitch_t]
            if all(math.isfinite(v) for v in row):
                times.append(t)
                rows.append(row)
    return make_table(times, rows, dt_s)


def median_state_age_s(paths) -> float | None:
    """The median age of the states a companion flew on in these logs (/state `age_s`: how old the
    state was when its target reached the autopilot, TIMESYNC), in the air in a guided mode: the
    latency a model trained on them has learned with. None when no log recorded it (older .mcap
    logs, .tlog, .BIN)."""
    ages = []
    for path in paths:
        if Path(path).suffix != ".mcap":
            continue
        for m in read_log(path, topics=[topics.STATE]):
            d = m.data
            age = d.get("age_s")
            if isinstance(age, int | float) and math.isfinite(age) and d.get("in_air") and d.get("mode") in GUIDED:
                ages.append(float(age))
    return float(np.median(ages)) if ages else None


def samples_from_log(path: str | Path) -> dict[str, np.ndarray]:
    path = Path(path)
    if path.suffix == ".mcap":
        return samples_from_mcap(path)
    if path.suffix == ".tlog":
        return samples_from_tlog(path)
    if path.suffix.lower() == ".bin":
        return samples_from_bin(path)
    raise ValueError(f"{path}: not a flight log (.mcap, .tlog or an ArduPilot .BIN)")
