"""Our JSBSim quadrotor as the physics of the real ArduCopter firmware (ArduPilot SITL's JSON backend).

ArduPilot's SITL started with `--model JSON` sends, every loop of its scheduler, one servo packet
(UDP to port 9002 + 10 N: magic 18458, frame rate, frame count, 16 PWM values) and waits for the
physics to answer with one JSON line: timestamp (s), IMU gyro (rad/s, body FRD) and accelerometer
(specific force, m/s^2, body FRD), NED position (m from home) and velocity (m/s), attitude (roll,
pitch, yaw, rad). The physics' timestamp is the firmware's clock: the firmware runs exactly as fast
as this process answers, so the physics decides the pace.

Motors 1-4 are ArduCopter's X quad (1 front right, 2 rear left, 3 front left, 4 rear right), as
`sim/jsbsim/aircraft/quad450` places them; PWM 1000-2000 is a motor command 0-1.

The pace:
- free-running: frames at `speedup` times the wall clock (the firmware's own `--speedup` is set high
  so that it never waits on its own);
- lockstep (`--lockstep`): the companion connects to this process (`--serve`), which forwards its
  link to the firmware's TCP port both ways. While the vehicle is armed in a guided mode and the
  companion has sent attitude targets, physics time runs in frames of the control period, each
  released by the next SET_ATTITUDE_TARGET (or after `timeout_s` of wall time): the firmware and
  the physics wait for the companion, as our SITL does (`sim.clock`).
- deterministic lockstep: a companion that answers frame markers (`autopilot.link.lockstep`, `fly
  --lockstep`) steps the whole session, from the firmware's first frame on. Physics runs one frame
  of the control period, the router sends the companion everything the firmware said up to there
  and a marker, and the next frame runs only when the companion has answered it (or after
  FRAME_TIMEOUT_S of wall time, counted). What the companion does then depends on the firmware's
  telemetry only, never on the wall clock; the firmware's own boot still varies by a few ms from run
  to run (its threads), so two flights differ by centimetres (docs/firmware_on_our_physics.md). A
  companion that does not answer the first marker within FIRST_ANSWER_S gets the rules above.

    python -m sim.json_backend --instance 3 --wind-north 2 --lockstep --serve tcpin:127.0.0.1:5800
"""

from __future__ import annotations

import argparse
import json
import select
import socket
import struct
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from autopilot.link import mavlink
from autopilot.link.codec import MavCodec
from autopilot.link.lockstep import MARKER_COMPONENT, is_answer, marker
from autopilot.link.modes import GUIDED_MODES
from autopilot.vocabulary import QUAD_DT_S
from sim.clock import released_end_s
from sim.quadrotor_fdm import QuadrotorFdm, QuadrotorParams, WindSettings

SERVO_16 = struct.Struct("<HHI16H")  # magic 18458: frame rate, frame count, 16 PWM
SERVO_32 = struct.Struct("<HHI32H")  # magic 29569: 32 PWM
MAGIC = {18458: SERVO_16, 29569: SERVO_32}
PWM_MIN, PWM_MAX = 1000.0, 2000.0
RECV_TIMEOUT_S = 0.5
# physics frames per second: ArduCopter's 400 Hz loop wants gyro samples at 1.8 times its rate at
# least ("PreArm: Gyro 0 rate 400Hz < loop ratex1.8"), and each frame is one gyro sample
PHYSICS_RATE_HZ = 800.0
STAMP_TOL_S = 0.005  # a stamp mapped to physics time may be this far ahead (ms rounding, the offset's error)
FIRST_ANSWER_S = 1.0  # wall time a new session's first frame waits for the companion's answer to its marker
FRAME_TIMEOUT_S = 2.0  # wall time a deterministic frame waits for its answer before it runs anyway (counted)


def physics_port(instance: int) -> int:
    """The UDP port the firmware sends its servo packets to (9002 + 10 N)."""
    return 9002 + 10 * instance


def motor_commands(pwm) -> np.ndarray:
    """ArduCopter's first four outputs (PWM, us) as motor commands in [0, 1]."""
    span = PWM_MAX - PWM_MIN
    return np.array([min(max((float(p) - PWM_MIN) / span, 0.0), 1.0) for p in pwm[:4]])  # (np.clip: 4x slower)


_SENSOR_LINE = (
    '{"timestamp":%.6f,"imu":{"gyro":[%.7f,%.7f,%.7f],"accel_body":[%.7f,%.7f,%.7f]},'
    '"position":[%.7f,%.7f,%.7f],"attitude":[%.7f,%.7f,%.7f],"velocity":[%.7f,%.7f,%.7f]}\n'
)  # no space before a "[": ArduPilot's sscanf wants none


