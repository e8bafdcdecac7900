"""The deterministic lockstep link (`autopilot.link.lockstep`): a companion in a LockstepLoop against a
simulator on a real loopback TCP socket that sends frame markers and waits for their answers."""

import asyncio
import random
import socket
import threading
import time

import pytest

from autopilot.link import lockstep, mavlink, open_link
from autopilot.link.codec import MavCodec
from autopilot.link.lockstep import MARKER_COMPONENT, LockstepLoop, is_answer, marker, take_marker

FRAME_S = 0.04


class Simulator(threading.Thread):
    """Frames of FRAME_S: a HEARTBEAT from the vehicle (1, 1) every 5th frame, then the marker; the next
    frame only once the marker is answered. `wall_jitter_s`: a random wall-clock pause before each
    marker (another machine's load). `seen`: (frame, message) of what the companion sent."""

    def __init__(self, frames: int, wall_jitter_s: float = 0.0, seed: int = 0) -> None:
        super().__init__(daemon=True)
        self.frames, self.jitter_s, self.rng = frames, wall_jitter_s, random.Random(seed)
        self.server = socket.create_server(("127.0.0.1", 0))
        self.port = self.server.getsockname()[1]
        self.seen: list[tuple[int, str]] = []
        self.unanswered = 0

    def run(self) -> None:
        conn, _ = self.server.accept()
        conn.settimeout(5.0)
        vehicle, markers, reader = MavCodec(source=(1, 1)), MavCodec(source=(1, MARKER_COMPONENT)), MavCodec()
        with conn:
            for k in range(self.frames):
                t_s = k * FRAME_S
                if k % 5 == 0:
                    conn.sendall(vehicle.encode(vehicle.mav.heartbeat_encode(2, 3, 0, 0, 4)))
                time.sleep(self.rng.uniform(0.0, self.jitter_s))
                conn.sendall(markers.encode(marker(markers, t_s)))
                answered = False
                while not answered:
                    try:
                        data = conn.recv(4096)
                    except TimeoutError:
                        self.unanswered += 1
                        break
                    if not data:
                        return
                    for msg in reader.decode(data):
                        if is_answer(msg, t_s):
                            answered = True
                        else:
                            text = msg.text if msg.get_type() == "STATUSTEXT" else msg.get_type()
                            self.seen.append((k, text))


async def companion(port: int, frames: int) -> dict:
    """Answers each vehicle HEARTBEAT after a few hops through the loop, sleeps 0.2 s of loop time
    once, and reports the loop's clock."""
    link = await open_link(f"tcp:127.0.0.1:{port}", source=(1, 191))
    loop = asyncio.get_running_loop()
    out = {"frames": 0}

    def say(text: str) -> None:
        link.send(link.codec.mav.statustext_encode(4, text.encode()))

    async def answer_heartbeat(n: int) -> None:
        for _ in range(3):
            await asyncio.sleep(0)  # work that takes a few turns of the loop
        say(f"heartbeat {n}")

    async def sleeper() -> None:
        start_s = loop.time()
        await asyncio.sleep(0.2)
        out["slept_s"] = loop.time() - start_s
        say("slept")

    heartbeats, tasks = 0, []
    try:
        while out["frames"] < frames:
            msg = await link.recv(timeout=5.0)
            if take_marker(link, msg):
                out["frames"] += 1
                if out["frames"] == 3:
                    tasks.append(asyncio.create_task(sleeper()))
                continue
            if msg.get_type() == "HEARTBEAT":
                heartbeats += 1
                tasks.append(asyncio.create_task(answer_heartbeat(heartbeats)))
        await asyncio.gather(*tasks)
    finally:
        await link.close()
    out["loop_frames"] = loop.frames if isinstance(loop, LockstepLoop) else None
    return out


def fly(frames: int, jitter_s: float, seed: int):
    sim = Simulator(frames, jitter_s, seed)
    sim.start()
    out = lockstep.run(companion(sim.port, frames), lockstep=True)
    sim.join(timeout=10.0)
    return sim, out


def test_the_companion_acts_between_frames_at_the_vehicle_time_whatever_the_wall_clock_does():
    """What the companion sends, and in which frame, is the same with and without wall-clock pauses
    of up to 30 ms before the markers; its answers come after its work (each heartbeat's answer in
    the frame of its heartbeat), and a 0.2 s sleep lasts 0.2 s of vehicle time: 5 frames."""
    calm, out = fly(20, 0.0, seed=1)
    jittery, out2 = fly(20, 0.03, seed=2)
    assert calm.unanswered == jittery.unanswered == 0
    assert calm.seen == jittery.seen
    heartbeats = [k for k, text in calm.seen if text.startswith("heartbeat")]
    assert heartbeats == [0, 5, 10, 15]  # answered in the frame that brought it, before the marker's answer
    # the sleep began at the 3rd marker (frame 2, t 0.08 s) and ended at the marker of 0.28 s (frame 7)
    assert (7, "slept") in calm.seen
    assert out["slept_s"] == out2["slept_s"] == pytest.approx(0.2, abs=1e-9)
    assert out["loop_frames"] == 20


def test_without_markers_a_lockstep_loop_keeps_the_wall_clock():
    async def main():
        loop = asyncio.get_running_loop()
        t0, w0 = loop.time(), time.monotonic()
        await asyncio.sleep(0.05)
        return loop.time() - t0, time.monotonic() - w0, abs(loop.time() - time.monotonic())

    slept_s, wall_s, off_s = lockstep.run(main(), lockstep=True)
    assert 0.05 <= slept_s and 0.05 <= wall_s < 1.0
    assert off_s < 0.01  # the loop's clock is the monotonic wall clock


def test_when_the_markers_stop_the_clock_runs_on_with_the_wall_clock(monkeypatch):
    """A simulator that is gone: after STALL_S of wall time without a marker, the loop's timeouts fire."""
    monkeypatch.setattr(lockstep, "STALL_S", 0.2)

    async def main():
        loop = asyncio.get_running_loop()
        loop.frame(10.0, lambda: None)  # one marker, then nothing
        w0 = time.monotonic()
        with pytest.raises(TimeoutError):
            await asyncio.wait_for(asyncio.Event().wait(), 0.3)
        return time.monotonic() - w0

    assert 0.4 <= lockstep.run(main(), lockstep=True) < 3.0  # STALL_S, then 0.3 s more


def test_a_marker_is_only_the_simulators_request():
    def wire(source, msg_of):
        codec = MavCodec(source=source)
        return MavCodec().decode(codec.encode(msg_of(codec.mav)))[0]

    assert lockstep.is_marker(wire((1, MARKER_COMPONENT), lambda m: m.timesync_encode(0, 40_000_000)))
    assert not lockstep.is_marker(wire((1, 1), lambda m: m.timesync_encode(0, 40_000_000)))  # the autopilot's own
    assert not lockstep.is_marker(wire((1, MARKER_COMPONENT), lambda m: m.timesync_encode(5, 40_000_000)))  # answer
    assert not lockstep.is_marker(wire((1, MARKER_COMPONENT), lambda m: m.heartbeat_encode(2, 3, 0, 0, 4)))
    assert is_answer(wire((1, 191), lambda m: m.timesync_encode(40_000_000, 40_000_000)), 0.04)
    assert not is_answer(wire((1, 191), lambda m: m.timesync_encode(123_456_789, 40_000_000)), 0.04)  # MAVSDK-like
    assert mavlink.MAV_COMP_ID_USER75 == MARKER_COMPONENT
