"""`autopilot sim`: run the SITL vehicle from the command line."""

from __future__ import annotations

import argparse
import asyncio
import signal


def add_sim_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "sim",
        help="run the SITL vehicle (JSBSim quadrotor, ArduCopter-like flight controller, MAVLink)",
        description="Run the simulated vehicle. It speaks MAVLink 2 as ArduCopter does (sysid 1, compid 1) "
        "on every --link; with none, it serves TCP on 127.0.0.1:5760 like ArduPilot's SITL. It prints the "
        "addresses it serves; Ctrl-C or SIGTERM stops it.",
    )
    add = p.add_argument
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
    add("--outage", default=None, metavar="START,SECONDS", help="every link dead for SECONDS from vehicle time START")
    add(
        "--signing-passphrase",
        default=None,
        help="sign every link with SHA-256(passphrase), as MAVProxy's 'signing setup' does",
    )
    add(
        "--controller-hz",
        type=float,
        default=100.0,
        help="flight-controller loop rate; JSBSim steps at 400 Hz beneath it (default 100)",
    )
    return p


def _numbers(text: str, n: int, option: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != n:
        raise ValueError(f"{option} takes {n} comma-separated numbers, got {text!r}")
    return values


def settings_from_args(args):
    from autopilot.link.codec import signing_key
    from sim.quadrotor_fdm import WindSettings
    from sim.sitl import LinkFaults, SensorNoise, SitlSettings

    north, east = _numbers(args.wind, 2, "--wind")
    outage = (None, 0.0) if args.outage is None else _numbers(args.outage, 2, "--outage")
    faults = LinkFaults(loss=args.loss, latency_s=args.latency, outage_start_s=outage[0], outage_s=outage[1])
    links = tuple(args.link) or ("tcpin:127.0.0.1:5760",)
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
        signing_key=None if args.signing_passphrase is None else signing_key(args.signing_passphrase),
    )


def run_sim(args) -> int:
    from sim.sitl import run_sitl

    settings = settings_from_args(args)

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
