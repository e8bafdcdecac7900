"""An ArduCopter-like flight controller for the SITL quadrotor.

Cascade (as AC_PosControl / AC_AttitudeControl): position -> velocity -> acceleration -> lean
angles; angle -> body rate -> angular acceleration -> torques; a climb-rate controller for
the collective; a mixer from collective and torques to the four motor thrusts (ArduCopter X).
Modes: STABILIZE, ALT_HOLD, GUIDED, LAND, BRAKE, GUIDED_NOGPS (numbers from `autopilot.link.modes`).
It reaches the airframe only through motor commands. Units SI; frames local NED and body FRD.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from autopilot.geometry import GRAVITY_MPS2, wrap_pi
from autopilot.link.modes import COPTER_MODES, GUIDED_MODES, mode_name
from sim.quadrotor_fdm import MOTOR_YAW_SIGN, QuadrotorParams, VehicleTruth

STABILIZE, ALT_HOLD, GUIDED, LAND, BRAKE, GUIDED_NOGPS = (
    COPTER_MODES[name] for name in ("STABILIZE", "ALT_HOLD", "GUIDED", "LAND", "BRAKE", "GUIDED_NOGPS")
)
SUPPORTED_MODES = frozenset({STABILIZE, ALT_HOLD, GUIDED, LAND, BRAKE, GUIDED_NOGPS})  # the modes this controller flies
ARMABLE_MODES = frozenset({STABILIZE, ALT_HOLD, GUIDED, BRAKE, GUIDED_NOGPS})
POSITION_MODES = frozenset({GUIDED, LAND, BRAKE})  # position-controlled (HEARTBEAT's guided flag)
REQUIRES_POSITION = frozenset({GUIDED, BRAKE})  # refused without an estimate (ArduCopter's LAND is not: requires_GPS)
# body (x forward, y right) positions of motors 1..4: front-right, rear-left, front-left, rear-right
ARM_M = 0.225 / math.sqrt(2)
MOTOR_XY_M = np.array([[ARM_M, ARM_M], [-ARM_M, -ARM_M], [ARM_M, -ARM_M], [-ARM_M, ARM_M]])
INERTIA_KGM2 = np.array([0.015, 0.015, 0.027])  # as in the airframe XML
BRAKE_STOPPED_MPS = 0.2  # BRAKE holds the position where the horizontal speed fell below this
VELOCITY_P, VELOCITY_I = 2.0, 0.5  # the horizontal velocity loop: acceleration per m/s of error, per m of its integral
VELOCITY_I_LIMIT_M = 2.0  # |integral| per axis


def default_params() -> dict[str, float]:
    """The parameters this controller really uses, with ArduCopter's names, units and defaults."""
    return {
        "SYSID_THISMAV": 1.0,
        "ANGLE_MAX": 3000.0,  # centidegrees: the lean limit
        "GUID_TIMEOUT": 3.0,  # s: attitude targets older than this level the vehicle
        "GUID_OPTIONS": 0.0,  # bit 3 (8): SET_ATTITUDE_TARGET thrust is raw collective
        "WPNAV_SPEED": 500.0,  # cm/s: horizontal speed limit towards position targets
        "WPNAV_SPEED_UP": 250.0,  # cm/s: climb rate at thrust 1
        "WPNAV_SPEED_DN": 150.0,  # cm/s: descent rate at thrust 0
        "PILOT_TKOFF_SPD": 100.0,  # cm/s: not ArduCopter's exact takeoff profile, a simple climb rate
        "LAND_SPEED": 50.0,  # cm/s: final descent rate in LAND
        "PILOT_SPEED_UP": 250.0,  # cm/s: ALT_HOLD's climb rate at full throttle stick
        "PILOT_SPEED_DN": 150.0,  # cm/s: ALT_HOLD's descent rate at zero throttle stick
        "RC_OVERRIDE_TIME": 3.0,  # s: a stick override older than this is dropped (sticks centred)
        "DISARM_DELAY": 10.0,  # s: landed and idle this long disarms
        # angle loop gains, 1/s. ArduCopter's default is 4.5 behind its input shaping (ATC_INPUT_TC 0.15 s);
        # this controller has no shaping: 5.0 matches the firmware's response to the same targets
        # (scripts/attitude_response.py: lag, gain and 63 % step time within 20 %, docs/quadrotor.md)
        "ATC_ANG_RLL_P": 5.0,
        "ATC_ANG_PIT_P": 5.0,
        "ATC_RATE_RP_MAX": 360.0,  # deg/s: roll and pitch rate limit
        "ATC_RATE_Y_MAX": 90.0,  # deg/s: yaw rate limit
    }


