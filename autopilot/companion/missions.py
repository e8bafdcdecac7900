"""Waypoint missions and geofences in the local frame of home (north, east, down; metres).

Sources: `--waypoint N,E[,D]` strings, a QGroundControl `.plan` file (its NAV_WAYPOINT items and
its first inclusion polygon as the fence; latitudes and longitudes are converted to metres from
the plan's `plannedHomePosition`, which is taken to be the vehicle's home), or the mission
stored on the vehicle (`autopilot.vehicle.mission` downloads its items, `waypoints_from_items`
places them). Every error names the file and item.
"""

from __future__ import annotations

import json
import logging
import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from autopilot.geometry import local_ne, local_ne_e7
from autopilot.link import mavlink as M  # noqa: N812  (the dialect as ArduPilot code calls it)
from autopilot.outcomes import AtEnd
from autopilot.vehicle.mission import MissionItem

log = logging.getLogger(__name__)

# the commands of a QGroundControl .plan file (MAVLink's MAV_CMD numbers) the companion flies
MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_LAND, MAV_CMD_NAV_TAKEOFF = (
    M.MAV_CMD_NAV_WAYPOINT,
    M.MAV_CMD_NAV_LAND,
    M.MAV_CMD_NAV_TAKEOFF,
)


@dataclass(frozen=True)
class Waypoint:
    north_m: float
    east_m: float
    down_m: float | None = None  # None: keep the flight altitude

    def __post_init__(self) -> None:
        values = (self.north_m, self.east_m) + (() if self.down_m is None else (self.down_m,))
        if not all(math.isfinite(v) for v in values):
            raise ValueError(f"waypoint coordinates must be finite numbers, got {values}")
        if self.down_m is not None and self.down_m > -0.3:
            raise ValueError(f"waypoint D = {self.down_m} m is not at least 0.3 m above home (D is down)")


@dataclass(frozen=True)
class Fence:
    """A convex inclusion fence as half-planes: A @ [north, east] <= b."""

    A: NDArray  # [k, 2]
    b: NDArray  # [k]
    vertices: NDArray | None = None  # [k, 2] (north, east) corners, for drawing

    @staticmethod
    def box(north_min: float, north_max: float, east_min: float, east_max: float) -> Fence:
        if not (north_min < north_max and east_min < east_max):
            raise ValueError(
                f"fence box needs N_MIN < N_MAX and E_MIN < E_MAX, got {north_min, north_max, east_min, east_max}"
            )
        A = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
        corners = np.array([[north_min, east_min], [north_max, east_min], [north_max, east_max], [north_min, east_max]])
        return Fence(A, np.array([north_max, -north_min, east_max, -east_min]), corners)

    @staticmethod
    def polygon(vertices_ne: NDArray, where: str = "fence") -> Fence:
        """From the vertices [k, 2] of a convex polygon (either orientation)."""
        V = np.asarray(vertices_ne, dtype=float)
        if V.ndim != 2 or V.shape[1] != 2 or len(V) < 3 or not np.all(np.isfinite(V)):
            raise ValueError(f"{where}: a fence polygon needs at least 3 finite vertices")
        edges = np.roll(V, -1, axis=0) - V
        cross = edges[:, 0] * np.roll(edges, -1, axis=0)[:, 1] - edges[:, 1] * np.roll(edges, -1, axis=0)[:, 0]
        if not (np.all(cross > 1e-9) or np.all(cross < -1e-9)):
            raise ValueError(f"{where}: the fence polygon is not convex (only convex fences become linear constraints)")
        sign = 1.0 if cross[0] > 0 else -1.0  # counter-clockwise in (N, E) coordinates: interior on the left
        normals = sign * np.stack([edges[:, 1], -edges[:, 0]], axis=1)  # outward
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
        return Fence(normals, np.einsum("ij,ij->i", normals, V), V)

    def margin_m(self, north_m: float, east_m: float) -> float:
        """Distance inside the fence (negative outside)."""
        return float(np.min(self.b - self.A @ np.array([north_m, east_m])))

    def contains(self, north_m: float, east_m: float, margin_m: float = 0.0) -> bool:
        return self.margin_m(north_m, east_m) >= margin_m


