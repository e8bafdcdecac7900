"""The SITL's command line: `python -m sim [options]`, and the options of `autopilot sim`.

The first stdout line says where the vehicle serves: a sentence (`--announce text`, the default) or one
JSON object (`--announce json`: {"serving": [address, ...], "pid": N}, the only stdout line) for programs
that start it (sim/process.py). Ctrl-C or SIGTERM stops it.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import signal
import sys

from autopilot.argv import join_negative_values

HELP = "run the SITL vehicle (JSBSim quadrotor, ArduCopter-like flight controller, MAVLink)"
DESCRIPTION = (
    "Run the simulated vehicle. It speaks MAVLink 2 as ArduCopter does (sysid 1, compid 1) "
    "on every --link; with none, it serves TCP on 127.0.0.1:5760 like ArduPilot's SITL. It prints the "
    "addresses it serves; Ctrl-C or SIGTERM stops it."
)
DEFAULT_LINK = "tcpin:127.0.0.1:5760"
COMMA_OPTIONS = ("--wind", "--noise", "--outage")  # their values may start with '-'


def add_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    add = parser.add_argument
    add(
        "--link",
        action="append",
        default=[],
        metavar="URL",
        help="udpout:HOST:PORT, udpin:HOST:PORT or tcpin:HOST:PORT (repeatable; binds where told, loopback by default)",
    )
    add("--speedup", type=float, default=1.0, help="simulated seconds per wall second (default 1)")
    add(
        "--lockstep",
        action="store_true",
        help="in guided modes, advance 0.04 s per SET_ATTITUDE_TARGET (deterministic flight tests)",
    )
    add("--seed", type=int, default=0, help="seed of gusts, noise and packet loss (default 0)")
    add(
        "--position-delay",
        type=float,
        default=5.0,
        help="seconds after boot before a position estimate exists (default 5, as ArduCopter)",
    )
    add("--wind", default="0,0", metavar="N,E", help="steady wind north,east in m/s (default 0,0)")
    add("--gust", type=float, default=0.0, help="gust standard deviation in m/s (default 0)")
    add(
        "--noise",
        default="0,0,0",
        metavar="POS,VEL,ATT",
        help="telemetry noise std: position m, velocity m/s, attitude rad (default 0,0,0; SIM_STATE stays true)",
    )
    add("--loss", type=float, default=0.0, help="message loss probability on every link, both ways (default 0)")
    add("--latency", type=float, default=0.0, help="outgoing latency in vehicle seconds (default 0)")
    add(
        "--outage",
        default=None,
        metavar="START,SECONDS",
        help="every link dead for SECONDS from vehicle time START (default: none)",
    )
    add(
        "--signing-passphrase",
        default=None,
        help="sign every link with SHA-256(passphrase), as MAVProxy's 'signing setup' does (default: unsigned)",
    )
    add(
        "--signing-key",
        default=None,
        metavar="FILE",
        help="sign every link with the key in FILE (32 bytes or 64 hex digits; default: unsigned; SETUP_SIGNING "
        "from a client sets one too)",
    )
    add(
        "--controller-hz",
        type=float,
        default=100.0,
        help="flight-controller loop rate; JSBSim steps at 400 Hz beneath it (default 100)",
    )
    add(
        "--firmware",
        choices=("ours", "arducopter"),
        default="ours",
        help="the flight controller (default ours): ours (ArduCopter-like, in this process) or arducopter, the real "
        "ArduCopter SITL firmware flying our JSBSim quadrotor through its JSON backend (needs the binary: "
        "$ARDUCOPTER_SITL or ../shared/ardupilot/arducopter; takes --speedup, --lockstep, --wind, --gust, --seed, "
        "--instance)",
    )
    add("--instance", type=int, default=0, help="--firmware arducopter: its instance N, TCP 5760 + 10 N (default 0)")
    add(
        "--dataflash",
        default=None,
        metavar="FILE.BIN",
        help="write the flight controller's own DataFlash log there, as ArduCopter does with LOG_BITMASK bit 0 "
        "(ANG, RATE, XKF1, MODE, ARM, PARM; for `autopilot train FILE.BIN`; default: none)",
    )
    add(
        "--announce",
        choices=("text", "json"),
        default="text",
        help='the first stdout line: a sentence, or one JSON object {"serving": [...], "pid": N} (default text)',
    )
    return parser


def _numbers(text: str, n: int, option: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != n:
        raise ValueError(f"{option} takes {n} comma-separated numbers, got {text!r}")
    return values


def settings_from_args(args):
    """The SitlSettings of parsed options; raises ValueError naming a malformed option."""
    from autopilot.link.codec import key_from_options
    from sim.quadrotor_fdm import WindSettings
    from sim.sitl import LinkFaults, SensorNoise, SitlSettings

    north, east = _numbers(args.wind, 2, "--wind")
    outage = (None, 0.0) if args.outage is None else _numbers(args.outage, 2, "--outage")
    faults = LinkFaults(loss=args.loss, latency_s=args.latency, outage_start_s=outage[0], outage_s=outage[1])
    links = tuple(args.link) or (DEFAULT_LINK,)
    return SitlSettings(
        links=links,
        link_faults=(faults,) * len(links),
        noise=SensorNoise(*_numbers(args.noise, 3, "--noise")),
        speedup=args.speedup,
        position_estimate_delay_s=args.position_delay,
        seed=args.seed,
        wind=WindSettings(north_mps=north, east_mps=east, gust_std_mps=args.gust),
        controller_rate_hz=args.controller_hz,
        lockstep=args.lockstep,
        signing_key=key_from_options(args.signing_key, args.signing_passphrase),
        dataflash_path=args.dataflash,
    )


def announcement(served: list[str], style: str = "text") -> str:
    """The readiness line: where the vehicle serves (listeners with their real ports)."""
    if style == "json":
        return json.dumps({"serving": served, "pid": os.getpid()})
    return "SITL vehicle (sysid 1) serving " + ", ".join(served)


def run(args) -> int:
    """Run the SITL until SIGINT or SIGTERM; raises ValueError for bad options, a link that cannot open
    or JSBSim not installed."""
    from sim.quadrotor_fdm import require_jsbsim
    from sim.sitl import run_sitl

    require_jsbsim()
    settings = settings_from_args(args)
    if args.firmware == "arducopter":
        return run_arducopter(args, settings)
    style = args.announce

    def ready(served, vehicle):
        print(announcement(served, style), flush=True)

    async def main():
        task = asyncio.create_task(run_sitl(settings, ready))
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, task.cancel)
        try:
            await task
        except asyncio.CancelledError:
            pass
        if style == "text":  # JSON: the announcement stays the only stdout line
            print("SITL vehicle stopped", flush=True)

    try:
        asyncio.run(main())
    except OSError as e:
        raise ValueError(f"cannot open a link: {e}") from None
    return 0


def run_arducopter(args, settings) -> int:
    """The real ArduCopter firmware over our JSBSim quadrotor until SIGINT or SIGTERM."""
    from sim.ardupilot import arducopter_process

    ours_only = {
        "--link": bool(args.link),
        "--noise": any(settings.noise.__dict__.values()),
        "--loss, --latency, --outage": bool(args.loss or args.latency or args.outage),
        "--signing-*": settings.signing_key is not None,
        "--controller-hz": args.controller_hz != 100.0,
        "--dataflash (the firmware writes its own .BIN in its logs/)": args.dataflash is not None,
    }
    if given := [k for k, v in ours_only.items() if v]:
        raise ValueError(f"{', '.join(given)}: our flight controller's, not with --firmware arducopter")
    stops = {signal.SIGINT, signal.SIGTERM}
    try:
        with arducopter_process(
            instance=args.instance,
            speedup=args.speedup,
            physics="jsbsim",
            lockstep=args.lockstep,
            wind=settings.wind,
            seed=args.seed,
        ) as ac:
            if args.announce == "json":
                print(json.dumps({"serving": [ac.url], "pid": os.getpid()}), flush=True)
            else:
                print(f"ArduCopter SITL (the real firmware) on our JSBSim quadrotor serving {ac.url}", flush=True)
            signal.pthread_sigmask(signal.SIG_BLOCK, stops)  # after the children started: theirs stay as they were
            try:
                while ac.proc.poll() is None and ac.physics.poll() is None:
                    if signal.sigtimedwait(stops, 0.5) is not None:  # a stop signal, or a child that died
                        break
            finally:
                signal.pthread_sigmask(signal.SIG_UNBLOCK, stops)
    except RuntimeError as e:
        raise ValueError(str(e)) from None
    if args.announce == "text":
        print("ArduCopter SITL stopped", flush=True)
    return 0


def main(argv: list[str] | None = None) -> int:
    """`python -m sim`: 0 when stopped, 2 for bad options (the message on stderr)."""
    parser = add_arguments(argparse.ArgumentParser(prog="python -m sim", description=DESCRIPTION))
    args = parser.parse_args(join_negative_values(sys.argv[1:] if argv is None else list(argv), COMMA_OPTIONS))
    try:
        return run(args)
    except ValueError as e:
        print(f"sim: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("sim: interrupted", file=sys.stderr)
        return 130
