"""The autopilot's own geofence as the last line behind the companion's: set 1 m outside it before
arming, restored after landing. The companion's monitor trips first (inside its own fence); the
autopilot's fence acts only if the companion has failed."""

from __future__ import annotations

import logging

from autopilot.companion.journal import FlightJournal
from autopilot.companion.missions import Fence
from autopilot.companion.preflight import wait_until
from autopilot.geometry import grown_polygon
from autopilot.vehicle import Vehicle
from autopilot.vehicle.geofence import ArmedFence, NoVehicleFence, arm_fence, restore_fence

log = logging.getLogger(__name__)

DEFAULT_MARGIN_M = 1.0  # the autopilot's fence lies this far outside the companion's


class AutopilotFence:
    def __init__(self, margin_m: float = DEFAULT_MARGIN_M) -> None:
        self.margin_m = margin_m
        self.armed: ArmedFence | None = None  # what was set, and what the vehicle had before

    async def arm(self, vehicle: Vehicle, fence: Fence, journal: FlightJournal) -> None:
        """Upload, enable and read back the fence grown by `margin_m` (waits for the vehicle's home)."""
        await wait_until(lambda: vehicle.status.home_e7 is not None, 30.0, "waiting for the vehicle's home")
        try:
            self.armed = await arm_fence(vehicle, grown_polygon(fence.vertices, self.margin_m), vehicle.status.home_e7)
        except NoVehicleFence as e:
            log.warning("the vehicle has no geofence (%s): flying without the autopilot's backstop", e)
            journal.event("vehicle_fence", vertices_ne=None, params=None)
            return
        p = self.armed.params
        log.info(
            "the autopilot's fence: %d vertices %g m outside the companion's, FENCE_TYPE %g, FENCE_ACTION %g "
            "(brake), enabled",
            len(self.armed.vertices_ne),
            self.margin_m,
            p["FENCE_TYPE"],
            p["FENCE_ACTION"],
        )
        journal.event("vehicle_fence", vertices_ne=self.armed.vertices_ne, params=p)

    async def restore(self, vehicle: Vehicle) -> None:
        """The vehicle's previous fence, if this one was armed."""
        if self.armed is not None:
            await restore_fence(vehicle, self.armed)
            self.armed = None
            log.info("the vehicle's previous fence is restored")
