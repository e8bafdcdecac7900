"""The vehicle's own position estimate, and what a GPS glitch does to it (as ArduCopter's EKF3 does).

Without a glitch the estimate is the truth (the sensor noise of `sim.faults` goes on top). A glitch is
set as on ArduPilot's SITL: the parameters SIM_GPS1_GLTCH_X and SIM_GPS1_GLTCH_Y offset the GPS
position north and east, in degrees of latitude and longitude, from the moment they are set until
they are set back to 0. The estimate fuses the offset GPS: its position error follows the GPS
innovation i (GPS - estimate) at `1 / FUSE_TAU_S`, and its velocity error lags the rate of that
slide, as measured on ArduCopter 4.7 SITL (3 m north: the estimate slid 1 m in 0.6 s and 3 m in
about 3 s, its velocity 0.1 m/s off after 0.25 s and 0.5 m/s off after 1 s; docs/safety.md). The
flight controller flies this estimate (its position control follows the slide with the real
vehicle), LOCAL_POSITION_NED and GLOBAL_POSITION_INT report it, and EKF_STATUS_REPORT reports its
innovation ratios (|i| / POSITION_GATE_M: 3 m shows 0.8, as EKF3 did). SIM_STATE stays the truth.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from autopilot.geometry import EARTH_RADIUS_M
from sim.quadrotor_fdm import VehicleTruth

FUSE_TAU_S = 1.2  # the position error's time constant towards the GPS
VELOCITY_SHARE = 0.6  # the velocity error: this share of the slide's rate ...
VELOCITY_TAU_S = 0.8  # ... reached with this lag
POSITION_GATE_M = 3.75  # innovation of ratio 1
VELOCITY_GATE_MPS = 2.5
GLITCH_PARAMS = {"SIM_GPS1_GLTCH_X": 0.0, "SIM_GPS1_GLTCH_Y": 0.0}  # degrees of latitude, longitude


class PositionEstimate:
    """The estimate's error (north, east) and its innovation, stepped with the flight controller."""

    def __init__(self, params: dict[str, float], home_lat_deg: float) -> None:
        self.params = params
        self._m_per_deg = (
            math.radians(1.0) * EARTH_RADIUS_M,
            math.radians(1.0) * EARTH_RADIUS_M * math.cos(math.radians(home_lat_deg)),
        )
        self.error_ne_m = np.zeros(2)
        self.velocity_error_ne_mps = np.zeros(2)
        self.innovation_ne_m = np.zeros(2)

    def gps_offset_ne_m(self) -> np.ndarray:
        p = self.params
        return np.array([p["SIM_GPS1_GLTCH_X"] * self._m_per_deg[0], p["SIM_GPS1_GLTCH_Y"] * self._m_per_deg[1]])

    def step(self, dt_s: float) -> None:
        self.innovation_ne_m = self.gps_offset_ne_m() - self.error_ne_m
        slide = self.innovation_ne_m / FUSE_TAU_S
        self.error_ne_m = self.error_ne_m + slide * dt_s
        self.velocity_error_ne_mps += (VELOCITY_SHARE * slide - self.velocity_error_ne_mps) * (dt_s / VELOCITY_TAU_S)

    @property
    def position_ratio(self) -> float:
        return float(np.hypot(*self.innovation_ne_m) / POSITION_GATE_M)

    @property
    def velocity_ratio(self) -> float:
        return float(np.hypot(*self.velocity_error_ne_mps) / VELOCITY_GATE_MPS)

    def of(self, truth: VehicleTruth) -> VehicleTruth:
        """What the vehicle believes: the truth moved by the estimate's error (the truth itself without one)."""
        if not (self.error_ne_m.any() or self.velocity_error_ne_mps.any()):
            return truth
        pos, vel = truth.position_ned_m.copy(), truth.velocity_ned_mps.copy()
        pos[:2] += self.error_ne_m
        vel[:2] += self.velocity_error_ne_mps
        return replace(truth, position_ned_m=pos, velocity_ned_mps=vel)