def parse_waypoint(text: str) -> Waypoint:
    """'N,E' or 'N,E,D' in metres from home (D down, so -3 is 3 m up)."""
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) not in (2, 3):
        raise ValueError(f"--waypoint takes N,E or N,E,D in metres, got {text!r}")
    return Waypoint(*values)


def parse_fence(text: str) -> Fence:
    """'N_MIN,N_MAX,E_MIN,E_MAX' in metres from home."""
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != 4:
        raise ValueError(f"--fence takes N_MIN,N_MAX,E_MIN,E_MAX in metres, got {text!r}")
    return Fence.box(*values)


def load_plan(path: str | Path) -> tuple[list[Waypoint], Fence | None, bool]:
    """(waypoints, fence or None, lands at the end) from a QGroundControl .plan file."""
    path = Path(path)
    try:
        plan = json.loads(path.read_text())
    except OSError as e:
        raise ValueError(f"{path}: cannot read the plan file: {e}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ValueError(f"{path}: not a QGroundControl .plan file (invalid JSON: {e})") from None
    if not isinstance(plan, dict) or plan.get("fileType") != "Plan" or not isinstance(plan.get("mission"), dict):
        raise ValueError(f"{path}: not a QGroundControl .plan file (needs fileType 'Plan' and a 'mission')")
    mission = plan["mission"]
    home = mission.get("plannedHomePosition")
    if not (isinstance(home, list) and len(home) >= 2 and all(isinstance(v, int | float) for v in home[:2])):
        raise ValueError(f"{path}: mission.plannedHomePosition must be [lat, lon, alt]")
    items = mission.get("items")
    if not isinstance(items, list):
        raise ValueError(f"{path}: mission.items must be a list")
    waypoints, lands = [], False
    for k, item in enumerate(items):
        where = f"{path}: mission item {k + 1}"
        if not isinstance(item, dict) or item.get("type") != "SimpleItem":
            raise ValueError(f"{where}: only SimpleItem items are supported (surveys and other complex items are not)")
        command, params = item.get("command"), item.get("params")
        if command == MAV_CMD_NAV_TAKEOFF:
            continue  # the companion takes off to --altitude itself
        if command == MAV_CMD_NAV_LAND:
            lands = True
            continue
        if command != MAV_CMD_NAV_WAYPOINT:
            raise ValueError(f"{where}: command {command} is not supported (NAV_WAYPOINT 16, TAKEOFF 22, LAND 21 are)")
        if not (isinstance(params, list) and len(params) == 7):
            raise ValueError(f"{where}: params must be a list of 7 numbers")
        lat, lon, alt = params[4], params[5], params[6]
        if not all(isinstance(v, int | float) and math.isfinite(v) for v in (lat, lon, alt)):
            raise ValueError(f"{where}: latitude, longitude and altitude must be numbers")
        if item.get("frame", 3) != 3:
            raise ValueError(f"{where}: only frame 3 (altitude relative to home) is supported")
        north, east = local_ne(lat, lon, (home[0], home[1]))
        try:
            waypoints.append(Waypoint(north, east, -float(alt)))
        except ValueError as e:
            raise ValueError(f"{where}: {e}") from None
    if not waypoints:
        raise ValueError(f"{path}: the mission has no NAV_WAYPOINT items")
    fence = None
    polygons = (plan.get("geoFence") or {}).get("polygons") or []
    inclusion = [p for p in polygons if isinstance(p, dict) and p.get("inclusion", True)]
    if inclusion:
        vertices = inclusion[0].get("polygon")
        if not (isinstance(vertices, list) and all(isinstance(v, list) and len(v) == 2 for v in vertices)):
            raise ValueError(f"{path}: geoFence polygon must be a list of [lat, lon] pairs")
        fence = Fence.polygon([local_ne(v[0], v[1], (home[0], home[1])) for v in vertices], f"{path}: geoFence")
    return waypoints, fence, lands


DEFAULT_MAX_DISTANCE_M = 100.0  # farthest waypoint from home (ArduCopter's FENCE_RADIUS default is 300 m)
DEFAULT_FENCE_MARGIN_M = 2.0  # the default fence: a box around home and the waypoints, this much wider


def check_mission(
    waypoints: list[Waypoint],
    fence: Fence | None,
    margin_m: float = 0.2,
    max_distance_m: float | None = DEFAULT_MAX_DISTANCE_M,
) -> None:
    """Pre-flight (and every mission change): a non-empty mission (a `Waypoint` is finite by
    construction), none higher than 100 m or farther than `max_distance_m` from home, every one at
    least `margin_m` inside the fence. ValueError."""
    if not waypoints:
        raise ValueError("the mission has no waypoints")
    for k, w in enumerate(waypoints):
        if w.down_m is not None and not -100.0 <= w.down_m <= 0.0:
            raise ValueError(f"waypoint {k + 1}: altitude {-w.down_m:.1f} m above home is outside 0..100 m")
        if max_distance_m is not None and math.hypot(w.north_m, w.east_m) > max_distance_m:
            raise ValueError(
                f"waypoint {k + 1} ({w.north_m:.1f} N, {w.east_m:.1f} E) is {math.hypot(w.north_m, w.east_m):.0f} m "
                f"from home, farther than --max-distance {max_distance_m:g} m"
            )
    if fence is None:
        return
    for k, w in enumerate(waypoints):
        if not fence.contains(w.north_m, w.east_m, margin_m):
            raise ValueError(
                f"waypoint {k + 1} ({w.north_m:.2f} N, {w.east_m:.2f} E) is not {margin_m} m inside the fence"
            )


def default_fence(waypoints: list[Waypoint], margin_m: float = DEFAULT_FENCE_MARGIN_M) -> Fence:
    """A box around home (the origin) and every waypoint, `margin_m` wider on each side: the fence
    a flight without --fence flies inside."""
    n = [0.0] + [w.north_m for w in waypoints]
    e = [0.0] + [w.east_m for w in waypoints]
    return Fence.box(min(n) - margin_m, max(n) + margin_m, min(e) - margin_m, max(e) + margin_m)


def waypoints_from_items(items: list[MissionItem], home_e7: tuple[float, float]) -> list[Waypoint]:
    """NAV_WAYPOINT items to waypoints; raises ValueError on an item it cannot fly."""
    out = []
    for it in items:
        if it.is_home:
            continue
        if not it.is_waypoint:
            continue  # takeoff, land, speed changes: the companion does those itself
        if not it.relative_altitude:
            raise ValueError(f"mission item {it.seq}: frame {it.frame} (only altitude relative to home is supported)")
        if not all(math.isfinite(float(v)) for v in (it.x, it.y, it.z)):
            raise ValueError(f"mission item {it.seq}: a coordinate is not a finite number")
        north, east = local_ne_e7(it.x, it.y, home_e7)
        out.append(Waypoint(north, east, -float(it.z) if it.z > 0.3 else None))
    if not out:
        raise ValueError("the mission has no NAV_WAYPOINT items")
    return out


@dataclass(frozen=True)
class Mission:
    """A waypoint mission to fly: its waypoints (None: the vehicle's own, downloaded before arming),
    its fence (None: the default box around home and the waypoints), what follows the last waypoint,
    and how far from home a waypoint may be (None: no limit)."""

    waypoints: tuple[Waypoint, ...] | None
    fence: Fence | None = None
    at_end: AtEnd = AtEnd.LAND
    max_distance_m: float | None = DEFAULT_MAX_DISTANCE_M

    def __post_init__(self) -> None:
        if self.waypoints is not None:
            object.__setattr__(self, "waypoints", tuple(self.waypoints))
        object.__setattr__(self, "at_end", AtEnd(self.at_end))

    def check(self, waypoints=None) -> None:
        """ValueError when the mission (or `waypoints`, a change of it) cannot be flown (`check_mission`)."""
        check_mission(
            list(waypoints if waypoints is not None else self.waypoints), self.fence, max_distance_m=self.max_distance_m
        )

    def fenced(self) -> Mission:
        """This mission, checked, with its fence: the default one when none was given (announced)."""
        self.check()
        if self.fence is not None:
            return self
        fence = default_fence(list(self.waypoints))
        n0, n1, e0, e1 = fence.vertices[:, 0].min(), fence.vertices[:, 0].max(), *fence.vertices[[0, 2], 1]
        log.info("no fence given: flying inside the default fence N %g..%g m, E %g..%g m from home", n0, n1, e0, e1)
        return replace(self, fence=fence)

    def with_waypoints(self, waypoints: list[Waypoint]) -> Mission:
        return replace(self, waypoints=tuple(waypoints))
