"""Telemetry -> the controller's state: the paper's 8-dimensional quadrotor state, gated by physics.

    [roll_rad, pitch_rad, roll_rate_radps, pitch_rate_radps, vx_mps, vy_mps, x_m, y_m]

x and y are in a heading-aligned frame relative to home (the origin of LOCAL_POSITION_NED, which
ArduCopter sets with its EKF origin): x forward along the held heading, y to the right. With
heading psi (rad, from north, clockwise):  x = cos(psi) N + sin(psi) E,  y = -sin(psi) N + cos(psi) E.
Roll and pitch are ATTITUDE's Euler angles (with the yaw held at psi they are the tilts about the
heading frame's axes); the rates are the body rates p and q of ATTITUDE.

The gate (`Gate`, `GateLimits`): every sample is checked against what physics allows since the
last accepted one of its kind, dt of vehicle time later. A position may move |v| dt plus
a_max dt^2 / 2 plus noise from where the last velocity carried it, a velocity change by a_max dt
plus noise, an angle by the largest body rate times dt plus noise; a sample stamped later than the
vehicle's (jump-protected) clock, or not after the last one, is refused too. What fails is refused
and counted by kind. A jump that `reset_samples` samples in a row agree on (each within the gate
of the one before) over `reset_span_s`, with none on the old track between them, is the vehicle's
own: an EKF reset or lane switch. It is taken as a reset
(counted, reported once by `take_reset`), after which the planner starts over from the new state.
One bad frame, or a stream of frames that do not agree with each other, never becomes the state.
"""

from __future__ import annotations

import logging
from collections import Counter, deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from autopilot.geometry import to_heading_frame, wrap_pi
from autopilot.plausibility import Track, kinematic_jump
from autopilot.vehicle import Attitude, LocalPosition
from autopilot.vocabulary import QUAD_STATES

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class QuadState:
    """One state estimate, at vehicle time `t_s`."""

    t_s: float  # vehicle time of the newer of the two samples, s
    values: NDArray  # [8] in QUAD_STATES order
    altitude_m: float  # above home (-D of LOCAL_POSITION_NED)
    climb_mps: float  # up positive
    yaw_rad: float  # ATTITUDE yaw
    # how old the state is when the cycle's target reaches the autopilot (TIMESYNC, `StateAge`); the
    # loop fills it in, the planner predicts the state forward by it
    age_s: float = 0.0

    names = QUAD_STATES


@dataclass(frozen=True)
class GateLimits:
    """What a multicopter can do between two samples (generously: the gate refuses the impossible,
    not the unusual)."""

    accel_mps2: float = 20.0  # the largest acceleration on any axis, about 2 g
    position_noise_m: float = 0.3  # a position's jitter beyond the kinematics (GPS, EKF steps)
    velocity_noise_mps: float = 0.5
    body_rate_radps: float = 10.0  # the largest angular rate (ArduCopter's rate limits are far lower)
    body_accel_radps2: float = 200.0  # the largest change of a body rate
    angle_noise_rad: float = 0.05
    rate_noise_radps: float = 1.0
    clock_ahead_s: float = 0.5  # a sample stamped this far past the vehicle's clock is refused
    reset_samples: int = 5  # a jump this many samples in a row agree on ...
    reset_span_s: float = 0.2  # ... over this long, with nothing on the old track between: a reset
    log_every: int = 100  # a refusal is logged the 1st, 100th, 200th ... time of its kind


class Gate:
    """The physics gate of one kind of sample (`position` or `attitude`): a `Track` with the
    kind's physics and the vehicle's clock."""

    def __init__(self, kind: str, limits: GateLimits) -> None:
        self.kind, self.limits = kind, limits
        self.track = Track(self.why_not, limits.reset_samples, limits.reset_span_s)

    def why_not(self, old, new) -> str | None:
        """Why `new` cannot follow `old` (None: it can)."""
        dt, lim = new.t_s - old.t_s, self.limits
        if self.kind == "position":
            return kinematic_jump(
                (old.north_m, old.east_m, old.down_m),
                (old.north_mps, old.east_mps, old.down_mps),
                (new.north_m, new.east_m, new.down_m),
                (new.north_mps, new.east_mps, new.down_mps),
                dt,
                lim.accel_mps2,
                lim.position_noise_m,
                lim.velocity_noise_mps,
            )
        turned = max(
            abs(wrap_pi(new.roll_rad - old.roll_rad)),
            abs(wrap_pi(new.pitch_rad - old.pitch_rad)),
            abs(wrap_pi(new.yaw_rad - old.yaw_rad)),
        )
        if turned > lim.body_rate_radps * dt + lim.angle_noise_rad:
            return f"a turn of {turned:.2f} rad in {dt:.2f} s"
        dw = max(abs(new.roll_rate_radps - old.roll_rate_radps), abs(new.pitch_rate_radps - old.pitch_rate_radps))
        if dw > lim.body_accel_radps2 * dt + lim.rate_noise_radps:
            return f"a body rate change of {dw:.2f} rad/s in {dt:.2f} s"
        return None

    def offer(self, sample, clock_s: float) -> tuple[bool, str | None, bool]:
        """(accepted, why refused, accepted as a reset)."""
        if sample.t_s > clock_s + self.limits.clock_ahead_s:
            return False, f"stamped {sample.t_s - clock_s:.1f} s after the vehicle's clock", False
        return self.track.offer(sample)


