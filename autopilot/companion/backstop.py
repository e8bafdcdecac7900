"""The autopilot's own protections behind the companion's, set before arming and restored after
landing: its geofence 1 m outside the companion's (it acts only if the companion has failed: the
companion's monitor trips first, inside its own fence), and the speed its position controller
flies a hold at (WPNAV_SPEED, which ArduCopter's GUIDED position targets use as their horizontal
speed limit), below the velocity box, so that a hold stays inside the box however far its point."""

from __future__ import annotations

import logging

from autopilot.companion.journal import FlightJournal
from autopilot.companion.missions import Fence
from autopilot.companion.preflight import wait_until
from autopilot.geometry import grown_polygon
from autopilot.vehicle import Vehicle, VehicleError
from autopilot.vehicle.geofence import ArmedFence, NoVehicleFence, arm_fence, fence_report_only, restore_fence
from autopilot.vehicle.params import get_param, set_param

log = logging.getLogger(__name__)

DEFAULT_MARGIN_M = 1.0  # the autopilot's fence lies this far outside the companion's
HOLD_SPEED_PARAM = "WPNAV_SPEED"  # cm/s: ArduCopter's speed limit towards GUIDED position targets


class AutopilotBackstop:
    """`fence`: arm the autopilot's fence (False: leave the vehicle's as it is); `hold_speed_mps`:
    the speed limit of the autopilot's holds (None: leave WPNAV_SPEED as it is)."""

    def __init__(self, fence: bool = True, hold_speed_mps: float | None = None, margin_m: float = DEFAULT_MARGIN_M):
        self.fence, self.hold_speed_mps, self.margin_m = fence, hold_speed_mps, margin_m
        self.armed: ArmedFence | None = None  # what was set, and what the vehicle had before
        self.previous_speed_cms: float | None = None

    async def arm(self, vehicle: Vehicle, fence: Fence, journal: FlightJournal) -> None:
        """Before arming: the hold speed, then the fence (uploaded, enabled and read back)."""
        if self.hold_speed_mps is not None:
            await self._limit_hold_speed(vehicle, journal)
        if self.fence:
            await self._arm_fence(vehicle, fence, journal)

    async def _limit_hold_speed(self, vehicle: Vehicle, journal: FlightJournal) -> None:
        try:
            previous = await get_param(vehicle, HOLD_SPEED_PARAM)
        except VehicleError as e:
            log.warning("the vehicle has no %s (%s): its holds fly at its own speed", HOLD_SPEED_PARAM, e)
            return
        now = await set_param(vehicle, HOLD_SPEED_PARAM, round(self.hold_speed_mps * 100.0))
        self.previous_speed_cms = previous
        log.info(
            "the autopilot's holds fly at %g m/s at most (%s %g, was %g)", now / 100, HOLD_SPEED_PARAM, now, previous
        )
        journal.event("hold_speed", param=HOLD_SPEED_PARAM, cms=now, previous_cms=previous)

    async def _arm_fence(self, vehicle: Vehicle, fence: Fence, journal: FlightJournal) -> None:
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

    async def stand_down_fence(self, vehicle: Vehicle, journal: FlightJournal, why: str) -> None:
        """The autopilot's fence judges the same position estimate the companion no longer trusts (a GPS
        glitch being fused): its breach would switch to BRAKE, which flies the real vehicle along with
        the sliding estimate. Its action is report-only until `restore` (after landing)."""
        if self.armed is None:
            return
        await fence_report_only(vehicle)
        log.warning("the autopilot's fence reports only until landed: it judges the same degraded estimate")
        journal.event("vehicle_fence_report_only", reason=why)

    async def restore(self, vehicle: Vehicle) -> None:
        """What the vehicle had before: its fence, its hold speed."""
        if self.armed is not None:
            await restore_fence(vehicle, self.armed)
            self.armed = None
            log.info("the vehicle's previous fence is restored")
        if self.previous_speed_cms is not None:
            await set_param(vehicle, HOLD_SPEED_PARAM, self.previous_speed_cms)
            log.info("the vehicle's %s is restored (%g)", HOLD_SPEED_PARAM, self.previous_speed_cms)
            self.previous_speed_cms = None
