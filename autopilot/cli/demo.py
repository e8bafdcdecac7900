"""`autopilot demo`: the whole quadrotor pipeline on the SITL (`run_quad_demo`), or with
`--cartpole` the extended cart pole agent (`run_demo`).

Cart pole: the RL-RCO agent learns the extended cart pole from scratch in a few episodes (a 30-step
sinusoid bootstrap, then FITC GP models re-learned after every episode and a 100-step SQP plan
every 20 ms step), then the learned model's multi-step prediction accuracy is reported on
held-out episodes of random forces.
"""

from __future__ import annotations

import json
from pathlib import Path

from autopilot.outcomes import FlightResult


def add_parser(sub) -> list[str]:
    demo = sub.add_parser(
        "demo",
        help="the whole pipeline on the simulator: collect, train, fly the paper's rectangle (no hardware needed)",
        description="Start the SITL quadrotor, fly an excitation pattern to collect data, train the GP dynamics "
        "models, fly the paper's rectangle (+-2, +-3) m under the 1 m/s velocity box with the learned-GP MPC, "
        "and print a summary and where the logs are. --cartpole runs the extended cart pole agent instead.",
    )
    demo.add_argument("--collect", type=float, default=150.0, help="seconds of excitation flight (default 150)")
    demo.add_argument("--out", type=Path, default=Path("runs/demo"), help="output folder (default runs/demo)")
    demo.add_argument("--cartpole", action="store_true", help="the extended cart pole agent instead of the quadrotor")
    demo.add_argument("--episodes", type=int, default=5, help="cart pole: learning episodes (default 5)")
    demo.add_argument("--selection", choices=("ard", "manual"), default="ard", help="GP input selection (default ard)")
    demo.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    demo.add_argument("--json", action="store_true", help="also print the results as one JSON object")
    return ["demo"]


def run(args) -> int:
    if not args.cartpole:
        return run_quad_demo(args.out, args.collect, args.seed, args.json)
    if args.episodes < 1:
        raise ValueError("--episodes must be >= 1")
    run_demo(episodes=args.episodes, seed=args.seed, selection=args.selection, as_json=args.json)
    return 0


def run_demo(episodes: int = 5, seed: int = 0, selection: str = "ard", as_json: bool = False) -> dict:
    from autopilot.experiments.cartpole import run_cartpole
    from autopilot.learning.validation import format_rmse_table

    print(f"RL-RCO on the extended cart pole ({selection} variable selection, seed {seed}):")
    print("start uniformly in |x| <= 1 m, |theta| <= 10 deg; goal x = 0; fail at |x| >= 2.4 m or |theta| >= 12 deg")
    print(
        f"{'episode':>7} {'steps':>5} {'result':>8} {'final |x| (m)':>13} {'learn (s)':>9} "
        f"{'plan p50/p99 (ms)':>17} {'data':>5}"
    )

    record = run_cartpole(selection, episodes, seed, validate=True)
    for ep in record["episodes"]:
        print(
            f"{ep['episode']:>7} {ep['steps']:>5} {'success' if ep['success'] else 'FAILED':>8} "
            f"{ep['final_distance_m']:>13.2e} {ep['learn_s']:>9.2f} "
            f"{ep['plan_ms_median']:>8.1f}/{ep['plan_ms_p99']:<8.1f} {ep['transitions']:>5}"
        )
    first = next((ep["episode"] for ep in record["episodes"] if ep["success"]), None)
    print(f"first successful episode: {first}" if first else "no successful episode yet: try more --episodes")
    result = {"record": {k: v for k, v in record.items() if k != "episodes"}, "first_success": first}
    result["episodes"] = [{k: v for k, v in ep.items() if k != "plan_ms"} for ep in record["episodes"]]
    result["rmse"] = record.get("rmse", {})
    if record.get("rmse"):
        print("learned model, held-out open-loop RMSE after k steps (0.02 s each):")
        print(format_rmse_table({int(k): v for k, v in record["rmse"].items()}))
    if as_json:
        print(json.dumps(result))
    return result


def run_quad_demo(out_dir: Path, collect_s: float = 150.0, seed: int = 0, as_json: bool = False) -> int:
    """Collect -> train -> fly the rectangle on the SITL; prints the summary. Returns the exit code."""
    from autopilot.experiments.pipeline import RECTANGLE, run_pipeline
    from logs.figures import flight_series, plot_flight
    from logs.reader import read_log

    r = run_pipeline(out_dir, collect_s=collect_s, seed=seed, progress=True)
    m, f = r["metrics"], r["flight"]

    records = list(read_log(r["logs"]["fly"]))
    figures = plot_flight(flight_series(records), out_dir, 1.0, [(w.north_m, w.east_m) for w in RECTANGLE])
    print()
    print(f"waypoints reached: {m.get('waypoints_reached')}/{m.get('waypoints_total')} (within 10 cm)")
    from logs.inspect import number_text

    print(f"max speed (true, |vx| or |vy|): {number_text(m.get('max_speed_mps'), '.3f')} m/s (box 1 m/s)")
    print(f"max overshoot past a waypoint: {number_text(m.get('max_overshoot_m'), '.3f')} m")
    print(f"leg time / minimum, worst leg: {number_text(m.get('leg_time_ratio_max'))}")
    print(f"attitude targets at constant speed: {number_text(m.get('command_ripple_rad'), '.4f')} rad peak to peak")
    print(
        f"cycle time median {m['cycle_ms_median']:.1f} ms, p99 {m['cycle_ms_p99']:.1f} ms; "
        f"{m['deadline_misses']} deadline misses, {m['relaxations']} relaxed plans, {m['fallbacks']} fallbacks"
    )
    print(
        f"took {r['wall_s']['total']:.0f} s (collect {r['wall_s']['collect']:.0f}, train {r['wall_s']['train']:.0f}, "
        f"fly {r['wall_s']['fly']:.0f})"
    )
    print(f"logs: {r['logs']['collect']}, {r['logs']['fly']}; model: {r['model']}")
    print(f"figures: {', '.join(str(p) for p in figures)}")
    print(f"look at the flight: autopilot logs inspect {r['logs']['fly']}  |  rerun {r['logs']['rerun']}")
    if as_json:
        print(json.dumps(r))
    return 0 if f["result"] == FlightResult.COMPLETE and m.get("waypoints_reached") == m.get("waypoints_total") else 1