def clip(x, lo, hi):
    """np.clip without its overhead (10x faster on the small arrays and floats of a control loop)."""
    if isinstance(x, float | int):
        return min(max(x, lo), hi)
    return np.minimum(np.maximum(x, lo), hi)


@dataclass
class AttitudeTarget:
    """A SET_ATTITUDE_TARGET as the controller keeps it."""

    euler_rad: NDArray  # roll, pitch, yaw
    rates_radps: NDArray | None  # body-rate feed-forward (None: none given)
    thrust: float  # climb-rate request 0..1 (0.5 holds), or raw collective with GUID_OPTIONS bit 3
    time_s: float  # vehicle time it arrived


STICK_TRIM_US, STICK_HALF_US, STICK_DZ_US = 1500.0, 500.0, 20.0  # RCn_TRIM, (MAX - MIN) / 2, RCn_DZ
THROTTLE_DZ = 0.1  # THR_DZ (100 of 1000): ALT_HOLD holds the altitude within this of mid stick, each way


def stick_unit(pwm_us: float) -> float:
    """A roll or pitch stick as ArduPilot's RC_Channel::norm_input_dz: -1..1, 0 in the dead zone."""
    dz_hi, dz_lo = STICK_TRIM_US + STICK_DZ_US, STICK_TRIM_US - STICK_DZ_US
    if pwm_us > dz_hi:
        return min(1.0, (pwm_us - dz_hi) / (STICK_TRIM_US + STICK_HALF_US - dz_hi))
    if pwm_us < dz_lo:
        return max(-1.0, (pwm_us - dz_lo) / (dz_lo - (STICK_TRIM_US - STICK_HALF_US)))
    return 0.0


def stick_lean_rad(roll_pwm_us: float, pitch_pwm_us: float, lean_max_rad: float) -> tuple[float, float]:
    """The lean a pilot's sticks ask for in STABILIZE / ALT_HOLD (ArduPilot's rc_input_to_roll_pitch)."""
    thrust_x = -math.tan(lean_max_rad * stick_unit(pitch_pwm_us))
    thrust_y = math.tan(lean_max_rad * stick_unit(roll_pwm_us))
    limit, size = math.tan(lean_max_rad), math.hypot(thrust_x, thrust_y)
    if size > limit:
        thrust_x, thrust_y = thrust_x * limit / size, thrust_y * limit / size
    pitch = -math.atan(thrust_x)
    return math.atan(math.cos(pitch) * thrust_y), pitch


