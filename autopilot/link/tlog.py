"""Reading `.tlog` files (MAVProxy's and QGroundControl's telemetry logs) with pymavlink."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

from autopilot.link.codec import mavlink  # noqa: F401  (sets MAVLINK20 before mavutil is imported)


def read_tlog(path: str | Path, types: list[str] | None = None) -> Iterator:
    """The messages of a .tlog in file order (only `types`, when given)."""
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    try:
        while (msg := log.recv_match(type=types)) is not None:
            yield msg
    finally:
        log.close()
