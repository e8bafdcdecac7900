"""The extended cart pole experiment of the paper (Figures 2 and 3); prints one JSON object.

R independent runs x E learning episodes (after a bootstrap episode) of the RL-RCO agent, for
both variable-selection modes (`ard`: all of state and action as GP inputs; `manual`: only
[force, theta]), spread over worker processes. Writes `results.json` (every episode of every
run) and the figures `fig2_success_rate.png`, `fig3_final_distance.png` to --out.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from autopilot.experiments.cartpole import run_cartpole  # noqa: E402
from autopilot.experiments.progress import Progress  # noqa: E402
from logs.figures import cartpole_curves, plot_cartpole  # noqa: E402


def run_all(args, modes: list[str]) -> list[dict]:
    """Every (mode, seed) run on the worker processes, with a progress bar; sorted records."""
    tasks = [(m, args.seed + r) for r in range(args.runs) for m in modes]
    records = []
    args.out.mkdir(parents=True, exist_ok=True)
    partial = args.out / "runs.jsonl"  # one line per finished run, so a stopped sweep keeps its runs
    with (
        ProcessPoolExecutor(max_workers=args.workers) as pool,
        Progress(len(tasks), "runs", force=True) as bar,
        open(partial, "w") as log,
    ):
        futures = {pool.submit(run_cartpole, m, args.episodes, s, args.deadline_ms / 1e3): (m, s) for m, s in tasks}
        for fut in as_completed(futures):
            records.append(fut.result())
            log.write(json.dumps(records[-1]) + "\n")
            log.flush()
            bar.update(f"({futures[fut][0]} seed {futures[fut][1]})")
    records.sort(key=lambda r: (r["selection"], r["seed"]))
    return records


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=50, help="independent runs per mode (default 50, the paper's)")
    ap.add_argument("--episodes", type=int, default=20, help="learning episodes per run (default 20)")
    ap.add_argument("--seed", type=int, default=0, help="base seed; run r uses seed + r")
    ap.add_argument("--out", type=Path, default=Path("runs/cartpole"), help="output folder (default runs/cartpole)")
    ap.add_argument("--workers", type=int, default=os.cpu_count(), help="worker processes (default: all cores)")
    ap.add_argument("--modes", default="ard,manual", help="variable selections, comma separated")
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
    modes = [m.strip() for m in args.modes.split(",") if m.strip()]
    for m in modes:
        if m not in ("ard", "manual"):
            ap.error(f"unknown mode {m!r}: use ard and/or manual")
    if args.runs < 1 or args.episodes < 1 or args.workers < 1:
        ap.error("--runs, --episodes and --workers must be >= 1")

    t0 = time.perf_counter()
    if args.summarize is not None:
        text = args.summarize.read_text()
        if args.summarize.suffix == ".jsonl":  # the runs a stopped sweep finished
            records, wall_s = [json.loads(line) for line in text.splitlines() if line.strip()], None
        else:
            saved = json.loads(text)
            records, wall_s = saved["runs"], saved.get("summary", {}).get("wall_s")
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
    if args.summarize is None:
        (args.out / "runs.jsonl").unlink(missing_ok=True)  # results.json now holds every run
    print(json.dumps(summary))
    print(f"wrote {args.out}/results.json and {len(figures)} figures", file=sys.stderr)


if __name__ == "__main__":
    main()
