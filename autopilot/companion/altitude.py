"""The altitude loop: SET_ATTITUDE_TARGET's thrust as ArduCopter reads it in GUIDED (GUID_OPTIONS
bit 3 clear), a climb-rate request: 0.5 holds the altitude, 1 climbs at WPNAV_SPEED_UP, 0 descends
at WPNAV_SPEED_DN. A P loop on the altitude error, limited to `max_climb_mps`."""

from __future__ import annotations

HOLD = 0.5  # the thrust value that holds the altitude
CLIMB_AT_FULL_MPS = 2.5  # WPNAV_SPEED_UP default, m/s, reached at thrust 1
DESCENT_AT_ZERO_MPS = 1.5  # WPNAV_SPEED_DN default, m/s, reached at thrust 0
DEADBAND_M = 0.03  # altitude errors below this hold


def climb_thrust(altitude_error_m: float, settings) -> float:
    """The thrust (climb-rate request, 0..1) for `altitude_error_m` = wanted - measured altitude;
    `settings` gives `climb_gain_per_s` and `max_climb_mps` (FlightSettings)."""
    if abs(altitude_error_m) < DEADBAND_M:
        return HOLD
    climb_mps = min(max(settings.climb_gain_per_s * altitude_error_m, -settings.max_climb_mps), settings.max_climb_mps)
    scale = CLIMB_AT_FULL_MPS if climb_mps > 0 else DESCENT_AT_ZERO_MPS
    return HOLD + climb_mps / (2 * scale)


def descent_thrust(descent_mps: float) -> float:
    """The thrust (climb-rate request) that descends at `descent_mps` (> 0)."""
    return HOLD - min(descent_mps, DESCENT_AT_ZERO_MPS) / (2 * DESCENT_AT_ZERO_MPS)
