"""The quadrotor experiment over seeds x wind x vehicle: every condition is collect -> train -> fly
the rectangle (+-2, +-3) m in the fence (-3, 3, -4, 4) m (or the mission of --plan), one sweep
job per (vehicle, wind, seed) on Ray or this machine's process pool (`autopilot.experiments.sweep`).

Prints one JSON object: `conditions` (per vehicle and wind: each metric's median and worst over
the seeds, the worst being the minimum of waypoints_reached and the maximum of the others) and
`runs` (every job's report); writes `table.md` (median (worst) per condition, for
docs/quadrotor.md) and `runs.jsonl` (one line per finished job: a restarted sweep skips them) to
--out. Metrics are judged by the simulator's ground truth (SIM_STATE), as `logs inspect` does.

Our SITL runs in lockstep (a job takes about 1.5 minutes with the 480 s collection, most of it CPU);
ArduCopter SITL runs free at real time (about 4 minutes a job, its boot at 10x) on an instance of its own. Each job
asks for 2 cores (--cpus-per-job): on this 2-core machine two flights at once missed their
wall-clock planning budget (1.4 % fallbacks); one at a time, none did.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from autopilot.experiments.pipeline import add_mission_options, parse_half_size  # noqa: E402
from autopilot.experiments.quad_sweep import (  # noqa: E402
    FLY_CONDITION,
    VEHICLES,
    markdown_table,
    summarize,
    wind_label,
)
from autopilot.experiments.sweep import ENGINES, Job, default_engine, run_sweep  # noqa: E402
from sim.ardupilot import find_arducopter  # noqa: E402

DEFAULT_WINDS = ("0,0", "2,0", "0,2")


def parse_wind(text: str) -> list[float]:
    try:
        wind = [float(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"wind {text!r}: expected N,E in m/s, e.g. 2,0") from None
    if len(wind) != 2 or not all(abs(v) < 20 for v in wind):
        raise argparse.ArgumentTypeError(f"wind {text!r}: expected N,E in m/s, each under 20")
    return wind


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", default="0,1,2", help="collection seeds, comma separated (default 0,1,2)")
    ap.add_argument(
        "--wind",
        type=parse_wind,
        action="append",
        metavar="N,E",
        help="a wind condition, towards north, east in m/s; repeat for more (default: 0,0 and 2,0 and 0,2)",
    )
    ap.add_argument("--gust", type=float, default=0.5, help="gusts in the windy conditions, m/s (default 0.5)")
    ap.add_argument(
        "--vehicles", default="sitl", help=f"comma separated, of {', '.join(VEHICLES)} (default sitl: our SITL)"
    )
    ap.add_argument(
        "--loss",
        type=float,
        default=0.0,
        help="message loss both ways during the flights, 0..1 (default 0; our SITL only: the flight then "
        "runs at real time)",
    )
    ap.add_argument("--latency", type=float, default=0.0, help="latency of the vehicle's messages, s (default 0)")
    ap.add_argument(
        "--max-compensated-age",
        type=float,
        default=0.2,
        metavar="S",
        help="the flights' latency compensation, at most this many seconds (`autopilot fly`'s; 0: off; default 0.2)",
    )
    ap.add_argument("--collect", type=float, default=480.0, help="seconds of excitation flight (default 480)")
    ap.add_argument("--restarts", type=int, default=10, help="GP hyperparameter restarts (default 10)")
    ap.add_argument("--plan", type=Path, default=None, help="a QGroundControl .plan mission (default: the rectangle)")
    add_mission_options(
        ap, "fly a rectangle of these half sizes, m, the fence 1 m outside it (default: the paper's rectangle)"
    )
    ap.add_argument(
        "--engine", choices=ENGINES, default=default_engine(), help=f"Ray or processes (default {default_engine()})"
    )
    ap.add_argument("--address", default=None, metavar="auto|HOST:PORT", help="join this Ray cluster (default none)")
    ap.add_argument(
        "--workers", type=int, default=os.cpu_count(), help=f"local cores to use (default {os.cpu_count()})"
    )
    ap.add_argument(
        "--cpus-per-job",
        type=float,
        default=2.0,
        help="cores each flight keeps busy (default 2: the simulator's process and the companion; with "
        "less, concurrent flights on a small machine miss their wall-clock planning budget)",
    )
    ap.add_argument("--out", type=Path, default=Path("runs/quad_sweep"), help="output folder (default runs/quad_sweep)")
    args = ap.parse_args()
    try:
        seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
    except ValueError:
        ap.error(f"--seeds takes integers, comma separated; got {args.seeds!r}")
    vehicles = [v.strip() for v in args.vehicles.split(",") if v.strip()]
    if not seeds or not vehicles or any(v not in VEHICLES for v in vehicles):
        ap.error(f"give at least one seed and vehicles among {', '.join(VEHICLES)}")
    if args.collect <= 0 or args.restarts < 1 or args.workers < 1 or args.gust < 0 or args.cpus_per_job <= 0:
        ap.error("--collect, --restarts, --workers and --cpus-per-job must be positive, --gust >= 0")
    if not 0.0 <= args.loss < 1.0 or not 0.0 <= args.latency < 1.0:
        ap.error("--loss takes 0..1 and --latency seconds under 1")
    if any(v.startswith("arducopter") for v in vehicles) and (args.loss or args.latency):
        ap.error("--loss and --latency fault our SITL's link: ArduCopter SITL has none to set")
    if args.address is not None and args.engine != "ray":
        ap.error("--address joins a Ray cluster: it needs --engine ray")
    if any(v.startswith("arducopter") for v in vehicles) and find_arducopter()[0] is None:
        ap.error(f"arducopter: {find_arducopter()[1]}")
    if args.plan is not None and not args.plan.is_file():
        ap.error(f"--plan {args.plan}: no such file")
    winds = args.wind or [parse_wind(w) for w in DEFAULT_WINDS]
    if not 0.2 <= args.speed_limit <= 10.0:
        ap.error(f"--speed-limit takes 0.2..10 m/s, got {args.speed_limit:g}")
    half_size = None
    if args.half_size is not None:
        if args.plan is not None:
            ap.error("--half-size flies a rectangle: give it or --plan, not both")
        try:
            half_size = list(parse_half_size(args.half_size))
        except ValueError as e:
            ap.error(str(e))

    jobs = []
    for v in vehicles:
        for w in winds:
            for s in seeds:
                kwargs = {
                    "vehicle": v,
                    "seed": s,
                    "wind": w,
                    "gust_mps": args.gust if any(w) else 0.0,
                    "collect_s": args.collect,
                    "restarts": args.restarts,
                    "plan": str(args.plan.resolve()) if args.plan else None,
                    "loss": args.loss,
                    "latency_s": args.latency,
                }
                if args.speed_limit != 1.0 or half_size or args.speed_shape != "box":  # earlier sweeps' keys stay valid
                    kwargs.update(speed_limit_mps=args.speed_limit, half_size_m=half_size, speed_shape=args.speed_shape)
                if args.max_compensated_age != 0.2:
                    kwargs.update(max_compensated_age_s=args.max_compensated_age)
                # a folder per job's arguments: another --collect never overwrites what runs.jsonl points to
                tag = hashlib.sha1(json.dumps(kwargs, sort_keys=True).encode()).hexdigest()[:8]
                where = args.out / f"{v}-{wind_label(w).replace(',', '_')}-seed{s}-{tag}"
                jobs.append(Job(FLY_CONDITION, {**kwargs, "out_dir": str(where.resolve())}, cpus=args.cpus_per_job))
    say = lambda msg: print(f"quad_sweep: {msg}", file=sys.stderr, flush=True)  # noqa: E731
    say(f"{len(jobs)} jobs ({len(vehicles)} vehicle(s) x {len(winds)} wind(s) x {len(seeds)} seed(s)) on {args.engine}")

    def done(job, r) -> None:
        speed = r.get("max_speed_mps")
        speed_text = "no speed (no truth in the mission)" if speed is None else f"{speed:.3f} m/s"
        reached = f"{r['waypoints_reached']}/{r['waypoints_total']}"
        say(f"{r['vehicle']} {r['wind']} seed {r['seed']}: {r['result']}, {reached}, {speed_text}")

    outcome = run_sweep(
        jobs, args.out / "runs.jsonl", args.engine, args.address, args.workers, title="flights", on_result=done
    )
    for key, why in outcome.failed.items():
        say(f"job {json.loads(key)} failed: {why}")
    runs = outcome.ordered(jobs)
    if not runs:
        say("no job finished")
        return 1
    out = {"conditions": summarize(runs), "runs": runs, "failed": len(outcome.failed), "retried": outcome.retried}
    table = markdown_table(out["conditions"])
    (args.out / "table.md").write_text(table + "\n")
    (args.out / "results.json").write_text(json.dumps(out, indent=1))
    print(json.dumps(out))
    print(table, file=sys.stderr)
    return 1 if outcome.failed else 0


if __name__ == "__main__":
    sys.exit(main())
