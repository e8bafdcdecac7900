"""ArduCopter's flight modes (HEARTBEAT custom_mode numbers), from pymavlink's own table."""

from __future__ import annotations

from pymavlink.mavutil import mode_mapping_acm

COPTER_MODE_NAMES: dict[int, str] = dict(mode_mapping_acm)  # number -> name, all of ArduCopter's
COPTER_MODES: dict[str, int] = {name: number for number, name in COPTER_MODE_NAMES.items()}  # name -> number
GUIDED_MODES = frozenset({COPTER_MODES["GUIDED"], COPTER_MODES["GUIDED_NOGPS"]})


def mode_name(number: int | None) -> str:
    """'GUIDED' for 4; the number as text for one ArduCopter does not have; '?' for None."""
    if number is None:
        return "?"
    return COPTER_MODE_NAMES.get(number, str(number))
