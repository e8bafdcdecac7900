"""Parameters on the vehicle: read one (PARAM_REQUEST_READ -> PARAM_VALUE) and set one (PARAM_SET ->
PARAM_VALUE, the vehicle's read-back, which is what it now uses), each request resent a few times."""

from __future__ import annotations

import asyncio
import math

from autopilot.link import mavlink
from autopilot.vehicle.errors import VehicleError

M = mavlink


def _name(msg) -> str:
    name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode(errors="replace")
    return name.rstrip("\x00")


async def _exchange(vehicle, request, name: str, timeout_s: float, attempts: int) -> float:
    for _ in range(attempts):
        vehicle.send(request)
        deadline = asyncio.get_running_loop().time() + timeout_s
        while (left := deadline - asyncio.get_running_loop().time()) > 0:
            try:
                reply = await vehicle.telemetry.next("PARAM_VALUE", left)
            except TimeoutError:
                break
            if reply.get_srcSystem() == vehicle.target_system and _name(reply) == name:
                return float(reply.param_value)
    raise VehicleError(f"the vehicle did not answer for parameter {name} ({attempts} requests)")


async def get_param(vehicle, name: str, timeout_s: float = 1.0, attempts: int = 3) -> float:
    request = vehicle.mav.param_request_read_encode(vehicle.target_system, vehicle.target_component, name.encode(), -1)
    return await _exchange(vehicle, request, name, timeout_s, attempts)


async def set_param(vehicle, name: str, value: float, timeout_s: float = 1.0, attempts: int = 3) -> float:
    """Set and read back; VehicleError if the vehicle keeps another value."""
    if not math.isfinite(value):
        raise ValueError(f"refusing to set {name} to {value}")
    request = vehicle.mav.param_set_encode(
        vehicle.target_system, vehicle.target_component, name.encode(), float(value), M.MAV_PARAM_TYPE_REAL32
    )
    got = await _exchange(vehicle, request, name, timeout_s, attempts)
    if abs(got - value) > 1e-3 * max(1.0, abs(value)):
        raise VehicleError(f"the vehicle kept {name} = {got:g} (asked for {value:g})")
    return got
