"""The `autopilot` command line."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

# The method is meant to run on one CPU core; threaded BLAS only slows its small matrices down.
# Set before numpy is first imported (the subcommands import it lazily).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="autopilot",
        description="RL-RCO drone companion: learns vehicle dynamics as sparse GPs and plans "
        "constrained trajectories in real time (Andersson et al., AAAI 2015).",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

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

    train = sub.add_parser(
        "train",
        help="train a GP dynamics model from data files",
        description="Train a dynamics model (one FITC GP per learned rate) from tables of named columns "
        "(.npz of 1-D arrays or .csv with a header), one row per time step, an optional 'episode' column. "
        "Column names are the layout's state and action names. Writes a portable .npz model and prints "
        "a validation report (multi-step prediction error on the held-out last part of the data).",
    )
    train.add_argument("data", nargs="+", type=Path, help="data files (.npz or .csv)")
    train.add_argument("--out", type=Path, required=True, help="model file to write (.npz)")
    group = train.add_mutually_exclusive_group()
    group.add_argument("--preset", default="cartpole", help="layout preset: cartpole, cartpole-manual, quadrotor")
    group.add_argument(
        "--layout", type=Path, help="layout JSON file (state_names, action_names, dt_s, learned, kinematics)"
    )
    train.add_argument("--inducing", type=int, default=None, help="inducing inputs m (default min(40, n))")
    train.add_argument("--restarts", type=int, default=10, help="random restarts (default 10)")
    train.add_argument("--holdout", type=float, default=0.2, help="fraction of rows held out for validation")
    train.add_argument("--seed", type=int, default=0, help="random seed (default 0)")

    from autopilot.sim_command import add_sim_parser, run_sim

    add_sim_parser(sub)
    from autopilot.flight_command import add_flight_parsers, run_flight_command

    flight_parsers = add_flight_parsers(sub)

    logs = sub.add_parser("logs", help="inspect flight logs (MCAP)")
    logs_sub = logs.add_subparsers(dest="logs_command", metavar="TOOL")
    inspect_p = logs_sub.add_parser("inspect", help="duration, topics, rates, planner timing, waypoints, drops")
    inspect_p.add_argument("file", type=Path, help="an MCAP flight log (a truncated one works too)")
    inspect_p.add_argument("--json", action="store_true", help="print the summary as JSON")
    tlog_p = logs_sub.add_parser("tlog", help="export the MAVLink traffic as a .tlog (MAVProxy, mavlogdump.py)")
    tlog_p.add_argument("file", type=Path, help="an MCAP flight log")
    tlog_p.add_argument("-o", "--out", type=Path, required=True, help="the .tlog to write")
    rerun_p = logs_sub.add_parser("rerun", help="build a Rerun recording (.rrd) of a flight, or show it live")
    rerun_p.add_argument("file", type=Path, help="an MCAP flight log")
    rerun_p.add_argument("-o", "--out", type=Path, default=None, help="the .rrd to write (default: beside the log)")
    rerun_p.add_argument("--spawn", action="store_true", help="open a Rerun viewer instead of writing a file")
    plot_p = logs_sub.add_parser("plot", help="the paper's Figure 4 and 5 style PNGs of a flight")
    plot_p.add_argument("file", type=Path, help="an MCAP flight log")
    plot_p.add_argument("-o", "--out", type=Path, default=None, help="output folder (default: beside the log)")
    plot_p.add_argument("--speed-limit", type=float, default=1.0, help="the velocity box to draw, m/s (default 1)")

    argv = join_negative_values(sys.argv[1:] if argv is None else list(argv))
    args = parser.parse_args(argv)
    from autopilot.vehicle import VehicleError

    if args.command is None:
        parser.print_help()
        return 0
    try:
        if args.command == "demo" and args.cartpole:
            from autopilot.demo import run_demo

            if args.episodes < 1:
                raise ValueError("--episodes must be >= 1")
            run_demo(episodes=args.episodes, seed=args.seed, selection=args.selection, as_json=args.json)
        elif args.command == "demo":
            from autopilot.demo import run_quad_demo

            return run_quad_demo(args.out, args.collect, args.seed, args.json)
        elif args.command in ("collect", "fly"):
            return run_flight_command(args, parser, flight_parsers, argv)
        elif args.command == "sim":
            return run_sim(args)
        elif args.command == "logs":
            from logs.inspect import format_summary, summarize

            if args.logs_command == "inspect":
                summary = summarize(args.file)
                print(json.dumps(summary) if args.json else format_summary(summary))
            elif args.logs_command == "tlog":
                from logs.mavlink_log import export_tlog

                print(f"wrote {export_tlog(args.file, args.out)} MAVLink frames to {args.out}")
            elif args.logs_command == "rerun":
                from logs.rerun_export import export_rerun

                n = export_rerun(args.file, args.out, spawn=args.spawn)
                print(
                    f"converted {n} messages"
                    + ("" if args.spawn else f" to {args.out or args.file.with_suffix('.rrd')}")
                )
            elif args.logs_command == "plot":
                from logs.figures import flight_series, plot_flight
                from logs.reader import read_log

                records = list(read_log(args.file))
                missions = [m.data["waypoints"] for m in records if m.topic == "/mission" and m.data.get("waypoints")]
                waypoints = (
                    [(w[0], w[1]) for w in missions[-1]]
                    if missions
                    else [
                        (m.data["north_m"], m.data["east_m"])
                        for m in records
                        if m.topic == "/mission" and "north_m" in m.data and "east_m" in m.data
                    ]
                )
                out = args.out or args.file.with_suffix("")
                for p in plot_flight(flight_series(records), out, args.speed_limit, waypoints or None):
                    print(f"wrote {p}")
            else:
                raise ValueError("choose a tool: autopilot logs inspect | tlog | rerun | plot (see --help)")
        elif args.command == "train":
            from autopilot.train import run_train

            run_train(args)
    except (ValueError, FileNotFoundError, VehicleError) as e:
        print(f"autopilot {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"autopilot {args.command}: interrupted", file=sys.stderr)
        return 130
    return 0


COMMA_OPTIONS = ("--waypoint", "--fence", "--wind", "--noise", "--outage")


def join_negative_values(argv: list[str]) -> list[str]:
    """`--waypoint -2,3` as `--waypoint=-2,3`: argparse would read '-2,3' as an option."""
    out: list[str] = []
    for a in argv:
        if out and out[-1] in COMMA_OPTIONS and a.startswith("-") and a[1:2].isdigit():
            out[-1] = f"{out[-1]}={a}"
        else:
            out.append(a)
    return out


def load_layout_arg(args) -> DynamicsLayout:  # noqa: F821
    """The layout named by --preset or read from --layout."""
    from autopilot.learning.dynamics import DynamicsLayout
    from autopilot.learning.presets import PRESETS

    if args.layout is not None:
        try:
            return DynamicsLayout.from_dict(json.loads(args.layout.read_text()))
        except (OSError, json.JSONDecodeError, KeyError, TypeError) as e:
            raise ValueError(f"{args.layout}: not a valid layout file: {e}") from None
    if args.preset not in PRESETS:
        raise ValueError(f"unknown preset {args.preset!r}; choose from {sorted(PRESETS)}")
    return PRESETS[args.preset]()


if __name__ == "__main__":
    sys.exit(main())
