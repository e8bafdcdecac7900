"""The autopilot's own geofence, as a plugin of the facade: uploaded, enabled, read back, restored.

`arm_fence` uploads a convex polygon (north, east from home) as an inclusion fence
(MAV_MISSION_TYPE_FENCE, MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION items, as QGroundControl does),
adds the polygon to FENCE_TYPE (keeping the vehicle's altitude and circle fences), sets
FENCE_ACTION to ArduCopter's brake (or land without a position) and FENCE_ENABLE 1, and reads each
back. `restore_fence` puts back what the vehicle had before.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from autopilot.geometry import offset_latlon
from autopilot.link import mavlink as M  # noqa: N812  (the dialect as ArduPilot code calls it)
from autopilot.vehicle.errors import VehicleError
from autopilot.vehicle.mission import download_mission, upload_mission
from autopilot.vehicle.params import get_param, set_param

FENCE_PARAMS = ("FENCE_ENABLE", "FENCE_TYPE", "FENCE_ACTION", "FENCE_MARGIN")
ARDUCOPTER_FENCE_ACTION_BRAKE = 4  # ArduCopter's FENCE_ACTION 4: brake, or land without a position
FENCE_ACTION_REPORT_ONLY = 0  # FENCE_ACTION 0: a breach is reported, nothing else


class NoVehicleFence(VehicleError):
    """The vehicle has no FENCE_* parameters (not ArduPilot, or built without a fence)."""


@dataclass(frozen=True)
class ArmedFence:
    """What `arm_fence` set, and what the vehicle had before (for `restore_fence`)."""

    vertices_ne: list  # [[north_m, east_m], ...] uploaded
    params: dict[str, float]  # FENCE_* as the vehicle now reports them
    previous_params: dict[str, float]
    previous_items: list  # the vehicle's fence items before (MissionItem)


def fence_items(vertices_ne: np.ndarray, home_e7: tuple[float, float]) -> list[dict]:
    home_deg = (home_e7[0] / 1e7, home_e7[1] / 1e7)
    items = []
    for n, e in vertices_ne:
        lat, lon = offset_latlon(float(n), float(e), home_deg)
        items.append(
            {
                "frame": M.MAV_FRAME_GLOBAL,
                "command": M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                "param1": len(vertices_ne),  # the polygon's vertex count
                "x": round(lat * 1e7),
                "y": round(lon * 1e7),
            }
        )
    return items


async def arm_fence(vehicle, vertices_ne, home_e7) -> ArmedFence:
    """Upload the polygon `vertices_ne` [k, 2] (m from home) and enable it; NoVehicleFence when the
    vehicle does not answer for FENCE_ENABLE; VehicleError on a refusal."""
    try:
        enable = await get_param(vehicle, "FENCE_ENABLE")
    except VehicleError as e:
        raise NoVehicleFence(str(e)) from None
    previous = {"FENCE_ENABLE": enable, **{p: await get_param(vehicle, p) for p in FENCE_PARAMS[1:]}}
    items = await download_mission(vehicle, mission_type=M.MAV_MISSION_TYPE_FENCE)
    vertices = np.asarray(vertices_ne, dtype=float)
    await upload_mission(vehicle, fence_items(vertices, home_e7), M.MAV_MISSION_TYPE_FENCE)
    fence_type = int(previous["FENCE_TYPE"]) | M.FENCE_TYPE_POLYGON
    now = {
        "FENCE_TYPE": await set_param(vehicle, "FENCE_TYPE", fence_type),
        "FENCE_ACTION": await set_param(vehicle, "FENCE_ACTION", ARDUCOPTER_FENCE_ACTION_BRAKE),
        "FENCE_ENABLE": await set_param(vehicle, "FENCE_ENABLE", 1),
        "FENCE_MARGIN": await get_param(vehicle, "FENCE_MARGIN"),
    }
    return ArmedFence(vertices.tolist(), now, previous, items)


async def restore_fence(vehicle, armed: ArmedFence) -> None:
    """The fence items and parameters the vehicle had before `arm_fence`."""
    await upload_mission(vehicle, [it.upload() for it in armed.previous_items], M.MAV_MISSION_TYPE_FENCE)
    for name in ("FENCE_ENABLE", "FENCE_TYPE", "FENCE_ACTION"):
        await set_param(vehicle, name, armed.previous_params[name])


async def fence_report_only(vehicle) -> float:
    """The armed fence's breaches reported only (FENCE_ACTION 0); `restore_fence` restores the
    action the vehicle had. Returns the value read back."""
    return await set_param(vehicle, "FENCE_ACTION", FENCE_ACTION_REPORT_ONLY)
