"""The vehicle's side of the MAVLink mission protocol (upload and download), as ArduPilot does it.

Upload: MISSION_COUNT -> the vehicle asks for each item with MISSION_REQUEST_INT (re-asking every
second, cancelling after 5 tries) -> MISSION_ITEM_INT answers -> MISSION_ACK ACCEPTED. Items must
come from the system/component that started the upload; out-of-order items are re-requested;
count 0 clears. Download: MISSION_REQUEST_LIST -> MISSION_COUNT -> MISSION_REQUEST_INT(seq) ->
MISSION_ITEM_INT. Missions are stored and listed; executing AUTO missions is not implemented.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from autopilot.link import mavlink as mav_dialect

M = mav_dialect
RETRY_S = 1.0
MAX_RETRIES = 5
MESSAGES = (  # the messages `MissionStore.handle` answers
    "MISSION_COUNT",
    "MISSION_ITEM_INT",
    "MISSION_ITEM",
    "MISSION_REQUEST_LIST",
    "MISSION_REQUEST_INT",
    "MISSION_REQUEST",
    "MISSION_CLEAR_ALL",
)


@dataclass
class Upload:
    peer: tuple[int, int]
    count: int
    items: list = field(default_factory=list)
    asked_s: float = 0.0
    retries: int = 0


class MissionStore:
    def __init__(self) -> None:
        self.items: list = []  # MISSION_ITEM_INT messages, seq 0 = home as ArduPilot stores it
        self.upload: Upload | None = None

    def handle(self, msg, now_s: float, mav) -> list:
        """Replies (messages to send) to one mission-protocol message."""
        kind, peer = msg.get_type(), (msg.get_srcSystem(), msg.get_srcComponent())
        if kind == "MISSION_COUNT":
            if msg.count == 0:
                self.items, self.upload = [], None
                return [mav.mission_ack_encode(*peer, M.MAV_MISSION_ACCEPTED, 0)]
            self.upload = Upload(peer, int(msg.count), asked_s=now_s)
            return [mav.mission_request_int_encode(*peer, 0, 0)]
        if kind in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            up = self.upload
            if up is None or peer != up.peer:
                return [mav.mission_ack_encode(*peer, M.MAV_MISSION_DENIED, 0)] if up is None else []
            if msg.seq != len(up.items):
                return [mav.mission_request_int_encode(*peer, len(up.items), 0)]  # out of order: ask again
            up.items.append(msg)
            up.asked_s, up.retries = now_s, 0
            if len(up.items) == up.count:
                self.items, self.upload = up.items, None
                return [mav.mission_ack_encode(*peer, M.MAV_MISSION_ACCEPTED, 0)]
            return [mav.mission_request_int_encode(*peer, len(up.items), 0)]
        if kind == "MISSION_REQUEST_LIST":
            return [mav.mission_count_encode(*peer, len(self.items), 0)]
        if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            if not 0 <= msg.seq < len(self.items):
                return [mav.mission_ack_encode(*peer, M.MAV_MISSION_INVALID_SEQUENCE, 0)]
            it = self.items[msg.seq]
            x, y = (it.x, it.y) if it.get_type() == "MISSION_ITEM_INT" else (int(it.x * 1e7), int(it.y * 1e7))
            return [
                mav.mission_item_int_encode(
                    *peer,
                    it.seq,
                    it.frame,
                    it.command,
                    0,
                    it.autocontinue,
                    it.param1,
                    it.param2,
                    it.param3,
                    it.param4,
                    x,
                    y,
                    it.z,
                    0,
                )
            ]
        if kind == "MISSION_CLEAR_ALL":
            self.items, self.upload = [], None
            return [mav.mission_ack_encode(*peer, M.MAV_MISSION_ACCEPTED, 0)]
        return []

    def poll(self, now_s: float, mav) -> list:
        """Re-request a missing item every second; cancel the upload after MAX_RETRIES."""
        up = self.upload
        if up is None or now_s - up.asked_s < RETRY_S:
            return []
        up.retries += 1
        up.asked_s = now_s
        if up.retries > MAX_RETRIES:
            self.upload = None
            return [mav.mission_ack_encode(*up.peer, M.MAV_MISSION_OPERATION_CANCELLED, 0)]
        return [mav.mission_request_int_encode(*up.peer, len(up.items), 0)]
