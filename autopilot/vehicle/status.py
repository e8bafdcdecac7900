"""What the autopilot last said about itself: its HEARTBEAT (mode, armed), EXTENDED_SYS_STATE
(landed state), HOME_POSITION and STATUSTEXT. The vehicle facade feeds it every message of the
autopilot's own system; STATUSTEXT is logged (escaped: text from the link is data)."""

from __future__ import annotations

import logging

from autopilot.link import mavlink as M  # noqa: N812  (the dialect as ArduPilot code calls it)
from autopilot.link.modes import GUIDED_MODES, mode_name
from autopilot.link.text import printable

log = logging.getLogger(__name__)

HOME_MOVE_E7 = 10  # about 1 m: a HOME_POSITION that moves home further in flight is refused


class VehicleStatus:
    def __init__(self) -> None:
        self.heartbeat = None  # the autopilot's latest HEARTBEAT (component 1)
        self.landed_state: int | None = None  # EXTENDED_SYS_STATE
        self.home_e7: tuple[int, int] | None = None  # HOME_POSITION latitude, longitude (degE7)
        self.home_locked = False  # fixed at arming: later HOME_POSITIONs that move it are refused
        self.home_refused = 0
        self.last_statustext = ""  # printable (escaped)

    def update(self, msg) -> None:
        """Take one message from the autopilot's system."""
        kind = msg.get_type()
        if kind == "HEARTBEAT" and msg.get_srcComponent() == 1:
            self.heartbeat = msg
        elif kind == "HOME_POSITION":
            if (problem := self._update_home(msg)) is not None and self.home_refused in (1, 10, 100):
                log.warning("%s (%d so far)", problem, self.home_refused)
        elif kind == "EXTENDED_SYS_STATE":
            self.landed_state = msg.landed_state
        elif kind == "STATUSTEXT":
            self.last_statustext = printable(msg.text)
            level = logging.WARNING if msg.severity <= M.MAV_SEVERITY_WARNING else logging.INFO
            log.log(level, "vehicle: %s", self.last_statustext)

    def lock_home(self) -> None:
        """From now on home stays where it is (the mission is relative to it)."""
        self.home_locked = self.home_e7 is not None

    def _update_home(self, msg) -> str | None:
        """Take a HOME_POSITION; returns why it was refused (None: taken)."""
        lat, lon = msg.latitude, msg.longitude
        if not (isinstance(lat, int) and isinstance(lon, int) and abs(lat) <= 90e7 and abs(lon) <= 180e7):
            self.home_refused += 1
            return f"refused a HOME_POSITION outside the Earth ({lat}, {lon})"
        if self.home_locked and max(abs(lat - self.home_e7[0]), abs(lon - self.home_e7[1])) > HOME_MOVE_E7:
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
        return self.heartbeat is not None and bool(self.heartbeat.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)

    def in_air(self, altitude_m: float | None = None) -> bool:
        """EXTENDED_SYS_STATE's landed state; without it, higher than 0.3 m above home."""
        if self.landed_state is not None:
            return self.landed_state == M.MAV_LANDED_STATE_IN_AIR
        return altitude_m is not None and altitude_m > 0.3

    def on_ground(self, altitude_m: float | None = None) -> bool:
        """EXTENDED_SYS_STATE says landed; without it, within 0.1 m of home's altitude."""
        if self.landed_state is not None:
            return self.landed_state == M.MAV_LANDED_STATE_ON_GROUND
        return altitude_m is not None and altitude_m < 0.1
