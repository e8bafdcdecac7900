"""Commands over a real loopback socket: two at once of the same id cannot take each other's
COMMAND_ACK (it names only the command it answers), and a slowed stream is asked for again."""

import asyncio
import random

import pytest

from autopilot.link import mavlink
from autopilot.vehicle import CommandRefused
from tests.autopilot.vehicle.peer import Autopilot


def accept_attitude_only(msg) -> int:
    """SET_MESSAGE_INTERVAL accepted for ATTITUDE, denied for any other message."""
    ok = msg.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL and int(msg.param1) == mavlink.MAVLINK_MSG_ID_ATTITUDE
    return mavlink.MAV_RESULT_ACCEPTED if ok else mavlink.MAV_RESULT_DENIED


def test_two_concurrent_commands_of_one_id_each_get_their_own_ack():
    async def main():
        async with Autopilot(accept_attitude_only) as autopilot:
            vehicle = await autopilot.vehicle()
            try:
                return await asyncio.gather(
                    vehicle.set_message_interval("ATTITUDE", 50),
                    vehicle.set_message_interval("HOME_POSITION", 1),
                    return_exceptions=True,
                ), autopilot.commands
            finally:
                await vehicle.close()

    (attitude, home), heard = asyncio.run(asyncio.wait_for(main(), 20))
    assert attitude is None  # accepted
    # refused, as the autopilot answered it: never credited with the ATTITUDE request's acceptance
    assert isinstance(home, CommandRefused) and "DENIED" in str(home)
    # one request each, none resent for a lost answer: the second was sent after the first's ACK
    assert [int(m.param1) for m in heard] == [mavlink.MAVLINK_MSG_ID_ATTITUDE, mavlink.MAVLINK_MSG_ID_HOME_POSITION]


def test_a_slowed_stream_is_asked_for_again_and_a_kept_one_is_not():
    """StreamKeeper: LOCAL_POSITION_NED slowed to 4 Hz after 2 s is asked for again once (not
    within retry_s), ATTITUDE at its rate throughout is not; another system's messages do not count.
    It is asked for as soon as one frame is 2.5 periods late (0.1 s), not after its rate over the
    1 s window has fallen (0.24 s): at 4 Hz the state would go stale first."""

    async def main():
        async with Autopilot(lambda msg: mavlink.MAV_RESULT_ACCEPTED, ack_delay_s=0.0) as autopilot:
            vehicle = await autopilot.vehicle()
            try:
                await vehicle.streams.keep({"ATTITUDE": 25.0, "LOCAL_POSITION_NED": 25.0})
                asked_before = len(autopilot.commands)
                mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
                other = mavlink.MAVLink(None, srcSystem=2, srcComponent=1)

                def heard(sender, msg):
                    msg.pack(sender)  # as from the wire: its header names the sender
                    vehicle._dispatch(msg)

                for k in range(100):  # 4 s of vehicle time
                    t_ms = 40 * k
                    heard(mav, mav.attitude_encode(t_ms, 0, 0, 0, 0, 0, 0))
                    if t_ms < 2000 or k % 6 == 0:
                        heard(mav, mav.local_position_ned_encode(t_ms, 0, 0, 0, 0, 0, 0))
                    heard(other, other.local_position_ned_encode(t_ms + 1, 0, 0, 0, 0, 0, 0))
                    if t_ms >= 1000:  # once a window of data is in (the flight checks from takeoff on)
                        vehicle.streams.check(t_ms / 1000.0)
                    await asyncio.sleep(0)
                await asyncio.sleep(0.3)  # the re-request's round trip
                return autopilot.commands[asked_before:], vehicle.streams.rerequests, vehicle.streams._asked_s
            finally:
                await vehicle.close()

    again, rerequests, asked_s = asyncio.run(asyncio.wait_for(main(), 20))
    assert rerequests == 1
    # the last 25 Hz frame at 1.96 s, the next at 2.16: more than 0.1 s late at the check of 2.08 s
    assert asked_s == {"LOCAL_POSITION_NED": pytest.approx(2.08)}
    assert [(int(m.param1), m.param2) for m in again] == [
        (mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, pytest.approx(40_000))
    ]


