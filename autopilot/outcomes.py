"""The typed outcomes every layer reports and compares: how a plan, a cycle, a flight ended.

They are `StrEnum`s, so a log written as JSON keeps the plain words ("fallback", "complete") and a
log read back compares equal to the members. Compare with the members, never with the words.
"""

from __future__ import annotations

from enum import StrEnum


class PlanStatus(StrEnum):
    """How the SQP planner's plan came about (`autopilot.control.sqp`)."""

    OPTIMAL = "optimal"  # every QP solved within the hard constraints
    RELAXED = "relaxed"  # the plan leaves the hard constraints somewhere (exact L1 penalty)
    FALLBACK = "fallback"  # no QP solved in time: the previous actions shifted, rolled through the model


class SafetyAction(StrEnum):
    """What the safety monitor lets the loop do this cycle (`autopilot.companion.monitor`)."""

    FLY = "fly"  # the controller commands
    HOLD = "hold"  # the autopilot's own position hold (GUIDED) or a level target (GUIDED_NOGPS)
    LAND = "land"  # the companion lands the vehicle
    # the autopilot's position estimate is degraded: zero horizontal velocity and down to the ground
    # (a velocity target: a position target would follow the drifting estimate); the flight ends there
    DESCEND = "descend"


class AtEnd(StrEnum):
    """After the last waypoint."""

    LAND = "land"
    HOVER = "hover"


class FlightResult(StrEnum):
    """Why a flight (or one phase of it) ended: `FlightSummary.result`."""

    RUNNING = "running"  # not ended yet
    NOT_FLOWN = "not flown"  # never got to the loop (a connect or pre-flight failure)
    COMPLETE = "complete"  # the controller finished its mission
    TIMEOUT = "timeout"  # a waypoint was not reached in time
    STOPPED = "stopped"  # SIGINT or SIGTERM
    SAFETY = "safety"  # the safety monitor tripped twice, or saw a fault it does not fly through
    PILOT = "pilot"  # the mode left GUIDED: the pilot has the vehicle
    DISARMED = "disarmed"  # the vehicle disarmed under the companion
    LINK_LOST = "link_lost"  # no link for `link_lost_abort_s`: the vehicle's failsafe has it
    FAULT = "fault"  # the companion's own code failed (a bug, not the vehicle): it lands

    @property
    def companion_lands(self) -> bool:
        """The companion lands the vehicle after a flight that ended this way (it still has it)."""
        return self in (
            FlightResult.COMPLETE,
            FlightResult.STOPPED,
            FlightResult.TIMEOUT,
            FlightResult.SAFETY,
            FlightResult.FAULT,
        )

    @property
    def in_words(self) -> str:
        """The result as the command line tells a user."""
        return _WORDS[self]


_WORDS = {
    FlightResult.RUNNING: "the flight is still running",
    FlightResult.NOT_FLOWN: "the flight did not start",
    FlightResult.COMPLETE: "the mission is complete",
    FlightResult.TIMEOUT: "a waypoint was not reached in time (landed)",
    FlightResult.STOPPED: "stopped by Ctrl-C or SIGTERM (landed)",
    FlightResult.SAFETY: "the safety monitor ended the flight (landed)",
    FlightResult.PILOT: "the pilot changed the mode (the pilot has the vehicle; not landed by the companion)",
    FlightResult.DISARMED: "the vehicle disarmed",
    FlightResult.LINK_LOST: "the link to the vehicle was lost (the vehicle's failsafe has it)",
    FlightResult.FAULT: "the companion's own code failed, a bug to report (landed)",
}