class FlightController:
    """Modes, arming and the control cascade; `update(truth, dt)` returns motor commands 0..1."""

    def __init__(self, airframe: QuadrotorParams = QuadrotorParams(), position_estimate_delay_s: float = 5.0):
        self.airframe = airframe
        self.params = default_params()
        self.position_estimate_delay_s = position_estimate_delay_s
        self.mode = STABILIZE
        self.armed = False
        self.landed = True
        self.time_s = 0.0
        self.status_texts: list[tuple[int, str]] = []  # (severity, text) waiting to be sent
        self.prearm_checks: list[Callable[[], str | None]] = []  # more pre-arm checks (the fence's): why not, or None
        self._mix_inv = np.linalg.inv(self._mixer_matrix())
        self._reset_targets(None)
        self._vel_i = np.zeros(2)  # horizontal velocity integrator
        self._climb_i = 0.0  # climb-rate integrator
        self._rate_i = np.zeros(3)
        self._last_rates = np.zeros(3)
        self._landed_since = 0.0
        self._idle_since: float | None = None
        self._sticks: tuple[float, NDArray] | None = None  # (vehicle time, PWM of channels 1-4) overridden
        self.euler_target_rad = np.zeros(3)  # the attitude target of the last update (the log's DesRoll...)

    # -- commands (from the MAVLink endpoint) ---------------------------------------------
    @property
    def position_ok(self) -> bool:
        return self.time_s >= self.position_estimate_delay_s

    @property
    def position_control_active(self) -> bool:
        """A position-controlled mode without an attitude target (HEARTBEAT's guided flag)."""
        return self.mode in POSITION_MODES and self._attitude_target is None

    def say(self, text: str, severity: int = 6) -> None:
        self.status_texts.append((severity, text))

    def set_mode(self, mode: int, truth: VehicleTruth) -> bool:
        if mode not in SUPPORTED_MODES:
            return False
        if mode in REQUIRES_POSITION and not self.position_ok:
            self.say("Mode change failed: requires position", 4)
            return False
        self.mode = mode
        self._reset_targets(truth)
        return True

    def arm(self, truth: VehicleTruth, force: bool = False) -> tuple[bool, str]:
        if self.armed:
            return True, ""
        if not force:
            if not self.position_ok:
                self.say("PreArm: Need Position Estimate", 2)
                return False, "PreArm: Need Position Estimate"
            if self.mode not in ARMABLE_MODES:
                self.say(f"Arm: Mode not armable ({mode_name(self.mode)})", 2)
                return False, "mode not armable"
            for check in self.prearm_checks:
                if (why := check()) is not None:
                    self.say(f"PreArm: {why}", 2)
                    return False, f"PreArm: {why}"
        self.armed = True
        self.landed = truth.on_ground
        self._idle_since = self.time_s
        self._reset_targets(truth)
        self.say("Arming motors", 6)
        return True, ""

    def disarm(self, force: bool = False) -> bool:
        if self.armed and not self.landed and not force:
            return False
        self.armed = False
        self.say("Disarming motors", 6)
        return True

    def takeoff(self, altitude_m: float, truth: VehicleTruth) -> bool:
        if not self.armed or not self.landed or self.mode != GUIDED or altitude_m <= -truth.position_ned_m[2]:
            return False
        self._pos_target = np.array([truth.position_ned_m[0], truth.position_ned_m[1], -altitude_m])
        self._vel_target = np.zeros(3)
        self._takeoff = True
        self.landed = False
        return True

    def set_position_target(self, pos_ned: NDArray | None, vel_ned: NDArray | None, yaw: float | None) -> bool:
        if self.mode != GUIDED:
            return False
        self._attitude_target = None
        if pos_ned is not None:
            self._pos_target = np.asarray(pos_ned, float)
        self._vel_target = np.zeros(3) if vel_ned is None else np.asarray(vel_ned, float)
        self._vel_only = pos_ned is None
        if yaw is not None:
            self._yaw_target = yaw
        return True

    def set_sticks(self, pwm_us) -> None:
        """A ground station's RC_CHANNELS_OVERRIDE of channels 1-4 (roll, pitch, throttle, yaw; PWM,
        None: that channel released to a centred stick)."""
        pwm = [STICK_TRIM_US if v is None else float(v) for v in pwm_us]
        self._sticks = (self.time_s, np.array(pwm))

    def _stick_targets(self, lean_max: float) -> tuple[float, float, float | None]:
        """ALT_HOLD's (roll, pitch, climb rate m/s or None to hold) from the sticks; centred when none
        came for RC_OVERRIDE_TIME."""
        if self._sticks is None or self.time_s - self._sticks[0] > self.params["RC_OVERRIDE_TIME"]:
            return 0.0, 0.0, None
        roll_us, pitch_us, throttle_us, _ = self._sticks[1]
        roll, pitch = stick_lean_rad(roll_us, pitch_us, lean_max)
        throttle = (throttle_us - (STICK_TRIM_US - STICK_HALF_US)) / (2 * STICK_HALF_US) - 0.5  # -0.5..0.5
        if abs(throttle) <= THROTTLE_DZ:
            return roll, pitch, None
        speed = self.params["PILOT_SPEED_UP" if throttle > 0 else "PILOT_SPEED_DN"] / 100
        beyond = (throttle - math.copysign(THROTTLE_DZ, throttle)) / (0.5 - THROTTLE_DZ)
        return roll, pitch, float(clip(beyond, -1.0, 1.0)) * speed

    def set_attitude_target(self, target: AttitudeTarget) -> bool:
        if self.mode not in GUIDED_MODES:
            return False
        raw = bool(int(self.params["GUID_OPTIONS"]) & 8)
        if self.landed and self.armed and target.thrust > (0.1 if raw else 0.5):
            self.landed = False  # a climb (or raw thrust above idle) while landed and armed starts a takeoff
        self._attitude_target = target
        self._takeoff = False  # as ModeGuided::set_angle: the angle sub-mode ends a takeoff
        return True

    # -- the loop ---------------------------------------------------------------------------
    def _reset_targets(self, truth: VehicleTruth | None) -> None:
        pos = np.zeros(3) if truth is None else truth.position_ned_m.copy()
        self._pos_target = pos
        self._vel_target = np.zeros(3)
        self._vel_only = False
        self._yaw_target = 0.0 if truth is None else float(truth.euler_rad[2])
        self._attitude_target: AttitudeTarget | None = None
        self._takeoff = False
        if truth is not None:
            # as AC_PosControl::init_xy_controller: the velocity loop's I term starts at the acceleration
            # of the current lean, so a vehicle leaning into the wind keeps leaning when a position mode
            # (LAND, BRAKE, GUIDED) takes over from attitude targets (started where the takeoff left it, LAND
            # drifted downwind)
            lim = VELOCITY_I_LIMIT_M
            self._vel_i = clip(self._lean_accel_ne(truth.euler_rad) / VELOCITY_I, -lim, lim)

    def update(self, truth: VehicleTruth, dt: float) -> NDArray:
        """One control step at vehicle time truth.time_s; returns motor commands [4] in 0..1."""
        self.time_s = truth.time_s
        self._update_landed(truth)
        if not self.armed:
            self._vel_i[:] = 0
            self._rate_i[:] = 0
            self._climb_i = 0.0
            return np.zeros(4)
        p = self.params
        lean_max = math.radians(p["ANGLE_MAX"] / 100.0)
        rate_ff = np.zeros(3)
        climb_mps: float | None = None  # None: hold the altitude target
        raw_collective: float | None = None
        euler_cmd: NDArray | None = None
        accel_xy = np.zeros(2)
        if self.mode == GUIDED_NOGPS or (self.mode == GUIDED and self._attitude_target is not None):
            euler_cmd, rate_ff, climb_mps, raw_collective = self._guided_attitude()
        elif self.mode in (GUIDED, BRAKE):
            accel_xy, climb_mps = self._position_control(truth, dt)
        elif self.mode == LAND:
            accel_xy, _ = self._position_control(truth, dt, hold_xy_only=True)
            climb_mps = -(p["LAND_SPEED"] if -truth.position_ned_m[2] < 10 else p["WPNAV_SPEED_DN"]) / 100
        elif self.mode == ALT_HOLD:  # the pilot's sticks (RC overrides), centred without them
            roll, pitch, climb_mps = self._stick_targets(lean_max)
            euler_cmd = np.array([roll, pitch, self._yaw_target])
        else:  # STABILIZE with centred sticks and zero throttle: level, motors at idle
            euler_cmd, raw_collective = np.array([0.0, 0.0, self._yaw_target]), 0.0
        if euler_cmd is None:
            roll, pitch = self._lean_angles(accel_xy, truth.euler_rad[2], lean_max)
            euler_cmd = np.array([roll, pitch, self._yaw_target])
        euler_cmd[:2] = clip(euler_cmd[:2], -lean_max, lean_max)
        self.euler_target_rad = euler_cmd.copy()

        if raw_collective is not None:
            collective_n = max(raw_collective, 0.0) * 4 * self.airframe.max_thrust_per_motor_n
            self._pos_target[2] = truth.position_ned_m[2]  # after a timeout, hold the altitude reached
        else:
            if climb_mps is None:
                climb_mps = float(clip(truth.position_ned_m[2] - self._pos_target[2], -1.0, 1.0))
            elif self.mode not in (GUIDED, BRAKE) or self._attitude_target is not None:
                self._pos_target[2] = truth.position_ned_m[2]  # a climb-rate request: hold here once it stops
            collective_n = self._climb_control(truth, climb_mps, dt)
        if self.landed and not self._takeoff and climb_mps is not None and climb_mps <= 0.0:
            collective_n = 0.1 * 4 * self.airframe.max_thrust_per_motor_n  # landed: spin at idle
        torque = self._attitude_control(truth, euler_cmd, rate_ff, dt)
        return self._mix(collective_n, torque)

    def _guided_attitude(self):
        """(euler, rate feed-forward, climb rate or None, raw collective or None) from the latest
        SET_ATTITUDE_TARGET; after GUID_TIMEOUT: level, hold yaw and altitude."""
        p, t = self.params, self._attitude_target
        if t is None or self.time_s - t.time_s > p["GUID_TIMEOUT"]:
            return np.array([0.0, 0.0, self._yaw_target]), np.zeros(3), None, None
        self._yaw_target = float(t.euler_rad[2])
        rates = np.zeros(3) if t.rates_radps is None else t.rates_radps
        if int(p["GUID_OPTIONS"]) & 8:
            return t.euler_rad.copy(), rates, None, float(clip(t.thrust, -1.0, 1.0))
        if abs(t.thrust - 0.5) < 1e-6:
            return t.euler_rad.copy(), rates, None, None
        speed = p["WPNAV_SPEED_UP"] if t.thrust > 0.5 else p["WPNAV_SPEED_DN"]
        return t.euler_rad.copy(), rates, (t.thrust - 0.5) * 2 * speed / 100, None

    def _position_control(self, truth: VehicleTruth, dt: float, hold_xy_only: bool = False):
        p = self.params
        pos, vel = truth.position_ned_m, truth.velocity_ned_mps
        if self._vel_only and not hold_xy_only:
            vel_cmd = self._vel_target.copy()
            self._pos_target = pos.copy()
        else:
            vel_cmd = 1.0 * (self._pos_target - pos) + self._vel_target
            vmax = p["WPNAV_SPEED"] / 100
            h = np.linalg.norm(vel_cmd[:2])
            if h > vmax:
                vel_cmd[:2] *= vmax / h
        if self.mode == BRAKE:  # as ModeBrake: decelerate to a stop, then hold where it stopped
            if math.hypot(vel[0], vel[1]) > BRAKE_STOPPED_MPS:
                self._pos_target[:2] = pos[:2]
            vel_cmd[:2] = 1.0 * (self._pos_target[:2] - pos[:2])
        err = vel_cmd[:2] - vel[:2]
        self._vel_i = clip(self._vel_i + err * dt, -VELOCITY_I_LIMIT_M, VELOCITY_I_LIMIT_M)
        accel = VELOCITY_P * err + VELOCITY_I * self._vel_i
        climb = None
        if not hold_xy_only:
            up = (p["PILOT_TKOFF_SPD"] if self._takeoff else p["WPNAV_SPEED_UP"]) / 100
            climb = float(clip(-vel_cmd[2], -p["WPNAV_SPEED_DN"] / 100, up))
            if self._takeoff and abs(self._pos_target[2] - pos[2]) < 0.1:
                self._takeoff = False
            if abs(self._pos_target[2] - pos[2]) < 0.5 and abs(vel_cmd[2]) < 0.5:
                climb = None  # hold: the altitude loop works on the position target
        return accel, climb

    @staticmethod
    def _lean_accel_ne(euler_rad: NDArray) -> NDArray:
        """The horizontal acceleration (north, east) of a lean: the inverse of `_lean_angles`."""
        roll, pitch, yaw = (float(a) for a in euler_rad[:3])
        fwd = -GRAVITY_MPS2 * math.tan(pitch)
        right = GRAVITY_MPS2 * math.tan(roll) / math.cos(pitch)
        c, s = math.cos(yaw), math.sin(yaw)
        return np.array([c * fwd - s * right, s * fwd + c * right])

    @staticmethod
    def _lean_angles(accel_ne: NDArray, yaw: float, lean_max: float) -> NDArray:
        """Lean angles for a horizontal acceleration (NED), as AC_PosControl."""
        c, s = math.cos(yaw), math.sin(yaw)
        fwd = c * accel_ne[0] + s * accel_ne[1]
        right = -s * accel_ne[0] + c * accel_ne[1]
        pitch = -math.atan(fwd / GRAVITY_MPS2)
        roll = math.atan(right * math.cos(pitch) / GRAVITY_MPS2)
        return clip([roll, pitch], -lean_max, lean_max)

    def _climb_control(self, truth: VehicleTruth, climb_mps: float, dt: float) -> float:
        """Collective thrust (N) for a climb rate (m/s, up positive)."""
        err = climb_mps - (-truth.velocity_ned_mps[2])
        self._climb_i = float(clip(self._climb_i + err * dt, -3, 3))
        accel_up = 3.0 * err + 1.5 * self._climb_i
        roll, pitch = truth.euler_rad[0], truth.euler_rad[1]
        tilt = max(math.cos(roll) * math.cos(pitch), 0.5)
        return self.airframe.mass_kg * (GRAVITY_MPS2 + accel_up) / tilt

    def _attitude_control(self, truth: VehicleTruth, euler_cmd: NDArray, rate_ff: NDArray, dt: float) -> NDArray:
        p = self.params
        err = euler_cmd - truth.euler_rad
        err[2] = wrap_pi(err[2])
        rp_max, y_max = math.radians(p["ATC_RATE_RP_MAX"]), math.radians(p["ATC_RATE_Y_MAX"])
        rate_cmd = np.array([p["ATC_ANG_RLL_P"], p["ATC_ANG_PIT_P"], 3.0]) * err + rate_ff
        rate_cmd = clip(rate_cmd, [-rp_max, -rp_max, -y_max], [rp_max, rp_max, y_max])
        rates = truth.body_rates_radps
        rate_err = rate_cmd - rates
        self._rate_i = clip(self._rate_i + rate_err * dt, -0.5, 0.5)
        d_rates = (rates - self._last_rates) / dt
        self._last_rates = rates.copy()
        ang_acc = np.array([25.0, 25.0, 8.0]) * rate_err + np.array([10.0, 10.0, 2.0]) * self._rate_i - 0.3 * d_rates
        return INERTIA_KGM2 * ang_acc

    def _mixer_matrix(self) -> NDArray:
        """[collective, roll, pitch, yaw torques] = M @ motor thrusts (body FRD)."""
        k = self.airframe.yaw_torque_per_thrust_m
        return np.vstack([np.ones(4), -MOTOR_XY_M[:, 1], MOTOR_XY_M[:, 0], k * MOTOR_YAW_SIGN])

    def _mix(self, collective_n: float, torque: NDArray) -> NDArray:
        tmax = self.airframe.max_thrust_per_motor_n
        collective_n = float(clip(collective_n, 0.4 * tmax * 0.1, 4 * tmax * 0.95))
        thrusts = self._mix_inv @ np.concatenate([[collective_n], torque])
        # keep roll and pitch authority: shift all motors rather than clip one
        low, high = thrusts.min(), thrusts.max()
        if high > tmax:
            thrusts -= high - tmax
        if low < 0.05 * tmax:
            thrusts += 0.05 * tmax - low
        return clip(thrusts / tmax, 0.0, 1.0)

    def _update_landed(self, truth: VehicleTruth) -> None:
        if not self.armed:
            self.landed = truth.on_ground
            return
        if truth.on_ground and not self._takeoff and truth.velocity_ned_mps[2] > -0.2:
            if self.time_s - self._landed_since > 1.0 and not self.landed:
                self.landed = True
                self._idle_since = self.time_s
                if self.mode == LAND:
                    self.disarm(force=True)
                    self.say("Land complete", 6)
        else:
            self._landed_since = self.time_s
        if self.armed and self.landed and self._idle_since is not None and self.params["DISARM_DELAY"] > 0:
            if self.time_s - self._idle_since > self.params["DISARM_DELAY"] and self._attitude_target is None:
                self.disarm(force=True)
