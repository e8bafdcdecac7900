"""A deterministic lockstep link: the simulator releases vehicle time in frames, and the companion's
asyncio clock is the simulator's.

A lockstep simulator (`sim.json_backend`'s router for the firmware over our physics, our SITL's
clock) holds its physics at the end of each frame, sends everything the vehicle said up to there,
then a frame marker: TIMESYNC from component `MARKER_COMPONENT` with tc1 0 and ts1 the frame's end
in physics ns. The companion, run in a `LockstepLoop`, takes that time as its clock and answers the
marker (TIMESYNC, ts1 the marker's, tc1 the same but never 0: a generic TIMESYNC responder's
answer carries its own clock) once it has nothing left to do at that time: every task woken by the
frame's telemetry has run, and every timer due by then has fired. A frame's messages are handled
together once its marker is in (`Vehicle` holds them until then, `stepping()`), so how the bytes
were cut into reads cannot change which task sees what, or at which time. Only then does the simulator run
the next frame, so what the companion sends, and the vehicle time at which the vehicle reads it,
depend on the telemetry alone, never on the wall clock.

    with asyncio.Runner(loop_factory=LockstepLoop) as runner:
        runner.run(main())

Every wait of the companion (`asyncio.sleep`, `wait_for`, `loop.time()` deadlines) then runs in
vehicle time. Before the first marker, and on a link without markers (a real vehicle), the loop's
clock is the wall clock, so a LockstepLoop is harmless where nothing sends markers. When markers
stop for STALL_S of wall time (the simulator is gone), the clock runs on with the wall clock, so
the companion's own timeouts still fire.
"""

from __future__ import annotations

import asyncio
import selectors
import time

from autopilot.link.codec import mavlink

MARKER_COMPONENT = mavlink.MAV_COMP_ID_USER75  # the simulator's frame markers come from this component
STALL_S = 2.0  # wall time without a marker after which the clock runs on with the wall clock


def is_marker(msg) -> bool:
    return msg.get_type() == "TIMESYNC" and msg.get_srcComponent() == MARKER_COMPONENT and msg.tc1 == 0


def marker(codec, physics_s: float):
    """The simulator's frame marker for physics time `physics_s` (encoded by `codec`, whose source
    component must be MARKER_COMPONENT)."""
    return codec.mav.timesync_encode(0, round(physics_s * 1e9))


def answer(codec, ts1: int):
    """The answer to the marker whose ts1 is `ts1`: tc1 = ts1 (never 0: that is a request). A
    generic TIMESYNC responder (MAVSDK answers every request with its own clock) is no answer."""
    return codec.mav.timesync_encode(max(ts1, 1), ts1)


def is_answer(msg, physics_s: float) -> bool:
    """Whether `msg` is a companion's answer to the marker of `physics_s`."""
    ts1 = round(physics_s * 1e9)
    return msg.get_type() == "TIMESYNC" and msg.ts1 == ts1 and msg.tc1 == max(ts1, 1)


class _IdleSelector(selectors.BaseSelector):
    """The loop's selector, which tells the loop when it is idle: asyncio blocks in `select` with a
    timeout other than 0 only when no callback is ready and no timer is due."""

    def __init__(self, inner: selectors.BaseSelector, on_idle) -> None:
        self._inner, self._on_idle = inner, on_idle

    def register(self, fileobj, events, data=None):
        return self._inner.register(fileobj, events, data)

    def unregister(self, fileobj):
        return self._inner.unregister(fileobj)

    def modify(self, fileobj, events, data=None):
        return self._inner.modify(fileobj, events, data)

    def select(self, timeout=None):
        if timeout is None or timeout > 0:
            self._on_idle()
        return self._inner.select(timeout)

    def close(self) -> None:
        self._inner.close()

    def get_key(self, fileobj):
        return self._inner.get_key(fileobj)

    def get_map(self):
        return self._inner.get_map()


class LockstepLoop(asyncio.SelectorEventLoop):
    """An event loop whose clock is the lockstep simulator's (see the module docstring)."""

    def __init__(self) -> None:
        super().__init__(_IdleSelector(selectors.DefaultSelector(), self._idle))
        self._offset_s: float | None = None  # loop time minus physics time, fixed at the first marker
        self._physics_s = 0.0  # the latest marker's physics time
        self._marker_wall_s = time.monotonic()
        self._now_s = time.monotonic()  # the clock never runs back
        self._answer = None  # sends the answer to the latest marker, once idle
        self.frames = 0  # markers taken

    def time(self) -> float:
        wall_s = time.monotonic()
        if self._offset_s is None:
            now_s = wall_s
        else:
            now_s = self._physics_s + self._offset_s + max(0.0, wall_s - self._marker_wall_s - STALL_S)
        self._now_s = max(self._now_s, now_s)
        return self._now_s

    def frame(self, physics_s: float, answer) -> None:
        """A marker: physics time `physics_s`; `answer()` is called once this time's work is done."""
        if self._offset_s is None:
            self._offset_s = self.time() - physics_s  # continuous with the wall clock until now
        self._physics_s = max(self._physics_s, physics_s)
        self._marker_wall_s = time.monotonic()
        self._answer = answer
        self.frames += 1

    def stalled(self) -> bool:
        return time.monotonic() - self._marker_wall_s > STALL_S

    def _idle(self) -> None:
        answer, self._answer = self._answer, None
        if answer is not None:
            answer()


def stepping() -> bool:
    """Whether this runs in a LockstepLoop that a simulator steps with markers (and they have not
    stopped): a frame's messages then wait for its marker, and are handled together at its time."""
    try:
        loop = asyncio.get_running_loop()
    except RuntimeError:
        return False
    return isinstance(loop, LockstepLoop) and loop.frames > 0 and not loop.stalled()


def take_marker(link, msg) -> bool:
    """If `msg` is a frame marker and this runs in a LockstepLoop: take its time, answer it on `link`
    once idle, and return True. False otherwise (the message is for the caller)."""
    if not is_marker(msg):
        return False
    loop = asyncio.get_running_loop()
    if not isinstance(loop, LockstepLoop):
        return True  # a marker on a loop that does not step with it: nothing to answer (the simulator times out)
    ts1 = msg.ts1
    loop.frame(ts1 / 1e9, lambda: link.send(answer(link.codec, ts1)))
    return True


def loop_time_s() -> float:
    """The running loop's clock (vehicle time in a LockstepLoop; else, and outside a loop, the
    monotonic wall clock): what every deadline of the companion is measured in."""
    try:
        return asyncio.get_running_loop().time()
    except RuntimeError:
        return time.monotonic()


def run(coro, lockstep: bool = False):
    """`asyncio.run(coro)`, in a LockstepLoop when `lockstep`."""
    if not lockstep:
        return asyncio.run(coro)
    with asyncio.Runner(loop_factory=LockstepLoop) as runner:
        return runner.run(coro)
