"""`autopilot logs inspect FILE`: what a flight log holds, at a glance."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np

from autopilot.link.text import printable
from logs import topics
from logs.metrics import flight_metrics
from logs.reader import read_log
from logs.topics import plan_ms


def summarize(path: str | Path) -> dict:
    """Duration, topics with counts and rates, planner timing and status, mission events, drops."""
    records = list(read_log(path, derived=True))  # every message in the file counts, as the recorder counts
    counts: Counter = Counter()
    first, last, timed = {}, {}, Counter()  # vehicle time span per topic, and how many carry it
    planner_ms, statuses, relaxed, deadline = [], Counter(), 0, 0
    speeds, waypoints, recorder, estimator = [], [], {}, []
    wall_first, wall_last = {}, {}
    t0 = t1 = None
    for m in records:
        counts[m.topic] += 1
        t = m.wall_ns / 1e9
        # rates in vehicle time where the message has it (vehicle clocks are far below the epoch)
        if 0 < m.vehicle_ns < 10**17:
            tv = m.vehicle_ns / 1e9
            timed[m.topic] += 1
            first[m.topic] = min(first.get(m.topic, tv), tv)
            last[m.topic] = max(last.get(m.topic, tv), tv)
        wall_first.setdefault(m.topic, t)
        wall_last[m.topic] = t
        t0 = t if t0 is None else min(t0, t)
        t1 = t if t1 is None else max(t1, t)
        d = m.data
        if m.topic == topics.PLANNER_CYCLE:
            planner_ms.append(plan_ms(d))
            statuses[d.get("status", "?")] += 1
            relaxed += bool(d.get("relaxed_stages"))
            deadline += bool(d.get("deadline_hit"))
        elif m.topic == topics.STATE:
            names, values = d.get("names", []), d.get("values", [])
            v = dict(zip(names, values))
            if "vx_mps" in v and "vy_mps" in v:
                speeds.append(float(np.hypot(v["vx_mps"], v["vy_mps"])))
        elif m.topic == topics.MISSION and d.get("event") == "waypoint_reached":
            waypoints.append({"index": d.get("waypoint_index"), "t_vehicle_s": d.get("t_vehicle_s")})
        elif m.topic == topics.MISSION and d.get("event") == "estimator":
            estimator.append((d.get("t_vehicle_s"), printable(str(d.get("source"))), printable(str(d.get("verdict")))))
        elif m.topic == topics.RECORDER:
            recorder = d
    duration = 0.0 if t0 is None else t1 - t0

    def rate(k: str, n: int) -> tuple[float | None, str]:
        """Messages per second of vehicle time when every message of the topic carries it, else of wall time."""
        a, b, clock = (first, last, "vehicle") if timed[k] == n else (wall_first, wall_last, "wall")
        span = b.get(k, 0.0) - a.get(k, 0.0)
        return ((n - 1) / span if n > 1 and span > 0 else None), clock

    by_topic = {}
    for k, n in sorted(counts.items()):
        r, clock = rate(k, n)
        by_topic[k] = {"count": n, "rate_hz": r, "clock": clock}
    # the flight's span by the companion's own records (their times come from the gated state and
    # the jump-protected vehicle clock), else by every topic's
    own = [k for k in (topics.STATE, topics.MISSION, topics.COMMAND) if k in last]
    vehicle_span = [last[k] - first[k] for k in (own or last)]
    out = {
        "file": str(path),
        "complete": bool(recorder),  # the recorder's closing counters made it to disk
        "duration_s": duration,  # wall time
        "vehicle_duration_s": max(vehicle_span) if vehicle_span else None,
        "messages": int(sum(counts.values())),
        "topics": by_topic,
        "max_speed_mps": max(speeds) if speeds else None,
        "waypoints_reached": waypoints,
        "dropped": recorder.get("dropped"),
        "estimator": estimator,  # (vehicle time, "ekf" or "gps", verdict): each change the companion saw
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


def number_text(v, fmt: str = ".2f", missing: str = "n/a") -> str:
    """A number for people: never 'nan'."""
    return missing if v is None or not np.isfinite(v) else format(v, fmt)


def format_summary(s: dict) -> str:
    vd = s.get("vehicle_duration_s")
    span = f"{vd:.1f} s of vehicle time ({s['duration_s']:.1f} s of wall time)" if vd else f"{s['duration_s']:.1f} s"
    lines = [
        f"{s['file']}: {s['messages']} messages over {span}"
        + ("" if s["complete"] else "  (truncated: the recorder did not close it; read up to the cut)"),
        f"{'topic':<20} {'count':>8} {'rate (Hz)':>10}",
    ]
    for topic, t in s["topics"].items():
        rate = "-" if t["rate_hz"] is None else f"{t['rate_hz']:.1f}"
        lines.append(f"{topic:<20} {t['count']:>8} {rate:>10}" + ("  (wall clock)" if t["clock"] == "wall" else ""))
    f = s.get("flight") or {}
    t_mission = f.get("mission_start_s")
    if "planner" in s:
        p = s["planner"]
        n = max(p["cycles"], 1)
        lines.append(
            f"planner: {p['cycles']} cycles, planning time median {p['plan_ms_median']:.1f} ms, p99 "
            f"{p['plan_ms_p99']:.1f} ms; {p['relaxed_cycles']} ({p['relaxed_cycles'] / n:.0%}) flew a relaxed plan "
            f"(Algorithm 1: the first stages' constraints relaxed); {p['deadline_misses']} stopped iterating at the "
            f"planning budget and flew the best plan so far (not a deadline miss); {p['statuses']}"
        )
    if f.get("waypoints_total"):
        ratio = f.get("leg_time_ratio_max")
        lines.append(
            f"mission: {f['waypoints_reached']}/{f['waypoints_total']} waypoints reached; "
            + ("max |v| " if f.get("speed_shape") == "disk" else "max |vx|, |vy| ")
            + f"{number_text(f['max_speed_mps'], '.3f')} m/s ({f['truth_source']}); max overshoot "
            f"{number_text(f.get('max_overshoot_m'), '.3f')} m (past the corner's bisector); max cross-track "
            f"{number_text(f.get('max_cross_track_m'), '.3f')} m; worst leg time / minimum "
            + (
                number_text(ratio)
                if f["waypoints_reached"] == f["waypoints_total"]
                else f"{number_text(ratio)} (legs flown)"
            )
        )
    if f.get("cycles"):
        lines.append(
            f"control cycles: compute (planning, estimate, command) median {f['cycle_ms_median']:.1f} ms, p99 "
            f"{f['cycle_ms_p99']:.1f} ms; {f['deadline_misses']} deadline misses (a cycle over its 40 ms period), "
            f"{f['fallbacks']} fallbacks"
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
        limit = "speed limit |v|" if f.get("speed_shape") == "disk" else "velocity box"
        speed = (
            f"above the {limit} {f.get('speed_excess_s', 0.0):.2f} s, at most "
            f"{f.get('speed_excess_mps', 0.0):.3f} m/s (truth), "
            f"{f.get('speed_excess_estimate_mps') or 0.0:.3f} m/s (estimate)"
        )
        lines.append(f"safety: {fence}; {speed}; {len(f.get('safety_trips', []))} monitor interventions")
        gap = f.get("vehicle_fence_gap_s")
        if gap is not None:
            lines.append(
                f"autopilot's fence: FENCE_STATUS at most {gap:.1f} s apart during the mission"
                + (" (armed throughout)" if gap <= 3.0 else " (not armed throughout: no FENCE_STATUS for that long)")
            )
    for trip in f.get("safety_trips", []):
        lines.append(f"  intervention at t = {trip['t_vehicle_s']:.2f} s: {trip['action']}: {trip['reason']}")
    if s.get("estimator"):
        said = ", ".join(f"{src} {verdict} at {number_text(t)} s" for t, src, verdict in s["estimator"])
        lines.append(f"the autopilot's own estimate (EKF_STATUS_REPORT, GPS_RAW_INT): {said}")
    if s["max_speed_mps"] is not None:
        lines.append(f"max horizontal speed |v| (estimate) {s['max_speed_mps']:.2f} m/s")
    for w in s["waypoints_reached"]:
        t = w["t_vehicle_s"]
        when = f"{t - t_mission:.2f} s after the mission started" if t_mission is not None else f"t = {t} s"
        lines.append(f"waypoint {w['index'] + 1} (index {w['index']}) reached {when}")
    if f.get("counters"):  # the companion's own count, at the end of the flight
        caught = ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in f["counters"].items() if v)
        lines.append(f"refused or caught in flight: {caught or 'nothing'}")
    if f.get("refused"):
        lines.append(
            "not taken as ground truth: " + ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in f["refused"].items())
        )
    lines.append(f"recorder drops: {s['dropped'] if s['dropped'] is not None else 'unknown (file not closed)'}")
    return "\n".join(lines)
