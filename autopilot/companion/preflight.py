"""Before the flight: streams, the EKF origin, the telemetry rates, guided mode, arming with
retries, takeoff to the flight altitude. ArduCopter's conventions (see the reference notes):
streams asked for with SET_MESSAGE_INTERVAL, arming retried with backoff while the vehicle's
STATUSTEXT says why it refuses, GUIDED takeoff."""

from __future__ import annotations

import asyncio
import math
import time
from typing import TYPE_CHECKING

from autopilot.companion.streams import StreamKeeper
from autopilot.link.modes import COPTER_MODES
from autopilot.vehicle import CommandRefused, VehicleError

if TYPE_CHECKING:
    from autopilot.companion.service import Companion


async def wait_until(condition, timeout_s: float, what: str, stop: asyncio.Event | None = None) -> None:
    """Wait (wall time) until `condition()` holds; VehicleError on timeout or when `stop` is set."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        if stop is not None and stop.is_set():
            raise VehicleError(f"stopped while {what}")
        if time.monotonic() > deadline:
            raise VehicleError(f"timed out after {timeout_s:.0f} s {what}")
        await asyncio.sleep(0.05)


async def prepare(c: Companion) -> None:
    """Streams, EKF origin, guided mode, arming with retries, takeoff to the flight altitude."""
    v, s, status = c.vehicle, c.settings, c.status
    kept = {"ATTITUDE": s.telemetry_rate_hz, "LOCAL_POSITION_NED": s.telemetry_rate_hz}
    for name, hz in (*kept.items(), ("EXTENDED_SYS_STATE", 5)):
        await v.set_message_interval(name, hz)
    if c.streams is None:  # kept at these rates for the whole flight (a router may change them)
        c.streams = StreamKeeper(v, kept, c.log)
        v.observers.append(c.streams.observe)
    # FENCE_STATUS: sent only while the autopilot's fence is enabled, so the log shows it stayed armed
    optional = (
        ("HOME_POSITION", 0.5),
        ("FENCE_STATUS", 1.0),
        ("SIM_STATE", s.control_rate_hz if s.request_truth else 0),
    )
    for name, hz in optional:
        if hz:
            try:
                await v.set_message_interval(name, hz)
            except VehicleError:
                pass  # a real vehicle has no SIM_STATE; these only help the metrics
    c.log("waiting for the vehicle's position estimate (LOCAL_POSITION_NED)")
    await wait_until(
        lambda: c.estimator.position is not None and status.heartbeat is not None,
        s.position_timeout_s,
        "waiting for LOCAL_POSITION_NED (is the EKF origin set?)",
        c.stop_requested,
    )
    await check_telemetry_rates(c)
    estimate = c.estimator.estimate()
    if status.armed and status.in_air(estimate.altitude_m if estimate else None) and status.guided:
        c.log(f"already flying in {status.mode_name}: taking over from here")
        status.lock_home()
    else:
        await _set_mode_with_retries(c, "GUIDED")
        for hook in c.before_arming:  # e.g. the autopilot's own fence
            await hook(c)
        await _arm_with_retries(c)
        await v.takeoff(s.altitude_m)
        c.log(f"taking off to {s.altitude_m:.1f} m")
        await wait_until(
            lambda: (e := c.estimator.estimate()) is not None and e.altitude_m > 0.9 * s.altitude_m,
            s.takeoff_timeout_s,
            f"climbing to {s.altitude_m} m",
            c.stop_requested,
        )
    if s.mode == "GUIDED_NOGPS" and status.mode != COPTER_MODES["GUIDED_NOGPS"]:
        await v.set_mode("GUIDED_NOGPS")
    if s.heading_deg is None:
        c.estimator.heading_rad = float(c.estimator.attitude.yaw)
    c.log(f"holding heading {math.degrees(c.estimator.heading_rad):.1f} deg; x forward, y right")


async def check_telemetry_rates(c: Companion, window_s: float = 1.0, attempts: int = 3) -> None:
    """ATTITUDE and LOCAL_POSITION_NED at least at the control rate, measured in vehicle time; when
    slower (a router changed them), asked for again and measured again, `attempts` times."""
    for attempt in range(1, attempts + 1):
        try:
            return await _measure_rates(c, window_s)
        except VehicleError as e:
            if attempt == attempts or "too slow" not in str(e):
                raise
            c.log(f"{e}: asking for the streams again ({attempt}/{attempts - 1})", "warning")
            for name, hz in (
                ("ATTITUDE", c.settings.telemetry_rate_hz),
                ("LOCAL_POSITION_NED", c.settings.telemetry_rate_hz),
            ):
                await c.vehicle.set_message_interval(name, hz)


async def _measure_rates(c: Companion, window_s: float) -> None:
    need = c.settings.control_rate_hz
    stamps = {"ATTITUDE": [], "LOCAL_POSITION_NED": []}

    def count(direction, msg):
        kind = msg.get_type()
        if direction == "in" and kind in stamps and msg.get_srcSystem() == c.vehicle.target_system:
            stamps[kind].append(msg.time_boot_ms / 1000.0)

    c.vehicle.observers.append(count)
    try:
        await wait_until(
            lambda: all(len(t) > 1 and t[-1] - t[0] >= window_s for t in stamps.values()),
            10.0,
            "measuring the telemetry rates (ATTITUDE, LOCAL_POSITION_NED)",
            c.stop_requested,
        )
    finally:
        c.vehicle.observers.remove(count)
    rates = {k: (len(t) - 1) / (t[-1] - t[0]) for k, t in stamps.items()}
    slow = {k: round(r, 1) for k, r in rates.items() if r < 0.9 * need}
    if slow:
        raise VehicleError(f"telemetry too slow for a {need:.0f} Hz control loop: {slow} Hz")
    c.log("telemetry: " + ", ".join(f"{k} {r:.0f} Hz" for k, r in rates.items()))


async def _set_mode_with_retries(c: Companion, mode: str) -> None:
    deadline = time.monotonic() + c.settings.arm_timeout_s
    while True:
        try:
            await c.vehicle.set_mode(mode)
            return
        except CommandRefused:
            if time.monotonic() > deadline:
                raise
            await asyncio.sleep(1.0)


async def _arm_with_retries(c: Companion) -> None:
    """Arm; while the vehicle refuses (e.g. 'PreArm: Need Position Estimate'), retry with backoff."""
    deadline, delay = time.monotonic() + c.settings.arm_timeout_s, 0.5
    while True:
        try:
            await c.vehicle.arm()
            c.status.lock_home()  # the mission is relative to home: it stays where it was at arming
            c.log("armed")
            return
        except CommandRefused as e:
            said = c.status.last_statustext
            if time.monotonic() + delay > deadline:
                raise VehicleError(
                    f"arming refused for {c.settings.arm_timeout_s:.0f} s: {e}; the vehicle said: {said!r}"
                ) from None
            c.log(f"arming refused ({said or e}); retrying in {delay:.1f} s")
            if c.stop_requested.is_set():
                raise VehicleError("stopped while arming") from None
            await asyncio.sleep(delay)
            delay = min(2 * delay, 8.0)
