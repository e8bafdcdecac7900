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

    demo = sub.add_parser("demo", help="run the most complete demonstration available (no hardware needed)")
    demo.add_argument("--episodes", type=int, default=5, help="learning episodes after the bootstrap (default 5)")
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

    simp = sub.add_parser(
        "sim",
        help="run the SITL vehicle (JSBSim quadrotor, ArduCopter-like flight controller, MAVLink)",
        description="Run the simulated vehicle. It speaks MAVLink 2 as ArduCopter does (sysid 1, compid 1) "
        "on every --link; with none, it serves TCP on 127.0.0.1:5760 like ArduPilot's SITL. Ctrl-C stops it.",
    )
    simp.add_argument(
        "--link",
        action="append",
        default=[],
        metavar="URL",
        help="udpout:HOST:PORT, udpin:HOST:PORT or tcpin:HOST:PORT (repeatable)",
    )
    simp.add_argument("--speedup", type=float, default=1.0, help="simulated seconds per wall second (default 1)")
    simp.add_argument("--seed", type=int, default=0, help="seed of wind gusts (default 0)")
    simp.add_argument(
        "--position-delay",
        type=float,
        default=5.0,
        help="seconds after boot before a position estimate exists (default 5, as ArduCopter)",
    )
    simp.add_argument("--wind", default="0,0", metavar="N,E", help="steady wind north,east in m/s (default 0,0)")
    simp.add_argument("--gust", type=float, default=0.0, help="gust standard deviation in m/s (default 0)")
    simp.add_argument(
        "--controller-hz",
        type=float,
        default=100.0,
        help="flight-controller loop rate; JSBSim steps at 400 Hz beneath it (default 100)",
    )

    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    try:
        if args.command == "demo":
            from autopilot.demo import run_demo

            if args.episodes < 1:
                raise ValueError("--episodes must be >= 1")
            run_demo(episodes=args.episodes, seed=args.seed, selection=args.selection, as_json=args.json)
        elif args.command == "sim":
            return run_sim(args)
        elif args.command == "train":
            from autopilot.train import run_train

            run_train(args)
    except (ValueError, FileNotFoundError) as e:
        print(f"autopilot {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"autopilot {args.command}: interrupted", file=sys.stderr)
        return 130
    return 0


def run_sim(args) -> int:
    import asyncio
    import signal

    from autopilot.link.codec import signing_key
    from sim.quadrotor_fdm import WindSettings
    from sim.sitl import LinkFaults, SensorNoise, SitlSettings, run_sitl

    try:
        north, east = (float(v) for v in args.wind.split(","))
    except ValueError:
        raise ValueError(f"--wind must be N,E in m/s, got {args.wind!r}") from None
    try:
        outage = (None, 0.0) if args.outage is None else tuple(float(v) for v in args.outage.split(","))
        noise = tuple(float(v) for v in args.noise.split(","))
        if len(outage) != 2 or len(noise) != 3:
            raise ValueError
    except ValueError:
        raise ValueError("--outage must be START,SECONDS and --noise POS,VEL,ATT (numbers)") from None
    faults = LinkFaults(loss=args.loss, latency_s=args.latency, outage_start_s=outage[0], outage_s=outage[1])
    links = tuple(args.link) or ("tcpin:127.0.0.1:5760",)
    settings = SitlSettings(
        links=links,
        link_faults=(faults,) * len(links),
        noise=SensorNoise(*noise),
        speedup=args.speedup,
        position_estimate_delay_s=args.position_delay,
        seed=args.seed,
        wind=WindSettings(north_mps=north, east_mps=east, gust_std_mps=args.gust),
        controller_rate_hz=args.controller_hz,
        lockstep=args.lockstep,
        signing_key=None if args.signing_passphrase is None else signing_key(args.signing_passphrase),
    )

    def ready(served, vehicle):
        print("SITL vehicle (sysid 1) serving " + ", ".join(served), flush=True)

    async def main():
        task = asyncio.create_task(run_sitl(settings, ready))
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, task.cancel)
        try:
            await task
        except asyncio.CancelledError:
            pass
        print("SITL vehicle stopped", flush=True)

    try:
        asyncio.run(main())
    except OSError as e:
        raise ValueError(f"cannot open a link: {e}") from None
    return 0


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