def sensor_line(truth) -> bytes:
    """The JSON line ArduPilot's JSON backend parses, from the physics' truth (a format string: 800 of
    them a second, json.dumps was a third of this process's time)."""
    vectors = (truth.body_rates_radps, truth.specific_force_body_mps2, truth.position_ned_m, truth.euler_rad)
    values = np.concatenate((*vectors, truth.velocity_ned_mps)).tolist()
    return (_SENSOR_LINE % (float(truth.time_s), *values)).encode()


@dataclass
class Gate:
    """Lockstep: how far physics time may run. `limit_s` None: free (paced by the wall clock)."""

    enabled: bool = False
    frame_s: float = QUAD_DT_S
    timeout_s: float = 1.0
    engaged: bool = False  # armed, guided, and attitude targets have started
    limit_s: float | None = None
    targets: int = 0
    cond: threading.Condition = field(default_factory=threading.Condition)
    # deterministic frames (a companion that answers markers)
    frames: bool = False  # this session's companion answers the markers: every frame waits for its answer
    first: bool = False  # a session has begun: its first frame waits FIRST_ANSWER_S for an answer
    held_s: float | None = None  # physics holds here until the marker of this time is answered
    on_hold: Callable[[], None] | None = None  # wakes the router to send the marker
    answered: int = 0  # frames answered this session
    unanswered: int = 0  # frames run after FRAME_TIMEOUT_S without an answer (the flight is no longer deterministic)

    def begin_session(self) -> None:
        """A companion connected: the first frame holds for its answer."""
        with self.cond:
            self.frames, self.first, self.held_s, self.limit_s = False, self.enabled, None, None
            self.answered = self.unanswered = 0
            self.cond.notify_all()

    def end_session(self) -> None:
        with self.cond:
            self.frames = self.first = False
            self.held_s, self.limit_s = None, None
            self.cond.notify_all()

    def holds(self) -> bool:
        return self.engaged or self.frames or self.first

    def answer(self, physics_s: float) -> None:
        """The companion answered the marker of `physics_s`: the next frame runs."""
        with self.cond:
            if self.held_s is None or abs(physics_s - self.held_s) > 1e-9:
                return  # not the marker physics holds at
            self.frames, self.first = True, False
            self.limit_s, self.held_s = self.held_s + self.frame_s, None
            self.answered += 1
            self.cond.notify_all()

    def vehicle_state(self, armed: bool, guided: bool) -> None:
        with self.cond:
            engaged = self.enabled and armed and guided and self.targets > 0
            if not (armed and guided):
                self.targets = 0
            if engaged != self.engaged:
                self.engaged = engaged
                self.limit_s = None
                self.cond.notify_all()

    def target(self, physics_s: float, attitude: bool = True, answers_s: float | None = None) -> None:
        """A companion's target at physics time `physics_s`, answering the state of physics time
        `answers_s` (its stamp; None: unknown): an attitude target, or a position target (a hold among
        attitude targets releases its frame like them). It releases time as in our SITL
        (`sim.clock.released_end_s`): a resend cannot run physics ahead of what the companion saw."""
        with self.cond:
            if self.frames:
                return  # deterministic frames: the answers to the markers release time
            if attitude:
                self.targets += 1
            elif self.targets == 0:
                return
            if self.engaged:
                end_s = released_end_s(physics_s, answers_s, self.frame_s, STAMP_TOL_S)
                self.limit_s = max(self.limit_s or 0.0, end_s)
                self.cond.notify_all()

    def wait(self, physics_s: float) -> None:
        """Block while lockstep holds physics time at `physics_s` (at most `timeout_s` of wall time)."""
        with self.cond:
            if self.frames or self.first:
                self._wait_for_answer(physics_s)
                return
            if not self.engaged:
                return
            if self.limit_s is None:
                self.limit_s = physics_s + self.frame_s
            deadline = time.monotonic() + self.timeout_s
            while self.engaged and physics_s >= self.limit_s - 1e-9:
                left = deadline - time.monotonic()
                if left <= 0:
                    self.limit_s = physics_s + self.frame_s  # the companion is silent: run a frame anyway
                    return
                self.cond.wait(left)

    def _wait_for_answer(self, physics_s: float) -> None:
        """Deterministic frames: at a frame's end, hold until the companion answers its marker."""
        if self.limit_s is not None and physics_s < self.limit_s - 1e-9:
            return  # within the frame released
        self.held_s = physics_s
        if self.on_hold is not None:
            self.on_hold()
        deadline = time.monotonic() + (FRAME_TIMEOUT_S if self.frames else FIRST_ANSWER_S)
        while self.held_s is not None and (self.frames or self.first):
            left = deadline - time.monotonic()
            if left <= 0:
                if self.frames:
                    self.unanswered += 1
                    self.limit_s = physics_s + self.frame_s  # the companion is silent: run a frame anyway
                self.first, self.held_s = False, None  # no answer to the first marker: the target rules
                return
            self.cond.wait(left)


