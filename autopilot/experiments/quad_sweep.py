"""The quadrotor experiment over conditions: one sweep job per (vehicle, wind, collection seed)
does collect -> train -> fly a mission (the paper's rectangle, or a QGroundControl .plan) and
returns the flight's report; `summarize` gives each condition's median and worst over the seeds.

Vehicles: "sitl" (our SITL in lockstep, a fresh process on a free port per job), "arducopter"
(the real ArduCopter 4.7 SITL firmware on its own physics, free-running) and "arducopter-jsbsim"
(the firmware flying our JSBSim quadrotor in lockstep, `sim.json_backend`); each ArduCopter job
reserves its own instance, so jobs on one machine use distinct `-I N` ports.
"""

from __future__ import annotations

import statistics
from pathlib import Path

from autopilot.companion.missions import Fence, Waypoint, load_plan
from autopilot.companion.settings import FlightSettings
from autopilot.experiments.ardupilot import run_ardupilot_rectangle
from autopilot.experiments.pipeline import rectangle, run_pipeline
from autopilot.outcomes import FlightResult
from sim.ardupilot import reserve_instance

VEHICLES = ("sitl", "arducopter", "arducopter-jsbsim")
FLY_CONDITION = "autopilot.experiments.quad_sweep:fly_condition"
# the report of one flight, judged by SIM_STATE (logs.metrics); the worst of each is its maximum,
# but for these two
REPORT_KEYS = (
    "waypoints_reached",
    "waypoints_total",
    "max_speed_mps",
    "max_speed_flight_mps",
    "max_overshoot_m",
    "max_cross_track_m",
    "fence_breach_m",
    "leg_time_ratio_max",
    "deadline_misses",
    "fallback_fraction",
    "cycle_ms_p99",
    "command_ripple_rad",
)
LOWEST_IS_WORST = ("waypoints_reached", "effectiveness_sign_ok_fraction")


def wind_label(wind: list[float] | None) -> str:
    return "calm" if not wind or (wind[0] == 0 and wind[1] == 0) else f"{wind[0]:g},{wind[1]:g}"


def fly_condition(
    vehicle: str,
    seed: int,
    out_dir: str,
    wind: list[float] | None = None,
    gust_mps: float = 0.0,
    collect_s: float = 480.0,
    restarts: int = 10,
    plan: str | None = None,
    loss: float = 0.0,
    latency_s: float = 0.0,
    speed_limit_mps: float = 1.0,
    half_size_m: list[float] | None = None,
    speed_shape: str = "box",
    max_compensated_age_s: float = 0.2,
) -> dict:
    """One sweep job: collect (seed) -> train -> fly, in `wind` (north, east) m/s with gusts of
    `gust_mps` (our SITL's --gust; ArduCopter's SIM_WIND_TURB). `loss` (0..1, both ways) and
    `latency_s` (the vehicle's messages) fault our SITL's link during the flight, which then runs at
    real time (`pipeline.run_pipeline`). `speed_limit_mps`: the speed limit (the collection flies fast
    runs above 1 m/s), `speed_shape` its shape (box or disk); `half_size_m` (N, E): a rectangle of
    that size, its fence 1 m outside, instead of the paper's; `max_compensated_age_s`: the flights'
    latency compensation (0: off). Returns the report (REPORT_KEYS)."""
    if vehicle not in VEHICLES:
        raise ValueError(f"unknown vehicle {vehicle!r}: use one of {', '.join(VEHICLES)}")
    if vehicle.startswith("arducopter") and (loss or latency_s):
        raise ValueError("link faults (loss, latency) are our SITL's: ArduCopter SITL has none to set")
    waypoints, fence = rectangle(*half_size_m) if half_size_m else mission_of(plan)
    settings = FlightSettings(
        speed_limit_mps=speed_limit_mps, speed_shape=speed_shape, max_compensated_age_s=max_compensated_age_s
    )
    out = Path(out_dir)
    windy = wind is not None and (wind[0] != 0 or wind[1] != 0)
    if vehicle == "sitl":
        sim_args = ["--seed", str(seed)]
        if windy:
            sim_args += ["--wind", f"{wind[0]},{wind[1]}"] + (["--gust", str(gust_mps)] if gust_mps else [])
        faults = (["--loss", str(loss)] if loss else []) + (["--latency", str(latency_s)] if latency_s else [])
        r = run_pipeline(
            out, collect_s, restarts, seed, sim_args, waypoints, link_faults=faults, fence=fence, settings=settings
        )
        m = r["metrics"]
        row = {k: m.get(k) for k in REPORT_KEYS if k != "fallback_fraction"}
        row["fallback_fraction"] = m.get("fallbacks", 0) / max(m.get("cycles", 0), 1)
        row["effectiveness_sign_ok_fraction"] = r["model_check"].get("effectiveness_sign_ok_fraction")
        row["result"] = r["flight"]["result"]
    else:
        with reserve_instance() as instance:
            r = run_ardupilot_rectangle(
                out,
                seed,
                collect_s,
                wind=tuple(wind) if windy else None,
                turbulence_mps=gust_mps if windy else 0.0,
                instance=instance,
                restarts=restarts,
                waypoints=waypoints,
                fence=fence,
                physics="jsbsim" if vehicle == "arducopter-jsbsim" else "builtin",
                settings=settings,
            )
        row = {k: r["passes"][0].get(k) for k in (*REPORT_KEYS, "effectiveness_sign_ok_fraction")}
        row["result"] = r["result"]
    condition = {"vehicle": vehicle, "wind": wind_label(wind), "gust_mps": gust_mps if windy else 0.0, "seed": seed}
    return {
        **condition,
        "loss": loss,
        "latency_s": latency_s,
        "speed_limit_mps": speed_limit_mps,
        "speed_shape": speed_shape,
        "max_compensated_age_s": max_compensated_age_s,
        **row,
    }


