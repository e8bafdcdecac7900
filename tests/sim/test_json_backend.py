"""Our physics for ArduPilot's JSON backend (`sim.json_backend`), without the firmware: the packet and
line formats, the lockstep gate, and the physics answering servo packets over a real UDP socket."""

import json
import re
import socket
import threading
import time

import numpy as np
import pytest

from sim.json_backend import (
    PHYSICS_RATE_HZ,
    SERVO_16,
    FirmwareClock,
    Gate,
    JsonPhysics,
    motor_commands,
    sensor_line,
)
from sim.quadrotor_fdm import QuadrotorFdm, QuadrotorParams

# what ArduPilot's SIM_JSON.cpp reads: the key, then two characters (`":`), then `[%f, %f, %f]`
ARDUPILOT_VECTOR = re.compile(r'"(gyro|accel_body|position|attitude|velocity)":\[(-?[0-9.e+-]+,){2}-?[0-9.e+-]+\]')


def test_pwm_1000_to_2000_is_a_motor_command_0_to_1_clipped():
    pwm = [1000, 1500, 2000, 2200] + [0] * 12
    assert motor_commands(pwm).tolist() == [0.0, 0.5, 1.0, 1.0]
    assert motor_commands([900, 1250, 1750, 1000]).tolist() == [0.0, 0.25, 0.75, 0.0]


def test_the_sensor_line_is_one_json_line_as_ardupilots_parser_reads_it():
    fdm = QuadrotorFdm(QuadrotorParams(rate_hz=PHYSICS_RATE_HZ))
    line = sensor_line(fdm.truth())
    assert line.endswith(b"\n") and line.count(b"\n") == 1
    text = line.decode()
    assert sorted(m.group(1) for m in ARDUPILOT_VECTOR.finditer(text)) == sorted(
        ["gyro", "accel_body", "position", "attitude", "velocity"]
    )
    msg = json.loads(text)
    assert msg["imu"]["accel_body"][2] == pytest.approx(-9.8, abs=0.05)  # resting on the ground: -g along z


def test_the_gate_holds_physics_until_a_target_and_lets_it_run_when_disengaged():
    gate = Gate(enabled=True, timeout_s=5.0)
    t0 = time.monotonic()
    gate.wait(0.0)  # not engaged: no wait
    assert time.monotonic() - t0 < 0.1
    gate.target(0.0, attitude=False)  # a position target before any attitude target: not a start
    gate.vehicle_state(armed=True, guided=True)
    assert not gate.engaged
    gate.target(0.0)
    gate.vehicle_state(armed=True, guided=True)
    assert gate.engaged
    gate.wait(0.0)  # the first frame [0, 0.04) is released
    done = threading.Event()

    def frame():
        gate.wait(0.04)
        done.set()

    waiter = threading.Thread(target=frame)
    waiter.start()
    assert not done.wait(0.2)  # held at 0.04 s of physics time
    gate.target(0.04)
    assert done.wait(2.0)
    waiter.join()
    gate.vehicle_state(armed=False, guided=True)  # disarmed: free again, the targets forgotten
    assert not gate.engaged and gate.targets == 0


def test_the_gate_runs_a_frame_anyway_after_its_timeout():
    gate = Gate(enabled=True, timeout_s=0.2)
    gate.target(0.0)
    gate.vehicle_state(armed=True, guided=True)
    gate.wait(0.0)
    t0 = time.monotonic()
    gate.wait(0.04)  # no target comes
    assert 0.15 <= time.monotonic() - t0 < 2.0
    assert gate.limit_s == pytest.approx(0.08)


def test_the_gate_releases_a_resend_of_an_answered_state_once():
    gate = Gate(enabled=True, timeout_s=5.0)
    gate.target(0.0, answers_s=0.0)
    gate.vehicle_state(armed=True, guided=True)
    gate.target(0.0, answers_s=0.0)
    assert gate.limit_s == pytest.approx(0.04)
    gate.target(0.04, answers_s=0.0)  # resent: the state at 0.04 may be lost, one more frame
    assert gate.limit_s == pytest.approx(0.08)
    gate.target(0.08, answers_s=0.0)  # resent again while telemetry is late: physics stays
    assert gate.limit_s == pytest.approx(0.08)
    gate.target(0.08, answers_s=0.08)
    assert gate.limit_s == pytest.approx(0.12)
    gate.target(0.12)  # no stamp known: a frame from now, as before stamps
    assert gate.limit_s == pytest.approx(0.16)


def test_the_firmware_clock_maps_its_stamps_to_physics_time_and_follows_a_restart():
    clock = FirmwareClock()
    assert clock.physics_s(1000) is None  # nothing heard yet
    clock.heard(1000, 13.003)  # the router read it 3 ms of physics after the firmware wrote it
    clock.heard(1040, 13.040)
    assert clock.physics_s(2000) == pytest.approx(14.0)
    assert clock.physics_s(0) is None  # unstamped
    clock.heard(40, 20.04)  # booted again
    assert clock.physics_s(1000) == pytest.approx(21.0)


def test_the_physics_answers_each_servo_packet_with_one_step_and_a_resent_one_without():
    fdm = QuadrotorFdm(QuadrotorParams(rate_hz=PHYSICS_RATE_HZ))
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    physics = JsonPhysics(fdm, port, speedup=0.0, gate=Gate())  # speedup 0: as fast as asked
    worker = threading.Thread(target=physics.run, daemon=True)
    worker.start()
    firmware = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    firmware.settimeout(5.0)
    try:
        replies = []
        for count in (1, 2, 2, 3):  # the third is a resend of frame 2
            pwm = [1600] * 4 + [0] * 12
            firmware.sendto(SERVO_16.pack(18458, 400, count, *pwm), ("127.0.0.1", port))
            replies.append(json.loads(firmware.recvfrom(65536)[0]))
        firmware.sendto(b"not a servo packet", ("127.0.0.1", port))  # ignored
        stamps = [r["timestamp"] for r in replies]
        assert stamps[2] == stamps[1]  # the resend got the same answer
        assert np.diff([stamps[0], stamps[1], stamps[3]]) == pytest.approx([1 / PHYSICS_RATE_HZ] * 2, abs=1e-6)
        assert physics.frames == 3 and physics.duplicates == 1
    finally:
        physics.close()
        firmware.close()
        worker.join(timeout=5)