class JsonPhysics:
    """Answers the firmware's servo packets with our JSBSim quadrotor's state."""

    def __init__(self, fdm: QuadrotorFdm, port: int, speedup: float, gate: Gate) -> None:
        self.fdm, self.speedup, self.gate = fdm, speedup, gate
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(RECV_TIMEOUT_S)
        self.frames, self.duplicates, self.last_count = 0, 0, None
        self.last_reply: bytes | None = None
        self.stop = threading.Event()

    def run(self) -> None:
        wall0, sim0 = time.monotonic(), self.fdm.time_s
        while not self.stop.is_set():
            try:
                data, addr = self.sock.recvfrom(1024)
            except TimeoutError:
                continue
            except OSError:
                if self.stop.is_set():
                    return  # closed: the end
                raise
            if len(data) < 2 or (layout := MAGIC.get(struct.unpack_from("<H", data)[0])) is None:
                continue  # not a servo packet
            if len(data) != layout.size:
                continue
            _, _, count, *pwm = layout.unpack(data)
            if count == self.last_count and self.last_reply is not None:
                self.duplicates += 1  # the firmware resent (it heard nothing for 1 s): answer again, no step
                self.sock.sendto(self.last_reply, addr)
                continue
            if self.last_count is not None and count < self.last_count:
                wall0, sim0 = time.monotonic(), self.fdm.time_s  # the firmware restarted: keep our time
            self.last_count = count
            if self.gate.holds():
                self.gate.wait(self.fdm.time_s)
                wall0, sim0 = time.monotonic(), self.fdm.time_s
            elif self.speedup > 0:
                ahead = (self.fdm.time_s - sim0) / self.speedup - (time.monotonic() - wall0)
                if ahead > 0.002:
                    time.sleep(ahead)  # pacing the clock against the wall, not waiting on a condition
                elif ahead < -0.5:
                    wall0, sim0 = time.monotonic(), self.fdm.time_s  # cannot keep up: rebase
            self.fdm.step(motor_commands(pwm))
            self.frames += 1
            self.last_reply = sensor_line(self.fdm.truth())
            self.sock.sendto(self.last_reply, addr)

    def close(self) -> None:
        self.stop.set()
        self.sock.close()


class FirmwareClock:
    """The firmware's time_boot_ms as physics time: the firmware's clock is the physics' timestamps
    from its boot, so the two differ by a constant, learned from the vehicle's stamped messages as
    they pass (physics time then is never earlier than the message's own: the smallest difference)."""

    RESTART_S = 1.0  # a difference this far off: the firmware (or its clock) started again

    def __init__(self) -> None:
        self.offset_s: float | None = None

    def heard(self, time_boot_ms: int, physics_s: float) -> None:
        offset_s = physics_s - time_boot_ms / 1000.0
        if self.offset_s is None or abs(offset_s - self.offset_s) > self.RESTART_S:
            self.offset_s = offset_s
        else:
            self.offset_s = min(self.offset_s, offset_s)

    def physics_s(self, time_boot_ms: int) -> float | None:
        """The physics time of a firmware stamp (None: no stamp, or nothing heard yet)."""
        if self.offset_s is None or time_boot_ms <= 0:
            return None
        return time_boot_ms / 1000.0 + self.offset_s


