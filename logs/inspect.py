"""`autopilot logs inspect FILE`: what a flight log holds, at a glance."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np

from logs.metrics import flight_metrics
from logs.reader import read_log
from logs.topics import plan_ms


def summarize(path: str | Path) -> dict:
    """Duration, topics with counts and rates, planner timing and status, mission events, drops."""
    records = list(read_log(path))
    counts: Counter = Counter()
    first, last = {}, {}
    planner_ms, statuses, relaxed, deadline = [], Counter(), 0, 0
    speeds, waypoints, recorder = [], [], {}
    t0 = t1 = None
    for m in records:
        counts[m.topic] += 1
        t = m.wall_ns / 1e9
        # rates in vehicle time where the message has it (vehicle clocks are far below the epoch)
        tv = m.vehicle_ns / 1e9 if 0 < m.vehicle_ns < 10**17 else t
        first.setdefault(m.topic, tv)
        last[m.topic] = tv
        t0 = t if t0 is None else min(t0, t)
        t1 = t if t1 is None else max(t1, t)
        d = m.data
        if m.topic == "/planner/cycle":
            planner_ms.append(plan_ms(d))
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
    out["flight"] = flight_metrics(path, records)  # the metrics the quadrotor experiment reports
    if planner_ms:
        c = np.asarray(planner_ms, dtype=float)
        out["planner"] = {
            "cycles": len(c),
            "plan_ms_median": float(np.nanmedian(c)),
            "plan_ms_p99": float(np.nanpercentile(c, 99)),
            "statuses": dict(statuses),
            "relaxed_cycles": relaxed,
            "deadline_misses": deadline,
        }
    return out


def format_summary(s: dict) -> str:
    lines = [
        f"{s['file']}: {s['messages']} messages over {s['duration_s']:.1f} s of wall time"
        + ("" if s["complete"] else "  (truncated: the recorder did not close it; read up to the cut)"),
        f"{'topic':<20} {'count':>8} {'rate (Hz)':>10}  (vehicle time where logged)",
    ]
    for topic, t in s["topics"].items():
        lines.append(f"{topic:<20} {t['count']:>8} {t['rate_hz']:>10.1f}")
    if "planner" in s:
        p = s["planner"]
        lines.append(
            f"planner: {p['cycles']} cycles, planning time median {p['plan_ms_median']:.1f} ms, "
            f"p99 {p['plan_ms_p99']:.1f} ms; {p['relaxed_cycles']} relaxed, "
            f"{p['deadline_misses']} hit the planning budget; {p['statuses']}"
        )
    f = s.get("flight") or {}
    if f.get("waypoints_total"):
        lines.append(
            f"mission: {f['waypoints_reached']}/{f['waypoints_total']} waypoints reached; max |vx|, |vy| "
            f"{f['max_speed_mps']:.3f} m/s ({f['truth_source']}); max overshoot {f.get('max_overshoot_m') or 0:.3f} m; "
            f"worst leg time / minimum {f.get('leg_time_ratio_max') or float('nan'):.2f}"
        )
    if f.get("cycles"):
        lines.append(
            f"control cycles: compute median {f['cycle_ms_median']:.1f} ms, p99 {f['cycle_ms_p99']:.1f} ms, "
            f"{f['deadline_misses']} deadline misses (> 40 ms), {f['relaxations']} relaxed, {f['fallbacks']} fallbacks"
        )
    if "command_ripple_rad" in f:
        ripple = f["command_ripple_rad"]
        lines.append(
            "smoothness: no stretch at constant speed"
            if ripple is None
            else f"smoothness: attitude targets at constant speed vary by {ripple:.4f} rad peak to peak "
            f"(median of {f['constant_speed_windows']} half-second windows)"
        )
    if "fence_breach_m" in f or "speed_excess_mps" in f:
        fence = (
            "no fence"
            if "fence_breach_m" not in f
            else "fence: not judged (no ground truth)"
            if f["fence_breach_m"] is None
            else f"outside the fence {f['fence_breach_s']:.2f} s, at most {f['fence_breach_m']:.2f} m"
        )
        speed = (
            f"above the velocity box {f.get('speed_excess_s', 0.0):.2f} s, at most "
            f"{f.get('speed_excess_mps', 0.0):.3f} m/s (truth), "
            f"{f.get('speed_excess_estimate_mps') or 0.0:.3f} m/s (estimate)"
        )
        lines.append(f"safety: {fence}; {speed}; {len(f.get('safety_trips', []))} monitor interventions")
    for trip in f.get("safety_trips", []):
        lines.append(f"  intervention at t = {trip['t_vehicle_s']:.2f} s: {trip['action']}: {trip['reason']}")
    if s["max_speed_mps"] is not None:
        lines.append(f"max horizontal speed |v| (estimate) {s['max_speed_mps']:.2f} m/s")
    for w in s["waypoints_reached"]:
        lines.append(f"waypoint {w['index']} reached at t = {w['t_vehicle_s']} s")
    lines.append(f"recorder drops: {s['dropped'] if s['dropped'] is not None else 'unknown (file not closed)'}")
    return "\n".join(lines)
