"""Flight metrics from a companion log: one module for `autopilot logs inspect`, the quadrotor
experiment script and the flight tests.

Ground truth comes from SIM_STATE in /mavlink/in (simulators send it), and only what is plausible
counts: from the autopilot's own system and component (the first autopilot HEARTBEAT's), finite,
and a track physics allows (`autopilot.plausibility.Track`: the same gate as the companion's state);
the rest is refused and counted (`refused`, by kind). Positions are relative to home as the
companion locked it at arming (its /mission "home" event; older logs: the latest valid
HOME_POSITION before the mission starts), in degE7 converted with the equirectangular formula of
`autopilot.geometry`, rotated into the heading frame logged with /state. Without SIM_STATE the
metrics fall back to the estimated state (/state) and say so (`truth_source`).

- max_speed_mps: the largest speed as the mission's limit judges it (its "speed_shape": "box", the
  largest |v_x| or |v_y| in the heading frame; "disk", the horizontal speed |v|) between the mission
  start and its end; max_horizontal_speed_mps the largest |v| then, whatever the shape;
  max_speed_flight_mps the limit's measure over the whole log (by SIM_STATE only);
- overshoot: for the leg that ends at waypoint i, the largest distance past w_i along the corner's
  outward bisector (`leg_metrics`), after w_i was reached, until the next waypoint is reached; past
  the last waypoint, until the vehicle first stopped (below STOPPED_MPS: a landing's drift in wind
  afterwards is not overshoot; before 2026-12-17 this ran to the end of the log);
- leg time: from reaching the previous waypoint (or the mission start) to reaching this one; its
  minimum is distance / v_max + v_max / (g tan(tilt_max)) (accelerate, cruise, brake);
- fence_breach_m / fence_breach_s: the largest distance outside the companion's fence (the /mission
  "fence" event) and the time spent outside it, from the fence's announcement to the end of the
  log (0 when inside throughout; None without a fence);
- speed_excess_mps / speed_excess_s: the largest speed (the limit's measure) above the mission's limit and
  the time spent above it (truth), speed_excess_estimate_mps the same by the estimate (/state);
- safety_trips: the safety monitor's interventions (/mission safety_trip and safety_land events);
- vehicle_fence_gap_s: when the companion armed the autopilot's fence (a /mission vehicle_fence
  event), the longest stretch from the first mission start to the end (vehicle time) without a
  FENCE_STATUS from the vehicle, which autopilots send only while their own fence is enabled (the
  companion asks for it at 1 Hz): about 1 s when it was armed throughout, the mission's length when
  it never was; absent when the companion did not arm one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from autopilot.geometry import GRAVITY_MPS2, distance_outside_polygon, limited_speed_mps, local_ne_e7
from autopilot.link import mavlink
from autopilot.outcomes import PlanStatus
from autopilot.plausibility import Track, kinematic_jump
from logs import topics
from logs.reader import read_log
from logs.topics import plan_ms


def number(value) -> float:
    """A logged field as a float: numbers, and the strings 'nan' / 'inf' the recorder writes for
    non-finite wire values; anything else is NaN."""
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


TRUTH_ACCEL_MPS2 = 20.0  # what the truth track allows between samples (as the companion's gate)
TRUTH_POSITION_NOISE_M, TRUTH_VELOCITY_NOISE_MPS = 0.3, 0.5
MAX_SPEED_MPS = 100.0  # no multicopter's ground truth is faster


@dataclass(frozen=True)
class _Truth:
    t_s: float
    ne: tuple[float, float]
    v: tuple[float, float]


def _truth_jump(old: _Truth, new: _Truth) -> str | None:
    return kinematic_jump(
        old.ne,
        old.v,
        new.ne,
        new.v,
        new.t_s - old.t_s,
        TRUTH_ACCEL_MPS2,
        TRUTH_POSITION_NOISE_M,
        TRUTH_VELOCITY_NOISE_MPS,
    )


def _vehicle_system(records) -> tuple[int, int] | None:
    """(system, component) of the autopilot: the first HEARTBEAT from a component 1 that is one."""
    for m in records:
        if m.topic == topics.MAVLINK_IN and m.data.get("type") == "HEARTBEAT":
            f = m.data.get("fields", {})
            if m.data.get("src_component") == 1 and f.get("autopilot") not in (None, mavlink.MAV_AUTOPILOT_INVALID):
                return m.data.get("src_system"), 1
    return None


def flight_metrics(path: str | Path, records=None) -> dict:
    """Waypoints reached, max speed, overshoot, leg times, cycle times, relaxations, deadline misses."""
    records = list(read_log(path)) if records is None else records
    heading, home, locked_home = 0.0, None, None
    vehicle = _vehicle_system(records)
    truth = Track(_truth_jump)
    refused: dict[str, int] = {}
    counters: dict = {}

    def refuse(kind: str) -> None:
        refused[kind] = refused.get(kind, 0) + 1

    truth_t, truth_ne, truth_v = [], [], []
    est_t, est_xy, est_v = [], [], []
    mission, mission_t0, mission_t1, reached = None, None, None, []
    limits: dict = {}  # the mission's speed limit and its shape, tilt limit
    fence, fence_t0 = None, None
    safety_trips = []
    compute_ms, statuses = [], {}
    cmd_t, cmd = [], []
    fence_status_t, first_mission_t0, vehicle_fence = [], None, False
    for m in records:
        d = m.data
        if m.topic == topics.MAVLINK_IN:
            kind, f = d.get("type"), d.get("fields", {})
            if kind in ("HOME_POSITION", "SIM_STATE", "FENCE_STATUS") and (
                vehicle is not None and (d.get("src_system"), d.get("src_component")) != vehicle
            ):  # (a log without an autopilot's HEARTBEAT cannot tell systems apart: all are taken)
                refuse(f"{kind}_other_system")  # not the autopilot's: never evidence
                continue
            if kind == "HOME_POSITION":
                lat, lon = number(f.get("latitude")), number(f.get("longitude"))
                # the latest valid home before the mission starts (the companion fixes home at arming)
                if abs(lat) <= 90e7 and abs(lon) <= 180e7 and (home is None or mission is None):
                    home = locked_home or (lat, lon)
            elif kind == "SIM_STATE" and home is not None:
                values = [number(f.get(k)) for k in ("lat_int", "lon_int", "vn", "ve")]
                if not all(math.isfinite(v) for v in values) or abs(values[0]) > 90e7 or abs(values[1]) > 180e7:
                    refuse("SIM_STATE_broken")  # a broken truth sample is not evidence either way
                    continue
                if max(abs(values[2]), abs(values[3])) > MAX_SPEED_MPS:
                    refuse("SIM_STATE_impossible")
                    continue
                sample = _Truth(m.vehicle_ns / 1e9, local_ne_e7(values[0], values[1], home), (values[2], values[3]))
                accepted, _, _ = truth.offer(sample)
                if not accepted:
                    refuse("SIM_STATE_implausible")  # physics does not allow it after the last one
                    continue
                truth_t.append(sample.t_s)
                truth_ne.append(sample.ne)
                truth_v.append(sample.v)
            elif kind == "FENCE_STATUS":
                fence_status_t.append(m.vehicle_ns / 1e9)
        elif m.topic == topics.STATE:
            heading = d.get("heading_rad", heading)
            v = dict(zip(d.get("names", []), d.get("values", [])))
            if {"x_m", "y_m", "vx_mps", "vy_mps"} <= set(v) and all(
                math.isfinite(number(v[k])) for k in ("x_m", "y_m", "vx_mps", "vy_mps")
            ):
                est_t.append(d["t_vehicle_s"])
                est_xy.append((v["x_m"], v["y_m"]))
                est_v.append((v["vx_mps"], v["vy_mps"]))
        elif m.topic == topics.MISSION:
            ev = d.get("event")
            if ev == "home" and d.get("home_e7") is not None:
                home = locked_home = tuple(d["home_e7"])  # the companion's, locked at arming
            elif ev == "counters":
                counters = {k: v for k, v in d.items() if k not in ("t_vehicle_s", "event")}
            elif ev == "mission":
                mission, mission_t0, mission_t1, reached = d, d.get("t_vehicle_s"), None, []
                limits = d
                first_mission_t0 = d.get("t_vehicle_s") if first_mission_t0 is None else first_mission_t0
            elif ev == "vehicle_fence":
                vehicle_fence = d.get("vertices_ne") is not None  # None: the vehicle has no geofence
            elif ev == "waypoint_reached":
                reached.append((d["waypoint_index"], d["t_vehicle_s"]))
            elif ev == "mission_complete":
                mission_t1 = d.get("t_vehicle_s")
            elif ev in ("safety_trip", "safety_land"):  # safety_land: the LAND after a second trip's hold
                action = "land" if ev == "safety_land" else d.get("action")
                safety_trips.append({"t_vehicle_s": d.get("t_vehicle_s"), "action": action, "reason": d.get("reason")})
            elif ev == "fence" and d.get("vertices_ne") is not None:
                fence, fence_t0 = np.asarray(d["vertices_ne"], dtype=float), d.get("t_vehicle_s")
        elif m.topic == topics.COMMAND and d.get("kind") == "attitude_target":
            f = d.get("fields", {})
            cmd_t.append(number(d.get("t_vehicle_s")))
            cmd.append((number(f.get("roll_target_rad")), number(f.get("pitch_target_rad"))))
        elif m.topic == topics.PLANNER_CYCLE:
            compute_ms.append(d.get("compute_ms", plan_ms(d)))
            statuses[d.get("status", "?")] = statuses.get(d.get("status", "?"), 0) + 1
    out: dict = {"cycles": len(compute_ms), "statuses": statuses, "safety_trips": safety_trips}
    out["refused"] = refused  # what the judge did not take as ground truth, by kind
    out["counters"] = counters  # what the companion refused or caught in flight (its "counters" event)
    if vehicle_fence:  # the companion armed the autopilot's fence: judge it over every pass of the mission
        end_s = mission_t1 if mission_t1 is not None else (est_t[-1] if est_t else None)
        out["vehicle_fence_gap_s"] = _longest_gap(fence_status_t, first_mission_t0, end_s)
    if compute_ms:
        c = np.asarray(compute_ms, dtype=float)
        out.update(
            cycle_ms_median=float(np.nanmedian(c)),
            cycle_ms_p99=float(np.nanpercentile(c, 99)),
            cycle_ms_max=float(np.nanmax(c)),
            deadline_misses=int(np.sum(c > 40.0)),
            relaxations=int(statuses.get(PlanStatus.RELAXED, 0)),
            fallbacks=int(statuses.get(PlanStatus.FALLBACK, 0)),
        )
    shape = str(limits.get("speed_shape", "box"))  # older logs: the paper's box
    c, s = math.cos(heading), math.sin(heading)
    if truth_t:
        t = np.asarray(truth_t)
        ne, vne = np.asarray(truth_ne), np.asarray(truth_v)
        xy = np.stack([c * ne[:, 0] + s * ne[:, 1], -s * ne[:, 0] + c * ne[:, 1]], axis=1)
        vxy = np.stack([c * vne[:, 0] + s * vne[:, 1], -s * vne[:, 0] + c * vne[:, 1]], axis=1)
        out["truth_source"] = "SIM_STATE"
        # every phase: takeoff, mission, holds, landing
        out["max_speed_flight_mps"] = float(limited_speed_mps(vxy[:, 0], vxy[:, 1], shape).max())
    elif est_t:
        t, xy, vxy = np.asarray(est_t), np.asarray(est_xy), np.asarray(est_v)
        out["truth_source"] = "estimate"
    else:
        out["truth_source"] = None
        return out
    if fence is not None and truth_t:
        t_f = fence_t0 if fence_t0 is not None else t[0]
        outside = distance_outside_polygon(fence, ne[t >= t_f]) if np.any(t >= t_f) else np.zeros(0)
        out["fence_breach_m"] = float(outside.max(initial=0.0))
        out["fence_breach_s"] = float(np.sum(outside > 0.0) * np.median(np.diff(t))) if len(t) > 1 else 0.0
    elif fence is not None:
        out["fence_breach_m"] = out["fence_breach_s"] = None  # the estimate alone cannot judge the fence
    if mission is None:
        out["max_speed_mps"] = float(limited_speed_mps(vxy[:, 0], vxy[:, 1], shape).max())
        return out
    wps_ne = np.asarray([w[:2] for w in mission["waypoints"]], dtype=float)
    wps = np.stack([c * wps_ne[:, 0] + s * wps_ne[:, 1], -s * wps_ne[:, 0] + c * wps_ne[:, 1]], axis=1)
    t0 = mission_t0 if mission_t0 is not None else t[0]
    out["mission_start_s"] = float(t0)
    t_end = mission_t1 if mission_t1 is not None else t[-1]
    during = (t >= t0) & (t <= t_end)
    out["waypoints_total"] = len(wps)
    out["waypoints_reached"] = len({i for i, _ in reached})
    speeds = limited_speed_mps(vxy[:, 0], vxy[:, 1], shape)
    out["speed_shape"] = shape
    out["max_speed_mps"] = float(speeds[during].max()) if during.any() else None
    out["max_horizontal_speed_mps"] = float(np.hypot(vxy[during, 0], vxy[during, 1]).max()) if during.any() else None
    v_max = float(limits.get("speed_limit_mps", 1.0))
    if during.any():
        above = speeds[during] - v_max
        out["speed_excess_mps"] = float(max(0.0, above.max()))
        out["speed_excess_s"] = float(np.sum(above > 0) * np.median(np.diff(t))) if len(t) > 1 else 0.0
    if est_t:
        te, ve = np.asarray(est_t), np.asarray(est_v)
        sel = (te >= t0) & (te <= t_end)
        judged = limited_speed_mps(ve[:, 0], ve[:, 1], shape)
        out["speed_excess_estimate_mps"] = float(max(0.0, judged[sel].max() - v_max)) if sel.any() else None
        out["command_ripple_rad"], out["constant_speed_windows"] = command_ripple(
            np.asarray(cmd_t), np.asarray(cmd).reshape(-1, 2), te, np.asarray(est_v), t0, t_end
        )
    tilt = float(limits.get("tilt_limit_rad", 0.35))
    start = xy[np.argmin(np.abs(t - t0))]
    reached_t = dict(reached)
    # the last waypoint's overshoot: until the vehicle first stopped after it (not the drift of a
    # landing in wind, or of a hover, long after)
    stopped_t = None
    if reached_t:
        after = (t >= reached_t[max(reached_t)]) & (np.hypot(vxy[:, 0], vxy[:, 1]) < STOPPED_MPS)
        stopped_t = float(t[after][0]) if after.any() else None
    legs, overshoots, cross = leg_metrics(t, xy, wps, start, t0, reached_t, v_max, tilt, end_t=stopped_t)
    out["overshoot_along_leg_m"] = [leg["past_along_leg_m"] for leg in legs]  # the definition before 2026-12-16
    out["leg_times_s"] = [leg["time_s"] for leg in legs]
    out["leg_min_times_s"] = [leg["min_time_s"] for leg in legs]
    out["leg_time_ratio_max"] = max((leg["ratio"] for leg in legs), default=None)
    out["overshoot_m"] = overshoots
    out["max_overshoot_m"] = max(overshoots, default=None)
    out["cross_track_max_m"] = [c[0] for c in cross]
    out["cross_track_rms_m"] = [c[1] for c in cross]
    out["max_cross_track_m"] = max((c[0] for c in cross), default=None)
    out["waypoint_distance_m"] = [
        float(
            np.min(
                np.linalg.norm(xy[(t >= reached_t[i] - 0.05) & (t <= reached_t[i] + 0.05)] - w, axis=1), initial=np.inf
            )
        )
        for i, w in enumerate(wps)
        if i in reached_t
    ]
    return out


STOPPED_MPS = 0.1  # a vehicle this slow has stopped (the end of the last waypoint's overshoot)
RIPPLE_WINDOW_S = 0.5  # windows of this length ...
CONSTANT_SPEED_MPS = 0.05  # ... over which the speed varies by less than this ...
MOVING_MPS = 0.5  # ... above this speed count as flying at constant speed


def command_ripple(t_cmd, targets, t_est, v_est, t0: float, t1: float) -> tuple[float | None, int]:
    """(median over windows at constant speed of the attitude targets' peak-to-peak, rad (the larger
    axis), number of such windows). A planner riding the velocity box with bang-bang targets shows
    here (0.27 rad); a smooth one stays under 0.01 rad. (None, 0) without such windows."""
    keep = np.isfinite(t_cmd) & np.all(np.isfinite(targets), axis=1) & (t_cmd >= t0) & (t_cmd <= t1)
    t_cmd, targets = t_cmd[keep], targets[keep]
    if len(t_cmd) < 3 or len(t_est) < 2:
        return None, 0
    speed = np.hypot(np.interp(t_cmd, t_est, v_est[:, 0]), np.interp(t_cmd, t_est, v_est[:, 1]))
    n = max(2, int(round(RIPPLE_WINDOW_S / max(float(np.median(np.diff(t_cmd))), 1e-3))))
    p2p = []
    for i in range(len(t_cmd) - n + 1):
        s = speed[i : i + n]
        if s.min() > MOVING_MPS and s.max() - s.min() < CONSTANT_SPEED_MPS:
            w = targets[i : i + n]
            p2p.append(float((w.max(axis=0) - w.min(axis=0)).max()))
    return (float(np.median(p2p)) if p2p else None), len(p2p)


def leg_metrics(
    t, xy, wps, start, t0: float, reached_t: dict, v_max: float, tilt_rad: float, end_t: float | None = None
):
    """Per leg (up to the first waypoint not reached): time against the minimum, the overshoot past
    its waypoint, and the cross-track error (max, RMS) while flying it. Positions [n, 2] in any
    consistent frame.

    Overshoot: how far the vehicle went beyond the waypoint, after reaching it and before the next
    one, along the corner's outward bisector n = (u - o) / |u - o| (u the leg's direction, o the
    next leg's; n = u at the last waypoint or a reversal). Moving on along the next leg is never
    counted, whatever the turn angle (along u alone, a pentagon's 108 degree turns counted the next
    leg's progress as 0.85 m of overshoot).
    The last waypoint's overshoot counts up to `end_t` (where the vehicle first stopped after it:
    a landing's drift in wind afterwards is not overshoot; default the end of the log).
    Cross-track: the distance from the leg's line between its two ends, from leaving the previous
    waypoint to reaching this one."""
    legs, overshoots, cross = [], [], []
    prev_point, prev_t = np.asarray(start, float), t0
    for i, w in enumerate(wps):
        if i not in reached_t:
            break
        r_t = reached_t[i]
        d = w - prev_point
        dist = float(np.linalg.norm(d))
        t_min = dist / v_max + v_max / (GRAVITY_MPS2 * math.tan(tilt_rad))
        legs.append({"leg": i, "time_s": r_t - prev_t, "min_time_s": t_min, "ratio": (r_t - prev_t) / t_min})
        u = d / max(dist, 1e-9)
        n = u
        if i + 1 < len(wps):
            o = wps[i + 1] - w
            b = u - o / max(float(np.linalg.norm(o)), 1e-9)
            # straight on (b = 0): passing the waypoint is progress, not overshoot; a reversal gives n = u
            n = b / np.linalg.norm(b) if np.linalg.norm(b) > 1e-6 else None
        until = reached_t.get(i + 1, t[-1] if end_t is None else end_t)
        after = (t >= r_t) & (t <= until)
        past = 0.0 if n is None or not after.any() else float(max(0.0, ((xy[after] - w) @ n).max()))
        overshoots.append(past)
        legs[-1]["past_along_leg_m"] = float(max(0.0, ((xy[after] - w) @ u).max())) if after.any() else 0.0
        during = (t >= prev_t) & (t <= r_t)
        if during.any() and dist > 1e-9:
            rel = xy[during] - prev_point
            off = np.abs(rel[:, 0] * u[1] - rel[:, 1] * u[0])
            cross.append((float(off.max()), float(np.sqrt(np.mean(off**2)))))
        else:
            cross.append((0.0, 0.0))
        prev_point, prev_t = w, r_t
    return legs, overshoots, cross


def _longest_gap(stamps: list[float], t0: float | None, t1: float | None) -> float | None:
    """The longest interval within [t0, t1] without a stamp (t1: the last stamp or t0 if none)."""
    if t0 is None:
        return None
    inside = sorted(t for t in stamps if t >= t0 and (t1 is None or t <= t1))
    end = max(t1, t0) if t1 is not None else (inside[-1] if inside else t0)
    edges = [t0, *inside, end]
    return float(max(b - a for a, b in zip(edges, edges[1:])))
