"""`autopilot sim`: the SITL quadrotor (its options and its run live in `sim.command`)."""

from __future__ import annotations


def add_parser(sub) -> list[str]:
    from autopilot.sim_command import add_sim_parser

    add_sim_parser(sub)
    return ["sim"]


def run(args) -> int:
    from autopilot.sim_command import run_sim

    return run_sim(args)
