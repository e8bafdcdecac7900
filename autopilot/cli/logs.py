"""`autopilot logs`: inspect, export and draw flight logs (MCAP)."""

from __future__ import annotations

import json
import math
from pathlib import Path


def add_parser(sub) -> list[str]:
    logs = sub.add_parser(
        "logs",
        help="inspect flight logs (MCAP; ArduPilot .BIN)",
        description="Tools for the companion's MCAP flight logs (truncated ones too): a summary, a .tlog "
        "export, a Rerun recording, the paper's figures. `inspect` and `rerun` also read the autopilot's "
        "own DataFlash logs (.BIN): what they hold and whether a model can be trained from them.",
    )
    logs_sub = logs.add_subparsers(dest="logs_command", metavar="TOOL")
    inspect_p = logs_sub.add_parser("inspect", help="duration, topics, rates, planner timing, waypoints, drops")
    inspect_p.add_argument(
        "file", type=Path, help="an MCAP flight log (a truncated one works too) or an ArduPilot DataFlash .BIN"
    )
    inspect_p.add_argument("--json", action="store_true", help="print the summary as JSON")
    tlog_p = logs_sub.add_parser("tlog", help="export the MAVLink traffic as a .tlog (MAVProxy, mavlogdump.py)")
    tlog_p.add_argument("file", type=Path, help="an MCAP flight log")
    tlog_p.add_argument("-o", "--out", type=Path, required=True, help="the .tlog to write")
    rerun_p = logs_sub.add_parser("rerun", help="build a Rerun recording (.rrd) of a flight, or show it live")
    rerun_p.add_argument("file", type=Path, help="an MCAP flight log or an ArduPilot DataFlash .BIN")
    rerun_p.add_argument("-o", "--out", type=Path, default=None, help="the .rrd to write (default: beside the log)")
    rerun_p.add_argument("--spawn", action="store_true", help="open a Rerun viewer instead of writing a file")
    rerun_p.add_argument("--overwrite", action="store_true", help="replace an existing .rrd (default: refuse)")
    plot_p = logs_sub.add_parser("plot", help="the paper's Figure 4 and 5 style PNGs of a flight")
    plot_p.add_argument("file", type=Path, help="an MCAP flight log")
    plot_p.add_argument("-o", "--out", type=Path, default=None, help="output folder (default: beside the log)")
    plot_p.add_argument(
        "--speed-limit",
        type=float,
        default=None,
        help="the velocity box to draw, m/s (default: the flight's own, from its mission event; 1 in older logs)",
    )
    return ["logs"]


def finite_json(value):
    """NaN and inf as null: strict JSON for tools like jq (Python's json would write NaN)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: finite_json(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [finite_json(v) for v in value]
    return value


def run(args) -> int:
    if args.logs_command == "inspect" and args.file.suffix.lower() == ".bin":
        from logs.dataflash import format_bin_summary, summarize_bin

        summary = summarize_bin(args.file)
        print(json.dumps(finite_json(summary)) if args.json else format_bin_summary(summary))
    elif args.logs_command == "inspect":
        from logs.inspect import format_summary, summarize

        summary = summarize(args.file)
        print(json.dumps(finite_json(summary)) if args.json else format_summary(summary))
    elif args.logs_command == "tlog":
        from logs.mavlink_log import export_tlog

        print(f"wrote {export_tlog(args.file, args.out)} MAVLink frames to {args.out}")
    elif args.logs_command == "rerun":
        from logs.rerun_export import export_rerun

        target = args.out or args.file.with_suffix(".rrd")
        if not args.spawn and target.exists() and not args.overwrite:
            raise ValueError(f"{target} exists: not overwriting it (give another -o, or --overwrite)")
        n = export_rerun(args.file, args.out, spawn=args.spawn)
        print(f"converted {n} messages" + ("" if args.spawn else f" to {args.out or args.file.with_suffix('.rrd')}"))
    elif args.logs_command == "plot":
        from logs.figures import flight_series, plot_flight, speed_limit_of, waypoints_of
        from logs.reader import read_log

        records = list(read_log(args.file))
        out = args.out or args.file.with_suffix("")
        limit = speed_limit_of(records) if args.speed_limit is None else args.speed_limit
        for p in plot_flight(flight_series(records), out, limit, waypoints_of(records)):
            print(f"wrote {p}")
    else:
        raise ValueError("choose a tool: autopilot logs inspect | tlog | rerun | plot (see --help)")
    return 0
