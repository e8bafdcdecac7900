"""Our SITL's attitude response next to the real ArduCopter firmware's, for the same target sequence.

Flies `autopilot.experiments.attitude_response.response_sequence` open loop (doublet steps of
0.15 rad on each axis, then random doublets) on our SITL (lockstep) and, where the binary is, on
ArduCopter 4.7 SITL on its own physics (speedup 1) and on our JSBSim quadrotor (`arducopter_jsbsim`,
the JSON backend, lockstep), and prints one JSON object: per vehicle and axis the lag (s), gain,
correlation and 63 % step time, and the ratios of ours and of the firmware on our physics over
ArduCopter on its own, for lag, gain and step time.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from autopilot.companion.session import run_flight  # noqa: E402
from autopilot.companion.settings import FlightSettings  # noqa: E402
from autopilot.experiments.attitude_response import ScriptedTargets, response_metrics, response_sequence  # noqa: E402
from autopilot.outcomes import FlightResult  # noqa: E402
from sim.ardupilot import arducopter_process, find_arducopter  # noqa: E402
from sim.process import sitl_process  # noqa: E402


def fly_sequence(url: str, log: Path, seed: int) -> dict:
    settings = FlightSettings()
    sequence = response_sequence(seed)
    make = lambda heading_rad, mission: ScriptedTargets(sequence, settings.altitude_m)  # noqa: E731
    summary, _ = asyncio.run(run_flight(url, settings, log, make_controller=make))
    if summary.result != FlightResult.COMPLETE:
        raise RuntimeError(f"the response flight ended early: {summary.result}")
    return response_metrics(log)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seed", type=int, default=0, help="seed of the random doublets (default 0)")
    ap.add_argument("--out", type=Path, default=Path("runs/attitude_response"), help="output folder")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    out: dict = {}
    with sitl_process() as sitl:
        out["sitl"] = fly_sequence(sitl.url, args.out / "sitl.mcap", args.seed)
    binary, why = find_arducopter()
    if binary is None:
        out["arducopter"] = None
        out["arducopter_skipped"] = why
    else:
        with arducopter_process(instance=8, speedup=1.0) as ac:
            out["arducopter"] = fly_sequence(ac.url, args.out / "arducopter.mcap", args.seed)
        with arducopter_process(instance=9, speedup=20.0, physics="jsbsim", lockstep=True) as ac:
            out["arducopter_jsbsim"] = fly_sequence(ac.url, args.out / "arducopter_jsbsim.mcap", args.seed)
        for vehicle in ("sitl", "arducopter_jsbsim"):
            out[f"{vehicle}_over_arducopter"] = {
                axis: {k: out[vehicle][axis][k] / out["arducopter"][axis][k] for k in ("lag_s", "gain", "step_t63_s")}
                for axis in ("roll", "pitch")
            }
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
