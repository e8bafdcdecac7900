"""The extended cart pole experiment of the paper (Figures 2 and 3); prints one JSON object.

R independent runs x E learning episodes (after a bootstrap episode) of the RL-RCO agent, for
both variable-selection modes (`ard`: all of state and action as GP inputs; `manual`: only
[force, theta]), each run one job of a sweep (`autopilot.experiments.sweep`): Ray tasks with the
cluster extra (`--address` joins a cluster), else this machine's process pool. Every finished run
is appended to `runs.jsonl` in --out; a restarted sweep skips the runs already there. Writes
`results.json` (every episode of every run) and the figures `fig2_success_rate.png`,
`fig3_final_distance.png` to --out. The same seeds give the same runs on either engine when wall
time plays no part (`--deadline-ms inf`).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from autopilot.experiments.sweep import ENGINES, Job, default_engine, run_sweep  # noqa: E402
from logs.figures import cartpole_curves, plot_cartpole  # noqa: E402

RUN_CARTPOLE = "autopilot.experiments.cartpole:run_cartpole"


def cartpole_jobs(args, modes: list[str]) -> list[Job]:
    """One job per (run, mode): `run_cartpole` of that seed. No deadline (`--deadline-ms inf`) is
    None, so that the job, and the key a restarted sweep matches, is plain JSON."""
    deadline_s = None if np.isinf(args.deadline_ms) else args.deadline_ms / 1e3
    return [
        Job(RUN_CARTPOLE, {"selection": m, "episodes": args.episodes, "seed": args.seed + r, "deadline_s": deadline_s})
        for r in range(args.runs)
        for m in modes
    ]


def run_all(args, modes: list[str]) -> list[dict]:
    """Every (mode, seed) run on the sweep engine, with a progress bar; sorted records. Each finished
    run is appended to runs.jsonl, so a stopped sweep keeps its runs and a restarted one skips them."""
    jobs = cartpole_jobs(args, modes)
    outcome = run_sweep(jobs, args.out / "runs.jsonl", args.engine, args.address, args.workers, title="cart pole runs")
    if outcome.failed:
        for key, why in outcome.failed.items():
            print(f"cartpole_experiment: run {json.loads(key)} failed: {why}", file=sys.stderr)
        raise SystemExit(
            f"cartpole_experiment: {len(outcome.failed)} of {len(jobs)} runs failed; the others are kept "
            f"in {args.out / 'runs.jsonl'} (run again to retry only the failed ones)"
        )
    records = outcome.ordered(jobs)
    records.sort(key=lambda r: (r["selection"], r["seed"]))
    return records


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=50, help="independent runs per mode (default 50, the paper's)")
    ap.add_argument("--episodes", type=int, default=20, help="learning episodes per run (default 20)")
    ap.add_argument("--seed", type=int, default=0, help="base seed; run r uses seed + r (default 0)")
    ap.add_argument("--out", type=Path, default=Path("runs/cartpole"), help="output folder (default runs/cartpole)")
    ap.add_argument(
        "--engine",
        choices=ENGINES,
        default=default_engine(),
        help=f"where the runs go: Ray tasks or this machine's process pool (default {default_engine()}: "
        "ray where the cluster extra is installed)",
    )
    ap.add_argument(
        "--address",
        default=None,
        metavar="auto|HOST:PORT",
        help="join this Ray cluster (default: none, a local Ray instance on --workers cores)",
    )
    ap.add_argument(
        "--workers", type=int, default=os.cpu_count(), help=f"local workers (default: all {os.cpu_count()} cores)"
    )
    ap.add_argument("--modes", default="ard,manual", help="variable selections, comma separated (default ard,manual)")
    ap.add_argument("--deadline-ms", type=float, default=20.0, help="planning budget per step (default 20 = period)")
    ap.add_argument("--quick", action="store_true", help="a few runs, enough episodes to learn (under 5 minutes)")
    ap.add_argument(
        "--summarize",
        type=Path,
        default=None,
        metavar="RESULTS_JSON",
        help="redraw the figures and the summary from an earlier results.json "
        "(or the runs.jsonl of a stopped sweep), running nothing",
    )
    args = ap.parse_args()
    if args.quick:
        args.runs, args.episodes = 3, 6
    modes = list(dict.fromkeys(m.strip() for m in args.modes.split(",") if m.strip()))  # each once
    for m in modes:
        if m not in ("ard", "manual"):
            ap.error(f"unknown mode {m!r}: use ard and/or manual")
    if args.runs < 1 or args.episodes < 1 or args.workers < 1:
        ap.error("--runs, --episodes and --workers must be >= 1")
    if args.address is not None and args.engine != "ray":
        ap.error("--address joins a Ray cluster: it needs --engine ray")

    t0 = time.perf_counter()
    if args.summarize is not None:
        text = args.summarize.read_text()
        if args.summarize.suffix == ".jsonl":  # the runs a stopped sweep finished
            lines = [json.loads(line) for line in text.splitlines() if line.strip()]
            per_run = ("seed", "selection")  # what differs between the runs of one sweep
            settings = {json.dumps({k: v for k, v in rec.get("job", {}).items() if k not in per_run}) for rec in lines}
            if len(settings) > 1:
                ap.error(
                    f"{args.summarize} holds runs of {len(settings)} different settings (episodes, deadline): "
                    "summarize one sweep's file (move runs.jsonl away before changing them)"
                )
            records, wall_s = [rec.get("result", rec) for rec in lines], None  # sweep lines, or older bare records
        else:
            saved = json.loads(text)
            records, wall_s = saved["runs"], saved.get("summary", {}).get("wall_s")
        if not records:
            ap.error(f"{args.summarize}: no finished runs in it")
        args.runs = len({r["seed"] for r in records})
        args.episodes = min(len(r["episodes"]) for r in records)
        modes = sorted({r["selection"] for r in records})
    else:
        records = run_all(args, modes)
        wall_s = time.perf_counter() - t0
    args.out.mkdir(parents=True, exist_ok=True)
    figures = plot_cartpole(records, args.out)
    curves = cartpole_curves(records)
    plan_ms = np.concatenate([e["plan_ms"] for r in records for e in r["episodes"]])
    summary = {
        "runs": args.runs,
        "episodes": args.episodes,
        "modes": modes,
        "seed": args.seed,
        "wall_s": wall_s,
        "plan_ms_median": float(np.median(plan_ms)),
        "plan_ms_p99": float(np.percentile(plan_ms, 99)),
        "plan_ms_max": float(plan_ms.max()),
        "plan_steps": int(plan_ms.size),
        "learn_s_mean": float(np.mean([e["learn_s"] for r in records for e in r["episodes"]])),
        **curves,  # per mode: success_rate, failures, final_distance_m_mean, final_distance_m_median
        "figures": [str(p) for p in figures],
        "results": str(args.out / "results.json"),
    }
    with open(args.out / "results.json", "w") as f:
        json.dump({"summary": summary, "runs": records}, f)
    print(json.dumps(summary))
    print(f"wrote {args.out}/results.json and {len(figures)} figures", file=sys.stderr)


if __name__ == "__main__":
    main()
