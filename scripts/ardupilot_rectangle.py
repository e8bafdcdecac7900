"""The quadrotor experiment on the real ArduCopter firmware: for each collection seed, collect
(300 s at speedup 2) -> train (with the model check) -> fly the rectangle (+-2, +-3) m with the
fence (-3, 3, -4, 4) m at speedup 1 on ArduCopter 4.7 SITL; then one `--episodes` run (the paper's
learning loop) on the first seed's model. Prints one JSON object on stdout (progress on stderr):

  seeds      one object per seed (its single pass)
  worst      each key's worst value over the seeds (minimum of waypoints_reached and
             effectiveness_sign_ok_fraction, maximum of the others)
  episodes   one object per pass of the --episodes run (omit with --episodes 1)

each with waypoints_reached, waypoints_total, max_speed_mps (true, SIM_STATE), fence_breach_m,
fallback_fraction, deadline_misses, leg_time_ratio_max, cycle_ms_p99 and the model's
effectiveness_sign_ok_fraction. Needs the ArduCopter SITL binary: $ARDUCOPTER_SITL or
../shared/ardupilot/arducopter (see sim/ardupilot.py). About 4 minutes per seed plus 2 per episode (the boot at 10x).

`--speed-limit 3 --half-size 10,15` flies a faster, larger rectangle (the fence 1 m outside it; the
collection then flies fast runs across a field of 3.5 s times the limit around home).

`--physics jsbsim` flies the firmware over our JSBSim quadrotor instead (ArduPilot's JSON backend,
`sim/json_backend.py`), collection and flight in lockstep: about 1 minute per seed; `--wind` and
`--gust` are then our physics' wind and gusts.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from autopilot.companion.settings import FlightSettings  # noqa: E402
from autopilot.experiments.ardupilot import run_ardupilot_rectangle, worst  # noqa: E402
from autopilot.experiments.pipeline import add_mission_options, parse_half_size, rectangle  # noqa: E402
from autopilot.experiments.progress import log_lines  # noqa: E402
from sim.ardupilot import find_arducopter  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", default="0,1,2", help="collection seeds, comma separated (default 0,1,2)")
    ap.add_argument("--episodes", type=int, default=3, help="passes of the learning-loop run on seed 0 (default 3)")
    ap.add_argument("--wind", default=None, metavar="N,E", help="steady wind towards north, east, m/s (default none)")
    ap.add_argument("--collect", type=float, default=300.0, help="seconds of excitation flight (default 300)")
    ap.add_argument("--instance", type=int, default=7, help="ArduCopter SITL instance: TCP 5760 + 10 N (default 7)")
    ap.add_argument("--out", type=Path, default=Path("runs/ardupilot_rectangle"), help="output folder")
    ap.add_argument(
        "--physics",
        choices=("builtin", "jsbsim"),
        default="builtin",
        help="ArduPilot's own multicopter model, free-running at real time (default), or our JSBSim "
        "quadrotor through the JSON backend, in lockstep",
    )
    ap.add_argument("--gust", type=float, default=0.0, help="gusts in m/s: SIM_WIND_TURB, or ours with jsbsim")
    add_mission_options(
        ap, "the rectangle's half sizes, m, the fence 1 m outside it (default 2,3: the paper's rectangle)"
    )
    args = ap.parse_args()
    try:
        settings = FlightSettings(speed_limit_mps=args.speed_limit, speed_shape=args.speed_shape)
        half = parse_half_size(args.half_size or "2,3")
        waypoints, fence = rectangle(*half)
    except ValueError as e:
        ap.error(str(e))
    binary, why = find_arducopter()
    if binary is None:
        print(f"ardupilot_rectangle: {why}", file=sys.stderr)
        return 2
    try:
        seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
        wind = tuple(float(v) for v in args.wind.split(",")) if args.wind else None
    except ValueError:
        print(f"ardupilot_rectangle: --seeds takes integers and --wind N,E numbers, got {args.seeds!r}, {args.wind!r}")
        return 2
    if not seeds or (wind is not None and len(wind) != 2) or args.episodes < 1:
        print("ardupilot_rectangle: give at least one seed, --wind N,E and --episodes >= 1", file=sys.stderr)
        return 2
    log_lines(flights=False)
    runs = []
    for s in seeds:
        r = run_ardupilot_rectangle(
            args.out / f"seed{s}",
            s,
            args.collect,
            wind=wind,
            turbulence_mps=args.gust,
            instance=args.instance,
            physics=args.physics,
            settings=settings,
            waypoints=waypoints,
            fence=fence,
        )
        print(f"[seed {s}] {json.dumps(r['passes'][0])}", file=sys.stderr, flush=True)
        runs.append(r)
    out = {"seeds": [dict(seed=r["seed"], **r["passes"][0]) for r in runs], "wind": wind}
    out.update(speed_limit_mps=args.speed_limit, speed_shape=args.speed_shape, half_size_m=half)
    out["worst"] = worst(out["seeds"])
    if args.episodes > 1:
        first = runs[0]
        e = run_ardupilot_rectangle(
            args.out / f"seed{first['seed']}-episodes",
            first["seed"],
            episodes=args.episodes,
            wind=wind,
            instance=args.instance,
            model=Path(first["model"]),
            training_logs=(Path(first["logs"]["collect"]),),
            turbulence_mps=args.gust,
            physics=args.physics,
            settings=settings,
            waypoints=waypoints,
            fence=fence,
        )
        out["episodes"] = e["passes"]
        out["episodes_result"] = e["result"]
    (args.out / "results.json").write_text(json.dumps(out, indent=1))
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
