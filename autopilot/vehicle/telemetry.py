"""What the vehicle says, typed: the samples the companion flies on, and one registry of watchers.

`Attitude` and `LocalPosition` are ATTITUDE and LOCAL_POSITION_NED as numbers with units and the
vehicle time they were taken at; a message with a non-finite field, or a field beyond what any
multicopter can show (`PHYSICAL_LIMITS`), never becomes a sample (counted in `refused` by message
type). Nothing above `vehicle/` reads a MAVLink field.

One registry for everything that wants messages as they arrive: `watch(key, callback)` with a
message type name ("PARAM_VALUE", for the protocols of this package) or a sample class
(`Attitude`, `LocalPosition`); `listen`, `next` and `subscribe` are queues built on it.
"""

from __future__ import annotations

import asyncio
import math
from collections import Counter
from dataclasses import dataclass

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


SAMPLES = {"ATTITUDE": (Attitude, attitude_sample), "LOCAL_POSITION_NED": (LocalPosition, position_sample)}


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
