"""The autopilot's own geofence as the last line behind the companion's: uploaded before arming.

`arm_vehicle_fence` uploads the companion's fence, grown by `margin_m` on every side, as an inclusion
polygon (MAV_MISSION_TYPE_FENCE, MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION items, as QGroundControl
does), adds the polygon to FENCE_TYPE (keeping the vehicle's altitude and circle fences), sets
FENCE_ACTION 4 (ArduCopter: brake, or land without a position) and FENCE_ENABLE 1, and reads each
back. The companion's monitor trips first (inside its own fence); the autopilot's fence acts only
if the companion has failed. `restore_vehicle_fence` puts back what the vehicle had before.
"""

from __future__ import annotations

import numpy as np

from autopilot.companion.missions import Fence
from autopilot.geometry import offset_latlon
from autopilot.link import mavlink as M  # noqa: N812  (the dialect as ArduPilot code calls it)
from autopilot.vehicle.errors import VehicleError
from autopilot.vehicle.mission import download_mission, upload_mission
from autopilot.vehicle.params import get_param, set_param

FENCE_PARAMS = ("FENCE_ENABLE", "FENCE_TYPE", "FENCE_ACTION", "FENCE_MARGIN")
POLYGON_BIT = 4  # FENCE_TYPE bit: inclusion/exclusion polygons
ACTION_BRAKE = 4  # FENCE_ACTION: brake or land
VERTEX_INCLUSION = 5001  # MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
DEFAULT_MARGIN_M = 1.0  # the autopilot's fence lies this far outside the companion's


def grown(fence: Fence, margin_m: float) -> np.ndarray:
    """The vertices [k, 2] (north, east) of the convex fence with every edge moved out by `margin_m`:
    vertex i is where the offset lines of its two edges meet."""
    V = np.asarray(fence.vertices, dtype=float)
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


def fence_items(vertices_ne: np.ndarray, home_e7: tuple[float, float]) -> list[dict]:
    home_deg = (home_e7[0] / 1e7, home_e7[1] / 1e7)
    items = []
    for n, e in vertices_ne:
        lat, lon = offset_latlon(float(n), float(e), home_deg)
        items.append(
            {
                "frame": M.MAV_FRAME_GLOBAL,
                "command": VERTEX_INCLUSION,
                "param1": len(vertices_ne),  # the polygon's vertex count
                "x": round(lat * 1e7),
                "y": round(lon * 1e7),
            }
        )
    return items


class NoVehicleFence(VehicleError):
    """The vehicle has no FENCE_* parameters (not ArduPilot, or built without a fence)."""


async def arm_vehicle_fence(vehicle, fence: Fence, home_e7, margin_m: float = DEFAULT_MARGIN_M) -> dict:
    """Upload and enable; returns what the vehicle had before ({"params", "items"}) for restoring.
    NoVehicleFence when the vehicle does not answer for FENCE_ENABLE; VehicleError on a refusal."""
    try:
        enable = await get_param(vehicle, "FENCE_ENABLE")
    except VehicleError as e:
        raise NoVehicleFence(str(e)) from None
    previous = {"params": {"FENCE_ENABLE": enable, **{p: await get_param(vehicle, p) for p in FENCE_PARAMS[1:]}}}
    previous["items"] = await download_mission(vehicle, mission_type=M.MAV_MISSION_TYPE_FENCE)
    vertices = grown(fence, margin_m)
    await upload_mission(vehicle, fence_items(vertices, home_e7), M.MAV_MISSION_TYPE_FENCE)
    fence_type = int(previous["params"]["FENCE_TYPE"]) | POLYGON_BIT
    now = {
        "FENCE_TYPE": await set_param(vehicle, "FENCE_TYPE", fence_type),
        "FENCE_ACTION": await set_param(vehicle, "FENCE_ACTION", ACTION_BRAKE),
        "FENCE_ENABLE": await set_param(vehicle, "FENCE_ENABLE", 1),
        "FENCE_MARGIN": await get_param(vehicle, "FENCE_MARGIN"),
    }
    return {"previous": previous, "now": now, "vertices_ne": vertices.tolist()}


async def restore_vehicle_fence(vehicle, previous: dict) -> None:
    """The fence items and parameters the vehicle had before `arm_vehicle_fence`."""
    items = [
        {
            "frame": it.frame,
            "command": it.command,
            "param1": it.param1,
            "param2": it.param2,
            "param3": it.param3,
            "param4": it.param4,
            "x": it.x,
            "y": it.y,
            "z": it.z,
        }
        for it in previous["items"]
    ]
    await upload_mission(vehicle, items, M.MAV_MISSION_TYPE_FENCE)
    for name in ("FENCE_ENABLE", "FENCE_TYPE", "FENCE_ACTION"):
        await set_param(vehicle, name, previous["params"][name])
