"""What the vehicle says, typed: the samples the companion flies on, and one registry of watchers.

`Attitude` and `LocalPosition` are ATTITUDE and LOCAL_POSITION_NED as numbers with units and the
vehicle time they were taken at; `EstimatorStatus` and `GpsFix` are the autopilot's own word on its
position estimate (EKF_STATUS_REPORT) and its GPS (GPS_RAW_INT). A message with a non-finite field,
or a field beyond what any multicopter can show (`PHYSICAL_LIMITS`), never becomes a sample (counted
in `refused` by message type). Nothing above `vehicle/` reads a MAVLink field.

One registry for everything that wants messages as they arrive: `watch(key, callback)` with a
message type name ("PARAM_VALUE", for the protocols of this package) or a sample class
(`Attitude`, `LocalPosition`); `listen`, `next` and `subscribe` are queues built on it.
"""

from __future__ import annotations

import asyncio
import math
from collections import Counter
from dataclasses import dataclass

from autopilot.link import mavlink as M  # noqa: N812  (the dialect as ArduPilot code calls it)

# the largest magnitude each field can have on a multicopter (beyond: a broken or hostile message)
PHYSICAL_LIMITS = {
    "ATTITUDE": {"roll": math.pi, "pitch": math.pi / 2, "yaw": 2 * math.pi, "rollspeed": 35.0, "pitchspeed": 35.0},
    "LOCAL_POSITION_NED": {"x": 1e5, "y": 1e5, "z": 1e4, "vx": 100.0, "vy": 100.0, "vz": 100.0},
}


@dataclass(frozen=True)
class Attitude:
    """ATTITUDE: Euler angles LOCAL_NED -> BODY_FRD and the body rates."""

    t_s: float  # vehicle time (time_boot_ms)
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    roll_rate_radps: float  # body rate p
    pitch_rate_radps: float  # body rate q


@dataclass(frozen=True)
class LocalPosition:
    """LOCAL_POSITION_NED: position and velocity in the local frame of the EKF origin (NED)."""

    t_s: float  # vehicle time (time_boot_ms)
    north_m: float
    east_m: float
    down_m: float
    north_mps: float
    east_mps: float
    down_mps: float


def _fields(msg, kind: str) -> list[float] | None:
    limits = PHYSICAL_LIMITS[kind]
    values = [msg.time_boot_ms / 1000.0] + [float(getattr(msg, name)) for name in limits]
    if all(math.isfinite(v) for v in values) and all(abs(v) <= lim for v, lim in zip(values[1:], limits.values())):
        return values
    return None


def attitude_sample(msg) -> Attitude | None:
    """The sample of an ATTITUDE message; None when it is broken."""
    v = _fields(msg, "ATTITUDE")
    return None if v is None else Attitude(*v)


def position_sample(msg) -> LocalPosition | None:
    """The sample of a LOCAL_POSITION_NED message; None when it is broken."""
    v = _fields(msg, "LOCAL_POSITION_NED")
    return None if v is None else LocalPosition(*v)


# the EKF_STATUS_REPORT flags a horizontal position needs (ArduPilot's EKF3 sets them all while it
# trusts its GPS-aided position), and those that say it does not
POSITION_FLAGS = M.EKF_ATTITUDE | M.EKF_VELOCITY_HORIZ | M.EKF_POS_HORIZ_ABS
DISTRUST_FLAGS = M.EKF_CONST_POS_MODE | M.EKF_UNINITIALIZED | M.EKF_GPS_GLITCHING
RATIO_LIMIT = 1e3  # an innovation test ratio beyond this is a broken number (1 is the edge of the gate)


@dataclass(frozen=True)
class EstimatorStatus:
    """EKF_STATUS_REPORT: the autopilot's EKF on its own health. ArduPilot sends its innovation test
    ratios in the "variance" fields (sqrt(innovation^2 / (gate^2 * innovation variance)), EKF3's
    `getVariances`): 0 agrees with the sensor, 1 is the edge of the gate at which the EKF starts to
    refuse it; ArduCopter's EKF failsafe acts at FS_EKF_THRESH (0.8)."""

    flags: int
    velocity_ratio: float
    position_horizontal_ratio: float
    position_vertical_ratio: float
    compass_ratio: float

    @property
    def position_flags_ok(self) -> bool:
        """The EKF says it has a GPS-aided horizontal position (not dead reckoning, not glitching)."""
        return self.flags & POSITION_FLAGS == POSITION_FLAGS and not self.flags & DISTRUST_FLAGS

    def flag_names(self) -> str:
        """The position flags that are missing and the distrust flags that are set, in words."""
        missing = [n for n, b in _FLAG_WORDS if b & POSITION_FLAGS and not self.flags & b]
        bad = [n for n, b in _FLAG_WORDS if b & DISTRUST_FLAGS and self.flags & b]
        return ", ".join([f"no {n}" for n in missing] + bad)


