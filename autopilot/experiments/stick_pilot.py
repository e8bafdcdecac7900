"""A scripted pilot: a manual flight as a pilot's sticks (RC_CHANNELS_OVERRIDE in ALT_HOLD), so that a
simulator writes the DataFlash log of a hand-flown flight without a person (the paper learned its
quadrotor from 8 minutes of manual flight).

The pilot is a ground station with a radio (system id 255), not the companion: it takes off in GUIDED,
switches to ALT_HOLD and flies sticks for `duration_s` of vehicle time, then lands in LAND. Its
sticks are what a pilot does: a lean it wants, changed every 0.4-1.2 s and moved there in a 0.25 s
ramp (a thumb, not a step), plus the correction that brings it back towards home (a weak
velocity loop on the position), within `max_lean_rad`. One stick command per telemetry sample, so
the sticks move in vehicle time at any speedup.

The stick to lean angle is ArduCopter's STABILIZE / ALT_HOLD mapping (`lean_to_pwm` inverts
`logs.dataflash.stick_lean_rad` for the default RC calibration: 1000-2000 us, trim 1500, dead
zone 20 us, ANGLE_MAX 30 deg).
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from dataclasses import asdict, dataclass, field

import numpy as np

from autopilot.companion.preflight import arm_with_retries, set_mode_with_retries, wait_until
from autopilot.geometry import to_heading_frame
from autopilot.vehicle import Attitude, LocalPosition, Vehicle
from autopilot.vehicle.params import get_param, set_param

log = logging.getLogger(__name__)

PILOT_SOURCE = (255, 190)  # a ground station's system id: ArduPilot takes RC overrides from SYSID_MYGCS
ANGLE_MAX_RAD = math.radians(30.0)  # ArduCopter's default ANGLE_MAX (3000 cdeg)
DEAD_ZONE_US, TRIM_US, HALF_RANGE_US = 20, 1500, 500


@dataclass
class StickFlight:
    duration_s: float = 0.0  # vehicle time flown on the sticks (ALT_HOLD)
    stick_commands: int = 0
    max_lean_rad: float = 0.0  # of the pilot's wanted lean
    max_speed_mps: float = 0.0  # horizontal, the vehicle's own estimate
    max_distance_m: float = 0.0  # from where the sticks started
    landed: bool = False
    # (vehicle time s, wanted roll rad, wanted pitch rad, then the telemetry it answered: roll rad,
    # pitch rad, north and east velocity m/s)
    sticks: list = field(default_factory=list, repr=False)

    def to_json(self) -> dict:
        d = {k: v for k, v in asdict(self).items() if k != "sticks"}
        return {k: (round(float(v), 4) if isinstance(v, float) else v) for k, v in d.items()}


def lean_to_pwm(lean_rad: float) -> int:
    """The stick PWM (us) that asks ArduCopter for this lean (roll, or pitch: pitch forward is a
    negative angle and a low stick), with the default calibration and its dead zone."""
    u = float(np.clip(lean_rad / ANGLE_MAX_RAD, -1.0, 1.0))
    if u == 0.0:
        return TRIM_US
    span = HALF_RANGE_US - DEAD_ZONE_US
    return int(round(TRIM_US + math.copysign(DEAD_ZONE_US + abs(u) * span, u)))


class StickSchedule:
    """The pilot's wanted lean (roll, pitch) in vehicle time: random levels in ramps, plus the way home."""

    def __init__(self, seed: int, amplitude_rad: float = 0.12, max_lean_rad: float = 0.2) -> None:
        self.rng = np.random.default_rng(seed)
        self.amplitude_rad, self.max_lean_rad = amplitude_rad, max_lean_rad
        self._from, self._to = np.zeros(2), np.zeros(2)  # the ramp from one wanted lean to the next
        self._t_change = self._t_next = None

    def intent(self, t_s: float) -> np.ndarray:
        if self._t_next is None or t_s >= self._t_next:
            self._from = self._ramp(t_s) if self._t_next is not None else np.zeros(2)
            self._to, self._t_change, self._t_next = self._level(), t_s, t_s + self.rng.uniform(0.4, 1.2)
        return self._ramp(t_s)

    def _ramp(self, t_s: float) -> np.ndarray:
        return self._from + min(1.0, (t_s - self._t_change) / 0.25) * (self._to - self._from)

    def _level(self) -> np.ndarray:
        return self.rng.uniform(-self.amplitude_rad, self.amplitude_rad, 2) * (self.rng.random(2) > 0.2)

    def lean(self, t_s: float, pos_xy_m: np.ndarray, vel_xy_mps: np.ndarray) -> np.ndarray:
        """(roll, pitch) in rad; position and velocity in the heading frame (x forward, y right)."""
        v_home = np.clip(-0.25 * pos_xy_m, -1.0, 1.0)  # the way home, slowly
        dv = v_home - vel_xy_mps
        correction = np.array([0.12 * dv[1], -0.12 * dv[0]])  # roll right speeds up +y, pitch down +x
        return np.clip(self.intent(t_s) + correction, -self.max_lean_rad, self.max_lean_rad)


