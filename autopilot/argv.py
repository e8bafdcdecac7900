"""Command-line words shared by the `autopilot` and `sim` commands (no dependencies)."""

from __future__ import annotations


def join_negative_values(argv: list[str], options: tuple[str, ...]) -> list[str]:
    """`--waypoint -2,3` as `--waypoint=-2,3` for each of `options`: argparse would read '-2,3'
    as an option."""
    out: list[str] = []
    for a in argv:
        if out and out[-1] in options and a.startswith("-") and a[1:2].isdigit():
            out[-1] = f"{out[-1]}={a}"
        else:
            out.append(a)
    return out
