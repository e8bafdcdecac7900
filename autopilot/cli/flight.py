"""`autopilot collect` and `autopilot fly`: the command-line side of `autopilot.companion.flight`.

Every option can also come from `--config FILE.toml` (keys are the long option names, with
dashes or underscores; `waypoint = ["2,3", "-2,3"]`); options given on the command line win.
"""

from __future__ import annotations

import argparse
import json
import sys
import tomllib
from pathlib import Path

from autopilot.outcomes import AtEnd, FlightResult


def _common(p: argparse.ArgumentParser) -> None:
    add = p.add_argument
    add(
        "--connect",
        default="tcp:127.0.0.1:5760",
        metavar="URL",
        help="the vehicle: tcp:HOST:PORT, udpin:HOST:PORT, udpout:HOST:PORT or serial:/dev/ttyX:BAUD "
        "(default tcp:127.0.0.1:5760, where `autopilot sim` and ArduPilot's SITL serve)",
    )
    add("--altitude", type=float, default=2.0, help="flight altitude above home, m (default 2)")
    add(
        "--speed-limit",
        type=float,
        default=1.0,
        metavar="M_S",
        help="the speed limit, m/s: `fly` plans and is monitored under it, `collect` flies up to it, so that a "
        "model for a fast mission knows speed (default 1, the paper's)",
    )
    add("--heading", type=float, default=None, help="heading to hold, deg from north (default: the vehicle's at start)")
    add("--mode", choices=("GUIDED", "GUIDED_NOGPS"), default="GUIDED", help="guided mode to fly in (default GUIDED)")
    add("--log", type=Path, default=None, help="the MCAP flight log to write (default runs/flights/KIND-TIME.mcap)")
    add("--config", type=Path, default=None, help="a TOML file with any of these options (default none)")
    add(
        "--signing-key",
        type=Path,
        default=None,
        metavar="FILE",
        help="sign the link with MAVLink 2 signing (the key: 32 bytes or 64 hex digits) and refuse unsigned frames "
        "(default: unsigned; `autopilot signing setup` makes a key and gives it to the vehicle)",
    )
    add(
        "--signing-passphrase",
        default=None,
        metavar="TEXT",
        help="sign the link with SHA-256(TEXT) as the key, as MAVProxy's `signing setup` derives it "
        "(default: unsigned)",
    )
    add(
        "--gcs-sysid",
        default="255",
        metavar="ID[,ID]",
        help="system ids of the ground stations allowed to change the mission in flight (default 255, as MAVProxy "
        "and QGroundControl)",
    )
    add(
        "--rerun",
        default="none",
        metavar="TARGET",
        help="a live Rerun recording besides the MCAP log: none (default; `autopilot logs rerun LOG` builds one "
        "afterwards), file (LOG.rrd beside the log, ~10 MB per minute), spawn (open a viewer), connect[:URL] "
        "(a running viewer, e.g. connect:rerun+http://127.0.0.1:9876/proxy) or PATH.rrd (never overwritten)",
    )


def _lockstep_option(parser, what: str) -> None:
    parser.add_argument(
        "--lockstep",
        action="store_true",
        help="the vehicle is a simulator in lockstep that waits for the companion (autopilot sim --lockstep, or "
        f"ArduCopter SITL over our physics in lockstep): {what}Over a simulator that sends frame markers (the "
        "firmware over our physics) the companion steps it frame by frame from its first one, and every wait "
        "of the companion runs in vehicle time. Never for a real vehicle, which does not wait (default off)",
    )


