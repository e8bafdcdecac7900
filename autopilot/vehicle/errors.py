"""What the vehicle refused or never answered: the facade raises these, never returns a bare False."""

from __future__ import annotations

from autopilot.link import mavlink as M  # noqa: N812  (the dialect as ArduPilot code calls it)

RESULT_NAMES = {v: k for k, v in vars(M).items() if k.startswith("MAV_RESULT_") and isinstance(v, int)}


class VehicleError(Exception):
    """Something the vehicle refused or never answered."""


class CommandRefused(VehicleError):
    def __init__(self, command: int, result: int) -> None:
        super().__init__(f"command {command} refused: {RESULT_NAMES.get(result, result)}")
        self.command, self.result = command, result


class CommandTimeout(VehicleError):
    def __init__(self, command: int, attempts: int) -> None:
        super().__init__(f"command {command}: no COMMAND_ACK after {attempts} attempts")
        self.command = command


class TelemetryTooSlow(VehicleError):
    """The vehicle's telemetry arrives slower than the control loop needs."""

    def __init__(self, need_hz: float, slow_hz: dict[str, float]) -> None:
        super().__init__(f"telemetry too slow for a {need_hz:.0f} Hz control loop: {slow_hz} Hz")
        self.need_hz, self.slow_hz = need_hz, slow_hz
