"""The vehicle facade: one autopilot over MAVLink, MAVSDK-like (one System, one plugin per domain).
It owns the vehicle's state; nothing above it reads a MAVLink field.

- `system`: `Vehicle.connect(url)`, commands that wait for COMMAND_ACK and raise, the heartbeat, the clock
- `status`: mode, armed, landed state, home, STATUSTEXT (escaped)
- `telemetry`: typed samples (Attitude, LocalPosition) and one registry of watchers
- `streams`: the stream rates a loop needs, asked for, measured and kept
- `offboard`: attitude targets (SET_ATTITUDE_TARGET) and position holds
- `mission`: the mission protocol (download, upload, uploads addressed to the companion)
- `requests`: requests ground stations address to the companion (DO_REPOSITION, mission uploads)
- `geofence`: the autopilot's own fence, uploaded, enabled and restored
- `params`: parameters read and set
- `timesync`: how old a state is when its target reaches the autopilot (TIMESYNC)
- `errors`: VehicleError, CommandRefused, CommandTimeout, TelemetryTooSlow
"""

from autopilot.vehicle.errors import CommandRefused, CommandTimeout, TelemetryTooSlow, VehicleError
from autopilot.vehicle.system import Vehicle
from autopilot.vehicle.telemetry import Attitude, LocalPosition

__all__ = [
    "Attitude",
    "CommandRefused",
    "CommandTimeout",
    "LocalPosition",
    "TelemetryTooSlow",
    "Vehicle",
    "VehicleError",
]
