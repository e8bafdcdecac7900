"""Frames and angles: the single home of every rotation and coordinate conversion.

Conventions (MAVLink): the local frame is NED (north, east, down) around home; the body frame is
FRD (forward, right, down); quaternions are [w, x, y, z] rotating LOCAL_NED -> BODY_FRD with
ZYX Euler angles (yaw, then pitch, then roll). The companion's heading frame is the local frame
turned by the held heading psi (rad from north, clockwise): x forward along psi, y to its right.
Latitude / longitude <-> metres uses the equirectangular (flat-earth) approximation on the WGS84
equatorial radius, as ArduPilot's `Location::get_distance_NE` does over a few km.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

EARTH_RADIUS_M = 6378137.0  # WGS84 equatorial radius
GRAVITY_MPS2 = 9.80665  # standard gravity (as ArduPilot's GRAVITY_MSS)


def wrap_pi(angle_rad: float) -> float:
    """The angle in [-pi, pi)."""
    return (angle_rad + math.pi) % (2 * math.pi) - math.pi


def euler_to_quaternion(roll_rad: float, pitch_rad: float, yaw_rad: float) -> NDArray:
    """ZYX Euler angles to the quaternion [w, x, y, z] (LOCAL_NED -> BODY_FRD)."""
    cr, sr = math.cos(roll_rad / 2), math.sin(roll_rad / 2)
    cp, sp = math.cos(pitch_rad / 2), math.sin(pitch_rad / 2)
    cy, sy = math.cos(yaw_rad / 2), math.sin(yaw_rad / 2)
    return np.array(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )


def quaternion_to_euler(q: NDArray) -> NDArray:
    """The quaternion [w, x, y, z] (LOCAL_NED -> BODY_FRD) to [roll, pitch, yaw] (rad)."""
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.array([roll, pitch, yaw])


def heading_rotation(heading_rad: float) -> NDArray:
    """R [2, 2] with [north, east] = R @ [x, y] for the heading frame of `heading_rad`."""
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    return np.array([[c, -s], [s, c]])


def to_heading_frame(north: float, east: float, heading_rad: float) -> tuple[float, float]:
    """(forward, right) components of a north-east vector in the frame of `heading_rad`."""
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    return c * north + s * east, -s * north + c * east


def from_heading_frame(x: float, y: float, heading_rad: float) -> tuple[float, float]:
    """(north, east) of a forward-right vector in the frame of `heading_rad`."""
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    return c * x - s * y, s * x + c * y


def local_ne(lat_deg: float, lon_deg: float, home_deg: tuple[float, float]) -> tuple[float, float]:
    """Metres (north, east) of a latitude / longitude from home (degrees)."""
    north = math.radians(lat_deg - home_deg[0]) * EARTH_RADIUS_M
    east = math.radians(lon_deg - home_deg[1]) * EARTH_RADIUS_M * math.cos(math.radians(home_deg[0]))
    return north, east


def local_ne_e7(lat_e7: float, lon_e7: float, home_e7: tuple[float, float]) -> tuple[float, float]:
    """The same for MAVLink's degE7 integers (MISSION_ITEM_INT, GLOBAL_POSITION_INT, SIM_STATE)."""
    return local_ne(lat_e7 / 1e7, lon_e7 / 1e7, (home_e7[0] / 1e7, home_e7[1] / 1e7))


def offset_latlon(north_m: float, east_m: float, home_deg: tuple[float, float]) -> tuple[float, float]:
    """Latitude and longitude (degrees) of the point `north_m`, `east_m` from home: local_ne's inverse."""
    lat = home_deg[0] + math.degrees(north_m / EARTH_RADIUS_M)
    lon = home_deg[1] + math.degrees(east_m / (EARTH_RADIUS_M * math.cos(math.radians(home_deg[0]))))
    return lat, lon


def distance_outside_polygon(vertices_ne, points_ne) -> np.ndarray:
    """How far each point [n, 2] lies outside a convex polygon (vertices [k, 2], either order); 0 inside.

    Outside, the distance is to the nearest edge segment (exact at the corners, unlike the largest
    half-plane violation)."""
    V = np.asarray(vertices_ne, dtype=float)
    P = np.atleast_2d(np.asarray(points_ne, dtype=float))
    E = np.roll(V, -1, axis=0) - V  # edges
    cross = E[:, 0] * (P[:, None, 1] - V[:, 1]) - E[:, 1] * (P[:, None, 0] - V[:, 0])  # [n, k]
    orientation = np.sign(np.sum(E[:, 0] * np.roll(E, -1, axis=0)[:, 1] - E[:, 1] * np.roll(E, -1, axis=0)[:, 0]))
    inside = np.all(orientation * cross >= 0.0, axis=1)
    s = np.clip(np.einsum("nkd,kd->nk", P[:, None, :] - V, E) / np.einsum("kd,kd->k", E, E), 0.0, 1.0)
    nearest = V + s[..., None] * E  # [n, k, 2]
    dist = np.linalg.norm(P[:, None, :] - nearest, axis=2).min(axis=1)
    return np.where(inside, 0.0, dist)


def grown_polygon(vertices_ne, margin_m: float) -> np.ndarray:
    """The vertices [k, 2] (north, east) of a convex polygon with every edge moved out by `margin_m`:
    vertex i is where the offset lines of its two edges meet."""
    V = np.asarray(vertices_ne, dtype=float)
    E = np.roll(V, -1, axis=0) - V  # edge i: V[i] -> V[i + 1]
    normals = np.stack([E[:, 1], -E[:, 0]], axis=1) / np.linalg.norm(E, axis=1, keepdims=True)
    centre = V.mean(axis=0)
    normals *= np.sign(np.einsum("ij,ij->i", normals, V - centre))[:, None]  # outwards
    offsets = np.einsum("ij,ij->i", normals, V) + margin_m
    out = []
    for i in range(len(V)):
        j = (i - 1) % len(V)
        out.append(np.linalg.solve(np.array([normals[j], normals[i]]), np.array([offsets[j], offsets[i]])))
    return np.asarray(out)


def limited_speed_mps(vx, vy, shape: str):
    """The speed a speed limit of this shape bounds: max(|vx|, |vy|) for the "box" (per axis, the
    paper's), the horizontal speed |(vx, vy)| for the "disk" (numbers or arrays)."""
    if shape == "disk":
        return np.hypot(vx, vy)
    if shape == "box":
        return np.maximum(np.abs(vx), np.abs(vy))
    raise ValueError(f"a speed limit is a box or a disk, not {shape!r}")