def add_parser(sub) -> list[str]:
    c = sub.add_parser(
        "collect",
        help="take off and fly an excitation pattern to record training data",
        description="Take off and fly smooth random attitude targets inside a safe box (like a pilot keeping "
        "a drone in a room) for --duration seconds of vehicle time, recording everything to an MCAP log; "
        "then land. Above a 1 m/s --speed-limit it flies fast runs across a --field around home instead. "
        "Train on the log with `autopilot train LOG --preset quadrotor`.",
    )
    _common(c)
    c.add_argument(
        "--duration", type=float, default=480.0, help="seconds of vehicle time (default 480: ~12 000 samples)"
    )
    c.add_argument("--seed", type=int, default=0, help="seed of the random attitude targets (default 0)")
    _lockstep_option(c, "")
    c.add_argument(
        "--field",
        type=float,
        default=None,
        metavar="M",
        help="fly fast straight runs between random points of the square +-M m around home (0: smooth random "
        "targets pulled back to home, below 0.9 of the speed limit; default 0 up to a 1 m/s limit, else 3.5 s "
        "times the limit, e.g. +-10.5 m at 3 m/s: keep that square clear)",
    )

    f = sub.add_parser(
        "fly",
        help="fly a waypoint mission with the learned-GP MPC",
        description="Fly waypoints (local frame of home: north, east, down in metres) with the RL-RCO planner "
        "on a learned model, at 25 Hz, under the --speed-limit (the horizontal speed |v|, or with --speed-shape box "
        "the paper's |vx|, |vy|; 1 m/s), the angle, rate "
        "and attitude-target limits the training data covered, and the fence. A waypoint is reached within "
        "10 cm. Ctrl-C lands.",
    )
    _common(f)
    # not required=True: --config may give it
    f.add_argument(
        "--model",
        type=Path,
        default=None,
        help="a model file from `autopilot train` (required, here or in --config; default none)",
    )
    f.add_argument("--waypoint", action="append", default=[], metavar="N,E[,D]", help="a waypoint (repeatable)")
    f.add_argument(
        "--speed-shape",
        choices=("box", "disk"),
        default="disk",
        help="the speed limit's shape: disk, the horizontal speed |v| in every direction, or box, |vx| and |vy| "
        "each in the held heading's frame (the paper's; up to 1.41 times the limit along a diagonal; the "
        "experiment scripts fly it) (default disk)",
    )
    f.add_argument(
        "--max-compensated-age",
        type=float,
        default=0.2,
        metavar="S",
        help="latency compensation: each cycle the state is predicted forward, with the model and the targets "
        "already sent, by how old it is when its target reaches the autopilot (measured with TIMESYNC) beyond "
        "the age the model's data had, by at most this many seconds; 0 switches it off (default 0.2)",
    )
    _lockstep_option(
        f,
        "each cycle plans to its end, without the wall-clock budget, so a slow or busy computer changes "
        "nothing in the flight. ",
    )
    f.add_argument(
        "--plan", type=Path, default=None, help="a QGroundControl .plan file (waypoints and fence; default none)"
    )
    f.add_argument(
        "--vehicle-mission",
        action="store_true",
        help="fly the mission stored on the vehicle (downloaded with the mission protocol before arming)",
    )
    f.add_argument(
        "--fence",
        default=None,
        metavar="N_MIN,N_MAX,E_MIN,E_MAX",
        help="a box geofence, m from home (default: the .plan's fence, else a box 2 m around home and the waypoints)",
    )
    f.add_argument(
        "--keep-vehicle-fence",
        action="store_true",
        help="leave the autopilot's own fence as it is (default: before arming, set it 1 m outside the companion's "
        "fence as a backstop, FENCE_ACTION brake, and restore the previous one after landing)",
    )
    f.add_argument(
        "--max-distance",
        type=float,
        default=100.0,
        metavar="M",
        help="refuse waypoints (and ground-station mission changes) farther than this from home, m (default 100)",
    )
    f.add_argument(
        "--episodes",
        type=int,
        default=1,
        help="fly the mission N times, re-learning the models after each from --train-log files plus this flight "
        "(the paper's learning loop, Algorithm 1; default 1). The vehicle hovers at the last waypoint while a "
        "worker re-learns; a re-learned model that fails its check is not flown (the current one stays)",
    )
    f.add_argument(
        "--train-log", action="append", default=[], type=Path, help="earlier logs to learn from (repeatable)"
    )
    f.add_argument("--at-end", choices=("land", "hover"), default="land", help="after the last waypoint (default land)")
    f.add_argument(
        "--force",
        action="store_true",
        help="fly a model that failed (or never had) the model check of `autopilot train` (with a warning)",
    )
    _SUBPARSERS.update(collect=c, fly=f)
    return ["collect", "fly"]


_SUBPARSERS: dict[str, argparse.ArgumentParser] = {}  # for --config: the command's own parser


