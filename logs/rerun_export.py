"""`autopilot logs rerun FILE.mcap`: a Rerun recording of a flight, offline and headless by default.

On the `vehicle_time` timeline: the vehicle position and its flown path in 3D (NED drawn with z
up: x north, y east, height = -down), each planner cycle's planned path, the waypoints, and time
series of every state component and the planner's cycle time. Works on truncated logs.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from logs.reader import read_log


def _xyz(names: list[str], values: list[float]) -> np.ndarray | None:
    v = dict(zip(names, values))
    north = v.get("north_m", v.get("x_m"))
    east = v.get("east_m", v.get("y_m"))
    if north is None or east is None:
        return None
    height = -v["down_m"] if "down_m" in v else v.get("height_m", 0.0)
    return np.array([north, east, height], dtype=float)


def export_rerun(mcap_path: str | Path, rrd_path: str | Path | None = None, spawn: bool = False) -> int:
    """Build the recording; save it to `rrd_path` (or spawn a viewer). Returns messages converted."""
    import rerun as rr  # imported here: it costs about 0.6 s

    rec = rr.RecordingStream("rlrco-autopilot", recording_id=str(mcap_path))
    if spawn:
        rec.spawn()
    else:
        rrd_path = Path(rrd_path or Path(mcap_path).with_suffix(".rrd"))
        rrd_path.parent.mkdir(parents=True, exist_ok=True)
        rec.save(str(rrd_path))
    path: list[np.ndarray] = []
    state_names: list[str] = []
    n = 0
    for m in read_log(mcap_path):
        d = m.data
        t = d.get("t_vehicle_s")
        if t is None:
            continue
        rec.set_time("vehicle_time", duration=float(t))
        if m.topic == "/state":
            state_names = d.get("names", [])
            for name, value in zip(state_names, d.get("values", [])):
                rec.log(f"state/{name}", rr.Scalars(float(value)))
            p = _xyz(state_names, d.get("values", []))
            if p is not None:
                path.append(p)
                rec.log("world/vehicle", rr.Points3D([p], radii=0.08))
                if len(path) % 10 == 0:
                    rec.log("world/flown_path", rr.LineStrips3D([np.array(path)]))
        elif m.topic == "/planner/cycle":
            rec.log("planner/cycle_ms", rr.Scalars(float(d.get("cycle_ms", np.nan))))
            states = np.asarray(d.get("states", []), dtype=float)
            if states.ndim == 2 and state_names and states.shape[1] == len(state_names):
                pts = [q for q in (_xyz(state_names, row) for row in states) if q is not None]
                if pts:
                    rec.log("world/plan", rr.LineStrips3D([np.array(pts)]))
        elif m.topic == "/mission" and "north_m" in d:
            rec.log(
                f"world/waypoints/{d.get('waypoint_index', 0)}",
                rr.Points3D([[d["north_m"], d.get("east_m", 0.0), d.get("height_m", 0.0)]], radii=0.15),
            )
        elif m.topic == "/log":
            rec.log("log", rr.TextLog(str(d.get("text", "")), level=str(d.get("level", "INFO")).upper()))
        n += 1
    if path:
        rec.log("world/flown_path", rr.LineStrips3D([np.array(path)]))
    rec.flush()
    rec.disconnect()
    return n
