"""ArduPilot DataFlash logs (`.BIN`) as training data and as something to inspect.

What the model needs from a hand-flown (or SYSID) flight, at its dt (0.04 s):
- the state: attitude (ANG Roll, Pitch), body rates (RATE R, P), velocity and position (XKF1 of
  EKF core 0: VN, VE, PN, PE), interpolated on a grid of the autopilot's time, in the heading frame
  of the vehicle's yaw;
- the action: the attitude target as it *enters* the attitude controller. That is what the companion
  sends (SET_ATTITUDE_TARGET goes through the same input shaping, ATC_INPUT_TC, as a pilot's lean
  angle in STABILIZE / ALT_HOLD and SYSID's chirp). The log holds the target *after* the shaping
  (ANG DesRoll, DesPitch, at the loop rate); in its linear range the shaping is a first-order lag,
  target' = (input - target) / ATC_INPUT_TC, so input = target + ATC_INPUT_TC * target' (with
  ATC_RATE_FF_ENAB 0 there is no shaping: input = target). Each grid interval's action is the
  mean of that input over the interval (the action in force over [t_k, t_k + dt]).
  Why not the sticks: RCIN is logged at 10 Hz only, and it is the stick before the shaping and the
  mode's mapping; why not DesRoll itself: a model trained on it would be told its action 0.15 s
  earlier than the companion's target, which is shaped after it is sent.
- only the parts of the flight where the model applies: armed, in the air (0.3 m above the EKF
  origin's down), in a mode whose target is a lean angle (STABILIZE, ALT_HOLD, SYSTEMID), or in
  GUIDED / GUIDED_NOGPS while attitude targets arrive (ArduCopter logs each SET_ATTITUDE_TARGET it
  takes as GUIA, before the shaping: there the action is GUIA's roll and pitch, the target in force
  at the middle of the interval); each part its own episode. GUIDED flown on position targets
  (takeoff, holds, missions) is left out.

With ArduCopter's default LOG_BITMASK, ANG, RATE and XKF1 are written at 10 Hz: too slow for a
0.04 s model. `too_slow()` says so in one line, with the LOG_BITMASK that fixes it (bit 0,
ATTITUDE_FAST: ANG and RATE at the loop rate, XKF1 at 25 Hz).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from autopilot.link.dataflash import read_dataflash
from autopilot.link.modes import mode_name
from autopilot.vocabulary import QUAD_ACTIONS, QUAD_DT_S, QUAD_STATES
from logs.samples import make_table

ATTITUDE_TARGET_MODES = frozenset({"STABILIZE", "ALT_HOLD", "SYSTEMID"})
GUIDED_MODE_NAMES = frozenset({"GUIDED", "GUIDED_NOGPS"})
GUIDED_TARGET_FRESH_S = 0.25  # GUIDED counts as attitude-target flight while a GUIA is this recent
ATTITUDE_FAST = 1  # LOG_BITMASK bit 0
IN_AIR_M = 0.3
FIELDS = {
    "ANG": ("DesRoll", "Roll", "DesPitch", "Pitch", "Yaw"),
    "RATE": ("R", "P"),
    "XKF1": ("VN", "VE", "PN", "PE", "PD"),
    "RCIN": ("C1", "C2"),
    "GUIA": ("Roll", "Pitch"),  # a GUIDED attitude target as it arrived (deg)
}
TYPES = [*FIELDS, "MODE", "ARM", "PARM"]


@dataclass
class DataflashFlight:
    """The messages a model needs, as arrays (t_s: the autopilot's time since boot)."""

    path: Path
    params: dict[str, float] = field(default_factory=dict)
    modes: list[tuple[float, str]] = field(default_factory=list)  # (t_s, mode entered)
    arm: list[tuple[float, bool]] = field(default_factory=list)  # (t_s, armed from then on)
    series: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    start_s: float = 0.0
    end_s: float = 0.0

    @property
    def duration_s(self) -> float:
        return self.end_s - self.start_s

    def rate_hz(self, kind: str) -> float:
        """The median rate of a message type (0 when there are fewer than two)."""
        t = self.series.get(kind, {}).get("t_s")
        if t is None or len(t) < 2:
            return 0.0
        steps = np.diff(t)
        steps = steps[steps > 0]
        return float(1.0 / np.median(steps)) if len(steps) else 0.0

    def armed_at(self, t_s: np.ndarray) -> np.ndarray:
        """Armed at each time: the ARM records; before the first, the opposite of it (a log opens
        at arming, so its first ARM record is usually the disarm)."""
        armed = np.full(len(t_s), not self.arm[0][1] if self.arm else True)
        for t, state in self.arm:
            armed[t_s >= t] = state
        return armed

    def mode_at(self, t_s: np.ndarray) -> np.ndarray:
        names = np.full(len(t_s), "?", dtype=object)
        for t, name in self.modes:
            names[t_s >= t] = name
        return names


def read_flight(path: str | Path) -> DataflashFlight:
    """The flight's messages (see FIELDS); ValueError when the file is not a DataFlash log."""
    flight = DataflashFlight(Path(path))
    rows: dict[str, list] = {kind: [] for kind in FIELDS}
    t_first = t_last = None
    for kind, d in read_dataflash(path, TYPES):
        if kind == "PARM":
            flight.params[str(d.get("Name"))] = float(d.get("Value", math.nan))
            continue
        t_s = d.get("TimeUS", 0) / 1e6
        t_first = t_s if t_first is None else min(t_first, t_s)
        t_last = t_s if t_last is None else max(t_last, t_s)
        if kind == "MODE":
            flight.modes.append((t_s, mode_name(int(d["ModeNum"]))))
        elif kind == "ARM":
            flight.arm.append((t_s, bool(d["ArmState"])))
        elif kind == "XKF1" and d.get("C", 0) != 0:
            continue  # EKF core 0 only (as LOCAL_POSITION_NED reports the primary)
        else:
            rows[kind].append([t_s] + [float(d[f]) for f in FIELDS[kind]])
    if t_first is None:
        raise ValueError(f"{flight.path}: a DataFlash log without any flight data (ANG, RATE, XKF1, MODE)")
    flight.start_s, flight.end_s = t_first, t_last
    for kind, r in rows.items():
        a = np.asarray(r, dtype=float).reshape(-1, 1 + len(FIELDS[kind]))
        flight.series[kind] = {"t_s": a[:, 0], **{f: a[:, i + 1] for i, f in enumerate(FIELDS[kind])}}
    return flight


def too_slow(flight: DataflashFlight, dt_s: float = QUAD_DT_S) -> str | None:
    """One line when the log's rates cannot make samples at `dt_s` (None when they can)."""
    need = {"ANG": 4.0 / dt_s, "RATE": 0.9 / dt_s, "XKF1": 0.9 / dt_s}  # ANG: its derivative, 4 per dt
    tolerance = 0.98  # a median step rounded to whole microseconds
    slow = {k: (flight.rate_hz(k), hz) for k, hz in need.items() if flight.rate_hz(k) < tolerance * hz}
    if not slow:
        return None
    bitmask = int(flight.params.get("LOG_BITMASK", 176126))
    what = ", ".join(f"{k} at {got:.0f} Hz (needs {hz:.0f})" for k, (got, hz) in slow.items())
    return (
        f"{flight.path.name} is logged too slowly for a {dt_s:g} s model: {what}. Set LOG_BITMASK to "
        f"{bitmask | ATTITUDE_FAST} (today {bitmask}; bit 0, ATTITUDE_FAST, logs ANG and RATE at the loop rate "
        "and XKF1 at 25 Hz) and fly again"
    )


def shaping_input_rad(t_s: np.ndarray, target_rad: np.ndarray, input_tc_s: float) -> np.ndarray:
    """The attitude target before the autopilot's input shaping, from the shaped one (see the
    module docstring): target + ATC_INPUT_TC * d target / dt."""
    if input_tc_s <= 0 or len(t_s) < 3:
        return target_rad.copy()
    return target_rad + input_tc_s * np.gradient(target_rad, t_s)


def _interval_means(t_s: np.ndarray, y: np.ndarray, grid_s: np.ndarray, dt_s: float) -> np.ndarray:
    """The mean of y (piecewise linear in t) over [grid, grid + dt] for each grid point."""
    area = np.concatenate([[0.0], np.cumsum(0.5 * (y[1:] + y[:-1]) * np.diff(t_s))])
    return (np.interp(grid_s + dt_s, t_s, area) - np.interp(grid_s, t_s, area)) / dt_s


def samples_from_bin(path: str | Path, dt_s: float = QUAD_DT_S) -> dict[str, np.ndarray]:
    """The training table of a .BIN (QUAD_STATES + QUAD_ACTIONS, episode, t_vehicle_s);
    ValueError with the reason when it has none (too slow: the LOG_BITMASK to set)."""
    flight = read_flight(path)
    if (why := too_slow(flight, dt_s)) is not None:
        raise ValueError(why)
    table, _ = _samples(flight, dt_s)
    return table


@dataclass
class _Grid:
    t_s: np.ndarray  # the autopilot's time, every dt over the whole log
    data: np.ndarray  # QUAD_STATES + QUAD_ACTIONS per grid point
    yaw_rad: np.ndarray
    altitude_m: np.ndarray  # above the EKF origin
    modes: np.ndarray
    use: np.ndarray  # where the model applies (armed, in the air, a lean-angle mode, finite)


def _grid(flight: DataflashFlight, dt_s: float, grid_s: np.ndarray | None = None) -> _Grid:
    ang, rate, ekf = flight.series["ANG"], flight.series["RATE"], flight.series["XKF1"]
    if min(len(ang["t_s"]), len(rate["t_s"]), len(ekf["t_s"])) < 2:
        raise ValueError(f"{flight.path.name}: no ANG, RATE or XKF1 records (LOG_BITMASK bit 0 or 1 logs them)")
    t0 = max(ang["t_s"][0], rate["t_s"][0], ekf["t_s"][0])
    t1 = min(ang["t_s"][-1], rate["t_s"][-1], ekf["t_s"][-1]) - dt_s
    if grid_s is not None:
        grid = np.asarray(grid_s, dtype=float)
        grid = grid[(grid >= t0) & (grid <= t1)]
    else:
        grid = np.arange(t0, t1, dt_s) if t1 > t0 else np.zeros(0)
    altitude = -np.interp(grid, ekf["t_s"], ekf["PD"])
    modes = flight.mode_at(grid)
    tc = flight.params.get("ATC_INPUT_TC", 0.15) if flight.params.get("ATC_RATE_FF_ENAB", 1) else 0.0
    yaw = np.interp(grid, ang["t_s"], np.unwrap(np.radians(ang["Yaw"])))
    c, s = np.cos(yaw), np.sin(yaw)

    def heading_frame(north, east):
        return c * north + s * east, -s * north + c * east

    vx, vy = heading_frame(*(np.interp(grid, ekf["t_s"], ekf[k]) for k in ("VN", "VE")))
    x, y = heading_frame(*(np.interp(grid, ekf["t_s"], ekf[k]) for k in ("PN", "PE")))
    columns = [
        np.radians(np.interp(grid, ang["t_s"], ang["Roll"])),
        np.radians(np.interp(grid, ang["t_s"], ang["Pitch"])),
        np.radians(np.interp(grid, rate["t_s"], rate["R"])),
        np.radians(np.interp(grid, rate["t_s"], rate["P"])),
        vx,
        vy,
        x,
        y,
    ]
    guia = flight.series["GUIA"]
    latest = np.searchsorted(guia["t_s"], grid + dt_s / 2, side="right") - 1  # the target in force mid-interval
    guided = _fresh(guia["t_s"], latest, grid + dt_s / 2) & np.isin(modes, list(GUIDED_MODE_NAMES))
    for name, field_name in (("DesRoll", "Roll"), ("DesPitch", "Pitch")):
        u = shaping_input_rad(ang["t_s"], np.radians(ang[name]), tc)
        action = _interval_means(ang["t_s"], u, grid, dt_s)
        action[guided] = np.radians(guia[field_name][latest[guided]])  # the companion's own, as it arrived
        columns.append(action)
    data = np.column_stack(columns) if len(grid) else np.zeros((0, len(columns)))
    attitude_modes = np.isin(modes, list(ATTITUDE_TARGET_MODES)) | guided
    use = flight.armed_at(grid) & (altitude > IN_AIR_M) & attitude_modes
    use &= np.all(np.isfinite(data), axis=1)
    return _Grid(grid, data, yaw, altitude, modes, use)


def _fresh(arrived_s: np.ndarray, latest: np.ndarray, at_s: np.ndarray) -> np.ndarray:
    """Whether the latest attitude target before each time `at_s` (its index `latest`, -1: none)
    arrived within GUIDED_TARGET_FRESH_S of it."""
    if len(arrived_s) == 0:
        return np.zeros(len(at_s), dtype=bool)
    ok = latest >= 0
    return ok & (at_s - arrived_s[np.maximum(latest, 0)] <= GUIDED_TARGET_FRESH_S)


def _samples(flight: DataflashFlight, dt_s: float) -> tuple[dict[str, np.ndarray], list[tuple[float, float, str]]]:
    g = _grid(flight, dt_s)
    spans = _spans(g.t_s, g.use, g.modes, dt_s)
    return make_table(g.t_s[g.use].tolist(), g.data[g.use].tolist(), dt_s), spans


def samples_at(path: str | Path, t_s, dt_s: float = QUAD_DT_S) -> dict[str, np.ndarray]:
    """The states and actions of a .BIN at the vehicle times `t_s` (those inside the log), whatever
    the mode: to hold a log against another record of the same flight."""
    g = _grid(read_flight(path), dt_s, np.asarray(t_s, dtype=float))
    return {"t_vehicle_s": g.t_s, **{n: g.data[:, i] for i, n in enumerate(QUAD_STATES + QUAD_ACTIONS)}}


def flight_records(path: str | Path, dt_s: float = QUAD_DT_S):
    """The whole flight of a .BIN as the companion's log topics (/state, /command, /log for each
    mode change), every `dt_s`: what `autopilot logs rerun FLIGHT.BIN` draws like our own logs."""
    from logs import topics

    flight = read_flight(path)
    g = _grid(flight, dt_s)
    names = list(QUAD_STATES)
    last_mode = None
    for i, t in enumerate(g.t_s.tolist()):
        if g.modes[i] != last_mode:
            last_mode = g.modes[i]
            yield topics.LOG, {"t_vehicle_s": t, "level": "info", "text": f"mode {last_mode}"}
        state = {
            "t_vehicle_s": t,
            "cycle": i,
            "names": names,
            "values": g.data[i, : len(names)].tolist(),
            "heading_rad": float(g.yaw_rad[i]),
            "yaw_rad": float(g.yaw_rad[i]),
            "altitude_m": float(g.altitude_m[i]),
            "mode": str(g.modes[i]),
        }
        yield topics.STATE, state
        fields = dict(zip(QUAD_ACTIONS, g.data[i, len(names) :].tolist(), strict=True))
        yield topics.COMMAND, {"t_vehicle_s": t, "cycle": i, "kind": "attitude_target", "fields": fields}


def _spans(grid, keep, modes, dt_s) -> list[tuple[float, float, str]]:
    """(start, end, mode) of each part of the flight used."""
    spans = []
    for i in np.flatnonzero(keep):
        if spans and abs(grid[i] - spans[-1][1] - dt_s) < 0.25 * dt_s and modes[i] == spans[-1][2]:
            spans[-1][1] = grid[i]
        else:
            spans.append([grid[i], grid[i], modes[i]])
    return [(float(a), float(b), str(m)) for a, b, m in spans]


def summarize_bin(path: str | Path, dt_s: float = QUAD_DT_S) -> dict:
    """What a .BIN holds, for `autopilot logs inspect`: duration, modes, the rates of the messages the
    model needs, whether it can train a model (and the parts of the flight it would use)."""
    flight = read_flight(path)
    mode_time: dict[str, float] = {}
    for (t, name), nxt in zip(flight.modes, [*flight.modes[1:], (flight.end_s, "")], strict=True):
        mode_time[name] = mode_time.get(name, 0.0) + max(0.0, nxt[0] - t)
    summary = {
        "file": flight.path.name,
        "duration_s": round(flight.duration_s, 1),
        "modes_s": {k: round(v, 1) for k, v in mode_time.items()},
        "rates_hz": {k: round(flight.rate_hz(k), 1) for k in FIELDS},
        "log_bitmask": int(flight.params["LOG_BITMASK"]) if "LOG_BITMASK" in flight.params else None,
        "input_tc_s": flight.params.get("ATC_INPUT_TC"),
    }
    why = too_slow(flight, dt_s)
    if why is None:
        table, spans = _samples(flight, dt_s)
        if spans:
            summary["trainable"] = True
            summary["samples"] = int(len(table["episode"]))
            summary["episodes"] = [{"start_s": round(a, 2), "end_s": round(b, 2), "mode": m} for a, b, m in spans]
        else:
            why = (
                "no part of the flight is in the air, armed, in STABILIZE, ALT_HOLD or SYSTEMID, or in GUIDED with "
                "attitude targets"
            )
    if why is not None:
        summary["trainable"] = False
        summary["why_not"] = why
    return summary


def format_bin_summary(s: dict) -> str:
    lines = [f"{s['file']}: ArduPilot DataFlash log, {s['duration_s']:.1f} s"]
    lines.append("modes: " + ", ".join(f"{k} {v:.1f} s" for k, v in s["modes_s"].items()))
    lines.append("rates: " + ", ".join(f"{k} {v:.0f} Hz" for k, v in s["rates_hz"].items()))
    if s.get("log_bitmask") is not None:
        lines.append(f"LOG_BITMASK {s['log_bitmask']}, ATC_INPUT_TC {s['input_tc_s']}")
    if s["trainable"]:
        lines.append(f"trainable: {s['samples']} samples in {len(s['episodes'])} part(s) of the flight:")
        lines += [f"  {e['start_s']:.1f}-{e['end_s']:.1f} s in {e['mode']}" for e in s["episodes"]]
    else:
        lines.append(f"not trainable: {s['why_not']}")
    return "\n".join(lines)
