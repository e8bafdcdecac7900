"""Requests a ground station addresses to the companion itself (its component, routed by the
autopilot): COMMAND_LONG / COMMAND_INT DO_REPOSITION and mission uploads. The protocol side: every
request is answered (COMMAND_ACK, MISSION_ACK); only the ground stations the user allows
(`gcs_sysids`, default 255 as MAVProxy and QGroundControl use) are heard, others are denied and
logged. What a request means for the flight is the handler's (`RequestHandler`)."""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

from autopilot.link import mavlink as M  # noqa: N812  (the dialect as ArduPilot code calls it)
from autopilot.vehicle.mission import MissionReceiver

if TYPE_CHECKING:
    from autopilot.vehicle.system import Vehicle

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Reposition:
    """DO_REPOSITION: fly to one point."""

    lat_e7: float
    lon_e7: float
    altitude_m: float  # above home (MAVLink's relative altitude); <= 0.3: keep the flight altitude


class RequestHandler(Protocol):
    def reposition(self, request: Reposition) -> str | None:
        """None to accept, else the reason it is refused."""

    def mission_upload(self, items: list) -> str | None:
        """A mission upload's items (MissionItem): None to accept, else the reason it is refused."""


class GroundStationRequests:
    """Answers every request addressed to the companion; `handler` (None: not flying a mission,
    everything is refused) decides."""

    def __init__(self, vehicle: Vehicle, gcs_sysids: tuple[int, ...] = (255,)) -> None:
        self.vehicle, self.gcs_sysids = vehicle, tuple(gcs_sysids)
        self.handler: RequestHandler | None = None
        self.refused = 0  # requests from systems that are not allowed
        self._receiver = MissionReceiver(vehicle, self._uploaded)

    def serve(self, handler: RequestHandler | None) -> None:
        """Decide requests with `handler` from now on (None: refuse them all, not flying a mission)."""
        self.handler = handler

    def addressed_to_us(self, msg) -> bool:
        source = self.vehicle.link.source
        return getattr(msg, "target_component", None) == source[1] and msg.target_system == source[0]

    def handle(self, msg) -> None:
        """One message addressed to the companion from another system than the autopilot's."""
        kind = msg.get_type()
        if not (kind.startswith("MISSION_") or kind in ("COMMAND_LONG", "COMMAND_INT")):
            return  # e.g. the autopilot's COMMAND_ACKs to the companion: not requests
        if msg.get_srcSystem() not in self.gcs_sysids:
            self.refused += 1
            if self.refused == 1 or self.refused % 100 == 0:
                log.warning(
                    "ignored %s from system %d: not an allowed ground station (--gcs-sysid %s); %d so far",
                    kind,
                    msg.get_srcSystem(),
                    ",".join(map(str, self.gcs_sysids)),
                    self.refused,
                )
            if kind in ("COMMAND_LONG", "COMMAND_INT"):
                self._ack(msg, M.MAV_RESULT_DENIED)
            return
        if kind.startswith("MISSION_"):
            self._receiver.handle(msg)
        elif msg.command == M.MAV_CMD_DO_REPOSITION:
            self._ack(msg, M.MAV_RESULT_ACCEPTED if self._reposition(msg) is None else M.MAV_RESULT_DENIED)
        else:
            self._ack(msg, M.MAV_RESULT_UNSUPPORTED)

    def _ack(self, msg, result: int) -> None:
        mav = self.vehicle.mav
        self.vehicle.send(
            mav.command_ack_encode(msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())
        )

    def _reposition(self, msg) -> str | None:
        """COMMAND_LONG: degrees in param5/6; COMMAND_INT: degE7 in x, y."""
        if msg.get_type() == "COMMAND_LONG":
            lat_e7, lon_e7, alt = msg.param5 * 1e7, msg.param6 * 1e7, msg.param7
        else:
            lat_e7, lon_e7, alt = msg.x, msg.y, msg.z
        if not all(math.isfinite(v) for v in (lat_e7, lon_e7, alt)) or abs(lat_e7) > 90e7 or abs(lon_e7) > 180e7:
            return "not a position on the Earth"
        if self.handler is None:
            return "not flying a mission"
        return self.handler.reposition(Reposition(float(lat_e7), float(lon_e7), float(alt)))

    def _uploaded(self, items) -> str | None:
        return "not flying a mission" if self.handler is None else self.handler.mission_upload(items)
