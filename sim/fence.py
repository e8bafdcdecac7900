"""ArduCopter's geofence, as ArduPilot 4.x builds it: the fence state and breach check of AC_Fence
(libraries/AC_Fence/AC_Fence.cpp), the fence items of the mission protocol and their geometry
(libraries/GCS_MAVLink/MissionItemProtocol_Fence.cpp, libraries/AC_Fence/AC_PolyFence_loader.cpp)
and ArduCopter's response to a breach (ArduCopter/fence.cpp, ArduCopter/mode.cpp).

Parameters, with ArduCopter's names and defaults (`default_params`): FENCE_ENABLE 0, FENCE_TYPE 7
(bits: 1 max altitude, 2 circle around home, 4 the polygons and circles uploaded as
MAV_MISSION_TYPE_FENCE), FENCE_ACTION 1, FENCE_ALT_MAX 100 m, FENCE_RADIUS 150 m, FENCE_MARGIN 2 m.

`Fence.check` runs every flight-controller period, armed or not (ArduCopter checks while disarmed
too, for its pre-arm check, and acts only when armed). A fence is breached beyond its boundary:
above FENCE_ALT_MAX over home, beyond FENCE_RADIUS from home, outside any inclusion polygon or
circle, inside any exclusion one. A breach is new once: the fence stays breached, without a new
breach or action, until the vehicle is back inside, but the altitude and circle fences breach
anew 20 m further out (AC_Fence's backup fences). Every mode change while breached (the pilot's,
the companion's or the fence's own) starts a 10 s manual recovery in which new breaches are
counted but not acted on (AC_Fence::manual_recovery_start); so after a breach the companion may
take the vehicle back in GUIDED. `Fence.respond` is ArduCopter's answer to a new breach while
armed.

Not built: FENCE_ALT_MIN and its floor fence, FENCE_AUTOENABLE, FENCE_OPTIONS (0: mode changes
allowed, inclusion zones intersect), the fence return point's use (stored, unused, as Copter),
MAV_CMD_DO_FENCE_ENABLE, the fence's avoidance (AC_Avoid, which FENCE_MARGIN is for: our SITL
never slows at a fence), RTL and SmartRTL (their fallback LAND is flown), the older FENCE_POINT
protocol.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np
from numpy.typing import NDArray

from autopilot.geometry import local_ne_e7
from autopilot.link import mavlink
from sim.flight_controller import BRAKE, LAND, STABILIZE, FlightController

M = mavlink  # the dialect
ALT_MAX, CIRCLE, POLYGON = 1, 2, 4  # FENCE_TYPE bits (AC_FENCE_TYPE_*); 8, the floor, is not built
BUILT_TYPES = ALT_MAX | CIRCLE | POLYGON
FENCE_NAMES = ("Max Alt", "Circle", "Polygon")  # AC_Fence::get_fence_names, by bit
BACKUP_DISTANCE_M = 20.0  # AC_FENCE_ALT_MAX_BACKUP_DISTANCE, AC_FENCE_CIRCLE_RADIUS_BACKUP_DISTANCE
GIVE_UP_DISTANCE_M = 100.0  # AC_FENCE_GIVE_UP_DISTANCE: further out than this, LAND whatever the action
MANUAL_RECOVERY_S = 10.0  # AC_FENCE_MANUAL_RECOVERY_TIME_MIN
BREACH_COUNT_MAX = 65500  # AC_Fence::record_breach stops counting here
NOTICE, INFO, WARNING = M.MAV_SEVERITY_NOTICE, M.MAV_SEVERITY_INFO, M.MAV_SEVERITY_WARNING

# fence items (MAV_MISSION_TYPE_FENCE), as MissionItemProtocol_Fence converts them
RETURN_POINT = M.MAV_CMD_NAV_FENCE_RETURN_POINT  # 5000
VERTEX_INCLUSION = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION  # 5001, param1 the vertex count
VERTEX_EXCLUSION = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION  # 5002
CIRCLE_INCLUSION = M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION  # 5003, param1 the radius (m)
CIRCLE_EXCLUSION = M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION  # 5004
VERTICES, CIRCLES = (VERTEX_INCLUSION, VERTEX_EXCLUSION), (CIRCLE_INCLUSION, CIRCLE_EXCLUSION)
GLOBAL_FRAMES = frozenset(
    getattr(M, f"MAV_FRAME_GLOBAL{suffix}")
    for suffix in ("", "_INT", "_RELATIVE_ALT", "_RELATIVE_ALT_INT", "_TERRAIN_ALT", "_TERRAIN_ALT_INT")
)


class Action(IntEnum):
    """FENCE_ACTION for Copter (AC_Fence::Action)."""

    REPORT_ONLY = 0
    RTL_AND_LAND = 1
    ALWAYS_LAND = 2
    SMART_RTL = 3
    BRAKE = 4
    SMART_RTL_OR_LAND = 5


def default_params() -> dict[str, float]:
    """AC_Fence's parameters with ArduCopter's names, units and defaults."""
    return {
        "FENCE_ENABLE": 0.0,
        "FENCE_TYPE": 7.0,  # max altitude | circle | polygons
        "FENCE_ACTION": float(Action.RTL_AND_LAND),
        "FENCE_ALT_MAX": 100.0,  # m above home
        "FENCE_RADIUS": 150.0,  # m from home (4.x releases; ArduPilot's master has since moved to 300 m)
        "FENCE_MARGIN": 2.0,  # m: for avoidance and the pre-arm checks; a breach is at the boundary itself
    }


def fence_names(fences: int) -> str:
    """'Polygon fence', 'Max Alt and Polygon fences': AC_Fence::get_fence_names."""
    names = [name for bit, name in enumerate(FENCE_NAMES) if fences & (1 << bit)]
    text = ", ".join(names[:-1]) + (" and " if len(names) > 1 else "") + names[-1]
    return text + (" fences" if len(names) > 1 else " fence")


# -- the fence items ---------------------------------------------------------------------------
@dataclass(frozen=True)
class FenceItem:
    """One stored fence item (AC_PolyFenceItem): what a download returns, frame GLOBAL and z 0."""

    command: int
    param1: float  # the vertex count of a polygon's vertex, the radius of a circle, 0 for the return point
    lat_e7: int
    lon_e7: int


class InvalidItem(Exception):
    """A fence item the vehicle refuses; `result` is the MAV_MISSION_RESULT its MISSION_ACK carries."""

    def __init__(self, result: int) -> None:
        super().__init__(result)
        self.result = result


def fence_item(msg) -> FenceItem:
    """A MISSION_ITEM_INT (or MISSION_ITEM) of mission type 1 as the vehicle stores it:
    MissionItemProtocol_Fence::convert_MISSION_ITEM_INT_to_AC_PolyFenceItem. InvalidItem when refused."""
    if msg.frame not in GLOBAL_FRAMES:
        raise InvalidItem(M.MAV_MISSION_UNSUPPORTED_FRAME)
    if not math.isfinite(msg.param1):
        raise InvalidItem(M.MAV_MISSION_INVALID_PARAM1)
    if msg.command in VERTICES and not 0 <= msg.param1 <= 255:
        raise InvalidItem(M.MAV_MISSION_INVALID_PARAM1)
    if msg.command not in (*VERTICES, *CIRCLES, RETURN_POINT):
        raise InvalidItem(M.MAV_MISSION_UNSUPPORTED)
    if msg.get_type() == "MISSION_ITEM":  # float degrees
        if not (math.isfinite(msg.x) and math.isfinite(msg.y)):
            raise InvalidItem(M.MAV_MISSION_INVALID)
        lat_e7, lon_e7 = round(msg.x * 1e7), round(msg.y * 1e7)
    else:
        lat_e7, lon_e7 = int(msg.x), int(msg.y)
    param1 = float(int(msg.param1)) if msg.command in VERTICES else 0.0 if msg.command == RETURN_POINT else msg.param1
    return FenceItem(int(msg.command), param1, lat_e7, lon_e7)


def fence_error(items: list[FenceItem]) -> str | None:
    """Why a complete upload is refused (the warning ArduPilot sends), or None:
    AC_PolyFence_loader::validate_fence."""
    expecting, left, size, seen_return_point = None, 0, 0, False
    for it in items:
        if it.command in VERTICES:
            count = int(it.param1)
            if count < 3:
                return f"Invalid vertex count ({count})"
            if left == 0:
                expecting, left, size = it.command, count, count
            elif it.command != expecting:
                return "Received incorrect vertex type"
            elif count != size:
                return f"Unexpected vertex count want={size} got={count}"
            left -= 1
        elif left:
            return "Received incorrect type"  # a polygon's vertices are not all there
        elif it.command in CIRCLES and not it.param1 > 0:
            return "Non-positive circle radius"
        elif it.command == RETURN_POINT:
            if seen_return_point:
                return "Multiple return points"
            seen_return_point = True
        if not (abs(it.lat_e7) <= 90e7 and abs(it.lon_e7) <= 180e7):
            return "Bad lat or lon"
    return "Incorrect item count" if left else None


@dataclass(frozen=True)
class Zones:
    """The stored fence as geometry, metres (north, east) from home."""

    inclusion: list[NDArray] = field(default_factory=list)  # polygons' vertices [k, 2]
    exclusion: list[NDArray] = field(default_factory=list)
    inclusion_circles: list[tuple[NDArray, float]] = field(default_factory=list)  # (centre [2], radius m)
    exclusion_circles: list[tuple[NDArray, float]] = field(default_factory=list)

    @classmethod
    def of(cls, items: list[FenceItem], home_e7: tuple[float, float]) -> Zones:
        """From validated items: each polygon is its run of `param1` vertex items."""
        zones, i = cls(), 0
        while i < len(items):
            it = items[i]
            if it.command in VERTICES:
                count = int(it.param1)
                ne = np.array([local_ne_e7(v.lat_e7, v.lon_e7, home_e7) for v in items[i : i + count]])
                (zones.inclusion if it.command == VERTEX_INCLUSION else zones.exclusion).append(ne)
                i += count
                continue
            if it.command in CIRCLES:
                circle = (np.array(local_ne_e7(it.lat_e7, it.lon_e7, home_e7)), float(it.param1))
                (zones.inclusion_circles if it.command == CIRCLE_INCLUSION else zones.exclusion_circles).append(circle)
            i += 1
        return zones

    def __bool__(self) -> bool:
        """Whether there is a zone (AC_PolyFence_loader::total_fence_count; the return point is none)."""
        return bool(self.inclusion or self.exclusion or self.inclusion_circles or self.exclusion_circles)

    def breached(self, ne: NDArray) -> bool:
        """Outside any inclusion zone or inside any exclusion zone (AC_PolyFence_loader::breached; the
        inclusion zones intersect, FENCE_OPTIONS bit 1 unset)."""
        return (
            any(not inside_polygon(ne, v) for v in self.inclusion)
            or any(inside_polygon(ne, v) for v in self.exclusion)
            or any(np.linalg.norm(ne - c) > r for c, r in self.inclusion_circles)
            or any(np.linalg.norm(ne - c) < r for c, r in self.exclusion_circles)
        )


def inside_polygon(point: NDArray, vertices: NDArray) -> bool:
    """Crossing-number test for any simple polygon, convex or not (as AP_Math's Polygon_outside)."""
    x, y = float(point[0]), float(point[1])
    inside = False
    for (x0, y0), (x1, y1) in zip(vertices, np.roll(vertices, -1, axis=0), strict=True):
        if (y0 > y) != (y1 > y) and x < x0 + (y - y0) * (x1 - x0) / (y1 - y0):
            inside = not inside
    return inside


# -- the fence ---------------------------------------------------------------------------------
class Fence:
    """AC_Fence's state: which fences are breached, the breach count and time, the backup fences and
    the manual recovery. Parameters are read from `params` (the vehicle's) at every check; STATUSTEXTs
    go to `say(text, severity)`; `status_due` asks for a FENCE_STATUS on every link now."""

    def __init__(self, params: dict[str, float], home_e7: tuple[float, float], say: Callable[[str, int], None]):
        self.params, self.home_e7, self.say = params, home_e7, say
        self.zones = Zones()
        self.breaches = 0  # bitmask of the fences breached now
        self.breach_count = 0
        self.breach_time_ms = 0  # vehicle time of the first breach after none
        self.status_due = False
        self._items: list[FenceItem] = []
        self._alt_backup_m = self._circle_backup_m = 0.0  # 0: none
        self._alt_breach_m = self._circle_breach_m = 0.0  # how far out
        self._recovery_start_s: float | None = None
        self._last_status_s = -math.inf

    # -- configuration ---------------------------------------------------------------------
    @property
    def enabled(self) -> bool:
        return bool(int(self.params["FENCE_ENABLE"]))

    @property
    def action(self) -> int:
        return int(self.params["FENCE_ACTION"])

    def load(self, items: list[FenceItem]) -> None:
        """The stored fence items (re-read when the store holds a new list)."""
        if items is not self._items:
            self._items, self.zones = items, Zones.of(items, self.home_e7)

    def present(self) -> int:
        """The configured fences that can be checked: a polygon fence needs a zone (AC_Fence::present)."""
        return int(self.params["FENCE_TYPE"]) & (ALT_MAX | CIRCLE | (POLYGON if self.zones else 0))

    def enabled_fences(self) -> int:
        return self.present() if self.enabled else 0

    # -- the check, every period -----------------------------------------------------------
    def check(self, position_ned_m: NDArray, position_ok: bool, landed: bool, now_s: float) -> int:
        """The fences newly breached (bitmask; 0 during a manual recovery): AC_Fence::check."""
        enabled = self.enabled_fences()
        had = self.breaches
        self.breaches &= enabled  # a disabled or unconfigured fence is no longer breached
        new = 0
        if enabled & ALT_MAX:
            new |= self._check_distance(ALT_MAX, -float(position_ned_m[2]), self.params["FENCE_ALT_MAX"], now_s)
        if enabled & CIRCLE and position_ok:  # without a position the circle keeps its state
            home_distance_m = math.hypot(position_ned_m[0], position_ned_m[1])
            new |= self._check_distance(CIRCLE, home_distance_m, self.params["FENCE_RADIUS"], now_s)
        if enabled & POLYGON:
            if position_ok and self.zones.breached(position_ned_m[:2]):  # no position: not breached
                if not self.breaches & POLYGON:
                    self._record_breach(POLYGON, now_s)
                    new |= POLYGON
            else:
                self.breaches &= ~POLYGON
        if had and not new and not self.breaches and not landed:
            self.say("Fence breach cleared", NOTICE)  # ArduCopter/fence.cpp, fence_checks_async
        if self._recovery_start_s is not None:  # breaches are recorded, not acted on
            if now_s - self._recovery_start_s < MANUAL_RECOVERY_S:
                return 0
            self._recovery_start_s = None
        return new

    def _check_distance(self, fence: int, value: float, limit: float, now_s: float) -> int:
        """The altitude and circle fences: breached at `limit`, again at a backup fence 20 m further out."""
        backup = self._alt_backup_m if fence == ALT_MAX else self._circle_backup_m
        if value >= limit:
            breach_m = value - limit
            new = not self.breaches & fence or (backup != 0.0 and value >= backup)
            if new:
                self._record_breach(fence, now_s)
                backup = value + BACKUP_DISTANCE_M
        else:
            self.breaches &= ~fence
            breach_m = backup = 0.0
            new = False
        if fence == ALT_MAX:
            self._alt_backup_m, self._alt_breach_m = backup, breach_m
        else:
            self._circle_backup_m, self._circle_breach_m = backup, breach_m
        return fence if new else 0

    def _record_breach(self, fence: int, now_s: float) -> None:
        """AC_Fence::record_breach: the time of the first breach, a FENCE_STATUS at once (at most 1 Hz), the count."""
        if not self.breaches:
            self.breach_time_ms = round(now_s * 1000)
            if now_s - self._last_status_s > 1.0:
                self._last_status_s, self.status_due = now_s, True
        self.breach_count = min(self.breach_count + 1, BREACH_COUNT_MAX)
        self.breaches |= fence

    def breach_distance(self, fences: int) -> float:
        """How far outside the given altitude and circle fences (a polygon's counts as 0, as ArduPilot's)."""
        return max(self._alt_breach_m if fences & ALT_MAX else 0.0, self._circle_breach_m if fences & CIRCLE else 0.0)

    # -- the vehicle's response ------------------------------------------------------------
    def respond(self, new: int, fc: FlightController, set_mode: Callable[[int], bool]) -> None:
        """ArduCopter's response to a new breach while armed (ArduCopter/fence.cpp, Copter::fence_check)."""
        if not new or not fc.armed:
            return
        if not fc.landed:
            self.say(f"{fence_names(new)} breached", NOTICE)
        action = self.action
        if action == Action.REPORT_ONLY:
            return
        # landed, or manual throttle at zero (our STABILIZE) below the ceiling: disarm
        if fc.landed or (fc.mode == STABILIZE and not self.breaches & ALT_MAX):
            fc.disarm(force=True)
        elif self.breach_distance(new) > GIVE_UP_DISTANCE_M:
            set_mode(LAND)
        elif action == Action.BRAKE:
            if not set_mode(BRAKE):  # BRAKE needs a position
                set_mode(LAND)
        else:  # RTL, SmartRTL: not simulated; LAND is their last fallback
            set_mode(LAND)

    def mode_changed(self, now_s: float) -> None:
        """Any successful mode change while breached starts the manual recovery (ArduCopter/mode.cpp,
        Copter::set_mode, unless FENCE_ACTION is report only)."""
        if self.action != Action.REPORT_ONLY and self.breaches:
            self._recovery_start_s = now_s
            self.say("Manual recovery started", INFO)

    def prearm_failure(self, position_ok: bool) -> str | None:
        """Why arming is refused (AC_Fence::pre_arm_check, in part), or None."""
        if self.enabled and not self.present():
            return "Fences enabled, but none selected"
        if not self.enabled or not int(self.params["FENCE_TYPE"]) & BUILT_TYPES:
            return None
        if int(self.params["FENCE_TYPE"]) & (CIRCLE | POLYGON) and not position_ok:
            return "Fence requires position"
        if self.breaches:
            return f"Vehicle breaching {fence_names(self.breaches)}"
        return None

    # -- FENCE_STATUS ------------------------------------------------------------------------
    def status(self, mav):
        """FENCE_STATUS, or None while the fence is disabled (GCS_MAVLINK::send_fence_status)."""
        if not self.enabled:
            return None
        kind = M.FENCE_BREACH_NONE
        if self.breaches & ALT_MAX:
            kind = M.FENCE_BREACH_MAXALT
        if self.breaches & (CIRCLE | POLYGON):
            kind = M.FENCE_BREACH_BOUNDARY
        return mav.fence_status_encode(
            int(self.breaches != 0), self.breach_count, kind, self.breach_time_ms, M.FENCE_MITIGATE_NONE
        )
