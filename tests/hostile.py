"""The fuzz proxy, the same for both vehicles: a UDP hop between the vehicle and the companion that
forwards both ways and injects hostile frames into the companion's stream from the vehicle's address."""

from __future__ import annotations

import os
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402


def hostile_frames(seed: int, n: int, now_ms=lambda: 0):
    """`n` hostile byte strings: garbage, frames with a bad CRC, truncated frames, the vehicle's own
    message types spoofed as system 1 with NaN, inf and out-of-range fields (ATTITUDE,
    LOCAL_POSITION_NED, HOME_POSITION, GLOBAL_POSITION_INT, EXTENDED_SYS_STATE enums, PARAM_VALUE,
    STATUSTEXT that is not text), huge-but-finite ones stamped with the vehicle's own time (`now_ms()`,
    the latest time_boot_ms it sent: a position 100 km away, ground truth at 3.4e38 m/s or 300 m off,
    a clock at 2^32 - 1 ms), and other systems' messages and commands for the companion. (Valid
    plausible messages spoofed as the vehicle are not hostile input a companion can tell apart without
    signing, so they are left out.)"""
    import random

    rnd = random.Random(seed)
    spoof = mavutil.mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    bad = [float("nan"), float("inf"), float("-inf"), 1e30, -1e30]
    huge = 3.4e38  # float32's largest: finite
    while n > 0:
        kind = rnd.randrange(15)
        other = mavutil.mavlink.MAVLink(None, srcSystem=rnd.randrange(2, 255), srcComponent=rnd.randrange(256))
        b = rnd.choice(bad)
        if kind == 0:
            frame = bytes(rnd.randrange(256) for _ in range(rnd.randrange(1, 280)))
        elif kind == 1:
            msg = spoof.attitude_encode(rnd.randrange(2**32), b, b, b, b, b, b)
            frame = msg.pack(spoof)
        elif kind == 2:
            msg = spoof.local_position_ned_encode(rnd.randrange(2**32), b, b, b, b, b, b)
            frame = msg.pack(spoof)
        elif kind == 3:
            lat = rnd.choice([2**31 - 1, -(2**31), 91 * 10**7])
            frame = spoof.home_position_encode(lat, lat, 0, b, b, b, [b, b, b, b], b, b, b).pack(spoof)
        elif kind == 4:  # other systems: repositions and missions for the companion
            frame = other.command_int_encode(1, 191, 6, 192, 0, 0, -1, 0, 0, 0, 473977420, 85455940, b).pack(other)
        elif kind == 5:
            frame = other.mission_count_encode(1, 191, rnd.randrange(65536), 0).pack(other)
        elif kind == 8:  # text that is not text
            raw = bytes(rnd.randrange(256) for _ in range(50))
            frame = spoof.statustext_encode(rnd.randrange(256), raw).pack(spoof)
        elif kind == 9:  # enums out of their range
            frame = spoof.extended_sys_state_encode(rnd.randrange(5, 256), rnd.randrange(5, 256)).pack(spoof)
        elif kind == 10:  # a parameter that is not a number
            name = rnd.choice([b"FENCE_ENABLE", b"FENCE_TYPE", b"FENCE_ACTION", b"ATC_ANG_RLL_P"])
            frame = spoof.param_value_encode(name, b, 9, 900, rnd.randrange(900)).pack(spoof)
        elif kind == 11:
            v = rnd.choice([2**31 - 1, -(2**31)])
            frame = spoof.global_position_int_encode(rnd.randrange(2**32), v, v, v, v, 32767, -32768, 32767, 65535)
            frame = frame.pack(spoof)
        elif kind == 12:  # huge but finite, within the fields' limits, at the vehicle's own time
            t = now_ms() + rnd.randrange(1, 20)
            x = rnd.choice([99_996.0, -99_996.0, 50.0])
            frame = spoof.local_position_ned_encode(t, x, -x, -2.0, 0.9, -0.9, 0.0).pack(spoof)
        elif kind == 13:  # ground truth that is no truth: at 3.4e38 m/s, or 300 m away
            lat = rnd.choice([473977420, 474004420])
            v = rnd.choice([huge, 0.5])
            frame = spoof.sim_state_encode(1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, v, v, 0, lat, 85455940)
            frame = frame.pack(spoof)
        elif kind == 14:  # a clock at its end, again and again
            frame = spoof.attitude_encode(2**32 - 1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0).pack(spoof)
        else:  # a valid frame, corrupted (CRC) or cut short
            frame = bytearray(spoof.attitude_encode(0, 0.1, 0.1, 0, 0, 0, 0).pack(spoof))
            if kind == 6:
                frame[rnd.randrange(len(frame))] ^= 1 + rnd.randrange(255)  # a bad CRC
            else:
                frame = frame[: rnd.randrange(1, len(frame))]
            frame = bytes(frame)
        yield frame
        n -= 1


