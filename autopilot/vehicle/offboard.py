"""Offboard control: attitude targets as ArduCopter expects SET_ATTITUDE_TARGET in GUIDED / GUIDED_NOGPS."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from autopilot.geometry import euler_to_quaternion

if TYPE_CHECKING:
    from autopilot.vehicle.system import Vehicle


class Offboard:
    """Attitude targets, sent as ArduCopter expects SET_ATTITUDE_TARGET in GUIDED / GUIDED_NOGPS."""

    def __init__(self, vehicle: Vehicle) -> None:
        self._v = vehicle

    def set_attitude(
        self, roll_rad: float, pitch_rad: float, yaw_rad: float, thrust: float = 0.5, stamp_s: float | None = None
    ) -> None:
        """Quaternion LOCAL_NED -> BODY_FRD, body rates ignored (type_mask 0x07); thrust 0.5 holds altitude.
        `stamp_s` (time_boot_ms): the vehicle time of the state this target answers (default: the
        latest heard); a lockstep simulator releases time by it. Raises ValueError on a non-finite
        number: nothing broken is ever sent."""
        values = (roll_rad, pitch_rad, yaw_rad, thrust)
        if not all(math.isfinite(v) for v in values):
            raise ValueError(f"refusing to send a non-finite attitude target {values}")
        q = [float(c) for c in euler_to_quaternion(roll_rad, pitch_rad, yaw_rad)]
        v = self._v
        t_ms = _stamp_ms(v.time_s if stamp_s is None else stamp_s)
        v.send(
            v.mav.set_attitude_target_encode(t_ms, v.target_system, v.target_component, 0x07, q, 0, 0, 0, float(thrust))
        )

    def hold_position(
        self, north_m: float, east_m: float, down_m: float, yaw_rad: float, stamp_s: float | None = None
    ) -> None:
        """SET_POSITION_TARGET_LOCAL_NED: the autopilot's position controller holds this point (GUIDED),
        zero velocity; positions only plus yaw (type_mask 0x9F8); `stamp_s` as for `set_attitude`.
        ValueError on a non-finite number."""
        values = (north_m, east_m, down_m, yaw_rad)
        if not all(math.isfinite(v) for v in values):
            raise ValueError(f"refusing to send a non-finite position target {values}")
        v = self._v
        t_ms = _stamp_ms(v.time_s if stamp_s is None else stamp_s)
        v.send(
            v.mav.set_position_target_local_ned_encode(
                t_ms,
                v.target_system,
                v.target_component,
                1,
                0x9F8,
                north_m,
                east_m,
                down_m,
                0,
                0,
                0,
                0,
                0,
                0,
                yaw_rad,
                0,
            )
        )

    def sticks(self, roll_pwm: int, pitch_pwm: int, throttle_pwm: int, yaw_pwm: int) -> None:
        """RC_CHANNELS_OVERRIDE of channels 1-4 (ArduCopter's roll, pitch, throttle, yaw; PWM in us),
        as a pilot's radio would send them; channels 5-8 left to the radio. ArduPilot takes it from
        its ground station's system id (SYSID_MYGCS, 255) and keeps it RC_OVERRIDE_TIME (3 s)."""
        pwm = [int(roll_pwm), int(pitch_pwm), int(throttle_pwm), int(yaw_pwm)]
        if not all(800 <= p <= 2200 for p in pwm):
            raise ValueError(f"refusing stick PWM outside 800-2200 us: {pwm}")
        v, ignore = self._v, 65535  # UINT16_MAX: this channel is not overridden
        v.send(v.mav.rc_channels_override_encode(v.target_system, v.target_component, *pwm, *[ignore] * 4))

    def release_sticks(self) -> None:
        """Channels 1-4 back to the radio (0 releases an override)."""
        v = self._v
        v.send(
            v.mav.rc_channels_override_encode(
                v.target_system, v.target_component, 0, 0, 0, 0, 65535, 65535, 65535, 65535
            )
        )


def _stamp_ms(t_s: float) -> int:
    return int(t_s * 1000) & 0xFFFFFFFF
