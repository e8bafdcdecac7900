"""The MAVLink mission protocol on the companion's side.

- `download_mission(vehicle)`: the mission stored on the vehicle (MISSION_REQUEST_LIST ->
  MISSION_COUNT -> MISSION_REQUEST_INT per item -> MISSION_ITEM_INT, then MISSION_ACK), each
  request resent up to 3 times.
- `upload_mission(vehicle, items, mission_type)`: items to the vehicle (MISSION_COUNT -> the vehicle
  asks with MISSION_REQUEST_INT / MISSION_REQUEST -> MISSION_ITEM_INT -> MISSION_ACK), e.g. the
  geofence (MAV_MISSION_TYPE_FENCE).
- `MissionReceiver`: a ground station uploads a mission to the companion itself (MISSION_COUNT
  addressed to its component 191 -> it asks for each item -> MISSION_ACK), as ArduPilot routes it.

Items are `MissionItem`s (MISSION_ITEM_INT's fields, degE7); the companion turns them into
waypoints (`autopilot.companion.missions.waypoints_from_items`).
"""

from __future__ import annotations

import asyncio
import math
from dataclasses import asdict, dataclass

from autopilot.link import mavlink
from autopilot.vehicle.errors import VehicleError

M = mavlink
RELATIVE_FRAMES = (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)


@dataclass(frozen=True)
class MissionItem:
    """One mission item as MISSION_ITEM_INT carries it."""

    seq: int
    frame: int  # MAV_FRAME
    command: int  # MAV_CMD
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0  # latitude, degE7
    y: int = 0  # longitude, degE7
    z: float = 0.0  # altitude, m (relative to home in the relative frames)

    @classmethod
    def from_message(cls, msg) -> MissionItem:
        return cls(
            int(msg.seq),
            int(msg.frame),
            int(msg.command),
            *(float(v) for v in (msg.param1, msg.param2, msg.param3, msg.param4)),
            int(msg.x),
            int(msg.y),
            float(msg.z),
        )

    @property
    def is_home(self) -> bool:
        """ArduPilot's convention: item 0 is home."""
        return self.seq == 0

    @property
    def is_waypoint(self) -> bool:
        return self.command == M.MAV_CMD_NAV_WAYPOINT

    @property
    def relative_altitude(self) -> bool:
        """The altitude is relative to home (the frames the companion flies)."""
        return self.frame in RELATIVE_FRAMES

    def upload(self) -> dict:
        """As `upload_mission` takes an item."""
        return {k: v for k, v in asdict(self).items() if k != "seq"}


async def download_mission(vehicle, timeout_s: float = 1.5, attempts: int = 3, mission_type: int = 0) -> list:
    """The vehicle's stored mission items, in order; `mission_type` 1: its fence."""
    mav, ts, tc = vehicle.mav, vehicle.target_system, vehicle.target_component

    async def ask(msg, kind: str, accept=lambda m: True):
        for _ in range(attempts):
            vehicle.send(msg)
            deadline = asyncio.get_running_loop().time() + timeout_s
            while (left := deadline - asyncio.get_running_loop().time()) > 0:
                try:
                    reply = await vehicle.telemetry.next(kind, left)
                except TimeoutError:
                    break
                if accept(reply):
                    return reply
        raise TimeoutError(f"no {kind} from the vehicle after {attempts} requests")

    count = await ask(mav.mission_request_list_encode(ts, tc, mission_type), "MISSION_COUNT")
    items = []
    for seq in range(count.count):
        items.append(
            await ask(
                mav.mission_request_int_encode(ts, tc, seq, mission_type),
                "MISSION_ITEM_INT",
                lambda m, s=seq: m.seq == s,
            )
        )
    vehicle.send(mav.mission_ack_encode(ts, tc, M.MAV_MISSION_ACCEPTED, mission_type))
    return [MissionItem.from_message(m) for m in items]


