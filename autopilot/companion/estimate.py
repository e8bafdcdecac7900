"""Telemetry -> the controller's state: the paper's 8-dimensional quadrotor state.

    [roll_rad, pitch_rad, roll_rate_radps, pitch_rate_radps, vx_mps, vy_mps, x_m, y_m]

x and y are in a heading-aligned frame relative to home (the origin of LOCAL_POSITION_NED, which
ArduCopter sets with its EKF origin): x forward along the held heading, y to the right. With
heading psi (rad, from north, clockwise):  x = cos(psi) N + sin(psi) E,  y = -sin(psi) N + cos(psi) E.
Roll and pitch are ATTITUDE's Euler angles (with the yaw held at psi they are the tilts about the
heading frame's axes); the rates are the body rates p and q of ATTITUDE.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from autopilot.geometry import to_heading_frame
from autopilot.vocabulary import QUAD_STATES


@dataclass(frozen=True)
class QuadState:
    """One state estimate, at vehicle time `t_s`."""

    t_s: float  # vehicle time of the newer of the two messages, s
    values: NDArray  # [8] in QUAD_STATES order
    altitude_m: float  # above home (-D of LOCAL_POSITION_NED)
    climb_mps: float  # up positive
    yaw_rad: float  # ATTITUDE yaw

    names = QUAD_STATES

    def as_dict(self) -> dict[str, float]:
        return dict(zip(QUAD_STATES, (float(v) for v in self.values)))


# the largest magnitude each field can have on a multicopter (beyond: a broken or hostile message)
PHYSICAL_LIMITS = {
    "ATTITUDE": {"roll": math.pi, "pitch": math.pi / 2, "yaw": 2 * math.pi, "rollspeed": 35.0, "pitchspeed": 35.0},
    "LOCAL_POSITION_NED": {"x": 1e5, "y": 1e5, "z": 1e4, "vx": 100.0, "vy": 100.0, "vz": 100.0},
}


class StateEstimator:
    """Keeps the latest ATTITUDE and LOCAL_POSITION_NED; `estimate()` combines them.

    `estimate()` returns None while either message is missing, older than `max_age_s` (vehicle
    time) relative to the other; a message with a non-finite number or one outside physical ranges
    (PHYSICAL_LIMITS) is refused (counted in `rejected`): the controller never acts on a broken state.
    """

    def __init__(self, heading_rad: float = 0.0, max_age_s: float = 0.1) -> None:
        self.heading_rad = heading_rad
        self.max_age_s = max_age_s
        self.attitude = None
        self.position = None
        self.rejected = 0  # messages with non-finite numbers

    def update(self, msg) -> None:
        kind = msg.get_type()
        limits = PHYSICAL_LIMITS.get(kind)
        if limits is None:
            return
        values = [getattr(msg, name) for name in limits]
        if not all(math.isfinite(v) and abs(v) <= limits[n] for n, v in zip(limits, values)):
            self.rejected += 1
            return
        if kind == "ATTITUDE":
            self.attitude = msg
        else:
            self.position = msg

    def estimate(self) -> QuadState | None:
        att, pos = self.attitude, self.position
        if att is None or pos is None:
            return None
        t_att, t_pos = att.time_boot_ms / 1000.0, pos.time_boot_ms / 1000.0
        if abs(t_att - t_pos) > self.max_age_s:
            return None
        psi = self.heading_rad
        x, y = to_heading_frame(pos.x, pos.y, psi)
        vx, vy = to_heading_frame(pos.vx, pos.vy, psi)
        values = np.array([att.roll, att.pitch, att.rollspeed, att.pitchspeed, vx, vy, x, y], dtype=float)
        return QuadState(max(t_att, t_pos), values, float(-pos.z), float(-pos.vz), float(att.yaw))
