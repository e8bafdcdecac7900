"""Before the flight, the steps of ArduCopter's conventions (see the reference notes): streams asked
for with SET_MESSAGE_INTERVAL and measured, guided mode and arming retried with backoff while the
vehicle's STATUSTEXT says why it refuses, GUIDED takeoff. `FlightSession` runs them in order."""

from __future__ import annotations

import asyncio
import logging

from autopilot.companion.estimate import StateEstimator
from autopilot.companion.settings import FlightSettings
from autopilot.link.lockstep import loop_time_s
from autopilot.vehicle import CommandRefused, TelemetryTooSlow, Vehicle, VehicleError

log = logging.getLogger(__name__)


async def wait_until(condition, timeout_s: float, what: str, stop: asyncio.Event | None = None) -> None:
    """Wait until `condition()` holds (the loop's clock: vehicle time in a lockstep loop); VehicleError
    on timeout or when `stop` is set."""
    deadline = loop_time_s() + timeout_s
    while not condition():
        if stop is not None and stop.is_set():
            raise VehicleError(f"stopped while {what}")
        if loop_time_s() > deadline:
            raise VehicleError(f"timed out after {timeout_s:.0f} s {what}")
        await asyncio.sleep(0.05)


def kept_streams(settings: FlightSettings) -> dict[str, float]:
    """The streams the control loop needs, at the rates it asks for them."""
    return {"ATTITUDE": settings.telemetry_rate_hz, "LOCAL_POSITION_NED": settings.telemetry_rate_hz}


async def ask_for_streams(vehicle: Vehicle, settings: FlightSettings) -> None:
    """The loop's streams (kept at their rates for the whole flight: a router may change them), the
    landed state, the autopilot's own word on its estimate (EKF_STATUS_REPORT, GPS_RAW_INT: the
    monitor judges them where the vehicle sends them), and what only helps the log: home,
    FENCE_STATUS (sent only while the autopilot's fence is enabled, so the log shows it stayed armed)
    and SIM_STATE (simulators only)."""
    await vehicle.streams.keep(kept_streams(settings))
    await vehicle.set_message_interval("EXTENDED_SYS_STATE", 5)
    optional = (
        ("EKF_STATUS_REPORT", 10.0),
        ("GPS_RAW_INT", 2.0),
        ("HOME_POSITION", 0.5),
        ("FENCE_STATUS", 1.0),
        ("SIM_STATE", settings.control_rate_hz if settings.request_truth else 0),
    )
    for name, hz in optional:
        if hz:
            try:
                await vehicle.set_message_interval(name, hz)
            except VehicleError:
                pass  # a real vehicle has no SIM_STATE; these only help the metrics


async def check_telemetry_rates(vehicle: Vehicle, settings: FlightSettings, attempts: int = 3) -> None:
    """ATTITUDE and LOCAL_POSITION_NED at least at the control rate, measured in vehicle time; when
    slower (a router changed them), asked for again and measured again, `attempts` times."""
    for attempt in range(1, attempts + 1):
        try:
            rates = await vehicle.streams.measure(settings.control_rate_hz)
            log.info("telemetry: %s", ", ".join(f"{k} {r:.0f} Hz" for k, r in rates.items()))
            return
        except TelemetryTooSlow as e:
            if attempt == attempts:
                raise
            log.warning("%s: asking for the streams again (%d/%d)", e, attempt, attempts - 1)
            await vehicle.streams.keep(kept_streams(settings))


async def set_mode_with_retries(vehicle: Vehicle, mode: str, timeout_s: float) -> None:
    deadline = loop_time_s() + timeout_s
    while True:
        try:
            await vehicle.set_mode(mode)
            return
        except CommandRefused:
            if loop_time_s() > deadline:
                raise
            await asyncio.sleep(1.0)


async def arm_with_retries(vehicle: Vehicle, timeout_s: float, stop: asyncio.Event) -> None:
    """Arm; while the vehicle refuses (e.g. 'PreArm: Need Position Estimate'), retry with backoff.
    Home is locked at arming (the mission is relative to it)."""
    deadline, delay = loop_time_s() + timeout_s, 0.5
    while True:
        try:
            await vehicle.arm()
            vehicle.status.lock_home()
            log.info("armed")
            return
        except CommandRefused as e:
            said = vehicle.status.last_statustext
            if loop_time_s() + delay > deadline:
                raise VehicleError(f"arming refused for {timeout_s:.0f} s: {e}; the vehicle said: {said!r}") from None
            log.info("arming refused (%s); retrying in %.1f s", said or e, delay)
            if stop.is_set():
                raise VehicleError("stopped while arming") from None
            await asyncio.sleep(delay)
            delay = min(2 * delay, 8.0)


async def take_off(vehicle: Vehicle, estimator: StateEstimator, settings: FlightSettings, stop: asyncio.Event) -> None:
    """GUIDED takeoff to the flight altitude; returns at 90 % of it."""
    await vehicle.takeoff(settings.altitude_m)
    log.info("taking off to %.1f m", settings.altitude_m)
    await wait_until(
        lambda: (e := estimator.estimate()) is not None and e.altitude_m > 0.9 * settings.altitude_m,
        settings.takeoff_timeout_s,
        f"climbing to {settings.altitude_m} m",
        stop,
    )
