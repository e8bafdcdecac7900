"""Does the GP earn its place? For each vehicle, one excitation collection trains three models: the
default (VFE, the GP on a linear prior mean), the same model with its GP switched off (the linear mean
alone, `autopilot.learning.dynamics.mean_only`) and the paper's FITC with a zero mean. Each is judged
on a second collection none of them was trained on (open-loop RMSE after 10 and 25 steps) and flies
the rectangle with the fence in the 1 m/s box (true speed from SIM_STATE). Vehicles: our SITL and
ArduCopter SITL over our JSBSim physics, both in lockstep. Prints one JSON object; progress on stderr.

    python scripts/gp_vs_mean.py --vehicles sitl,arducopter-jsbsim --collect 300
    python scripts/gp_vs_mean.py --wind 2,0 --gust 0.5     # in our physics' wind, collection and flights
    python scripts/gp_vs_mean.py --speed-limit 3 --half-size 10,15   # fast runs, the 3 m/s box, 20 x 30 m
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from autopilot.companion.flight import collect, fly  # noqa: E402
from autopilot.companion.missions import Mission  # noqa: E402
from autopilot.companion.model_check import refusal  # noqa: E402
from autopilot.companion.settings import FlightSettings  # noqa: E402
from autopilot.companion.training import load_training_table, settings_for, train_and_check  # noqa: E402
from autopilot.experiments.pipeline import add_mission_options, parse_half_size, rectangle  # noqa: E402
from autopilot.learning.presets import quadrotor_layout  # noqa: E402
from autopilot.learning.validation import multistep_rmse, split_episodes  # noqa: E402
from logs.metrics import flight_metrics  # noqa: E402
from sim.ardupilot import arducopter_process, find_arducopter  # noqa: E402
from sim.process import sitl_process  # noqa: E402
from sim.quadrotor_fdm import WindSettings  # noqa: E402

VARIANTS = {
    "gp": dict(gp_off=False, overrides={}),
    "mean_only": dict(gp_off=True, overrides={}),
    "fitc_zero_mean": dict(gp_off=False, overrides={"objective": "fitc", "prior_mean": "zero"}),
}
FLIGHT_KEYS = (
    "waypoints_reached",
    "max_speed_mps",
    "fence_breach_m",
    "leg_time_ratio_max",
    "max_overshoot_m",
    "fallbacks",
    "cycles",
    "cycle_ms_median",
)


class Vehicles:
    """A fresh vehicle per flight, each in lockstep (ArduCopter instances counted up from `instance`)."""

    def __init__(self, instance: int, out: Path, wind: WindSettings) -> None:
        self.instance, self.out, self.wind = instance, out, wind

    @contextlib.contextmanager
    def start(self, kind: str, name: str):
        if kind == "sitl":
            w = self.wind
            args = ["--wind", f"{w.north_mps},{w.east_mps}", "--gust", str(w.gust_std_mps)]
            with sitl_process(args, speedup=20.0, lockstep=True, log_path=self.out / f"{name}.sitl.log") as s:
                yield s.url
        else:
            self.instance += 1
            process = dict(physics="jsbsim", lockstep=True, speedup=20.0, wind=self.wind)
            with arducopter_process(instance=self.instance, log_path=self.out / f"{name}.ac.log", **process) as ac:
                yield ac.url


def say(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def run_vehicle(
    kind: str, vehicles: Vehicles, out: Path, collect_s: float, seed: int, flight: FlightSettings, mission: Mission
) -> dict:
    logs = {}
    for name, duration, s in (("train", collect_s, seed), ("heldout", collect_s / 5, seed + 100)):
        say(f"{kind}: collecting {duration:.0f} s ({name}, seed {s})")
        with vehicles.start(kind, f"{kind}_{name}") as url:
            summary, logs[name] = collect(url, flight, duration, out / f"{kind}_{name}.mcap", seed=s)
        if summary.result != "complete":
            raise RuntimeError(f"{kind}: the {name} collection ended {summary.result}")
    table, layout = load_training_table(logs["train"]), quadrotor_layout()
    held = split_episodes(load_training_table(logs["heldout"]), layout)
    result = {}
    for variant, how in VARIANTS.items():
        say(f"{kind}: training {variant}")
        settings = settings_for("quadrotor", num_restarts=5, seed=seed, **how["overrides"])
        model, _ = train_and_check(table, layout, settings, gp_off=how["gp_off"])
        rmse = multistep_rmse(model, *held, horizons=(10, 25))
        entry = {
            "check_passed": model.check["passed"],
            "rmse_heldout": {
                h: {k: round(v[k], 4) for k in ("roll_rad", "vx_mps", "vy_mps", "x_m")} for h, v in rmse.items()
            },
        }
        if (why := refusal(model)) is not None:
            entry["flight"] = f"refused: {why}"
        else:
            say(f"{kind}: flying the rectangle with {variant}")
            with vehicles.start(kind, f"{kind}_{variant}") as url:
                lockstep = replace(flight, lockstep=True)  # both vehicles in lockstep: they wait for each cycle
                summary, log = fly(url, lockstep, model, mission, out / f"{kind}_{variant}.mcap")
            m = flight_metrics(log)
            entry["flight"] = {"result": str(summary.result), "truth": m["truth_source"]}
            entry["flight"].update({k: (round(m[k], 3) if isinstance(m[k], float) else m[k]) for k in FLIGHT_KEYS})
        result[variant] = entry
    return result


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--vehicles", default="sitl,arducopter-jsbsim", help="sitl, arducopter-jsbsim (default both)")
    ap.add_argument("--collect", type=float, default=300.0, help="seconds of the training collection (default 300)")
    ap.add_argument("--seed", type=int, default=0, help="collection seed (default 0)")
    ap.add_argument("--instance", type=int, default=60, help="first ArduCopter SITL instance (default 60)")
    ap.add_argument("--wind", default="0,0", metavar="N,E", help="steady wind towards north, east, m/s (default 0,0)")
    ap.add_argument("--gust", type=float, default=0.0, help="gusts' standard deviation, m/s (default 0)")
    ap.add_argument("--out", type=Path, default=Path("runs/gp_vs_mean"), help="output folder (default runs/gp_vs_mean)")
    add_mission_options(
        ap,
        "fly a rectangle of these half sizes, m, its fence 1 m outside (default: the paper's, fence 1 m outside)",
        shape=False,
    )
    args = ap.parse_args()
    try:
        flight = FlightSettings(speed_limit_mps=args.speed_limit)
        mission = Mission(*rectangle(*parse_half_size(args.half_size or "2,3")))
    except ValueError as e:
        ap.error(str(e))
    kinds = [k.strip() for k in args.vehicles.split(",") if k.strip()]
    if bad := [k for k in kinds if k not in ("sitl", "arducopter-jsbsim")]:
        print(f"gp_vs_mean: unknown vehicle(s) {', '.join(bad)}", file=sys.stderr)
        return 2
    if "arducopter-jsbsim" in kinds and find_arducopter()[0] is None:
        print(f"gp_vs_mean: {find_arducopter()[1]}", file=sys.stderr)
        return 2
    try:
        north, east = (float(v) for v in args.wind.split(","))
    except ValueError:
        print(f"gp_vs_mean: --wind takes N,E in m/s, not {args.wind!r}", file=sys.stderr)
        return 2
    wind = WindSettings(north_mps=north, east_mps=east, gust_std_mps=args.gust)
    args.out.mkdir(parents=True, exist_ok=True)
    vehicles, t0, out = (
        Vehicles(args.instance, args.out, wind),
        time.monotonic(),
        {"wind": args.wind, "gust": args.gust, "speed_limit_mps": args.speed_limit, "half_size_m": args.half_size},
    )
    for kind in kinds:
        out[kind] = run_vehicle(kind, vehicles, args.out, args.collect, args.seed, flight, mission)
    out["wall_s"] = round(time.monotonic() - t0, 1)
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
