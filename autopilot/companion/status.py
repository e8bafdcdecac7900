"""What the autopilot last said about itself: its HEARTBEAT (mode, armed), EXTENDED_SYS_STATE
(landed state), HOME_POSITION and STATUSTEXT. Fed by the companion's observer."""

from __future__ import annotations

from autopilot.link.modes import GUIDED_MODES, mode_name

MAV_LANDED_STATE_IN_AIR = 2
ARMED_FLAG = 128  # MAV_MODE_FLAG_SAFETY_ARMED in HEARTBEAT.base_mode


class VehicleStatus:
    def __init__(self) -> None:
        self.heartbeat = None  # the autopilot's latest HEARTBEAT (component 1)
        self.landed_state: int | None = None  # EXTENDED_SYS_STATE
        self.home_e7: tuple[int, int] | None = None  # HOME_POSITION latitude, longitude (degE7)
        self.last_statustext = ""

    def update(self, msg) -> str | None:
        """Take one message from the autopilot; returns the text of a STATUSTEXT, else None."""
        kind = msg.get_type()
        if kind == "HEARTBEAT" and msg.get_srcComponent() == 1:
            self.heartbeat = msg
        elif kind == "HOME_POSITION":
            self.home_e7 = (msg.latitude, msg.longitude)
        elif kind == "EXTENDED_SYS_STATE":
            self.landed_state = msg.landed_state
        elif kind == "STATUSTEXT":
            text = msg.text.decode(errors="replace") if isinstance(msg.text, bytes) else str(msg.text)
            self.last_statustext = text.rstrip("\x00")
            return self.last_statustext
        return None

    @property
    def mode(self) -> int | None:
        """HEARTBEAT custom_mode (ArduCopter's mode number), None before the first heartbeat."""
        return None if self.heartbeat is None else self.heartbeat.custom_mode

    @property
    def mode_name(self) -> str:
        return mode_name(self.mode)

    @property
    def guided(self) -> bool:
        return self.mode in GUIDED_MODES

    @property
    def armed(self) -> bool:
        return self.heartbeat is not None and bool(self.heartbeat.base_mode & ARMED_FLAG)

    def in_air(self, altitude_m: float | None = None) -> bool:
        """EXTENDED_SYS_STATE's landed state; without it, higher than 0.3 m above home."""
        if self.landed_state is not None:
            return self.landed_state == MAV_LANDED_STATE_IN_AIR
        return altitude_m is not None and altitude_m > 0.3
