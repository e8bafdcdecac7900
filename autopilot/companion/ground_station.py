"""Mission changes from a ground station in flight (DO_REPOSITION, a mission upload to the companion):
what they mean for the flight. The vehicle facade (`autopilot.vehicle.requests`) answers the
protocol; `MissionChanges` places a request in the local frame of home, checks it like the mission
before flight (the fence, the farthest distance) and hands it to the controller, or says why not."""

from __future__ import annotations

import logging

from autopilot.companion.missions import Mission, Waypoint, waypoints_from_items
from autopilot.geometry import local_ne_e7
from autopilot.vehicle.requests import Reposition
from autopilot.vehicle.status import VehicleStatus

log = logging.getLogger(__name__)


class MissionChanges:
    """A `RequestHandler` for a flight: `set_waypoints(waypoints)` flies a checked change."""

    def __init__(self, mission: Mission, status: VehicleStatus, set_waypoints) -> None:
        self.mission, self.status, self.set_waypoints = mission, status, set_waypoints

    def reposition(self, request: Reposition) -> str | None:
        if self.status.home_e7 is None:
            return "no HOME_POSITION yet"
        north, east = local_ne_e7(request.lat_e7, request.lon_e7, self.status.home_e7)
        try:
            down = -request.altitude_m if request.altitude_m > 0.3 else None
            return self._change([Waypoint(north, east, down)], "DO_REPOSITION")
        except ValueError as e:
            log.warning("DO_REPOSITION refused: %s", e)
            return str(e)

    def mission_upload(self, items: list) -> str | None:
        if self.status.home_e7 is None:
            return "no HOME_POSITION yet"
        try:
            return self._change(waypoints_from_items(items, self.status.home_e7), "mission upload")
        except ValueError as e:
            log.warning("mission upload refused: %s", e)
            return str(e)

    def _change(self, waypoints: list[Waypoint], source: str) -> str | None:
        try:
            self.mission.check(waypoints)
        except ValueError as e:
            log.warning("%s refused: %s", source, e)
            return str(e)
        self.set_waypoints(waypoints)
        log.info("new mission from the ground station (%s): %d waypoint(s)", source, len(waypoints))
        return None