# ArduCopter's SYSID mode (25): a chirp added to one axis' lean target, before the input shaping.
# Smaller and slower than its defaults (15 deg, 0.5-40 Hz): frequencies a 25 Hz model sees, and a
# start slow enough that the vehicle reaches the speeds a 1 m/s mission flies (a lean a at f Hz
# swings the speed by about g a / (2 pi f): 1.2 m/s for 9 deg at 0.2 Hz; 6 deg at 0.5 Hz gave
# 0.37 m/s, and a model from it was rightly refused in flight, outside its training range).
SID_SETTINGS = {
    "SID_MAGNITUDE": 9.0,  # deg
    "SID_F_START_HZ": 0.2,
    "SID_F_STOP_HZ": 5.0,
    "SID_T_FADE_IN": 5.0,
    "SID_T_REC": 60.0,
    "SID_T_FADE_OUT": 2.0,
}
SID_AXES = {"roll": 1, "pitch": 2}  # SID_AXIS: input roll angle, input pitch angle


def sysid_duration_s(sid: dict[str, float]) -> float:
    """How long ArduCopter's SYSID runs one axis (mode_systemid.cpp): 1 + fade in + 2 / f_start +
    record + fade out."""
    return 1.0 + sid["SID_T_FADE_IN"] + 2.0 / sid["SID_F_START_HZ"] + sid["SID_T_REC"] + sid["SID_T_FADE_OUT"]


async def fly_sticks(
    url: str,
    duration_s: float,
    seed: int = 0,
    altitude_m: float = 5.0,
    progress=None,
    timeout_s: float = 120.0,
    sysid_axes: tuple[str, ...] = (),
    sid: dict[str, float] | None = None,
) -> StickFlight:
    """The scripted manual flight (see the module docstring): `duration_s` of sticks in ALT_HOLD,
    then, for each of `sysid_axes` ("roll", "pitch"), ArduCopter's SYSID mode on that axis (entered
    from STABILIZE, as it must be: the pilot holds the altitude with the throttle stick and the
    position with small leans), with `sid` (SID_* parameters; SID_SETTINGS by default) set before
    and restored after. `progress(seconds flown)` now and then."""
    v = await Vehicle.connect(url, source=PILOT_SOURCE)
    flight, sid = StickFlight(), dict(SID_SETTINGS if sid is None else sid)
    saved: dict[str, float] = {}
    try:
        await v.streams.keep({"ATTITUDE": 25.0, "LOCAL_POSITION_NED": 25.0})
        await v.set_message_interval("EXTENDED_SYS_STATE", 5)
        await wait_until(  # the EKF's origin is set: GUIDED takeoff needs a position
            lambda: v.telemetry.latest.get(LocalPosition) is not None, timeout_s, "waiting for LOCAL_POSITION_NED"
        )
        if sysid_axes:
            for name in [*sid, "SID_AXIS"]:
                saved[name] = await get_param(v, name)
            for name, value in sid.items():
                await set_param(v, name, value)
        await set_mode_with_retries(v, "GUIDED", timeout_s)
        await arm_with_retries(v, timeout_s, asyncio.Event())
        await v.takeoff(altitude_m)
        await wait_until(lambda: _altitude_m(v) > 0.9 * altitude_m, timeout_s, f"climbing to {altitude_m} m")
        centre = (TRIM_US, TRIM_US, TRIM_US, TRIM_US)  # throttle mid: ALT_HOLD holds the altitude
        v.offboard.sticks(*centre)
        await _enter(v, "ALT_HOLD")
        pilot = _Pilot(v, flight, progress)
        if duration_s > 0:
            log.info("flying the sticks in ALT_HOLD for %.0f s", duration_s)
            await pilot.fly(duration_s, StickSchedule(seed), "ALT_HOLD")
        for axis in sysid_axes:
            await set_param(v, "SID_AXIS", SID_AXES[axis])
            hold = StickSchedule(seed, amplitude_rad=0.0)  # only the way home: the chirp is the excitation
            await _enter(v, "STABILIZE")
            await pilot.fly(2.0, hold, "STABILIZE", altitude_m)
            await _enter(v, "SYSTEMID")
            log.info("ArduCopter's SYSID on the %s axis for %.0f s", axis, sysid_duration_s(sid))
            await pilot.fly(1.0, hold, "SYSTEMID", altitude_m)
            said = v.status.last_statustext or ""
            if "SystemID" in said and "Error" in said:  # it stays in the mode, flying like STABILIZE
                raise RuntimeError(f"ArduCopter's SYSID refused its SID_* settings ({sid}): it said {said!r}")
            await pilot.fly(sysid_duration_s(sid), hold, "SYSTEMID", altitude_m)
            await _enter(v, "ALT_HOLD")
            v.offboard.sticks(*centre)
        v.offboard.sticks(*centre)
        await set_mode_with_retries(v, "LAND", 10.0)
        await wait_until(lambda: not v.status.armed, timeout_s, "landing (LAND disarms on the ground)")
        flight.landed = True
    finally:
        if v.status.armed is False:
            v.offboard.release_sticks()
        for name, value in saved.items():
            try:
                await set_param(v, name, value)
            except Exception as e:  # noqa: BLE001  (restoring is best effort: say what was left)
                log.warning("could not restore %s to %g: %s", name, value, e)
        await v.close()
    return flight


