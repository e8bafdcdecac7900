"""The `autopilot` command line: one module per command, each with `add_parser(sub)` and `run(args)`.

Nothing imports this package; it imports everything (the top of the dependency rule).
"""

from __future__ import annotations

import argparse
import logging
import os
import sys

from autopilot.argv import join_negative_values

# The method is meant to run on one CPU core; threaded BLAS only slows its small matrices down.
# Set before numpy is first imported (the commands import it lazily).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

COMMA_OPTIONS = ("--waypoint", "--fence", "--wind", "--noise", "--outage")


def build_parser() -> tuple[argparse.ArgumentParser, dict]:
    """The parser with every command; returns it and {command: run function}."""
    from autopilot.cli import demo, flight, logs, signing, sim, train

    parser = argparse.ArgumentParser(
        prog="autopilot",
        description="RL-RCO drone companion: learns vehicle dynamics as sparse GPs and plans "
        "constrained trajectories in real time (Andersson et al., AAAI 2015).",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    runs = {}
    for module in (demo, train, sim, flight, logs, signing):
        for name in module.add_parser(sub):
            runs[name] = module.run
    return parser, runs


def main(argv: list[str] | None = None) -> int:
    argv = join_negative_values(sys.argv[1:] if argv is None else list(argv), COMMA_OPTIONS)
    parser, runs = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    from autopilot.vehicle import VehicleError

    args.parser, args.argv = parser, argv  # for --config (re-parsing with a file's defaults)
    console_log()
    try:
        return runs[args.command](args) or 0
    except (ValueError, FileNotFoundError, VehicleError) as e:
        print(f"autopilot {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"autopilot {args.command}: interrupted", file=sys.stderr)
        return 130


def console_log() -> None:
    """The companion's log lines (logger "autopilot") on standard output, as they happen."""
    logger = logging.getLogger("autopilot")
    for old in [h for h in logger.handlers if getattr(h, "console", False)]:
        logger.removeHandler(old)  # (a command run before in this process: the stream may have changed)
    handler = logging.StreamHandler(sys.stdout)
    handler.setFormatter(logging.Formatter("%(message)s"))
    handler.console = True
    logger.addHandler(handler)
    logger.setLevel(logging.INFO)
