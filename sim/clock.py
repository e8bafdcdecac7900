"""The clock: vehicle time runs free at the speedup, or in lockstep with the companion's attitude targets,
or (a companion that answers frame markers, `autopilot.link.lockstep`) in frames from the first client on.

Free-running, the simulation catches up with the wall clock (times the speedup) in whole flight-controller
periods, reading the links between them; when it cannot keep up it rebases instead of spiralling.
Lockstep (when enabled): while a guided mode is active, the vehicle is armed and attitude targets have
started, time advances in frames of `frame_s`, each released by the next accepted SET_ATTITUDE_TARGET
(or after `timeout_s` of wall time). A target stamped with the vehicle time it answers (time_boot_ms)
releases time up to that stamp + `frame_s` (so the frame ends where the companion's next cycle is due and
no later telemetry is sent before the next target), and at least `frame_s` from now, but never past the
stamp + 2 `frame_s` (`released_end_s`): a target resent after a lost state lets the next state be sent,
and resends while telemetry is only late (a loaded router) cannot run the vehicle ahead of what the
companion has seen.
"""

from __future__ import annotations

import asyncio
import time
from dataclasses import dataclass
from typing import Protocol

from autopilot.vocabulary import QUAD_DT_S

MAX_BURST = 100  # periods run in one wake-up before the clock rebases
POLL_EVERY = 10  # periods between reads of the links within a burst
LOCKSTEP_POLL_S = 0.0002  # wall time between reads of the links while a frame waits for its target
FIRST_ANSWER_S = 0.5  # wall time the first frame marker waits for an answer before the target rules apply
STALE_TARGET_S = 1.0  # a target stamped further back (vehicle time) than this is not answering this vehicle


class Simulation(Protocol):
    time_s: float  # vehicle time
    period_s: float  # one flight-controller period

    def step(self) -> None:
        """One flight-controller period, then the messages due."""

    def poll(self) -> None:
        """Handle the messages that arrived."""

    def lockstep_engaged(self) -> bool: ...

    def has_client(self) -> bool:
        """Whether any link has a peer (a client that may answer markers)."""

    def send_marker(self, time_s: float) -> None:
        """The frame marker for vehicle time `time_s`, on every link."""


@dataclass
class Lockstep:
    """The lockstep state: attitude targets release frames of vehicle time, or the answers to frame markers."""

    enabled: bool = False
    frame_s: float = QUAD_DT_S  # vehicle time per frame (the companion's control period)
    timeout_s: float = 1.0  # wall-clock bound: a frame runs anyway after this long
    targets: int = 0  # attitude targets accepted since the last mode change
    released: bool = False  # the next frame may run
    target_time_s: float | None = None  # the vehicle time the latest target answers (None: unstamped)
    # deterministic frames (`autopilot.link.lockstep`): a companion that answers frame markers steps
    # the vehicle from its first frame, whatever the mode
    frames: bool = False  # a client answers the markers: every frame waits for its answer
    tried: bool = False  # the first marker was sent (answered or not, it decides `frames`)
    marker_s: float | None = None  # the marker waiting for its answer
    answered: bool = False
    unanswered: int = 0  # frames run after `timeout_s` without an answer

    def engaged(self, guided_and_armed: bool) -> bool:
        return self.enabled and guided_and_armed and self.targets > 0

    def mode_changed(self) -> None:
        self.targets = 0  # wait for the new mode's first target

    def target_accepted(self, time_s: float | None = None) -> None:
        self.targets += 1
        self.released = True
        self.target_time_s = time_s

    def answer(self, physics_s: float) -> None:
        if self.marker_s is not None and abs(physics_s - self.marker_s) < 1e-9:
            self.answered = True


