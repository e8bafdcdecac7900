"""Telemetry -> the controller's state: the paper's 8-dimensional quadrotor state.

    [roll_rad, pitch_rad, roll_rate_radps, pitch_rate_radps, vx_mps, vy_mps, x_m, y_m]

x and y are in a heading-aligned frame relative to home (the origin of LOCAL_POSITION_NED, which
ArduCopter sets with its EKF origin): x forward along the held heading, y to the right. With
heading psi (rad, from north, clockwise):  x = cos(psi) N + sin(psi) E,  y = -sin(psi) N + cos(psi) E.
Roll and pitch are ATTITUDE's Euler angles (with the yaw held at psi they are the tilts about the
heading frame's axes); the rates are the body rates p and q of ATTITUDE.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from autopilot.geometry import to_heading_frame
from autopilot.vehicle import Attitude, LocalPosition
from autopilot.vocabulary import QUAD_STATES


@dataclass(frozen=True)
class QuadState:
    """One state estimate, at vehicle time `t_s`."""

    t_s: float  # vehicle time of the newer of the two samples, s
    values: NDArray  # [8] in QUAD_STATES order
    altitude_m: float  # above home (-D of LOCAL_POSITION_NED)
    climb_mps: float  # up positive
    yaw_rad: float  # ATTITUDE yaw

    names = QUAD_STATES


class StateEstimator:
    """Keeps the latest attitude and local position samples (the vehicle facade refuses broken
    messages before they become samples); `estimate()` combines them. It returns None while either
    is missing, or when they are more than `max_age_s` (vehicle time) apart."""

    def __init__(self, heading_rad: float = 0.0, max_age_s: float = 0.1) -> None:
        self.heading_rad = heading_rad  # the held heading the frame is aligned with
        self.max_age_s = max_age_s
        self.attitude: Attitude | None = None
        self.position: LocalPosition | None = None

    def hold_heading(self, heading_rad: float) -> None:
        """Align the frame with this heading from now on."""
        self.heading_rad = heading_rad

    def update_attitude(self, sample: Attitude) -> None:
        self.attitude = sample

    def update_position(self, sample: LocalPosition) -> None:
        self.position = sample

    def estimate(self) -> QuadState | None:
        att, pos = self.attitude, self.position
        if att is None or pos is None or abs(att.t_s - pos.t_s) > self.max_age_s:
            return None
        psi = self.heading_rad
        x, y = to_heading_frame(pos.north_m, pos.east_m, psi)
        vx, vy = to_heading_frame(pos.north_mps, pos.east_mps, psi)
        values = np.array([att.roll_rad, att.pitch_rad, att.roll_rate_radps, att.pitch_rate_radps, vx, vy, x, y])
        return QuadState(max(att.t_s, pos.t_s), values, -pos.down_m, -pos.down_mps, att.yaw_rad)