class LockstepRouter:
    """The companion's link to the firmware through this process: bytes both ways unchanged, read
    on the way for the gate (SET_ATTITUDE_TARGET and its stamp, the answers to the frame markers
    from the companion; HEARTBEAT and the firmware's clock from the vehicle), and the frame markers
    added (deterministic lockstep: after everything the firmware said up to the frame's end)."""

    def __init__(self, listen_port: int, firmware_port: int, gate: Gate, physics: JsonPhysics) -> None:
        self.gate, self.physics, self.firmware_port = gate, physics, firmware_port
        self.server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.server.bind(("127.0.0.1", listen_port))
        self.server.listen(1)
        self.port = self.server.getsockname()[1]
        self.stop = threading.Event()
        self._wake_r, self._wake_w = socket.socketpair()  # the physics thread's "held": send the marker
        self._wake_r.setblocking(False)
        gate.on_hold = lambda: self._wake_w.send(b"h")
        self._markers = MavCodec(source=(1, MARKER_COMPONENT))

    def run(self) -> None:
        while not self.stop.is_set():
            readable, _, _ = select.select([self.server], [], [], 0.2)
            if not readable:
                continue
            client, _ = self.server.accept()
            firmware = socket.create_connection(("127.0.0.1", self.firmware_port))
            for s in (client, firmware):
                s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self.gate.begin_session()
            try:
                self._pump(client, firmware)
            finally:
                self.gate.end_session()
                print(
                    f"json_backend: session ended: {self.gate.answered} frames answered, "
                    f"{self.gate.unanswered} run without an answer, {self.physics.duplicates} servo packets resent",
                    file=sys.stderr,
                    flush=True,
                )
                client.close()
                firmware.close()

    def _pump(self, client: socket.socket, firmware: socket.socket) -> None:
        up, down = MavCodec(), MavCodec()  # read only, without a key: a signed frame is read unchecked
        clock = FirmwareClock()
        marked_s: float | None = None  # the latest marker's physics time

        held_back: list[bytes] = []  # deterministic frames: what the firmware says waits for the frame's end

        def downlink(data: bytes) -> None:
            if self.gate.frames or self.gate.first:
                held_back.append(data)  # the companion must not act while physics runs
            else:
                client.sendall(b"".join(held_back) + data)
                held_back.clear()
            if self.gate.frames:
                return  # the markers pace this session: the vehicle's HEARTBEAT and clock are not needed
            for msg in down.decode(data):
                if msg.get_srcComponent() != 1:
                    continue
                if msg.get_type() in ("ATTITUDE", "LOCAL_POSITION_NED"):
                    clock.heard(msg.time_boot_ms, self.physics.fdm.time_s)
                if msg.get_type() == "HEARTBEAT":
                    armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
                    self.gate.vehicle_state(armed, msg.custom_mode in GUIDED_MODES)

        while not self.stop.is_set():
            readable, _, _ = select.select([client, firmware, self._wake_r], [], [], 0.2)
            if self._wake_r in readable:
                while True:
                    try:
                        self._wake_r.recv(4096)
                    except BlockingIOError:
                        break
                held_s = self.gate.held_s
                if held_s is not None and held_s != marked_s:
                    # the firmware is waiting for its next physics frame: all it said up to here is in
                    # its socket; pass it on, then the marker
                    firmware.setblocking(False)
                    try:
                        while data := firmware.recv(65536):
                            downlink(data)
                    except BlockingIOError:
                        pass
                    finally:
                        firmware.setblocking(True)
                    client.sendall(b"".join(held_back) + self._markers.encode(marker(self._markers, held_s)))
                    held_back.clear()
                    marked_s = held_s
                continue  # the sockets again (what the firmware said is passed on already)
            for sock in readable:
                data = sock.recv(65536)
                if not data:
                    return
                if sock is client:
                    firmware.sendall(data)
                    for msg in up.decode(data):
                        kind = msg.get_type()
                        if kind in ("SET_ATTITUDE_TARGET", "SET_POSITION_TARGET_LOCAL_NED"):
                            answers_s = clock.physics_s(msg.time_boot_ms)  # the state it answers
                            self.gate.target(self.physics.fdm.time_s, kind == "SET_ATTITUDE_TARGET", answers_s)
                        elif marked_s is not None and is_answer(msg, marked_s):
                            self.gate.answer(marked_s)
                else:
                    downlink(data)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sim.json_backend", description=__doc__.split("\n\n")[0])
    ap.add_argument("--instance", type=int, default=0, help="ArduCopter SITL instance N (UDP 9002 + 10 N)")
    ap.add_argument("--speedup", type=float, default=1.0, help="free-running pace, times the wall clock")
    ap.add_argument("--lockstep", action="store_true", help="physics time released by the companion's targets")
    ap.add_argument(
        "--serve", type=int, default=None, metavar="PORT", help="TCP port the companion connects to (0: any free one)"
    )
    ap.add_argument("--wind-north", type=float, default=0.0, help="steady wind towards north (m/s)")
    ap.add_argument("--wind-east", type=float, default=0.0, help="steady wind towards east (m/s)")
    ap.add_argument("--gust-std", type=float, default=0.0, help="gusts' standard deviation per axis (m/s)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    wind = WindSettings(north_mps=args.wind_north, east_mps=args.wind_east, gust_std_mps=args.gust_std)
    fdm = QuadrotorFdm(QuadrotorParams(rate_hz=PHYSICS_RATE_HZ), wind, seed=args.seed)
    gate = Gate(enabled=args.lockstep)
    physics = JsonPhysics(fdm, physics_port(args.instance), args.speedup, gate)
    threads = [threading.Thread(target=physics.run, daemon=True)]
    router = None
    if args.lockstep or args.serve is not None:
        router = LockstepRouter(args.serve or 0, 5760 + 10 * args.instance, gate, physics)
        threads.append(threading.Thread(target=router.run, daemon=True))
    for t in threads:
        t.start()
    print(json.dumps({"physics_port": physics_port(args.instance), "serving": router.port if router else None}))
    sys.stdout.flush()
    try:
        while True:
            time.sleep(3600)  # the threads do the work until SIGTERM / SIGINT
    except KeyboardInterrupt:
        pass
    finally:
        physics.close()
        if router is not None:
            router.stop.set()
    return 0


if __name__ == "__main__":
    sys.exit(main())