async def upload_mission(vehicle, items: list[dict], mission_type: int, timeout_s: float = 10.0) -> None:
    """Upload MISSION_ITEM_INT items given as dicts (frame, command, param1..4, x, y, z), in order;
    VehicleError when the vehicle denies it or stops asking."""
    deadline = asyncio.get_running_loop().time() + timeout_s
    replies = vehicle.telemetry.listen(("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"))
    try:
        await _upload(vehicle, items, mission_type, replies, deadline)
    finally:
        vehicle.telemetry.unlisten(replies)


async def _upload(vehicle, items, mission_type, replies, deadline) -> None:
    mav, ts, tc = vehicle.mav, vehicle.target_system, vehicle.target_component
    loop = asyncio.get_running_loop()
    vehicle.send(mav.mission_count_encode(ts, tc, len(items), mission_type))
    last_sent = loop.time()
    while loop.time() < deadline:
        try:
            reply = await asyncio.wait_for(replies.get(), 0.5)
        except TimeoutError:
            if loop.time() - last_sent > 2.0:  # nothing asked for: the count was lost
                vehicle.send(mav.mission_count_encode(ts, tc, len(items), mission_type))
                last_sent = loop.time()
            continue
        if reply.get_srcSystem() != ts or getattr(reply, "mission_type", mission_type) != mission_type:
            continue
        if reply.get_type() == "MISSION_ACK":
            if reply.type != M.MAV_MISSION_ACCEPTED:
                raise VehicleError(f"the vehicle refused the upload (MISSION_ACK {reply.type})")
            return
        if 0 <= reply.seq < len(items):
            it = items[reply.seq]
            vehicle.send(
                mav.mission_item_int_encode(
                    ts,
                    tc,
                    reply.seq,
                    it["frame"],
                    it["command"],
                    0,
                    1,
                    it.get("param1", 0),
                    it.get("param2", 0),
                    it.get("param3", 0),
                    it.get("param4", 0),
                    int(it["x"]),
                    int(it["y"]),
                    float(it.get("z", 0)),
                    mission_type,
                )
            )
            last_sent = loop.time()
    raise VehicleError("the vehicle did not finish the upload in time")


class MissionReceiver:
    """Accepts a mission upload addressed to the companion; `on_mission(items)` gets the items
    (`MissionItem`) and returns None to accept or a reason (str) to deny it."""

    def __init__(self, vehicle, on_mission) -> None:
        self.vehicle, self.on_mission = vehicle, on_mission
        self.peer: tuple[int, int] | None = None
        self.count = 0
        self.items: list = []

    def handle(self, msg) -> None:
        mav, kind = self.vehicle.mav, msg.get_type()
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        if kind == "MISSION_COUNT":
            self.peer, self.count, self.items = peer, int(msg.count), []
            if self.count == 0:
                self._ack(M.MAV_MISSION_DENIED)
                return
            self.vehicle.send(mav.mission_request_int_encode(*peer, 0, 0))
        elif kind in ("MISSION_ITEM_INT", "MISSION_ITEM") and peer == self.peer:
            if msg.seq != len(self.items):
                self.vehicle.send(mav.mission_request_int_encode(*peer, len(self.items), 0))
                return
            if not all(math.isfinite(float(v)) for v in (msg.x, msg.y, msg.z)):
                self._ack(M.MAV_MISSION_INVALID)  # NaN or inf: never a waypoint
                return
            if kind == "MISSION_ITEM":  # float degrees: as MISSION_ITEM_INT
                if abs(msg.x) > 90.0 or abs(msg.y) > 180.0:
                    self._ack(M.MAV_MISSION_INVALID)
                    return
                msg.x, msg.y = int(msg.x * 1e7), int(msg.y * 1e7)
            self.items.append(MissionItem.from_message(msg))
            if len(self.items) < self.count:
                self.vehicle.send(mav.mission_request_int_encode(*peer, len(self.items), 0))
                return
            reason = self.on_mission(self.items)
            self._ack(M.MAV_MISSION_ACCEPTED if reason is None else M.MAV_MISSION_DENIED)

    def _ack(self, result: int) -> None:
        if self.peer is not None:
            self.vehicle.send(self.vehicle.mav.mission_ack_encode(*self.peer, result, 0))
        self.peer = None
