"""`autopilot logs inspect FILE`: what a flight log holds, at a glance."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np

from logs.reader import read_log


def summarize(path: str | Path) -> dict:
    """Duration, topics with counts and rates, planner timing and status, mission events, drops."""
    counts: Counter = Counter()
    first, last = {}, {}
    cycle_ms, statuses, relaxed, deadline = [], Counter(), 0, 0
    speeds, waypoints, recorder = [], [], {}
    t0 = t1 = None
    for m in read_log(path):
        counts[m.topic] += 1
        t = m.wall_ns / 1e9
        first.setdefault(m.topic, t)
        last[m.topic] = t
        t0 = t if t0 is None else min(t0, t)
        t1 = t if t1 is None else max(t1, t)
        d = m.data
        if m.topic == "/planner/cycle":
            cycle_ms.append(d.get("cycle_ms", np.nan))
            statuses[d.get("status", "?")] += 1
            relaxed += bool(d.get("relaxed_stages"))
            deadline += bool(d.get("deadline_hit"))
        elif m.topic == "/state":
            names, values = d.get("names", []), d.get("values", [])
            v = dict(zip(names, values))
            if "vx_mps" in v and "vy_mps" in v:
                speeds.append(float(np.hypot(v["vx_mps"], v["vy_mps"])))
        elif m.topic == "/mission" and d.get("event") == "waypoint_reached":
            waypoints.append({"index": d.get("waypoint_index"), "t_vehicle_s": d.get("t_vehicle_s")})
        elif m.topic == "/recorder":
            recorder = d
    duration = 0.0 if t0 is None else t1 - t0
    topics = {
        k: {"count": n, "rate_hz": (n - 1) / (last[k] - first[k]) if n > 1 and last[k] > first[k] else 0.0}
        for k, n in sorted(counts.items())
    }
    out = {
        "file": str(path),
        "complete": bool(recorder),  # the recorder's closing counters made it to disk
        "duration_s": duration,
        "messages": int(sum(counts.values())),
        "topics": topics,
        "max_speed_mps": max(speeds) if speeds else None,
        "waypoints_reached": waypoints,
        "dropped": recorder.get("dropped"),
    }
    if cycle_ms:
        c = np.asarray(cycle_ms, dtype=float)
        out["planner"] = {
            "cycles": len(c),
            "cycle_ms_median": float(np.nanmedian(c)),
            "cycle_ms_p99": float(np.nanpercentile(c, 99)),
            "statuses": dict(statuses),
            "relaxed_cycles": relaxed,
            "deadline_misses": deadline,
        }
    return out


def format_summary(s: dict) -> str:
    lines = [
        f"{s['file']}: {s['messages']} messages over {s['duration_s']:.1f} s"
        + ("" if s["complete"] else "  (truncated: the recorder did not close it; read up to the cut)"),
        f"{'topic':<20} {'count':>8} {'rate (Hz)':>10}",
    ]
    for topic, t in s["topics"].items():
        lines.append(f"{topic:<20} {t['count']:>8} {t['rate_hz']:>10.1f}")
    if "planner" in s:
        p = s["planner"]
        lines.append(
            f"planner: {p['cycles']} cycles, cycle time median {p['cycle_ms_median']:.1f} ms, "
            f"p99 {p['cycle_ms_p99']:.1f} ms; {p['relaxed_cycles']} relaxed, "
            f"{p['deadline_misses']} deadline misses; {p['statuses']}"
        )
    if s["max_speed_mps"] is not None:
        lines.append(f"max horizontal speed {s['max_speed_mps']:.2f} m/s")
    for w in s["waypoints_reached"]:
        lines.append(f"waypoint {w['index']} reached at t = {w['t_vehicle_s']} s")
    lines.append(f"recorder drops: {s['dropped'] if s['dropped'] is not None else 'unknown (file not closed)'}")
    return "\n".join(lines)
