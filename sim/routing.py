"""MAVLink routing between the vehicle's links, as ArduPilot's MAVLink_routing.

Each link learns the (system, component) pairs heard on it. A message for another system or component
goes on, as its original frame, to the links where that target was heard; a broadcast goes to every other
link that has heard anyone, and is handled here too. Forwarded frames bypass the fault model.
Not built: ArduPilot's exception for unsigned frames on channel 0.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

from autopilot.link import Link

SYSID, COMPID = 1, 1  # this vehicle's MAVLink address (ArduCopter's defaults)


class RoutedLink(Protocol):
    link: Link
    seen: set[tuple[int, int]]  # (system, component) heard on this link
    routed: int  # messages forwarded to this link


def route(msg, arrived_on: RoutedLink, links: Sequence[RoutedLink], own: tuple[int, int] = (SYSID, COMPID)) -> bool:
    """Learn where `msg` came from, forward it where it is going; True when it is not for this vehicle."""
    arrived_on.seen.add((msg.get_srcSystem(), msg.get_srcComponent()))
    target_sys = getattr(msg, "target_system", 0)
    target_comp = getattr(msg, "target_component", 0)
    broadcast = target_sys == 0
    for other in links:
        if other is not arrived_on and ((broadcast and other.seen) or heard(other.seen, target_sys, target_comp)):
            other.link.send_bytes(bytes(msg.get_msgbuf()))
            other.routed += 1
    return not broadcast and (target_sys != own[0] or target_comp not in (0, own[1]))


def heard(seen: set[tuple[int, int]], system: int, component: int) -> bool:
    """Whether the target was heard (component 0: any component of the system)."""
    return any(s == system and (component == 0 or c == component) for s, c in seen)
