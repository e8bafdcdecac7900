"""`autopilot sim`: the SITL quadrotor as a subcommand (its options and its run live in
`sim.command`, which `python -m sim` runs too)."""

from __future__ import annotations


def add_parser(sub) -> list[str]:
    from sim import command

    command.add_arguments(sub.add_parser("sim", help=command.HELP, description=command.DESCRIPTION))
    return ["sim"]


def run(args) -> int:
    from sim import command

    return command.run(args)
