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
        self.home_locked = False  # fixed at arming: later HOME_POSITIONs that move it are refused
        self.home_refused = 0
        self.last_statustext = ""

    def update(self, msg) -> str | None:
        """Take one message from the autopilot; returns the text of a STATUSTEXT, else None."""
        kind = msg.get_type()
        if kind == "HEARTBEAT" and msg.get_srcComponent() == 1:
            self.heartbeat = msg
        elif kind == "HOME_POSITION":
            self.update_home(msg)
        elif kind == "EXTENDED_SYS_STATE":
            self.landed_state = msg.landed_state
        elif kind == "STATUSTEXT":
            text = msg.text.decode(errors="replace") if isinstance(msg.text, bytes) else str(msg.text)
            self.last_statustext = text.rstrip("\x00")
            return self.last_statustext
        return None

    def lock_home(self) -> None:
        """From now on home stays where it is (the mission is relative to it)."""
        self.home_locked = self.home_e7 is not None

    def update_home(self, msg) -> str | None:
        """Take a HOME_POSITION; returns why it was refused (None: taken)."""
        lat, lon = msg.latitude, msg.longitude
        if not (isinstance(lat, int) and isinstance(lon, int) and abs(lat) <= 90e7 and abs(lon) <= 180e7):
            self.home_refused += 1
            return f"refused a HOME_POSITION outside the Earth ({lat}, {lon})"
        if self.home_locked and (abs(lat - self.home_e7[0]) > 10 or abs(lon - self.home_e7[1]) > 10):  # ~1 m
            self.home_refused += 1
            return f"refused a HOME_POSITION that moves home in flight (to {lat / 1e7:.7f}, {lon / 1e7:.7f})"
        self.home_e7 = (lat, lon)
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