@dataclass
class Clock:
    speedup: float  # vehicle seconds per wall second
    tick_s: float  # vehicle time between wake-ups
    lockstep: Lockstep

    async def run(self, sim: Simulation, stopped: asyncio.Event) -> None:
        """Advance `sim` until `stopped` is set."""
        wall0_s, sim0_s = time.perf_counter(), sim.time_s
        while not stopped.is_set():
            sim.poll()
            ls = self.lockstep
            if ls.enabled and not ls.tried and sim.time_s == 0.0 and not sim.has_client():
                await asyncio.sleep(LOCKSTEP_POLL_S)  # lockstep: time starts with the first client
                continue
            if ls.enabled and (ls.frames or not ls.tried):
                await self._marked_frame(sim, stopped)
                wall0_s, sim0_s = time.perf_counter(), sim.time_s
                continue
            if sim.lockstep_engaged():
                await self._lockstep_frame(sim, stopped)
                wall0_s, sim0_s = time.perf_counter(), sim.time_s  # free-running resumes from here
                continue
            if not self._catch_up(sim, sim0_s + (time.perf_counter() - wall0_s) * self.speedup):
                wall0_s, sim0_s = time.perf_counter(), sim.time_s
            await asyncio.sleep(max(0.0, self.tick_s / self.speedup - 0.001))

    @staticmethod
    def _catch_up(sim: Simulation, target_s: float) -> bool:
        """Whole periods up to vehicle time `target_s`, at most MAX_BURST; False when those were not enough."""
        periods = 0
        while sim.time_s + sim.period_s <= target_s + 1e-9 and periods < MAX_BURST:
            sim.step()  # every period, so rates hold at any speedup
            periods += 1
            if periods % POLL_EVERY == 0:
                sim.poll()
        return periods < MAX_BURST

    async def _marked_frame(self, sim: Simulation, stopped: asyncio.Event) -> None:
        """Deterministic frames: the marker of now, the wait for its answer (reading the links, at the
        same vehicle time, meanwhile), then one frame. No answer to the first marker within
        FIRST_ANSWER_S: the client does not step with markers (the target rules from there)."""
        ls = self.lockstep
        ls.marker_s, ls.answered = sim.time_s, False
        sim.send_marker(sim.time_s)
        deadline_s = time.perf_counter() + (ls.timeout_s if ls.tried else FIRST_ANSWER_S)
        while not ls.answered and time.perf_counter() < deadline_s and not stopped.is_set():
            await asyncio.sleep(LOCKSTEP_POLL_S)
            sim.poll()
        first, ls.tried, ls.marker_s = not ls.tried, True, None
        if first:
            ls.frames = ls.answered
            if not ls.frames:
                return  # not a client that steps with markers
        elif not ls.answered:
            ls.unanswered += 1  # the client is silent: the frame runs anyway
        end_s = sim.time_s + ls.frame_s
        while sim.time_s + sim.period_s / 2 < end_s:
            sim.step()

    async def _lockstep_frame(self, sim: Simulation, stopped: asyncio.Event) -> None:
        """One frame, once the next attitude target arrives (or the wall-clock bound passes)."""
        ls = self.lockstep
        deadline_s = time.perf_counter() + ls.timeout_s
        while not ls.released and time.perf_counter() < deadline_s and not stopped.is_set():
            await asyncio.sleep(LOCKSTEP_POLL_S)
            sim.poll()
        released, ls.released = ls.released, False
        t_s = ls.target_time_s if released else None
        end_s = released_end_s(sim.time_s, t_s, ls.frame_s, sim.period_s / 2)
        while sim.time_s + sim.period_s / 2 < end_s:  # whole periods, the last one nearest end_s
            sim.step()


def released_end_s(now_s: float, answers_s: float | None, frame_s: float, tol_s: float) -> float:
    """How far a target releases time, at `now_s`, answering the state of time `answers_s` (None:
    unstamped, or not this vehicle's time): a frame from now, or up to the next cycle
    (`answers_s` + frame); never more than one frame past that (a resend that answers a state
    already answered releases at most one more frame: the next state, if the last was lost)."""
    end_s = now_s + frame_s
    if answers_s is None or not now_s - STALE_TARGET_S < answers_s <= now_s + tol_s:
        return end_s
    return min(max(end_s, answers_s + frame_s), answers_s + 2 * frame_s)
