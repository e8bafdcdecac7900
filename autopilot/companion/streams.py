"""Keeping the telemetry streams the control loop needs, whatever else is on the link.

A router or ground station can change the vehicle's stream rates under the companion: MAVProxy,
with its default settings, asks for every stream at 4 Hz every 15 s, which would leave a 25 Hz
loop without its state. `StreamKeeper` watches the rate of each stream it was asked to keep, in
vehicle time over the last `window_s`, and when one falls below `min_fraction` of its rate it asks
again (SET_MESSAGE_INTERVAL), at most every `retry_s`. Each re-request is logged.
"""

from __future__ import annotations

import asyncio
from collections import deque

from autopilot.vehicle import VehicleError


class StreamKeeper:
    def __init__(self, vehicle, rates_hz: dict[str, float], log, window_s: float = 1.0, min_fraction: float = 0.8):
        self.vehicle, self.rates_hz, self.log = vehicle, dict(rates_hz), log
        self.window_s, self.min_fraction, self.retry_s = window_s, min_fraction, 2.0
        self._stamps = {name: deque(maxlen=int(hz * window_s * 4) + 2) for name, hz in rates_hz.items()}
        self._asked_s: dict[str, float] = {}
        self.rerequests = 0
        self._tasks: set[asyncio.Task] = set()

    def observe(self, direction: str, msg) -> None:
        """A vehicle observer: records the vehicle time of every kept stream's message."""
        if direction != "in" or msg.get_srcSystem() != self.vehicle.target_system:
            return
        stamps = self._stamps.get(msg.get_type())
        if stamps is not None:
            stamps.append(msg.time_boot_ms / 1000.0)

    def rate_hz(self, name: str, now_s: float) -> float:
        """Messages per second of vehicle time over the last window (0 when none)."""
        stamps = self._stamps[name]
        return sum(1 for t in stamps if now_s - self.window_s < t <= now_s) / self.window_s

    def slow(self, now_s: float) -> dict[str, float]:
        """The kept streams below `min_fraction` of their rate now: {name: measured Hz}."""
        return {n: r for n, hz in self.rates_hz.items() if (r := self.rate_hz(n, now_s)) < self.min_fraction * hz}

    def check(self, now_s: float) -> None:
        """Ask again for every slow stream (not more often than `retry_s` each); call once a cycle."""
        for name, measured in self.slow(now_s).items():
            if now_s - self._asked_s.get(name, -1e9) < self.retry_s:
                continue
            self._asked_s[name] = now_s
            self.rerequests += 1
            hz = self.rates_hz[name]
            self.log(f"{name} arrives at {measured:.0f} Hz (asked for {hz:.0f}): asking the vehicle again", "warning")
            task = asyncio.get_running_loop().create_task(self._ask(name, hz))
            self._tasks.add(task)
            task.add_done_callback(self._tasks.discard)

    async def _ask(self, name: str, hz: float) -> None:
        try:
            await self.vehicle.set_message_interval(name, hz)
        except VehicleError as e:
            self.log(f"the vehicle did not take the stream rate for {name}: {e}", "warning")
