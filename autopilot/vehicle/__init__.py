"""The vehicle facade: one autopilot over MAVLink, MAVSDK-like (one System, one module per domain).

- `system`: `Vehicle.connect(url)`, commands that wait for COMMAND_ACK and raise, the heartbeat
- `telemetry`: incoming messages as async iterators by type
- `offboard`: attitude targets (SET_ATTITUDE_TARGET)
- `mission`: the mission protocol (download from the vehicle, uploads addressed to the companion)
- `errors`: VehicleError, CommandRefused, CommandTimeout
"""

from autopilot.vehicle.errors import CommandRefused, CommandTimeout, VehicleError
from autopilot.vehicle.system import Vehicle

__all__ = ["CommandRefused", "CommandTimeout", "Vehicle", "VehicleError"]
