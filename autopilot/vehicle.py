"""A facade over a MAVLink vehicle (an ArduCopter, or the SITL): telemetry as async iterators,
commands that wait for COMMAND_ACK and raise, a 1 Hz companion heartbeat.

    vehicle = await Vehicle.connect("udpin:127.0.0.1:14550")
    await vehicle.set_message_interval("ATTITUDE", 50)
    async for att in vehicle.telemetry.subscribe("ATTITUDE"): ...
    await vehicle.set_mode("GUIDED_NOGPS"); await vehicle.arm()
    vehicle.offboard.set_attitude(roll_rad, pitch_rad, yaw_rad, thrust=0.5)

Messages from other systems are ignored (counted). Vehicle time is the autopilot's: the latest
`time_boot_ms` heard (`vehicle.time_s`), never the companion's wall clock.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import time

from autopilot.link import Link, mavlink, open_link

M = mavlink
COPTER_MODES = {
    "STABILIZE": 0,
    "ACRO": 1,
    "ALT_HOLD": 2,
    "AUTO": 3,
    "GUIDED": 4,
    "LOITER": 5,
    "RTL": 6,
    "LAND": 9,
    "POSHOLD": 16,
    "BRAKE": 17,
    "GUIDED_NOGPS": 20,
    "SMART_RTL": 21,
}
RESULT_NAMES = {v: k for k, v in vars(M).items() if k.startswith("MAV_RESULT_") and isinstance(v, int)}


class VehicleError(Exception):
    """Something the vehicle refused or never answered."""


class CommandRefused(VehicleError):
    def __init__(self, command: int, result: int) -> None:
        super().__init__(f"command {command} refused: {RESULT_NAMES.get(result, result)}")
        self.command, self.result = command, result


class CommandTimeout(VehicleError):
    def __init__(self, command: int, attempts: int) -> None:
        super().__init__(f"command {command}: no COMMAND_ACK after {attempts} attempts")
        self.command = command


class Telemetry:
    """Fan-out of incoming messages by type to any number of async iterators."""

    def __init__(self) -> None:
        self._subs: dict[str, list[asyncio.Queue]] = {}
        self.latest: dict[str, object] = {}

    def publish(self, msg) -> None:
        kind = msg.get_type()
        self.latest[kind] = msg
        for q in self._subs.get(kind, ()):
            if q.full():
                q.get_nowait()  # a slow reader sees the newest messages, not a growing backlog
            q.put_nowait(msg)

    async def subscribe(self, kind: str, queue_size: int = 100):
        q: asyncio.Queue = asyncio.Queue(maxsize=queue_size)
        self._subs.setdefault(kind, []).append(q)
        try:
            while True:
                yield await q.get()
        finally:
            self._subs[kind].remove(q)

    async def next(self, kind: str, timeout_s: float = 3.0):
        """The next message of a type (asyncio.TimeoutError after `timeout_s`)."""
        gen = self.subscribe(kind)
        try:
            return await asyncio.wait_for(gen.__anext__(), timeout_s)
        finally:
            await gen.aclose()


class Offboard:
    """Attitude targets, sent as ArduCopter expects SET_ATTITUDE_TARGET in GUIDED / GUIDED_NOGPS."""

    def __init__(self, vehicle: Vehicle) -> None:
        self._v = vehicle

    def set_attitude(self, roll_rad: float, pitch_rad: float, yaw_rad: float, thrust: float = 0.5) -> None:
        """Quaternion LOCAL_NED -> BODY_FRD, body rates ignored (type_mask 0x07); thrust 0.5 holds altitude.
        Raises ValueError on a non-finite number: nothing broken is ever sent."""
        values = (roll_rad, pitch_rad, yaw_rad, thrust)
        if not all(math.isfinite(v) for v in values):
            raise ValueError(f"refusing to send a non-finite attitude target {values}")
        cr, sr = math.cos(roll_rad / 2), math.sin(roll_rad / 2)
        cp, sp = math.cos(pitch_rad / 2), math.sin(pitch_rad / 2)
        cy, sy = math.cos(yaw_rad / 2), math.sin(yaw_rad / 2)
        q = [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
        v = self._v
        t_ms = int(v.time_s * 1000) & 0xFFFFFFFF
        v.send(
            v.mav.set_attitude_target_encode(t_ms, v.target_system, v.target_component, 0x07, q, 0, 0, 0, float(thrust))
        )


class Vehicle:
    def __init__(self, link: Link, target_system: int, target_component: int = 1) -> None:
        self.link, self.mav = link, link.codec.mav
        self.target_system, self.target_component = target_system, target_component
        self.telemetry = Telemetry()
        self.offboard = Offboard(self)
        self.time_s = 0.0  # vehicle time of the latest timestamped message
        self.last_heartbeat_wall_s = time.monotonic()
        self.ignored = 0  # messages from other systems
        self.last_message_wall_s = time.monotonic()  # any message from the autopilot
        self.observers: list = []  # callables(direction "in" | "out", msg): e.g. the flight recorder
        self._acks: dict[int, asyncio.Future] = {}
        self._tasks: list[asyncio.Task] = []

    @classmethod
    async def connect(cls, url: str, source=(1, 191), timeout_s: float = 10.0, key: bytes | None = None) -> Vehicle:
        """Open the link, wait for an autopilot's heartbeat (component 1), start the companion heartbeat."""
        link = await open_link(url, source=source, key=key)
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                await link.close()
                raise VehicleError(f"no autopilot heartbeat on {url} within {timeout_s} s")
            # speak first (a udpin autopilot learns its peers from what they send), once a second
            link.send(
                link.codec.mav.heartbeat_encode(
                    M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE
                )
            )
            try:
                msg = await link.recv(timeout=min(left, 1.0))
            except TimeoutError:
                continue
            if (
                msg.get_type() == "HEARTBEAT"
                and msg.get_srcComponent() == 1
                and msg.autopilot != M.MAV_AUTOPILOT_INVALID
            ):
                break
        vehicle = cls(link, msg.get_srcSystem())
        vehicle._dispatch(msg)
        vehicle._tasks = [asyncio.create_task(vehicle._receive()), asyncio.create_task(vehicle._heartbeat())]
        return vehicle

    @property
    def heartbeat_age_s(self) -> float:
        """Wall seconds since the autopilot's last heartbeat (link loss when this grows past a few s)."""
        return time.monotonic() - self.last_heartbeat_wall_s

    async def _receive(self) -> None:
        async for msg in self.link:
            self._dispatch(msg)

    def send(self, msg) -> None:
        """Send one message to the vehicle (and show it to the observers)."""
        self.link.send(msg)
        for observe in self.observers:
            observe("out", msg)

    @property
    def message_age_s(self) -> float:
        """Wall seconds since any message from the autopilot (the link-loss signal)."""
        return time.monotonic() - self.last_message_wall_s

    def _dispatch(self, msg) -> None:
        for observe in self.observers:
            observe("in", msg)
        if msg.get_srcSystem() != self.target_system:
            self.ignored += 1
            return
        kind = msg.get_type()
        self.last_message_wall_s = time.monotonic()
        if kind == "HEARTBEAT" and msg.get_srcComponent() == 1:
            self.last_heartbeat_wall_s = time.monotonic()
        if kind == "COMMAND_ACK":
            fut = self._acks.get(msg.command)
            if fut is not None and not fut.done():
                fut.set_result(msg.result)
        t_ms = getattr(msg, "time_boot_ms", None)
        if t_ms is not None:
            self.time_s = t_ms / 1000.0
        self.telemetry.publish(msg)

    async def _heartbeat(self) -> None:
        while True:
            self.send(
                self.mav.heartbeat_encode(
                    M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE
                )
            )
            await asyncio.sleep(1.0)

    async def command(self, command: int, *params: float, timeout_s: float = 1.0, attempts: int = 3) -> None:
        """COMMAND_LONG, resent until acknowledged; raises CommandRefused or CommandTimeout."""
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        for attempt in range(attempts):
            fut = asyncio.get_running_loop().create_future()
            self._acks[command] = fut
            self.send(self.mav.command_long_encode(self.target_system, self.target_component, command, attempt, *p))
            try:
                result = await asyncio.wait_for(fut, timeout_s)
            except TimeoutError:
                continue
            finally:
                self._acks.pop(command, None)
            if result != M.MAV_RESULT_ACCEPTED:
                raise CommandRefused(command, result)
            return
        raise CommandTimeout(command, attempts)

    async def set_mode(self, mode: str | int) -> None:
        number = COPTER_MODES.get(mode) if isinstance(mode, str) else int(mode)
        if number is None:
            raise ValueError(f"unknown ArduCopter mode {mode!r}; known: {sorted(COPTER_MODES)}")
        await self.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, number)

    async def arm(self) -> None:
        await self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)

    async def disarm(self, force: bool = False) -> None:
        await self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196 if force else 0)

    async def takeoff(self, altitude_m: float) -> None:
        await self.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, altitude_m)

    async def land(self) -> None:
        await self.command(M.MAV_CMD_NAV_LAND)

    async def set_message_interval(self, message: str | int, rate_hz: float) -> None:
        mid = message if isinstance(message, int) else getattr(M, f"MAVLINK_MSG_ID_{message}")
        await self.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, mid, 1e6 / rate_hz if rate_hz > 0 else -1)

    async def close(self) -> None:
        for t in self._tasks:
            t.cancel()
        for t in self._tasks:
            with contextlib.suppress(asyncio.CancelledError):
                await t
        await self.link.close()
