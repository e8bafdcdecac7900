"""The clock: catching up in whole periods, rebasing, lockstep frames (a fake simulation, no JSBSim)."""

import asyncio

import pytest

from sim.clock import MAX_BURST, POLL_EVERY, Clock, Lockstep, released_end_s


class FakeSim:
    period_s = 0.01

    def __init__(self, engaged=False):
        self.time_s, self.steps, self.polls, self.engaged = 0.0, 0, 0, engaged

    def step(self):
        self.steps += 1
        self.time_s = self.steps * self.period_s

    def poll(self):
        self.polls += 1

    def lockstep_engaged(self):
        return self.engaged


def test_catch_up_runs_whole_periods_up_to_the_target():
    sim = FakeSim()
    assert Clock._catch_up(sim, 0.055)
    assert sim.steps == 5 and sim.polls == 0


def test_catch_up_stops_after_a_burst_and_reads_the_links_within_it():
    sim = FakeSim()
    assert not Clock._catch_up(sim, 100.0)  # cannot keep up: the caller rebases
    assert sim.steps == MAX_BURST and sim.polls == MAX_BURST // POLL_EVERY


def test_lockstep_engages_with_the_first_target_and_waits_again_after_a_mode_change():
    lockstep = Lockstep(enabled=True)
    assert not lockstep.engaged(guided_and_armed=True)
    lockstep.target_accepted()
    assert lockstep.engaged(True) and lockstep.released and not lockstep.engaged(False)
    lockstep.mode_changed()
    assert not lockstep.engaged(True)
    assert not Lockstep(enabled=False, targets=3).engaged(True)


def test_a_released_frame_runs_one_frame_of_vehicle_time():
    sim, lockstep = FakeSim(), Lockstep(enabled=True, frame_s=0.04)
    lockstep.target_accepted()
    asyncio.run(Clock(1.0, 0.01, lockstep)._lockstep_frame(sim, asyncio.Event()))
    assert sim.steps == 4 and not lockstep.released


def test_a_frame_runs_anyway_after_the_wall_clock_bound():
    sim, lockstep = FakeSim(), Lockstep(enabled=True, frame_s=0.04, timeout_s=0.01)
    asyncio.run(Clock(1.0, 0.01, lockstep)._lockstep_frame(sim, asyncio.Event()))
    assert sim.steps == 4 and sim.polls >= 1


def test_run_advances_until_stopped():
    async def main():
        sim, stopped = FakeSim(), asyncio.Event()
        step = sim.step

        def step_then_stop():
            step()
            if sim.time_s >= 0.5:
                stopped.set()

        sim.step = step_then_stop
        await asyncio.wait_for(Clock(50.0, 0.01, Lockstep()).run(sim, stopped), 10)
        return sim

    sim = asyncio.run(main())
    assert 0.5 <= sim.time_s < 0.5 + MAX_BURST * sim.period_s and sim.polls >= 1


def test_a_stamped_target_runs_up_to_its_stamp_plus_one_frame_and_at_least_a_frame():
    sim, lockstep = FakeSim(), Lockstep(enabled=True, frame_s=0.04)
    sim.steps, sim.time_s = 3, 0.03
    lockstep.target_accepted(0.029)  # the companion's stamp, a millisecond short of the vehicle's time
    asyncio.run(Clock(1.0, 0.01, lockstep)._lockstep_frame(sim, asyncio.Event()))
    assert sim.steps == 7  # up to 0.07, where its next cycle is due
    lockstep.target_accepted(0.045)  # answers a state 25 ms behind the vehicle
    asyncio.run(Clock(1.0, 0.01, lockstep)._lockstep_frame(sim, asyncio.Event()))
    assert sim.steps == 11  # a whole frame from now
    lockstep.target_accepted(0.07)  # resent: answers the state before the last (that one was lost)
    asyncio.run(Clock(1.0, 0.01, lockstep)._lockstep_frame(sim, asyncio.Event()))
    assert sim.steps == 15 and not lockstep.released  # a whole frame, so that the next state is sent


def test_resends_of_an_answered_state_cannot_run_the_vehicle_ahead_of_the_companion():
    """A loaded router delays telemetry past the companion's resend: each resend answers the same
    state, and together they release one frame past its cycle, not one frame each."""
    sim, lockstep = FakeSim(), Lockstep(enabled=True, frame_s=0.04, timeout_s=0.05)
    clock = Clock(1.0, 0.01, lockstep)
    lockstep.target_accepted(0.0)
    asyncio.run(clock._lockstep_frame(sim, asyncio.Event()))
    assert sim.steps == 4  # its cycle's frame: the state at 0.04 is sent (and is late)
    lockstep.target_accepted(0.0)  # resent: one more frame, in case the state at 0.04 was lost
    asyncio.run(clock._lockstep_frame(sim, asyncio.Event()))
    assert sim.steps == 8
    lockstep.target_accepted(0.0)  # resent again: nothing more
    asyncio.run(clock._lockstep_frame(sim, asyncio.Event()))
    assert sim.steps == 8
    lockstep.target_accepted(0.08)  # the companion has seen the state at 0.08: its frame
    asyncio.run(clock._lockstep_frame(sim, asyncio.Event()))
    assert sim.steps == 12


def test_released_end_treats_a_stamp_that_is_not_this_vehicles_time_as_unstamped():
    assert released_end_s(5.0, None, 0.04, 0.005) == pytest.approx(5.04)
    assert released_end_s(5.0, 2.0, 0.04, 0.005) == pytest.approx(5.04)  # seconds old: another boot
    assert released_end_s(5.0, 5.5, 0.04, 0.005) == pytest.approx(5.04)  # in the future
    assert released_end_s(5.0, 4.9, 0.04, 0.005) == pytest.approx(4.98)  # answered long ago: nothing new


class MarkedSim(FakeSim):
    """A fake simulation whose client answers each frame marker (or never: `answers=False`)."""

    def __init__(self, lockstep, answers=True):
        super().__init__()
        self.lockstep, self.answers, self.markers = lockstep, answers, []

    def has_client(self):
        return True

    def send_marker(self, time_s):
        self.markers.append(time_s)

    def poll(self):
        super().poll()
        if self.answers and self.lockstep.marker_s is not None:
            self.lockstep.answer(self.lockstep.marker_s)


def test_a_client_that_answers_the_markers_steps_every_frame_from_time_zero():
    lockstep = Lockstep(enabled=True, frame_s=0.04, timeout_s=5.0)
    sim, clock = MarkedSim(lockstep), Clock(1.0, 0.01, lockstep)
    for _ in range(3):
        asyncio.run(clock._marked_frame(sim, asyncio.Event()))
    assert lockstep.frames and lockstep.unanswered == 0
    assert sim.markers == pytest.approx([0.0, 0.04, 0.08]) and sim.time_s == pytest.approx(0.12)


def test_a_client_that_does_not_answer_the_first_marker_gets_the_target_rules(monkeypatch):
    import sim.clock

    monkeypatch.setattr(sim.clock, "FIRST_ANSWER_S", 0.05)
    lockstep = Lockstep(enabled=True, frame_s=0.04)
    fake = MarkedSim(lockstep, answers=False)
    asyncio.run(Clock(1.0, 0.01, lockstep)._marked_frame(fake, asyncio.Event()))
    assert lockstep.tried and not lockstep.frames and fake.steps == 0  # no frame ran: the old rules from here
    lockstep.answer(0.0)  # a late answer to a marker no longer waiting: nothing
    assert not lockstep.answered
