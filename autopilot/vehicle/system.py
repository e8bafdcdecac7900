"""A facade over a MAVLink vehicle (an ArduCopter, or the SITL): it owns what the vehicle says
(status, typed telemetry, stream rates, requests addressed to the companion), commands that wait
for COMMAND_ACK and raise, and a 1 Hz companion heartbeat.

    vehicle = await Vehicle.connect("udpin:127.0.0.1:14550")
    await vehicle.streams.keep({"ATTITUDE": 50})
    async for att in vehicle.telemetry.subscribe(Attitude): ...
    await vehicle.set_mode("GUIDED_NOGPS"); await vehicle.arm()
    vehicle.offboard.set_attitude(roll_rad, pitch_rad, yaw_rad, thrust=0.5)
    vehicle.status.armed, vehicle.status.mode_name, vehicle.status.home_e7

Messages from other systems are ignored (counted), but for requests addressed to the companion
(`requests`, from the ground stations allowed). Commands of one id are sent one at a time:
COMMAND_ACK carries no request id, so two at once could not tell their answers apart.

Vehicle time is the autopilot's: the latest `time_boot_ms` heard (`vehicle.time_s`), never the
companion's wall clock. It moves forward by at most MAX_CLOCK_STEP_S per message; a larger step (or
a step back, as after a reboot) is taken only once messages on the new time base have run on for
CLOCK_CONFIRM_S of their own stamps, so broken or hostile timestamps (one, or many that do not run
on like a clock) cannot jump it (`clock_rejected` counts them). Within MAX_CLOCK_STEP_S it is
trusted: a spoofed stamp that little ahead holds the clock there until the real ones catch up
(only signing tells a plausible spoof).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time

from autopilot.link import Link, mavlink, open_link
from autopilot.link.codec import SIGNING_EPOCH_S
from autopilot.link.lockstep import is_marker, stepping, take_marker
from autopilot.link.lockstep import loop_time_s as _now_s
from autopilot.link.modes import COPTER_MODES
from autopilot.vehicle.errors import CommandRefused, CommandTimeout, VehicleError
from autopilot.vehicle.offboard import Offboard
from autopilot.vehicle.requests import GroundStationRequests
from autopilot.vehicle.status import VehicleStatus
from autopilot.vehicle.streams import StreamKeeper
from autopilot.vehicle.telemetry import LocalPosition, Telemetry
from autopilot.vehicle.timesync import StateAge

M = mavlink
log = logging.getLogger(__name__)
MAX_CLOCK_STEP_S = 0.25  # the largest step of vehicle time one message may make (beyond: a confirmed jump)
CLOCK_CONFIRM_S = 0.2  # a jump is taken once the new time base has run this long on its own stamps


class Vehicle:
    """One autopilot (system `target_system`, component 1) on a link; see the module docstring."""

    def __init__(
        self, link: Link, target_system: int, target_component: int = 1, gcs_sysids: tuple[int, ...] = (255,)
    ) -> None:
        self.link, self.mav = link, link.codec.mav
        self.target_system, self.target_component = target_system, target_component
        self.telemetry = Telemetry()  # what the vehicle's system says, raw and typed
        self.status = VehicleStatus()  # mode, armed, landed state, home, STATUSTEXT
        self.streams = StreamKeeper(self)  # the stream rates a loop needs, measured and kept
        self.requests = GroundStationRequests(self, gcs_sysids)  # requests addressed to the companion
        self.offboard = Offboard(self)
        self.state_age = StateAge(self)  # how old a state is when its target arrives (TIMESYNC)
        self.time_s = 0.0  # vehicle time of the latest timestamped message
        self.clock_rejected = 0  # timestamps that would have jumped the clock, unconfirmed
        self._clock_jump: tuple[float, float] | None = None  # an unconfirmed jump's (first, latest) stamps
        self.ignored = 0  # messages from other systems
        self.last_message_s = _now_s()  # loop time of any message from the autopilot
        self.taps: list = []  # callables(direction "in" | "out", msg): the raw wire, e.g. the flight recorder
        self.tap_errors = 0  # exceptions raised by taps (caught; see _tap)
        self._acks: dict[int, asyncio.Future] = {}
        self._command_locks: dict[int, asyncio.Lock] = {}  # one command of each id in flight at a time
        self._tasks: list[asyncio.Task] = []

    @classmethod
    async def connect(
        cls,
        url: str,
        source=(1, 191),
        timeout_s: float = 10.0,
        key: bytes | None = None,
        gcs_sysids: tuple[int, ...] = (255,),
    ) -> Vehicle:
        """Open the link, wait for an autopilot's heartbeat (component 1), start the companion heartbeat.
        `gcs_sysids`: the ground stations whose requests to the companion are heard."""
        link = await open_link(url, source=source, key=key)
        # wall time, even in a lockstep loop: the firmware's boot waits on its own threads while it
        # steps physics, so 10 s of vehicle time can pass in one of wall time before its first HEARTBEAT
        deadline, beat_s = time.monotonic() + timeout_s, -math.inf
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                await link.close()
                raise VehicleError(f"no autopilot heartbeat on {url} within {timeout_s} s")
            # speak first (a udpin autopilot learns its peers from it), once a second
            if time.monotonic() - beat_s >= 1.0:
                beat_s = time.monotonic()
                link.send(
                    link.codec.mav.heartbeat_encode(
                        M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE
                    )
                )
            try:
                msg = await link.recv(timeout=min(left, 1.0 - (time.monotonic() - beat_s)))
            except TimeoutError:
                continue
            if take_marker(link, msg):
                continue  # a lockstep simulator's frame: answered once this time's work is done
            if (
                msg.get_type() == "HEARTBEAT"
                and msg.get_srcComponent() == 1
                and msg.autopilot != M.MAV_AUTOPILOT_INVALID
            ):
                break
        vehicle = cls(link, msg.get_srcSystem(), gcs_sysids=gcs_sysids)
        vehicle._dispatch(msg)
        vehicle._tasks = [asyncio.create_task(vehicle._receive()), asyncio.create_task(vehicle._heartbeat())]
        return vehicle

    async def _receive(self) -> None:
        frame: list = []  # stepped by a lockstep simulator: a frame's messages wait for its marker
        async for msg in self.link:
            if is_marker(msg):
                self._dispatch(msg)  # the frame's time first, then its messages, all at once
                batch, frame = frame, []
                for m in batch:
                    self._dispatch(m)
            elif stepping():
                frame.append(msg)
            else:
                for m in (*frame, msg):
                    self._dispatch(m)
                frame = []

    def send(self, msg) -> None:
        """Send one message to the vehicle (and show it to the taps)."""
        self.link.send(msg)
        self._tap("out", msg)

    def status_text(self, text: str, severity: int = 4) -> None:
        """STATUSTEXT from the companion (severity 4: warning), for the ground stations on the link."""
        self.send(self.mav.statustext_encode(severity, text.encode("ascii", "replace")[:50]))

    def _tap(self, direction: str, msg) -> None:
        """Show a message to every tap; a tap's exception is caught and counted (`tap_errors`):
        nothing a vehicle sends stops the receive loop."""
        for tap in self.taps:
            try:
                tap(direction, msg)
            except Exception:  # noqa: BLE001  (a recorder's trouble: counted, never fatal)
                self.tap_errors += 1

    @property
    def watcher_errors(self) -> int:
        """Exceptions raised by the companion's own watchers of telemetry: bugs, not hostile input."""
        return self.telemetry.watcher_errors

    @property
    def message_age_s(self) -> float:
        """Seconds since any message from the autopilot (the link-loss signal; the loop's clock: the
        wall clock, or vehicle time in a lockstep loop)."""
        return _now_s() - self.last_message_s

    def _dispatch(self, msg) -> None:
        self._tap("in", msg)
        if take_marker(self.link, msg):
            return  # a lockstep simulator's frame: answered once this time's work is done
        if msg.get_srcSystem() != self.target_system:
            if self.requests.addressed_to_us(msg):
                self.requests.handle(msg)  # a ground station's request to the companion
            else:
                self.ignored += 1
            return
        kind = msg.get_type()
        self.last_message_s = _now_s()
        if kind == "COMMAND_ACK":
            fut = self._acks.get(msg.command)
            if fut is not None and not fut.done():
                fut.set_result(msg.result)
        elif kind == "TIMESYNC" and msg.get_srcComponent() == self.target_component:
            self.state_age.handle(msg)
        t_ms = getattr(msg, "time_boot_ms", None)
        if isinstance(t_ms, int | float) and math.isfinite(t_ms):
            self._clock(t_ms / 1000.0)
        self.status.update(msg)
        self.telemetry.publish(msg)

    def _clock(self, t_s: float) -> None:
        """Vehicle time from a message's timestamp: small forward steps at once (messages a few ms out
        of order do not move it back); a jump only once messages on the new time base have run on for
        CLOCK_CONFIRM_S of their own time with none on the old one between them (a reboot, a long
        outage). Stamps that do not run on (a spoofer's constant or random ones) never confirm."""
        step = t_s - self.time_s
        if self.time_s == 0.0 or 0.0 <= step <= MAX_CLOCK_STEP_S:
            self.time_s, self._clock_jump = max(self.time_s, t_s), None
            return
        if -MAX_CLOCK_STEP_S <= step < 0.0:
            self._clock_jump = None  # a message a little older than the last: the old base lives
            return
        jump = self._clock_jump
        if jump is not None and 0.0 <= t_s - jump[1] <= MAX_CLOCK_STEP_S:
            self._clock_jump = (jump[0], t_s)
            if t_s - jump[0] >= CLOCK_CONFIRM_S - 1e-6:  # (stamps are whole ms)
                self.time_s, self._clock_jump = t_s, None  # confirmed
                return
        else:
            self._clock_jump = (t_s, t_s)
        self.clock_rejected += 1

    async def _heartbeat(self) -> None:
        while True:
            self.send(
                self.mav.heartbeat_encode(
                    M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE
                )
            )
            await asyncio.sleep(1.0)

    async def command(self, command: int, *params: float, timeout_s: float = 1.0, attempts: int = 3) -> None:
        """COMMAND_LONG, resent until acknowledged; raises CommandRefused or CommandTimeout. Commands
        of the same id wait for each other (an ACK names only the command it answers)."""
        lock = self._command_locks.setdefault(command, asyncio.Lock())
        async with lock:
            await self._command(command, params, timeout_s, attempts)

    async def _command(self, command: int, params, timeout_s: float, attempts: int) -> None:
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

    async def judged(self, done, settle_s: float, command: int, *params: float, refused_settle_s: float = 0.2) -> None:
        """A command whose effect the vehicle's state shows (`done()`): when its answers were lost
        (or it was refused: an earlier copy may have been executed), the state decides: if `done()`
        within `settle_s` (`refused_settle_s` after a refusal), it was done, else the error stands."""
        try:
            await self.command(command, *params)
        except (CommandTimeout, CommandRefused) as e:
            deadline = _now_s() + (settle_s if isinstance(e, CommandTimeout) else refused_settle_s)
            while not done():
                if _now_s() > deadline:
                    raise
                await asyncio.sleep(0.02)
            log.info("%s; the vehicle's state shows it done (an answer lost on the link)", e)

    async def set_mode(self, mode: str | int) -> None:
        """An ArduCopter mode by name ('GUIDED') or number (4); judged by the HEARTBEAT's mode."""
        number = COPTER_MODES.get(mode) if isinstance(mode, str) else int(mode)
        if number is None:
            raise ValueError(f"unknown ArduCopter mode {mode!r}; known: {sorted(COPTER_MODES)}")
        done = lambda: self.status.mode == number  # noqa: E731
        await self.judged(done, 1.5, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, number)

    async def arm(self) -> None:
        """Arm; judged by the HEARTBEAT's armed flag."""
        await self.judged(lambda: self.status.armed, 1.5, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)

    async def disarm(self, force: bool = False) -> None:
        await self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196 if force else 0)

    async def takeoff(self, altitude_m: float) -> None:
        """GUIDED takeoff; judged by the vehicle taking off (its landed state, or 0.2 m of climb): a
        copy whose ACK was lost may have started it, and ArduCopter refuses the next while climbing."""
        start = self.telemetry.latest.get(LocalPosition)

        def taking_off() -> bool:
            if self.status.landed_state in (M.MAV_LANDED_STATE_TAKEOFF, M.MAV_LANDED_STATE_IN_AIR):
                return True
            now = self.telemetry.latest.get(LocalPosition)
            return start is not None and now is not None and now.down_m < start.down_m - 0.2

        await self.judged(taking_off, 3.0, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, altitude_m, refused_settle_s=3.0)

    async def land(self) -> None:
        await self.command(M.MAV_CMD_NAV_LAND)

    async def set_message_interval(self, message: str | int, rate_hz: float) -> None:
        mid = message if isinstance(message, int) else getattr(M, f"MAVLINK_MSG_ID_{message}")
        await self.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, mid, 1e6 / rate_hz if rate_hz > 0 else -1)

    async def setup_signing(self, key: bytes, timeout_s: float = 4.0) -> None:
        """Give the vehicle `key` (SETUP_SIGNING, sent 3 times: it has no answer), then sign this link
        with it and wait for the vehicle's signed frames; VehicleError (and this link unsigned again)
        when none come. An all-zero key removes signing on an ArduPilot vehicle. Only over a link
        you trust: the key crosses it in the clear."""
        stamp = int((time.time() - SIGNING_EPOCH_S) * 1e5)
        for _ in range(3):
            self.send(self.mav.setup_signing_encode(self.target_system, self.target_component, list(key), stamp))
            await asyncio.sleep(0.2)
        removing = not any(key)
        self.link.set_key(None if removing else key)
        if removing:
            return
        heard = self.telemetry.listen(("HEARTBEAT",))
        try:
            for _ in range(2):  # only signed frames pass the link now (the first may be from before)
                await asyncio.wait_for(heard.get(), timeout_s / 2)
        except TimeoutError:
            self.link.set_key(None)
            raise VehicleError(
                f"the vehicle sent no signed frame within {timeout_s:.0f} s of SETUP_SIGNING: it keeps its old key"
            ) from None
        finally:
            self.telemetry.unlisten(heard)

    async def close(self) -> None:
        for t in self._tasks:
            t.cancel()
        for t in self._tasks:
            with contextlib.suppress(asyncio.CancelledError):
                await t
        await self.link.close()
