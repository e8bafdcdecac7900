"""`autopilot collect` and `autopilot fly` through the command line over a lossy, late link, on our
SITL in wind: for each seed, a collection and then the rectangle with the fence (-3, 3, -4, 4) m
flown on a model trained from it, with `--loss` and `--latency` both ways on the vehicle's link, free-
running at real time and in lockstep. Prints one JSON object: per run the exit codes, the flight's
summary counters, the true max speed and fence breach (SIM_STATE) in every phase, and the real-time
factor (vehicle seconds per wall second).

    python scripts/lossy_link.py                       # 3 seeds x (free-running, lockstep), 5 % loss, 40 ms
    python scripts/lossy_link.py --seeds 0 --modes lockstep --collect 60
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from autopilot.vocabulary import RECTANGLE_FENCE_M, RECTANGLE_NE_M  # noqa: E402
from logs.inspect import summarize  # noqa: E402
from logs.metrics import flight_metrics  # noqa: E402
from sim.process import sitl_process  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def cli(*args: str) -> tuple[int, str, float]:
    """`autopilot ARGS` in a child process: (exit code, the last lines it printed, wall seconds)."""
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-m", "autopilot.cli", *args], capture_output=True, text=True, cwd=ROOT)
    return out.returncode, (out.stdout + out.stderr)[-1500:], time.perf_counter() - t0


def run(out: Path, seed: int, lockstep: bool, args) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    sim = ["--seed", str(seed), "--wind", args.wind, "--gust", str(args.gust)]
    sim += ["--loss", str(args.loss), "--latency", str(args.latency)]
    row: dict = {"seed": seed, "mode": "lockstep" if lockstep else "free-running"}
    speedup = 5.0 if lockstep else 1.0
    with sitl_process(sim, speedup=speedup, lockstep=lockstep, log_path=out / "sitl.log") as sitl:
        code, said, wall = cli(
            "collect",
            "--connect",
            sitl.url,
            "--duration",
            str(args.collect),
            "--seed",
            str(seed),
            "--log",
            str(out / "collect.mcap"),
        )
        row["collect"] = {"exit_code": code, "wall_s": wall, **_judged(out / "collect.mcap", wall)}
        if code != 0:
            row["collect"]["said"] = said
            return row
        code, said, _ = cli(
            "train",
            str(out / "collect.mcap"),
            "--preset",
            "quadrotor",
            "--out",
            str(out / "model.npz"),
            "--restarts",
            "3",
        )
        if code != 0:
            row["train"] = {"exit_code": code, "said": said}
            return row
        fence = ",".join(f"{v:g}" for v in RECTANGLE_FENCE_M)
        fly = ["fly", "--connect", sitl.url, "--model", str(out / "model.npz"), "--fence", fence, "--force"]
        fly += ["--log", str(out / "fly.mcap")]
        for n, e in RECTANGLE_NE_M:
            fly += ["--waypoint", f"{n:g},{e:g}"]
        code, said, wall = cli(*fly)
        summary = json.loads(said.strip().splitlines()[-1]) if code in (0, 1) and "{" in said else {}
        row["fly"] = {"exit_code": code, "wall_s": wall, "summary": summary, **_judged(out / "fly.mcap", wall)}
        if code != 0:
            row["fly"]["said"] = said
    return row


def _judged(log: Path, wall_s: float) -> dict:
    """By SIM_STATE over the whole log (every phase: takeoff, mission, holds, landing)."""
    if not log.exists():
        return {}
    m = flight_metrics(log)
    s = summarize(log)
    vehicle_s = s.get("vehicle_duration_s") or 0.0
    return {
        "truth_source": m.get("truth_source"),
        "waypoints_reached": m.get("waypoints_reached"),
        "max_speed_mps": m.get("max_speed_mps"),
        "fence_breach_m": m.get("fence_breach_m"),
        "safety_trips": len(m.get("safety_trips", [])),
        "real_time_factor": vehicle_s / wall_s if wall_s else None,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", default="0,1,2", help="seeds, comma separated (default 0,1,2)")
    ap.add_argument("--modes", default="free-running,lockstep", help="free-running and/or lockstep (default both)")
    ap.add_argument("--loss", type=float, default=0.05, help="message loss both ways (default 0.05)")
    ap.add_argument("--latency", type=float, default=0.04, help="latency of the vehicle's messages, s (default 0.04)")
    ap.add_argument("--wind", default="0,2", help="wind towards N,E m/s (default 0,2: 2 m/s from the west)")
    ap.add_argument("--gust", type=float, default=0.5, help="gust strength, m/s (default 0.5)")
    ap.add_argument("--collect", type=float, default=120.0, help="seconds of excitation flight (default 120)")
    ap.add_argument("--out", type=Path, default=Path("runs/lossy_link"), help="output folder")
    args = ap.parse_args()
    modes = [m.strip() for m in args.modes.split(",") if m.strip()]
    if not set(modes) <= {"free-running", "lockstep"}:
        print("lossy_link: --modes takes free-running and/or lockstep", file=sys.stderr)
        return 2
    rows = []
    for seed in (int(s) for s in args.seeds.split(",") if s.strip()):
        for mode in modes:
            print(f"seed {seed}, {mode} ...", file=sys.stderr, flush=True)
            rows.append(run(args.out / f"{mode}-seed{seed}", seed, mode == "lockstep", args))
            print(json.dumps(rows[-1]), file=sys.stderr, flush=True)
    print(
        json.dumps(
            {"loss": args.loss, "latency_s": args.latency, "wind": args.wind, "gust_mps": args.gust, "runs": rows}
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