_FLAG_WORDS = (
    ("attitude", M.EKF_ATTITUDE),
    ("horizontal velocity", M.EKF_VELOCITY_HORIZ),
    ("absolute horizontal position", M.EKF_POS_HORIZ_ABS),
    ("constant-position mode (no GPS)", M.EKF_CONST_POS_MODE),
    ("uninitialised", M.EKF_UNINITIALIZED),
    ("GPS glitching", M.EKF_GPS_GLITCHING),
)


@dataclass(frozen=True)
class GpsFix:
    """GPS_RAW_INT: the fix the GPS reports (MAV_GPS_FIX_TYPE: 3 is a 3D fix) and its satellites."""

    fix_type: int
    satellites: int  # 255: unknown

    @property
    def has_3d_fix(self) -> bool:
        return self.fix_type >= M.GPS_FIX_TYPE_3D_FIX


def estimator_sample(msg) -> EstimatorStatus | None:
    """The sample of an EKF_STATUS_REPORT; None when a ratio is not finite, negative or absurd."""
    ratios = [
        float(v) for v in (msg.velocity_variance, msg.pos_horiz_variance, msg.pos_vert_variance, msg.compass_variance)
    ]
    if not all(math.isfinite(r) and 0.0 <= r <= RATIO_LIMIT for r in ratios):
        return None
    return EstimatorStatus(int(msg.flags), *ratios)


def gps_sample(msg) -> GpsFix | None:
    """The sample of a GPS_RAW_INT (its fix and satellites; integers on the wire)."""
    return GpsFix(int(msg.fix_type), int(msg.satellites_visible))


SAMPLES = {
    "ATTITUDE": (Attitude, attitude_sample),
    "LOCAL_POSITION_NED": (LocalPosition, position_sample),
    "EKF_STATUS_REPORT": (EstimatorStatus, estimator_sample),
    "GPS_RAW_INT": (GpsFix, gps_sample),
}


class Listener(asyncio.Queue):
    """A queue of messages in which a slow reader sees the newest, not a growing backlog."""

    def put_latest(self, item) -> None:
        if self.full():
            self.get_nowait()
        self.put_nowait(item)


class Telemetry:
    """The latest message of each type and sample, and the watchers of each (see the module docstring).
    A watcher's exception is caught and counted (`watcher_errors`, `last_watcher_error`): it is a bug
    of the watcher, which the companion treats as one (its flight ends safely)."""

    def __init__(self) -> None:
        self._watchers: dict[object, list] = {}
        self.latest: dict[object, object] = {}  # by type name and by sample class
        self.refused: Counter[str] = Counter()  # messages refused as samples, by type
        self.watcher_errors = 0
        self.last_watcher_error = ""

    def publish(self, msg) -> None:
        """One message from the vehicle's own system: to its watchers, and as a sample to theirs."""
        kind = msg.get_type()
        self.latest[kind] = msg
        self._notify(kind, msg)
        typed = SAMPLES.get(kind)
        if typed is not None:
            cls, make = typed
            sample = make(msg)
            if sample is None:
                self.refused[kind] += 1
                return
            self.latest[cls] = sample
            self._notify(cls, sample)

    def _notify(self, key, item) -> None:
        for callback in tuple(self._watchers.get(key, ())):
            try:
                callback(item)
            except Exception as e:  # noqa: BLE001  (counted and surfaced: never stops the receive loop)
                self.watcher_errors += 1
                self.last_watcher_error = f"{getattr(callback, '__qualname__', callback)} on {key}: {e!r}"

    def watch(self, key, callback) -> None:
        """Call `callback(item)` with every message of type `key` (a name) or sample of class `key`."""
        self._watchers.setdefault(key, []).append(callback)

    def unwatch(self, key, callback) -> None:
        subs = self._watchers.get(key, [])
        if callback in subs:
            subs.remove(callback)

    def listen(self, kinds: tuple, queue_size: int = 100) -> Listener:
        """A queue that receives every message of these types from now on (registered at once, so
        no reply to a request sent next is missed); `unlisten` it when done."""
        q = Listener(maxsize=queue_size)
        for kind in kinds:
            self.watch(kind, q.put_latest)
        return q

    def unlisten(self, q: Listener) -> None:
        for key in list(self._watchers):
            self.unwatch(key, q.put_latest)

    async def subscribe(self, kind, queue_size: int = 100):
        """Every message (or sample) of a kind from now on, as an async iterator."""
        q = self.listen((kind,), queue_size)
        try:
            while True:
                yield await q.get()
        finally:
            self.unlisten(q)

    async def next(self, kind, timeout_s: float = 3.0):
        """The next message (or sample) of a kind (TimeoutError after `timeout_s`)."""
        q = self.listen((kind,), 1)
        try:
            return await asyncio.wait_for(q.get(), timeout_s)
        finally:
            self.unlisten(q)