def _apply_config(parser: argparse.ArgumentParser, sub: argparse.ArgumentParser, argv: list[str] | None, args):
    """Re-parse with the TOML file's values as defaults (command-line options still win)."""
    try:
        config = tomllib.loads(args.config.read_text())
    except OSError as e:
        raise ValueError(f"{args.config}: cannot read the config file: {e}") from None
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"{args.config}: not valid TOML: {e}") from None
    defaults = {}
    for key, value in config.items():
        name = key.replace("-", "_")
        if not hasattr(args, name) or name in ("command", "config", "parser", "argv"):
            raise ValueError(f"{args.config}: unknown option {key!r}")
        defaults[name] = Path(value) if name in ("model", "plan", "log") else value
        if name == "train_log":
            defaults[name] = [Path(v) for v in value]
    sub.set_defaults(**defaults)
    return parser.parse_args(argv)


def settings_from_args(args):
    from autopilot.companion.settings import FlightSettings

    try:
        sysids = tuple(int(v) for v in str(args.gcs_sysid).split(",") if v.strip())
    except ValueError:
        raise ValueError(f"--gcs-sysid takes system ids 1-255, comma separated, got {args.gcs_sysid!r}") from None
    if not sysids or not all(1 <= v <= 255 for v in sysids):
        raise ValueError(f"--gcs-sysid takes system ids 1-255, got {args.gcs_sysid!r}")
    return FlightSettings(
        altitude_m=args.altitude,
        heading_deg=args.heading,
        mode=args.mode,
        gcs_sysids=sysids,
        speed_limit_mps=args.speed_limit,
        speed_shape=getattr(args, "speed_shape", "box"),  # `fly` has it (default disk); `collect` flies the box
        max_compensated_age_s=getattr(args, "max_compensated_age", 0.2),
        lockstep=getattr(args, "lockstep", False),
        excitation_field_m=getattr(args, "field", None),  # `collect` has it
    )


def run(args) -> int:
    from autopilot.companion.flight import collect, default_log_path
    from autopilot.link.codec import key_from_options

    if args.config is not None:
        args = _apply_config(args.parser, _SUBPARSERS[args.command], args.argv, args)
    settings = settings_from_args(args)
    key = key_from_options(args.signing_key, args.signing_passphrase)
    log_path = args.log or default_log_path(args.command)
    if args.command == "collect":
        from autopilot.experiments.progress import VEHICLE_TIME_BAR, collection_progress, progress_bar

        with progress_bar(args.duration, "collecting", unit="s", bar_format=VEHICLE_TIME_BAR) as bar:
            progress = collection_progress(bar, args.duration)
            summary, path = collect(
                args.connect, settings, args.duration, log_path, args.seed, args.rerun, progress, key=key
            )
    else:
        summary, path = _fly(args, settings, log_path, key)
    print(json.dumps(summary.as_dict()))
    if summary.result == FlightResult.COMPLETE:
        return 0
    print(f"autopilot {args.command}: the flight ended early: {summary.result.in_words}", file=sys.stderr)
    return 1


def _fly(args, settings, log_path, key):
    """`autopilot fly`: the mission from --waypoint, --plan or the vehicle, checked before connecting."""
    from autopilot.companion.flight import fly
    from autopilot.companion.missions import Mission, load_plan, parse_fence, parse_waypoint
    from autopilot.learning.model_file import load_model

    waypoints = [parse_waypoint(w) for w in args.waypoint]
    fence = parse_fence(args.fence) if args.fence else None
    at_end = args.at_end
    if args.plan is not None:
        plan_wps, plan_fence, lands = load_plan(args.plan)
        waypoints += plan_wps
        fence = fence or plan_fence
        at_end = AtEnd.LAND if lands else at_end
    if args.vehicle_mission:
        if waypoints:
            raise ValueError("--vehicle-mission flies the vehicle's mission: give no --waypoint or --plan")
        waypoints = None
    elif not waypoints:
        raise ValueError("no mission: give --waypoint N,E[,D] (repeatable), --plan FILE.plan or --vehicle-mission")
    mission = Mission(waypoints, fence, at_end, args.max_distance)
    if waypoints is not None:
        mission.check()  # before anything connects or arms (and before the model is read)
    if args.model is None:
        raise ValueError("--model is required (train one with `autopilot train LOG --preset quadrotor`)")
    return fly(
        args.connect,
        settings,
        load_model(args.model),
        mission,
        log_path,
        episodes=args.episodes,
        training_logs=tuple(args.train_log),
        rerun=args.rerun,
        force=args.force,
        vehicle_fence=not args.keep_vehicle_fence,
        model_name=str(args.model),
        key=key,
    )