def test_injected_frames_neither_fill_a_streams_window_nor_keep_a_dead_stream_alive():
    """Frames of the vehicle's own system with stamps of their own (a hostile hop, unsigned): stamps
    in the past, 10-60 s ahead at random (the vehicle's clock refuses the jumps: they do not run on
    like a clock) or repeating the stream's last real one do not count. ATTITUDE
    at 25 Hz among them measures 25 Hz and is not asked for again; LOCAL_POSITION_NED, dead after
    2 s while such frames keep coming, is asked for again as late."""

    async def main():
        async with Autopilot(lambda msg: mavlink.MAV_RESULT_ACCEPTED, ack_delay_s=0.0) as autopilot:
            vehicle = await autopilot.vehicle()
            try:
                await vehicle.streams.keep({"ATTITUDE": 25.0, "LOCAL_POSITION_NED": 25.0})
                mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
                rng = random.Random(0)

                def heard(msg):
                    msg.pack(mav)
                    vehicle._dispatch(msg)

                rates = []
                for k in range(100):  # 4 s of vehicle time
                    t_ms = 40 * k
                    heard(mav.attitude_encode(t_ms, 0, 0, 0, 0, 0, 0))
                    if t_ms < 2000:
                        heard(mav.local_position_ned_encode(t_ms, 0, 0, 0, 0, 0, 0))
                    if k >= 25:  # from 1 s on (the vehicle's clock runs on the real ones)
                        ahead_ms = t_ms + rng.randint(10_000, 60_000)
                        for fake_ms in (t_ms - 500, ahead_ms, t_ms):  # past, far ahead, repeated
                            heard(mav.attitude_encode(fake_ms, 0, 0, 0, 0, 0, 0))
                        for fake_ms in (t_ms - 500, ahead_ms, min(t_ms, 1960)):  # the last real one repeated
                            heard(mav.local_position_ned_encode(fake_ms, 0, 0, 0, 0, 0, 0))
                    if t_ms >= 1000:
                        rates.append(vehicle.streams.rate_hz("ATTITUDE", t_ms / 1000.0))
                        vehicle.streams.check(t_ms / 1000.0)
                    await asyncio.sleep(0)
                return rates, dict(vehicle.streams._asked_s)
            finally:
                await vehicle.close()

    rates, asked_s = asyncio.run(asyncio.wait_for(main(), 20))
    assert all(24 <= r <= 26 for r in rates), rates  # 25 Hz (+-1: a frame on the window's edge)
    assert set(asked_s) == {"LOCAL_POSITION_NED"}  # late from 2.08 s on; ATTITUDE never


def test_a_statustext_with_escape_sequences_prints_escaped(capsys):
    """Text from the link is data: the vehicle's STATUSTEXT reaches the console (the command line's
    handler) with its control bytes shown escaped, never as terminal control."""
    import logging

    from autopilot.cli import console_log

    async def main():
        async with Autopilot(lambda msg: mavlink.MAV_RESULT_ACCEPTED) as autopilot:
            vehicle = await autopilot.vehicle()
            try:
                heard = vehicle.telemetry.listen(("STATUSTEXT",))
                hostile = b"PreArm: \x1b[2J\x1b[31mred\x07\x00\x00"
                autopilot.link.send(autopilot.link.codec.mav.statustext_encode(mavlink.MAV_SEVERITY_WARNING, hostile))
                await asyncio.wait_for(heard.get(), 5)
                return vehicle.status.last_statustext
            finally:
                await vehicle.close()

    console_log()
    try:
        text = asyncio.run(asyncio.wait_for(main(), 20))
    finally:
        logger = logging.getLogger("autopilot")
        for h in [h for h in logger.handlers if getattr(h, "console", False)]:
            logger.removeHandler(h)
    out = capsys.readouterr().out
    assert text == "PreArm: \\x1b[2J\\x1b[31mred\\x07"
    assert "vehicle: PreArm: \\x1b[2J\\x1b[31mred\\x07" in out
    assert "\x1b" not in out and "\x07" not in out