async def _enter(v: Vehicle, mode: str) -> None:
    """The mode, once the vehicle's HEARTBEAT says so (its ACK can come first)."""
    await set_mode_with_retries(v, mode, 10.0)
    await wait_until(lambda: v.status.mode_name == mode, 5.0, f"waiting for the vehicle to report {mode}")


def _altitude_m(v: Vehicle) -> float:
    pos = v.telemetry.latest.get(LocalPosition)
    return -pos.down_m if pos is not None else 0.0


class _Pilot:
    """One stick command per LOCAL_POSITION_NED sample (vehicle time), in a mode it expects."""

    def __init__(self, v: Vehicle, flight: StickFlight, progress) -> None:
        self.v, self.flight, self.progress = v, flight, progress
        self.origin = None
        self._next_progress = time.monotonic()

    async def fly(self, duration_s: float, schedule: StickSchedule, mode: str, altitude_m: float | None = None):
        """`altitude_m`: hold it with the throttle stick (STABILIZE, SYSID), else throttle mid."""
        v, flight = self.v, self.flight
        heard = v.telemetry.listen(("LOCAL_POSITION_NED",))
        t0 = None
        try:
            while True:
                await asyncio.wait_for(heard.get(), 5.0)
                pos, att = v.telemetry.latest.get(LocalPosition), v.telemetry.latest.get(Attitude)
                if pos is None or att is None:
                    continue
                if v.status.mode_name != mode:
                    raise RuntimeError(f"the vehicle left {mode} (now {v.status.mode_name}): the pilot stops")
                if t0 is None:
                    t0 = pos.t_s
                    self.origin = self.origin or (pos.north_m, pos.east_m)
                if pos.t_s - t0 >= duration_s:
                    return
                step_s = pos.t_s - flight.sticks[-1][0] if flight.sticks else 0.0
                flight.duration_s += step_s if 0.0 < step_s < 0.2 else 0.0  # not across mode changes
                self._stick(pos, att, schedule, altitude_m)
                if self.progress is not None and time.monotonic() >= self._next_progress:
                    self.progress(flight.duration_s)
                    self._next_progress = time.monotonic() + 2.0
        finally:
            v.telemetry.unlisten(heard)

    def _stick(self, pos: LocalPosition, att: Attitude, schedule: StickSchedule, altitude_m: float | None) -> None:
        flight = self.flight
        xy = np.array(to_heading_frame(pos.north_m - self.origin[0], pos.east_m - self.origin[1], att.yaw_rad))
        vel = np.array(to_heading_frame(pos.north_mps, pos.east_mps, att.yaw_rad))
        roll, pitch = schedule.lean(pos.t_s, xy, vel)
        throttle = TRIM_US
        if altitude_m is not None:  # hover throttle is mid stick; a PD on the altitude around it
            climb_us = 40.0 * (altitude_m + pos.down_m) + 60.0 * pos.down_mps
            throttle = int(round(TRIM_US + float(np.clip(climb_us, -150.0, 150.0))))
        self.v.offboard.sticks(lean_to_pwm(roll), lean_to_pwm(pitch), throttle, TRIM_US)
        flight.stick_commands += 1
        flight.sticks.append(
            (pos.t_s, float(roll), float(pitch), att.roll_rad, att.pitch_rad, pos.north_mps, pos.east_mps)
        )
        flight.max_lean_rad = max(flight.max_lean_rad, abs(roll), abs(pitch))
        flight.max_speed_mps = max(flight.max_speed_mps, math.hypot(pos.north_mps, pos.east_mps))
        flight.max_distance_m = max(flight.max_distance_m, float(np.hypot(*xy)))
