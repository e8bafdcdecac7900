"""What the companion commands, each command sent through the vehicle facade and journaled once
(/command): attitude targets at the held heading and the autopilot's position hold."""

from __future__ import annotations

from autopilot.companion.estimate import StateEstimator
from autopilot.companion.journal import FlightJournal
from autopilot.vehicle import Vehicle


class Commander:
    def __init__(self, vehicle: Vehicle, journal: FlightJournal, estimator: StateEstimator) -> None:
        self.vehicle, self.journal, self.estimator = vehicle, journal, estimator
        self._last = None  # the last command (send, its arguments, and its journal record), for `resend`

    def attitude(self, roll_rad: float, pitch_rad: float, thrust: float, cycle: int | None = None) -> None:
        """One SET_ATTITUDE_TARGET at the held heading; refuses non-finite numbers (ValueError).
        `thrust` is ArduCopter's GUIDED climb-rate request (0.5 holds the altitude)."""
        yaw, stamp_s = self.estimator.heading_rad, self.vehicle.time_s  # stamp: the state it answers
        self.vehicle.offboard.set_attitude(roll_rad, pitch_rad, yaw, thrust, stamp_s)
        fields = {"roll_target_rad": roll_rad, "pitch_target_rad": pitch_rad, "yaw_rad": yaw, "thrust": thrust}
        self.journal.command("attitude_target", cycle, **fields)
        self._last = (
            self.vehicle.offboard.set_attitude,
            (roll_rad, pitch_rad, yaw, thrust, stamp_s),
            "attitude_target",
            cycle,
            fields,
        )

    def hold_position(self, north_m: float, east_m: float, altitude_m: float, reason: str, cycle: int) -> None:
        """The autopilot's position controller holds this point (GUIDED position target), at the held heading."""
        yaw, stamp_s = self.estimator.heading_rad, self.vehicle.time_s
        self.vehicle.offboard.hold_position(north_m, east_m, -altitude_m, yaw, stamp_s)
        fields = {"north_m": north_m, "east_m": east_m, "down_m": -altitude_m, "reason": reason}
        self.journal.command("hold_position", cycle, **fields)
        self._last = (
            self.vehicle.offboard.hold_position,
            (north_m, east_m, -altitude_m, yaw, stamp_s),
            "hold_position",
            cycle,
            fields,
        )

    def resend(self) -> bool:
        """The last command again, as it was, stamped with the state it answers (a lost one stalls a
        lockstep simulator, which releases no more than one frame for a resend; an autopilot just
        hears its setpoint again); journaled as a resend; False when nothing was sent yet."""
        if self._last is None:
            return False
        send, args, kind, cycle, fields = self._last
        send(*args)
        self.journal.command(kind, cycle, resend=True, **fields)
        return True

    def forget(self) -> None:
        """Nothing to resend (a phase ended: the next one starts with its own first command)."""
        self._last = None
