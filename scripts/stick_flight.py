"""A manual flight without a person: our scripted pilot flies sticks (RC_CHANNELS_OVERRIDE in ALT_HOLD)
on ArduCopter SITL for `--duration` seconds (the paper's 8 minutes by default) and the autopilot's own
DataFlash log of it is copied to `--out` (.BIN), ready for `autopilot train FLIGHT.BIN`. The
companion is not connected while it is flown. LOG_BITMASK gets bit 0 (ATTITUDE_FAST) so that the
log is fast enough for a 0.04 s model. `--sysid roll,pitch` then flies ArduCopter's SYSID mode on
those axes (a chirp on each lean target; the SID_* parameters set, then restored); `--duration 0
--sysid roll,pitch` makes a SYSID-only log. Prints one JSON object (the pilot's numbers and the log's
summary); progress on stderr. Needs the ArduCopter SITL binary ($ARDUCOPTER_SITL or
../shared/ardupilot/arducopter).

    python scripts/stick_flight.py --duration 480 --out runs/sticks/manual.BIN
    python scripts/stick_flight.py --duration 0 --sysid roll,pitch --out runs/sticks/sysid.BIN

`--connect URL` flies a vehicle that is already running instead (our SITL started with
`autopilot sim --dataflash FILE.BIN`, which writes the log itself; SYSID is ArduCopter's only):

    autopilot sim --speedup 10 --dataflash runs/sticks/ours.BIN &
    python scripts/stick_flight.py --connect tcp:127.0.0.1:5760 --duration 480
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import shutil
import sys
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from autopilot.experiments.stick_pilot import SID_AXES, SID_SETTINGS, fly_sticks, sysid_duration_s  # noqa: E402
from autopilot.vehicle import VehicleError  # noqa: E402
from logs.dataflash import summarize_bin  # noqa: E402
from sim.ardupilot import arducopter_process, find_arducopter  # noqa: E402

FAST_LOG_BITMASK = 176126 | 1  # ArduCopter's default plus ATTITUDE_FAST


def main() -> int:
    try:
        return fly(parse())
    except (VehicleError, RuntimeError, ValueError, OSError) as e:
        print(f"stick_flight: {e}", file=sys.stderr)
        return 1


def parse() -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=480.0, help="seconds of stick flight, vehicle time (default 480)")
    ap.add_argument("--seed", type=int, default=0, help="the pilot's random sticks (default 0)")
    ap.add_argument("--speedup", type=float, default=4.0, help="ArduCopter SITL's speedup (default 4)")
    ap.add_argument("--instance", type=int, default=8, help="ArduCopter SITL instance: TCP 5760 + 10 N (default 8)")
    ap.add_argument(
        "--out",
        type=Path,
        default=Path("runs/sticks/manual.BIN"),
        help="where the .BIN goes (default runs/sticks/manual.BIN)",
    )
    ap.add_argument(
        "--sysid",
        default="",
        metavar="AXES",
        help="SYSID mode on these axes after the sticks: roll,pitch (default none)",
    )
    ap.add_argument(
        "--connect", default=None, metavar="URL", help="fly this running vehicle instead of starting ArduCopter SITL"
    )
    return ap.parse_args()


def fly(args: argparse.Namespace) -> int:
    axes = tuple(a.strip() for a in args.sysid.split(",") if a.strip())
    if bad := [a for a in axes if a not in SID_AXES]:
        print(f"stick_flight: --sysid takes roll and pitch, not {', '.join(bad)}", file=sys.stderr)
        return 2
    if args.duration < 0 or args.speedup <= 0 or (args.duration == 0 and not axes):
        print("stick_flight: --duration (or --sysid) must give something to fly, --speedup > 0", file=sys.stderr)
        return 2
    total_s = args.duration + len(axes) * (sysid_duration_s(SID_SETTINGS) + 3.0)
    progress = lambda s: print(f"flown by the sticks: {s:.0f} / {total_s:.0f} s", file=sys.stderr)  # noqa: E731
    if args.connect is not None:
        flight = asyncio.run(
            fly_sticks(args.connect, args.duration, seed=args.seed, progress=progress, sysid_axes=axes)
        )
        print(json.dumps({"pilot": flight.to_json(), "log": "on the vehicle"}, indent=1))
        return 0
    binary, why = find_arducopter()
    if binary is None:
        print(f"stick_flight: {why}", file=sys.stderr)
        return 2
    args.out.parent.mkdir(parents=True, exist_ok=True)
    params = {"LOG_BITMASK": FAST_LOG_BITMASK}
    with arducopter_process(instance=args.instance, speedup=args.speedup, params=params) as ac:
        flight = asyncio.run(fly_sticks(ac.url, args.duration, seed=args.seed, progress=progress, sysid_axes=axes))
        logs = sorted((ac.workdir / "logs").glob("*.BIN"))
        if not logs:
            print("stick_flight: ArduCopter wrote no .BIN", file=sys.stderr)
            return 1
        shutil.copy(logs[-1], args.out)
    print(json.dumps({"pilot": flight.to_json(), "log": str(args.out), "summary": summarize_bin(args.out)}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
