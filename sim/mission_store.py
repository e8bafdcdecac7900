"""The vehicle's side of the MAVLink mission protocol (upload and download), as ArduPilot does it.

Each mission type has its own store and its own upload, as ArduPilot keeps one MissionItemProtocol per
type (libraries/GCS_MAVLink/MissionItemProtocol.cpp): the mission (MAV_MISSION_TYPE_MISSION, 0) and the
geofence (MAV_MISSION_TYPE_FENCE, 1; sim/fence.py). Uploading one leaves the other as it is; every reply
carries the request's mission_type; other types (rally) are answered MAV_MISSION_UNSUPPORTED.

Upload: MISSION_COUNT -> the vehicle asks for each item with MISSION_REQUEST_INT (re-asking every
second, cancelling after 5 tries) -> MISSION_ITEM_INT answers -> MISSION_ACK ACCEPTED. Items must
come from the system/component that started the upload (another's MISSION_COUNT meanwhile is
denied); out-of-order items are re-requested; count 0 clears. Fence items are checked as ArduPilot's
MissionItemProtocol_Fence does: a refused item ends the upload with its MISSION_ACK result, an
inconsistent fence with MAV_MISSION_ERROR and a warning. Download: MISSION_REQUEST_LIST ->
MISSION_COUNT -> MISSION_REQUEST_INT(seq) -> MISSION_ITEM_INT, denied while that type is uploading.
Mission items are stored as sent, fence items as ArduPilot stores them (they come back with frame
GLOBAL and z 0). Executing AUTO missions is not implemented.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from autopilot.link import mavlink as mav_dialect
from sim.fence import FenceItem, InvalidItem, fence_error, fence_item

M = mav_dialect
MISSION, FENCE = M.MAV_MISSION_TYPE_MISSION, M.MAV_MISSION_TYPE_FENCE
TYPES = (MISSION, FENCE)  # the mission types stored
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
    mission_type: int
    items: list = field(default_factory=list)
    asked_s: float = 0.0
    retries: int = 0


class MissionStore:
    def __init__(self) -> None:
        self.stored: dict[int, list] = {t: [] for t in TYPES}  # per mission type; a list is replaced, never edited
        self.uploads: dict[int, Upload] = {}  # per mission type, the upload under way

    @property
    def items(self) -> list:
        """The mission: MISSION_ITEM_INT (or MISSION_ITEM) messages, seq 0 = home as ArduPilot stores it."""
        return self.stored[MISSION]

    @property
    def fence(self) -> list[FenceItem]:
        return self.stored[FENCE]

    def handle(self, msg, now_s: float, mav) -> list:
        """Replies (messages to send) to one mission-protocol message."""
        kind, peer = msg.get_type(), (msg.get_srcSystem(), msg.get_srcComponent())
        mission_type = int(getattr(msg, "mission_type", MISSION))

        def ack(result: int):
            return mav.mission_ack_encode(*peer, result, mission_type)

        if kind == "MISSION_CLEAR_ALL" and mission_type == M.MAV_MISSION_TYPE_ALL:
            self.stored, self.uploads = {t: [] for t in TYPES}, {}
            return [ack(M.MAV_MISSION_ACCEPTED)]
        if mission_type not in TYPES:
            return [ack(M.MAV_MISSION_UNSUPPORTED)]
        up = self.uploads.get(mission_type)
        if kind == "MISSION_COUNT":
            if up is not None and up.peer != peer:
                return [ack(M.MAV_MISSION_DENIED)]  # someone else is uploading
            if msg.count == 0:
                self.stored[mission_type] = []
                self.uploads.pop(mission_type, None)
                return [ack(M.MAV_MISSION_ACCEPTED)]
            self.uploads[mission_type] = Upload(peer, int(msg.count), mission_type, asked_s=now_s)
            return [mav.mission_request_int_encode(*peer, 0, mission_type)]
        if kind in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            if up is None:
                return [ack(M.MAV_MISSION_DENIED)]
            return self._item(up, msg, peer, now_s, mav) if peer == up.peer else []
        if kind in ("MISSION_REQUEST_LIST", "MISSION_REQUEST_INT", "MISSION_REQUEST") and up is not None:
            return [ack(M.MAV_MISSION_DENIED)]  # no download during an upload
        stored = self.stored[mission_type]
        if kind == "MISSION_REQUEST_LIST":
            return [mav.mission_count_encode(*peer, len(stored), mission_type)]
        if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            if not 0 <= msg.seq < len(stored):
                return [ack(M.MAV_MISSION_INVALID_SEQUENCE)]
            return [_item_int(mav, peer, msg.seq, stored[msg.seq], mission_type)]
        if kind == "MISSION_CLEAR_ALL":
            self.stored[mission_type] = []
            self.uploads.pop(mission_type, None)
            return [ack(M.MAV_MISSION_ACCEPTED)]
        return []

    def _item(self, up: Upload, msg, peer, now_s: float, mav) -> list:
        """One item of the upload under way: the next request, or the end (MISSION_ACK)."""
        if msg.seq != len(up.items):
            return [mav.mission_request_int_encode(*peer, len(up.items), up.mission_type)]  # out of order: ask again
        item = msg
        if up.mission_type == FENCE:
            try:
                item = fence_item(msg)
            except InvalidItem as refused:  # the upload ends here
                del self.uploads[up.mission_type]
                return [mav.mission_ack_encode(*peer, refused.result, up.mission_type)]
        up.items.append(item)
        up.asked_s, up.retries = now_s, 0
        if len(up.items) < up.count:
            return [mav.mission_request_int_encode(*peer, len(up.items), up.mission_type)]
        del self.uploads[up.mission_type]
        why = fence_error(up.items) if up.mission_type == FENCE else None
        if why is not None:
            texts = (why, "Fence validation failed")
            warnings = [mav.statustext_encode(M.MAV_SEVERITY_WARNING, t.encode()) for t in texts]
            return [*warnings, mav.mission_ack_encode(*peer, M.MAV_MISSION_ERROR, up.mission_type)]
        self.stored[up.mission_type] = up.items
        return [mav.mission_ack_encode(*peer, M.MAV_MISSION_ACCEPTED, up.mission_type)]

    def poll(self, now_s: float, mav) -> list:
        """Re-request a missing item every second; cancel the upload after MAX_RETRIES."""
        replies = []
        for mission_type, up in list(self.uploads.items()):
            if now_s - up.asked_s < RETRY_S:
                continue
            up.retries += 1
            up.asked_s = now_s
            if up.retries > MAX_RETRIES:
                del self.uploads[mission_type]
                replies.append(mav.mission_ack_encode(*up.peer, M.MAV_MISSION_OPERATION_CANCELLED, mission_type))
            else:
                replies.append(mav.mission_request_int_encode(*up.peer, len(up.items), mission_type))
        return replies


def _item_int(mav, peer, seq: int, it, mission_type: int):
    """A stored item as the MISSION_ITEM_INT a download gets."""
    if isinstance(it, FenceItem):  # as MissionItemProtocol_Fence::get_item_as_mission_item
        return mav.mission_item_int_encode(
            *peer, seq, M.MAV_FRAME_GLOBAL, it.command, 0, 0, it.param1, 0, 0, 0, it.lat_e7, it.lon_e7, 0, mission_type
        )
    x, y = (it.x, it.y) if it.get_type() == "MISSION_ITEM_INT" else (int(it.x * 1e7), int(it.y * 1e7))
    return mav.mission_item_int_encode(
        *peer,
        seq,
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
        mission_type,
    )