class StateEstimator:
    """Keeps the latest gated attitude and local position samples (the vehicle facade has already
    refused broken messages); `estimate()` combines the newest of each, or, when they are further
    apart than `max_age_s`, the newest position with the attitude nearest its time (from the last
    few: an attitude that arrives a moment before the position it was sent with, after a gap, is no
    mismatch). It returns None while either is missing, when no pair is
    within `max_age_s` (vehicle time), or when the pair is older than `stale_s` on the vehicle's
    clock (`clock()`, vehicle time: samples keep being refused)."""

    def __init__(
        self,
        heading_rad: float = 0.0,
        max_age_s: float = 0.1,
        clock=None,
        limits: GateLimits = GateLimits(),
        stale_s: float = 0.3,
    ) -> None:
        self.heading_rad = heading_rad  # the held heading the frame is aligned with
        self.max_age_s, self.stale_s, self.limits = max_age_s, stale_s, limits
        self.clock = clock  # vehicle time now; None: the newest sample's time (no staleness)
        self.attitude: Attitude | None = None
        self.position: LocalPosition | None = None
        self.gates = {"attitude": Gate("attitude", limits), "position": Gate("position", limits)}
        self.refused: Counter[str] = Counter()  # samples refused by the gate, by kind
        self.resets = 0  # jumps taken as the vehicle's own resets
        self._reset_pending = False
        self.accepted_positions: deque = deque(maxlen=25)  # the last accepted (t_s, north_m, east_m)
        self._attitudes: deque[Attitude] = deque(maxlen=8)  # the last accepted, oldest first
        self._positions: deque[LocalPosition] = deque(maxlen=8)

    def hold_heading(self, heading_rad: float) -> None:
        """Align the frame with this heading from now on."""
        self.heading_rad = heading_rad

    def update_attitude(self, sample: Attitude) -> None:
        if self._gate("attitude", sample):
            self.attitude = sample
            self._attitudes.append(sample)

    def update_position(self, sample: LocalPosition) -> None:
        if self._gate("position", sample):
            self.position = sample
            self._positions.append(sample)
            self.accepted_positions.append((sample.t_s, sample.north_m, sample.east_m))

    def _gate(self, kind: str, sample) -> bool:
        clock_s = self.clock() if self.clock is not None else sample.t_s
        accepted, why, reset = self.gates[kind].offer(sample, clock_s)
        if reset:
            self.resets += 1
            self._reset_pending = True
            span = self.limits.reset_span_s
            log.warning("the vehicle's %s jumped and stayed (%.1f s of samples agree): taken as a reset", kind, span)
        if not accepted:
            self.refused[kind] += 1
            n = self.refused[kind]
            if n == 1 or n % self.limits.log_every == 0:
                log.warning("refused a %s sample: %s (%d so far)", kind, why, n)
        return accepted

    def take_reset(self) -> bool:
        """True once after the state was reset (the planner should start over)."""
        pending, self._reset_pending = self._reset_pending, False
        return pending

    def _pair(self) -> tuple[Attitude, LocalPosition] | None:
        """The newest attitude with the newest position when they are within `max_age_s`; else the
        newest position with an attitude within `max_age_s` of it (the nearest), and that attitude."""
        att, pos = self.attitude, self.position
        if att is None or pos is None:
            return None
        if abs(att.t_s - pos.t_s) <= self.max_age_s:
            return att, pos
        for pos in reversed(self._positions):
            att = min(self._attitudes, key=lambda a: abs(a.t_s - pos.t_s))
            if abs(att.t_s - pos.t_s) <= self.max_age_s:
                return att, pos
        return None

    def estimate(self) -> QuadState | None:
        if (pair := self._pair()) is None:
            return None
        att, pos = pair
        t_s = max(att.t_s, pos.t_s)
        if self.clock is not None and self.clock() - t_s > self.stale_s:
            return None
        psi = self.heading_rad
        x, y = to_heading_frame(pos.north_m, pos.east_m, psi)
        vx, vy = to_heading_frame(pos.north_mps, pos.east_mps, psi)
        values = np.array([att.roll_rad, att.pitch_rad, att.roll_rate_radps, att.pitch_rate_radps, vx, vy, x, y])
        return QuadState(t_s, values, -pos.down_m, -pos.down_mps, att.yaw_rad)

    def trusted_position_ne(self) -> tuple[float, float] | None:
        """Where the vehicle is by its last accepted positions (the median of up to the last 0.5 s of
        them): never a single frame's word."""
        if not self.accepted_positions:
            return None
        t_last = self.accepted_positions[-1][0]
        recent = np.array([(n, e) for t, n, e in self.accepted_positions if t_last - t <= 0.5])
        return float(np.median(recent[:, 0])), float(np.median(recent[:, 1]))