class HostileLink:
    """A UDP hop between our SITL (udpout to `vehicle_port`) and the companion (udpin on
    `companion_port`), forwarding both ways, that injects hostile frames into the companion's
    stream from the vehicle's address: what a broken radio or an attacker on the vehicle's side of
    the link would deliver, garbage and bad CRCs included (nothing in between filters it)."""

    def __init__(self, companion_port: int, frames: int = 100_000) -> None:
        import socket
        import threading

        self.companion = ("127.0.0.1", companion_port)
        self.from_vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.from_vehicle.bind(("127.0.0.1", 0))
        self.vehicle_port = self.from_vehicle.getsockname()[1]
        self.to_companion = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.to_companion.bind(("127.0.0.1", 0))
        self.vehicle = None
        self.armed = threading.Event()  # the companion sent MAV_CMD_COMPONENT_ARM_DISARM
        self.stop = threading.Event()
        self.frames, self.sent, self.finished_wall_s = frames, 0, None
        self.vehicle_ms = 0  # the latest time_boot_ms the vehicle sent (what spoofs stamp themselves with)
        self._parser = mavutil.mavlink.MAVLink(None)
        self._parser.robust_parsing = True
        self._vehicle_parser = mavutil.mavlink.MAVLink(None)
        self._vehicle_parser.robust_parsing = True
        self._threads = [threading.Thread(target=self._forward, daemon=True)]
        self._threads.append(threading.Thread(target=self._inject, daemon=True))

    def __enter__(self):
        for t in self._threads:
            t.start()
        return self

    def __exit__(self, *exc):
        self.stop.set()
        for t in self._threads:
            t.join(timeout=10)
        self.from_vehicle.close()
        self.to_companion.close()

    def _forward(self) -> None:
        import select

        while not self.stop.is_set():
            readable, _, _ = select.select([self.from_vehicle, self.to_companion], [], [], 0.1)
            for sock in readable:
                data, addr = sock.recvfrom(65536)
                if sock is self.from_vehicle:
                    self.vehicle = addr
                    self.to_companion.sendto(data, self.companion)
                    for msg in self._vehicle_parser.parse_buffer(data) or []:
                        if msg.get_type() == "LOCAL_POSITION_NED":
                            self.vehicle_ms = msg.time_boot_ms
                elif self.vehicle is not None:
                    self.from_vehicle.sendto(data, self.vehicle)
                    for msg in self._parser.parse_buffer(data) or []:
                        if msg.get_type() == "COMMAND_LONG" and msg.command == 400 and msg.param1 == 1:
                            self.armed.set()

    def _inject(self, rate_hz: float = 4000.0) -> None:
        """`frames` frames from arming on, at most `rate_hz` (a fast telemetry radio's worth)."""
        if not self.armed.wait(timeout=120):
            return
        t0 = time.monotonic()
        for frame in hostile_frames(7, self.frames, lambda: self.vehicle_ms):
            if self.stop.is_set():
                return
            self.to_companion.sendto(frame, self.companion)
            self.sent += 1
            if self.sent % 100 == 0 and (ahead := t0 + self.sent / rate_hz - time.monotonic()) > 0:
                time.sleep(ahead)  # pacing a link's bandwidth, not waiting for a condition
        self.finished_wall_s = time.time()
