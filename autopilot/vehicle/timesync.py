"""How old the state is when a target reaches the autopilot, measured with TIMESYNC.

    age = vehicle.state_age
    age.probe(state.t_s)     # just before the cycle's target: TIMESYNC (tc1 0, ts1 an id of ours)
    age.age_s                # median of the recent answers (s), None without enough of them

The autopilot answers a TIMESYNC request with its own clock in ns (ArduPilot's handle_timesync: the
time base of time_boot_ms, AP_HAL::micros64(); 4.7 takes its link's estimate of when the request
arrived) and our ts1 echoed. The request leaves
just before the target on the same link, so tc1 minus the stamp of the state that target answers
is the state's age when the target arrives: the telemetry's way down, the companion's compute and
the target's way up, with no clock of the companion in it (so it holds at wall-clock speed, at a
speedup and in lockstep alike). Answers are data: one that is not to a request of ours, not from
the autopilot, or implausible (from more than EARLY_S before the state, or older than `max_age_s`)
is refused and counted.
"""

from __future__ import annotations

import math
import secrets
import statistics
from collections import OrderedDict, deque
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from autopilot.vehicle.system import Vehicle

MAX_PENDING = 64  # requests remembered (older ones are forgotten unanswered)
# how far before the state's stamp an answer may be and still count (as age 0): stamps are whole ms,
# and ArduPilot 4.7 stamps a request with its link's estimate of when the frame arrived (the bytes
# queued before it at the port's baud rate); with signing, on the firmware, answers came up to 6.2
# ms before the stamp of the state the request followed, and once 23.7 ms (2026-12-18: the signed
# fuzz over SERIAL1, 548 answers)
EARLY_S = 0.05


class StateAge:
    def __init__(
        self, vehicle: Vehicle, window: int = 9, min_answers: int = 5, max_age_s: float = 1.0, fresh_s: float = 2.0
    ) -> None:
        self._v = vehicle
        self.window, self.min_answers, self.max_age_s, self.fresh_s = window, min_answers, max_age_s, fresh_s
        self._pending: OrderedDict[int, float] = OrderedDict()  # ts1 -> the stamp of the state (vehicle s)
        self._forgotten: set[int] = set()  # requests of ours still on their way at the last reset
        self._ages: deque[tuple[float, float]] = deque(maxlen=window)  # (vehicle time of the answer, age s)
        # ids from a random start: another client's requests on the link (a second companion, MAVSDK
        # stamping its own clock) are answered to everyone, and must not match ours
        self._next_id = secrets.randbits(62) + 1
        self.sent = 0
        self.answers = 0
        self.refused = 0  # answers to no request of ours, or with an implausible age

    def probe(self, stamp_s: float) -> None:
        """Ask the autopilot's time now, for the state of vehicle time `stamp_s`."""
        if not math.isfinite(stamp_s):
            return
        ts1 = self._next_id
        self._next_id += 1
        self._pending[ts1] = stamp_s
        while len(self._pending) > MAX_PENDING:
            self._pending.popitem(last=False)
        self.sent += 1
        self._v.send(self._v.mav.timesync_encode(0, ts1))

    def handle(self, msg) -> None:
        """A TIMESYNC from the autopilot: an answer to one of our requests, or (tc1 0) its own request."""
        if msg.tc1 == 0:
            return  # the autopilot asking: not ours to answer (ArduPilot measures its links so)
        if msg.ts1 in self._forgotten:
            self._forgotten.discard(msg.ts1)  # ours, asked before a reset: not this phase's age
            return
        stamp_s = self._pending.pop(msg.ts1, None)
        age_s = msg.tc1 / 1e9 - stamp_s if stamp_s is not None else math.nan
        if not -EARLY_S <= age_s <= self.max_age_s:  # (NaN fails too)
            self.refused += 1
            return
        self.answers += 1
        self._ages.append((msg.tc1 / 1e9, max(age_s, 0.0)))

    @property
    def age_s(self) -> float | None:
        """The median age of the last `window` answers; None with fewer than `min_answers` of them (a
        few odd ones never set it), or when none came within `fresh_s` of vehicle time."""
        if len(self._ages) < self.min_answers or self._v.time_s - self._ages[-1][0] > self.fresh_s:
            return None
        return statistics.median(a for _, a in self._ages)

    def reset(self) -> None:
        """Forget the answers (a phase starts over: after a link loss the path may be another); the
        answers still on their way are ours but not this phase's: dropped, not refused."""
        self._ages.clear()
        self._forgotten = set(self._pending)
        self._pending.clear()
