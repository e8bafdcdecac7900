"""The telemetry streams a control loop needs, asked for, measured and kept whatever else is on the link.

A router or ground station can change the vehicle's stream rates under the companion: MAVProxy,
with its default settings, asks for every stream at 4 Hz every 15 s, which would leave a 25 Hz
loop without its state. `StreamKeeper` is the one place stream rates are measured: it keeps the
vehicle-time stamps of each kept stream, `measure()` waits for a window of them before a flight
(TelemetryTooSlow when they are slower than needed), and `check()`, at every wake of the control
loop, asks again (SET_MESSAGE_INTERVAL), at most every `retry_s`, for a stream whose newest frame is
`late_periods` of its period old (a router's 4 Hz reaches a 25 Hz stream's state in 0.1 s: waiting
to measure the rate would let the state go stale first) or that fell below `min_fraction` of its
rate over the window. Each re-request is logged. Only frames whose stamps run on like the vehicle's
clock count (`_observe`): a link's injected frames do not.
"""

from __future__ import annotations

import asyncio
import logging
from collections import deque
from typing import TYPE_CHECKING

from autopilot.link.lockstep import loop_time_s
from autopilot.vehicle.errors import TelemetryTooSlow, VehicleError

if TYPE_CHECKING:
    from autopilot.vehicle.system import Vehicle

log = logging.getLogger(__name__)
STAMP_TOL_S = 1e-6  # (stamps are whole ms)


class StreamKeeper:
    def __init__(
        self,
        vehicle: Vehicle,
        window_s: float = 1.0,
        min_fraction: float = 0.8,
        retry_s: float = 2.0,
        late_periods: float = 2.5,
    ):
        self.vehicle, self.window_s, self.min_fraction, self.retry_s = vehicle, window_s, min_fraction, retry_s
        self.late_periods = late_periods  # a frame this many periods overdue: asked for again at once
        self.rates_hz: dict[str, float] = {}
        self._stamps: dict[str, deque] = {}
        self._asked_s: dict[str, float] = {}
        self.rerequests = 0
        self._tasks: set[asyncio.Task] = set()

    async def keep(self, rates_hz: dict[str, float]) -> None:
        """Ask for these streams (name: Hz) and keep them at these rates from now on."""
        for name, hz in rates_hz.items():
            if name not in self._stamps:
                self._stamps[name] = deque(maxlen=int(hz * self.window_s * 4) + 2)
                self.vehicle.telemetry.watch(name, self._observe)
            self.rates_hz[name] = hz
            await self.vehicle.set_message_interval(name, hz)

    def _observe(self, msg) -> None:
        """A frame counts when its stamp runs on from the last one counted and is not ahead of the
        vehicle's clock (which refuses jumps): frames injected with stamps of their own cannot fill
        the window, hide a dead stream behind a stamp from the future, or age a live one."""
        t_s, stamps = msg.time_boot_ms / 1000.0, self._stamps[msg.get_type()]
        if stamps and stamps[-1] > self.vehicle.time_s + STAMP_TOL_S:
            stamps.clear()  # the vehicle's clock went back (a restart): count afresh
        if (stamps and t_s <= stamps[-1]) or t_s > self.vehicle.time_s + STAMP_TOL_S:
            return
        stamps.append(t_s)

    def rate_hz(self, name: str, now_s: float) -> float:
        """Messages per second of vehicle time over the last window (0 when none)."""
        return sum(1 for t in self._stamps[name] if now_s - self.window_s < t <= now_s) / self.window_s

    def slow(self, now_s: float) -> dict[str, float]:
        """The kept streams below `min_fraction` of their rate now: {name: measured Hz}."""
        return {n: r for n, hz in self.rates_hz.items() if (r := self.rate_hz(n, now_s)) < self.min_fraction * hz}

    def late(self, now_s: float) -> dict[str, float]:
        """The kept streams whose newest frame is `late_periods` periods old at `now_s`: {name: age s}."""
        return {
            n: age
            for n, hz in self.rates_hz.items()
            if self._stamps[n] and (age := now_s - self._stamps[n][-1]) > self.late_periods / hz
        }

    def check(self, now_s: float) -> None:
        """Ask again for every late or slow stream (not more often than `retry_s` each); call at
        every wake of the loop, with or without a state (`now_s`: the vehicle's time)."""
        late, slow = self.late(now_s), self.slow(now_s)
        for name in self.rates_hz:
            if name not in late and name not in slow:
                continue
            if now_s - self._asked_s.get(name, -1e9) < self.retry_s:
                continue
            self._asked_s[name] = now_s
            self.rerequests += 1
            hz = self.rates_hz[name]
            if name in late:
                why = f"its last frame is {late[name]:.2f} s old"
            else:
                why = f"it arrives at {slow[name]:.0f} Hz"
            log.warning("%s: %s (asked for %.0f Hz): asking the vehicle again", name, why, hz)
            task = asyncio.get_running_loop().create_task(self._ask(name, hz))
            self._tasks.add(task)
            task.add_done_callback(self._tasks.discard)

    async def _ask(self, name: str, hz: float) -> None:
        try:
            await self.vehicle.set_message_interval(name, hz)
        except VehicleError as e:
            log.warning("the vehicle did not take the stream rate for %s: %s", name, e)

    async def measure(self, need_hz: float, window_s: float = 1.0, timeout_s: float = 10.0) -> dict[str, float]:
        """Every kept stream's rate over a fresh `window_s` of vehicle time; TelemetryTooSlow when one
        is below 0.9 `need_hz`, VehicleError when they do not arrive within `timeout_s` (the loop's clock)."""
        start = {name: len(s) and s[-1] for name, s in self._stamps.items()}
        deadline = loop_time_s() + timeout_s

        def window(name: str) -> list[float]:
            return [t for t in self._stamps[name] if t > start[name]]

        while not all(len(w) > 1 and w[-1] - w[0] >= window_s for w in map(window, self._stamps)):
            if loop_time_s() > deadline:
                raise VehicleError(f"timed out after {timeout_s:.0f} s measuring the telemetry rates ({self.rates_hz})")
            await asyncio.sleep(0.05)
        rates = {name: (len(w) - 1) / (w[-1] - w[0]) for name, w in ((n, window(n)) for n in self._stamps)}
        slow = {k: round(r, 1) for k, r in rates.items() if r < 0.9 * need_hz}
        if slow:
            raise TelemetryTooSlow(need_hz, slow)
        return rates