def mission_of(plan: str | None) -> tuple[list[Waypoint], Fence | None]:
    """The rectangle (+-2, +-3) m in the box (-3, 3, -4, 4) m, or a .plan file's waypoints and fence."""
    if plan is None:
        return rectangle(2.0, 3.0)
    waypoints, fence, _ = load_plan(plan)
    return waypoints, fence


def summarize(rows: list[dict]) -> list[dict]:
    """One object per (vehicle, wind, link faults): the seeds, and each report key's median and worst."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault((r["vehicle"], r["wind"], r.get("loss", 0.0), r.get("latency_s", 0.0)), []).append(r)
    out = []
    for (vehicle, wind, loss, latency_s), group in groups.items():
        entry = {"vehicle": vehicle, "wind": wind, "loss": loss, "latency_s": latency_s}
        entry["seeds"] = sorted(r["seed"] for r in group)
        entry["completed"] = sum(r.get("result") == FlightResult.COMPLETE for r in group)
        for key in (*REPORT_KEYS, "effectiveness_sign_ok_fraction"):
            values = [r[key] for r in group if isinstance(r.get(key), int | float)]
            if not values:
                entry[key] = {"median": None, "worst": None}
                continue
            worst = min(values) if key in LOWEST_IS_WORST else max(values)
            entry[key] = {"median": statistics.median(values), "worst": worst}
        out.append(entry)
    return out


def markdown_table(summary: list[dict]) -> str:
    """The summary as a docs/quadrotor.md table: median (worst) over the seeds."""
    cols = [
        ("waypoints", "waypoints_reached", "{:.0f}"),
        ("max true speed (m/s)", "max_speed_mps", "{:.3f}"),
        ("overshoot (m)", "max_overshoot_m", "{:.3f}"),
        ("outside fence (m)", "fence_breach_m", "{:.2f}"),
        ("leg ratio", "leg_time_ratio_max", "{:.2f}"),
        ("deadline misses", "deadline_misses", "{:.0f}"),
        ("fallbacks", "fallback_fraction", "{:.1%}"),
        ("cycle p99 (ms)", "cycle_ms_p99", "{:.1f}"),
        ("ripple (rad)", "command_ripple_rad", "{:.4f}"),
    ]

    def cell(entry: dict, key: str, fmt: str) -> str:
        v = entry[key]
        if v["median"] is None:
            return "-"
        return f"{fmt.format(v['median'])} ({fmt.format(v['worst'])})"

    head = "| vehicle | wind | link faults | seeds | completed | " + " | ".join(c[0] for c in cols) + " |"
    lines = [head, "|" + "---|" * (5 + len(cols))]
    for e in summary:
        total = e["waypoints_total"]["median"]
        cells = [cell(e, key, fmt) for _, key, fmt in cols]
        if total is not None:
            cells[0] = f"{cells[0]} of {total:.0f}"
        seeds = ",".join(str(s) for s in e["seeds"])
        faults = f"{e['loss']:.0%} loss, {e['latency_s'] * 1e3:.0f} ms" if e["loss"] or e["latency_s"] else "none"
        first = [e["vehicle"], e["wind"], faults, seeds, f"{e['completed']}/{len(e['seeds'])}"]
        lines.append("| " + " | ".join(first + cells) + " |")
    return "\n".join(lines)
