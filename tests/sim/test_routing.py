"""MAVLink routing between links, as ArduPilot's MAVLink_routing (no sockets)."""

from dataclasses import dataclass, field

from autopilot.link import mavlink
from sim.routing import route


class Wire:
    def __init__(self):
        self.frames = []

    def send_bytes(self, data):
        self.frames.append(bytes(data))


@dataclass
class Peer:
    link: Wire = field(default_factory=Wire)
    seen: set = field(default_factory=set)
    routed: int = 0


def command(source, target):
    """A COMMAND_LONG from `source` to `target` (system, component), as it arrives."""
    mav = mavlink.MAVLink(None, srcSystem=source[0], srcComponent=source[1])
    frame = mav.command_long_encode(*target, 31000, 0, 0, 0, 0, 0, 0, 0, 0).pack(mav)
    return mavlink.MAVLink(None).parse_buffer(frame)[0], frame


def test_a_message_for_another_component_goes_as_it_came_to_where_that_was_heard():
    gcs, companion, radio = Peer(), Peer(seen={(1, 191)}), Peer(seen={(51, 68)})
    msg, frame = command((255, 190), (1, 191))
    assert route(msg, gcs, [gcs, companion, radio])  # not for this vehicle
    assert companion.link.frames == [frame] and companion.routed == 1
    assert radio.link.frames == [] and gcs.link.frames == []
    assert gcs.seen == {(255, 190)}  # learnt where the sender is


def test_component_zero_means_any_component_of_the_system():
    gcs, companion = Peer(), Peer(seen={(1, 191)})
    msg, _ = command((255, 190), (1, 0))
    assert not route(msg, gcs, [gcs, companion])  # for this vehicle too
    assert companion.routed == 1


def test_a_broadcast_goes_to_every_other_link_that_heard_anyone_and_is_handled_here():
    gcs, companion, silent = Peer(), Peer(seen={(1, 191)}), Peer()
    msg, frame = command((255, 190), (0, 0))
    assert not route(msg, gcs, [gcs, companion, silent])
    assert companion.link.frames == [frame] and silent.link.frames == [] and gcs.link.frames == []


def test_a_message_for_this_vehicle_stays_and_one_for_nobody_heard_goes_nowhere():
    gcs, companion = Peer(), Peer(seen={(1, 191)})
    assert not route(command((255, 190), (1, 1))[0], gcs, [gcs, companion])
    assert route(command((255, 190), (7, 1))[0], gcs, [gcs, companion])
    assert route(command((255, 190), (1, 5))[0], gcs, [gcs, companion])  # this system, another component
    assert companion.link.frames == []
