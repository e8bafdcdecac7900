"""Command handlers and routing inside the vehicle, on fake links stepped by hand (no sockets)."""

import math

import pytest

from autopilot.link import mavlink
from sim.commands import COMMAND_HANDLERS, MESSAGE_HANDLERS

A, DENIED, FAILED, UNSUPPORTED = (
    mavlink.MAV_RESULT_ACCEPTED,
    mavlink.MAV_RESULT_DENIED,
    mavlink.MAV_RESULT_FAILED,
    mavlink.MAV_RESULT_UNSUPPORTED,
)


def exchange(vehicle, build, link=0, source=(255, 190)):
    """Deliver `build(mav)` on a link, handle it; the messages the vehicle sent there in reply."""
    fake = vehicle.links[link].link
    fake.received()
    fake.deliver(build, source)
    vehicle.poll()
    return fake.received()


def acks(replies):
    return [(m.command, m.result) for m in replies if m.get_type() == "COMMAND_ACK"]


@pytest.mark.parametrize(
    ("command", "params", "result"),
    [
        (511, (30, 1e5), A),  # SET_MESSAGE_INTERVAL
        (511, (999, 1e5), DENIED),  # no such stream
        (512, (24,), FAILED),  # REQUEST_MESSAGE of GPS_RAW_INT: not simulated
        (400, (math.nan,), DENIED),  # NaN in params 1..4
        (400, (3,), DENIED),  # neither arm nor disarm
        (400, (0,), A),  # disarming a disarmed vehicle
        (176, (1, 77), FAILED),  # no such mode
        (176, (1, 4), A),  # GUIDED (the estimate is there at once)
        (22, (0, 0, 0, 0, 0, 0, 5.0), FAILED),  # takeoff while disarmed
        (12345, (), UNSUPPORTED),
    ],
)
def test_every_command_long_gets_one_ack_with_its_result(fake_vehicle, command, params, result):
    p = list(params) + [0.0] * (7 - len(params))
    replies = exchange(fake_vehicle, lambda mav: mav.command_long_encode(1, 1, command, 0, *p))
    assert acks(replies) == [(command, result)]


def test_requested_messages_come_before_their_ack(fake_vehicle):
    replies = exchange(fake_vehicle, lambda mav: mav.command_long_encode(1, 1, 512, 0, 30, 0, 0, 0, 0, 0, 0))
    assert [m.get_type() for m in replies] == ["ATTITUDE", "COMMAND_ACK"]
    replies = exchange(fake_vehicle, lambda mav: mav.command_long_encode(1, 1, 520, 0, 1, 0, 0, 0, 0, 0, 0))
    assert [m.get_type() for m in replies] == ["AUTOPILOT_VERSION", "COMMAND_ACK"]


def test_command_int_and_set_mode_change_the_mode(fake_vehicle):
    replies = exchange(fake_vehicle, lambda mav: mav.command_int_encode(1, 1, 0, 176, 0, 0, 1, 20, 0, 0, 0, 0, 0))
    assert acks(replies) == [(176, A)] and fake_vehicle.fc.mode == 20
    replies = exchange(fake_vehicle, lambda mav: mav.set_mode_encode(1, 1, 4))
    assert acks(replies) == [(11, A)] and fake_vehicle.fc.mode == 4  # acked with SET_MODE's message id


def test_params_are_listed_read_and_set(fake_vehicle):
    names = list(fake_vehicle.fc.params)
    listed = exchange(fake_vehicle, lambda mav: mav.param_request_list_encode(1, 1))
    assert [m.param_id for m in listed] == names
    read = exchange(fake_vehicle, lambda mav: mav.param_request_read_encode(1, 1, b"ANGLE_MAX", -1))
    assert [(m.param_id, m.param_value, m.param_index) for m in read] == [("ANGLE_MAX", 3000.0, 1)]
    done = exchange(fake_vehicle, lambda mav: mav.param_set_encode(1, 1, b"LAND_SPEED", 40.0, 9))
    assert [(m.param_id, m.param_value) for m in done] == [("LAND_SPEED", 40.0)]
    assert exchange(fake_vehicle, lambda mav: mav.param_set_encode(1, 1, b"NOPE", 1.0, 9)) == []
    assert fake_vehicle.links[0].dropped == 1


def test_bad_and_unknown_messages_are_dropped_and_counted(fake_vehicle):
    nan_q = [math.nan, 0, 0, 0]
    assert exchange(fake_vehicle, lambda mav: mav.set_attitude_target_encode(0, 1, 1, 7, nan_q, 0, 0, 0, 0.5)) == []
    assert exchange(fake_vehicle, lambda mav: mav.attitude_encode(0, 0, 0, 0, 0, 0, 0)) == []  # nothing handles it
    assert exchange(fake_vehicle, lambda mav: mav.system_time_encode(0, 0)) == []  # quiet: not counted
    assert fake_vehicle.links[0].dropped == 2


def test_a_command_for_another_component_is_routed_not_handled(fake_vehicle):
    exchange(fake_vehicle, lambda mav: mav.heartbeat_encode(18, 8, 0, 0, 4), link=1, source=(1, 191))
    replies = exchange(fake_vehicle, lambda mav: mav.command_long_encode(1, 191, 31000, 0, 0, 0, 0, 0, 0, 0, 0))
    assert replies == []
    forwarded = fake_vehicle.links[1].link.received()
    assert [(m.get_type(), m.get_srcSystem(), m.target_component) for m in forwarded] == [("COMMAND_LONG", 255, 191)]


def test_every_handler_has_its_message_or_command():
    assert set(MESSAGE_HANDLERS) >= {"COMMAND_LONG", "COMMAND_INT", "SET_MODE", "SET_ATTITUDE_TARGET", "PARAM_SET"}
    assert all(hasattr(mavlink, f"MAVLINK_MSG_ID_{kind}") for kind in MESSAGE_HANDLERS)
    assert mavlink.MAV_CMD_COMPONENT_ARM_DISARM in COMMAND_HANDLERS
