"""The paper's quadrotor experiment on the SITL: collect -> train -> fly the rectangle
(+-2, +-3) m under the 1 m/s velocity box; prints one JSON object and writes Figures 4 and 5.
`--speed-limit 3 --half-size 10,15` flies a faster, larger mission (the fence 1 m outside it; the
collection then flies fast runs across a field of 3.5 s times the limit around home).

Everything runs over real sockets: `autopilot sim` (JSBSim quadrotor, ArduCopter-like flight
controller, lockstep) in a child process and the companion in this one. The metrics come from the
flight log through `logs.metrics` (the same module `autopilot logs inspect` uses), judged by the
simulator's ground truth (SIM_STATE):

  waypoints_reached / waypoints_total   within 10 cm
  max_speed_mps        largest true |v_x| or |v_y| during the mission        (target <= limit + 0.05)
  max_overshoot_m      largest distance past a waypoint along the corner's outward bisector (<= 0.10)
  overshoot_along_leg_m  the same along the leg's own direction (the definition before 2026-12-16)
  max_cross_track_m    largest distance from a leg's line while flying it
  leg_times_s, leg_time_ratio_max   leg time over distance / v + v / (g tan(max tilt)) (<= 1.5)
  cycle_ms_median, cycle_ms_p99     the control cycle's compute, wall time     (p99 < 40)
  deadline_misses      cycles whose compute exceeded the 40 ms period          (target 0)
  relaxations          cycles whose plan relaxed constraints (Algorithm 1)
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from autopilot.companion.settings import FlightSettings  # noqa: E402
from autopilot.experiments.pipeline import RECTANGLE, add_mission_options, parse_half_size, rectangle, run_pipeline  # noqa: E402
from autopilot.experiments.progress import log_lines  # noqa: E402
from logs.figures import flight_series, plot_flight  # noqa: E402
from logs.reader import read_log  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument(
        "--collect", type=float, default=480.0, help="seconds of excitation flight (default 480, as the paper)"
    )
    ap.add_argument("--restarts", type=int, default=10, help="GP hyperparameter restarts (default 10)")
    ap.add_argument("--seed", type=int, default=0, help="the simulator's and the collection's seed (default 0)")
    ap.add_argument("--wind", default=None, metavar="N,E", help="steady wind, m/s (default none)")
    ap.add_argument("--gust", type=float, default=0.0, help="gust standard deviation, m/s (default 0)")
    ap.add_argument(
        "--loss",
        type=float,
        default=0.0,
        help="message loss both ways during the flight, 0..1 (default 0; the flight "
        "then runs free at real time on a fresh simulator, after the clean lockstep collection)",
    )
    ap.add_argument(
        "--latency", type=float, default=0.0, help="latency of the vehicle's messages in flight, s (default 0)"
    )
    ap.add_argument("--out", type=Path, default=Path("runs/quad_rectangle"), help="output folder")
    ap.add_argument("--objective", choices=("fitc", "vfe"), default=None, help="GP objective (default: the preset's)")
    ap.add_argument(
        "--prior-mean", choices=("zero", "linear"), default=None, help="GP prior mean (default: the preset's)"
    )
    add_mission_options(
        ap,
        "the rectangle's half sizes, m, with the fence 1 m outside it (default 2,3, the paper's, with the "
        "default fence 2 m outside)",
    )
    args = ap.parse_args()
    try:
        settings = FlightSettings(speed_limit_mps=args.speed_limit, speed_shape=args.speed_shape)
        waypoints, fence = RECTANGLE, None
        if args.half_size is not None:
            waypoints, fence = rectangle(*parse_half_size(args.half_size))
    except ValueError as e:
        ap.error(str(e))
    sim_args = ["--seed", str(args.seed)]
    if args.wind:
        sim_args += ["--wind", args.wind]
    if args.gust:
        sim_args += ["--gust", str(args.gust)]
    faults = []  # for the flight only (see run_pipeline)
    if args.loss:
        faults += ["--loss", str(args.loss)]
    if args.latency:
        faults += ["--latency", str(args.latency)]
    log_lines()
    training = {k: v for k, v in (("objective", args.objective), ("prior_mean", args.prior_mean)) if v is not None}
    r = run_pipeline(
        args.out,
        args.collect,
        args.restarts,
        args.seed,
        sim_args,
        training=training,
        link_faults=faults,
        progress=True,
        waypoints=waypoints,
        fence=fence,
        settings=settings,
    )
    m = r["metrics"]
    wps = [(w.north_m, w.east_m) for w in waypoints]
    figures = plot_flight(flight_series(read_log(r["logs"]["fly"])), args.out, args.speed_limit, wps)
    keys = (
        "waypoints_reached",
        "waypoints_total",
        "max_speed_mps",
        "max_speed_flight_mps",
        "fence_breach_m",
        "max_overshoot_m",
        "overshoot_m",
        "overshoot_along_leg_m",
        "max_cross_track_m",
        "leg_times_s",
        "leg_min_times_s",
        "leg_time_ratio_max",
        "cycle_ms_median",
        "cycle_ms_p99",
        "cycle_ms_max",
        "deadline_misses",
        "relaxations",
        "fallbacks",
        "waypoint_distance_m",
        "command_ripple_rad",
        "truth_source",
    )
    out = {k: m.get(k) for k in keys}
    out.update(
        result=r["flight"]["result"],
        late_cycles=r["flight"]["late_cycles"],
        collect_s=r["collect_s"],
        collect_samples=r["collect_samples"],
        speed_limit_mps=args.speed_limit,
        speed_shape=args.speed_shape,
        half_size_m=args.half_size,
        wind=args.wind,
        gust_mps=args.gust,
        loss=args.loss,
        latency_s=args.latency,
        wall_s=r["wall_s"],
        logs=r["logs"],
        model=r["model"],
        model_check=r["model_check"],
        figures=[str(p) for p in figures],
    )
    (args.out / "results.json").write_text(json.dumps(out, indent=1))
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
