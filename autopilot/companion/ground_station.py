"""Requests a ground station addresses to the companion itself (component 191, routed by the
autopilot): COMMAND_LONG / COMMAND_INT DO_REPOSITION and mission uploads. Each becomes a new
mission for `on_mission(waypoints) -> None | reason`; every request is answered (COMMAND_ACK,
MISSION_ACK). Only the ground stations the user allows (`gcs_sysids`, default 255 as MAVProxy and
QGroundControl use) may change the mission; others are denied and logged."""

from __future__ import annotations

import math

from autopilot.companion.missions import Waypoint, waypoints_from_items
from autopilot.geometry import local_ne_e7
from autopilot.link import mavlink as M  # noqa: N812  (the dialect as ArduPilot code calls it)
from autopilot.vehicle.mission import MissionReceiver


class GroundStationServer:
    def __init__(self, vehicle, status, log, gcs_sysids: tuple[int, ...] = (255,)) -> None:
        self.vehicle, self.status, self.log = vehicle, status, log
        self.gcs_sysids = tuple(gcs_sysids)
        self.refused = 0  # requests from systems that are not allowed
        # set by the flight: called with a new mission (list of Waypoint); returns None to accept
        # or the reason to refuse
        self.on_mission = None
        self._receiver = MissionReceiver(vehicle, self._uploaded_mission)

    def addressed_to_us(self, msg) -> bool:
        source = self.vehicle.link.source
        return getattr(msg, "target_component", None) == source[1] and msg.target_system == source[0]

    def handle(self, msg) -> None:
        kind = msg.get_type()
        if not (kind.startswith("MISSION_") or kind in ("COMMAND_LONG", "COMMAND_INT")):
            return  # e.g. the autopilot's COMMAND_ACKs to the companion: not requests
        if msg.get_srcSystem() == self.vehicle.target_system:
            return  # the autopilot answering the companion (mission download), not a ground station
        if msg.get_srcSystem() not in self.gcs_sysids:
            self.refused += 1
            if self.refused == 1 or self.refused % 100 == 0:
                self.log(
                    f"ignored {kind} from system {msg.get_srcSystem()}: not an allowed ground station "
                    f"(--gcs-sysid {','.join(map(str, self.gcs_sysids))}); {self.refused} so far",
                    "warning",
                )
            if kind in ("COMMAND_LONG", "COMMAND_INT"):
                self.vehicle.send(
                    self.vehicle.mav.command_ack_encode(
                        msg.command, M.MAV_RESULT_DENIED, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
                    )
                )
            return
        if kind.startswith("MISSION_"):
            self._receiver.handle(msg)
        elif kind in ("COMMAND_LONG", "COMMAND_INT"):
            result = self._reposition(msg) if msg.command == M.MAV_CMD_DO_REPOSITION else M.MAV_RESULT_UNSUPPORTED
            self.vehicle.send(
                self.vehicle.mav.command_ack_encode(
                    msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
                )
            )

    def _reposition(self, msg) -> int:
        """DO_REPOSITION: fly to one point (COMMAND_LONG: degrees in param5/6; COMMAND_INT: degE7)."""
        if msg.get_type() == "COMMAND_LONG":
            lat_e7, lon_e7, alt = msg.param5 * 1e7, msg.param6 * 1e7, msg.param7
        else:
            lat_e7, lon_e7, alt = msg.x, msg.y, msg.z
        home = self.status.home_e7
        if home is None or not all(math.isfinite(v) for v in (lat_e7, lon_e7, alt)):
            return M.MAV_RESULT_DENIED
        if abs(lat_e7) > 90e7 or abs(lon_e7) > 180e7:
            return M.MAV_RESULT_DENIED
        north, east = local_ne_e7(lat_e7, lon_e7, home)
        try:
            reason = self._new_mission([Waypoint(north, east, -float(alt) if alt > 0.3 else None)], "DO_REPOSITION")
        except ValueError as e:
            self.log(f"DO_REPOSITION refused: {e}", "warning")
            reason = str(e)
        return M.MAV_RESULT_ACCEPTED if reason is None else M.MAV_RESULT_DENIED

    def _uploaded_mission(self, items) -> str | None:
        if self.status.home_e7 is None:
            return "no HOME_POSITION yet"
        try:
            return self._new_mission(waypoints_from_items(items, self.status.home_e7), "mission upload")
        except ValueError as e:
            self.log(f"mission upload refused: {e}", "warning")
            return str(e)

    def _new_mission(self, waypoints, source: str) -> str | None:
        if self.on_mission is None:
            return "not flying a mission"
        reason = self.on_mission(waypoints)
        if reason is None:
            self.log(f"new mission from the ground station ({source}): {len(waypoints)} waypoint(s)")
        else:
            self.log(f"{source} refused: {reason}", "warning")
        return reason
