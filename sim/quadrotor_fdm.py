"""JSBSim flight dynamics of the SITL quadrotor (`sim/jsbsim/aircraft/quad450`).

Only rotor forces and moments, translational drag, wind and gravity act on the airframe: each
step the four motor commands (0..1) pass a first-order lag, become rotor thrusts along body -z
and a yaw reaction moment, and the drag of the air-relative velocity is applied along the body
axes. JSBSim integrates the rigid body (WGS84 gravity, ground contact) at `rate_hz`.

Units: JSBSim's external forces are lbf whatever the XML says (the yaw torque is a couple of
two side forces, since this JSBSim build has no external moment element); this module
speaks SI (N, m, s, rad) and converts at the boundary. Frames: local NED relative to the start
point (home); body FRD.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from autopilot.geometry import EARTH_RADIUS_M, wrap_pi

try:
    import jsbsim
except ModuleNotFoundError:  # a companion computer's install: the simulator is the [sim] extra
    jsbsim = None

JSBSIM_MISSING = (
    "the simulator needs JSBSim, which the companion's install leaves out: "
    "pip install 'rlrco-autopilot[sim]' (from a checkout: pip install -e '.[sim]')"
)


def require_jsbsim() -> None:
    """ValueError saying how to install JSBSim when it is not installed."""
    if jsbsim is None:
        raise ValueError(JSBSIM_MISSING)


JSBSIM_ROOT = Path(__file__).parent / "jsbsim"
N_TO_LBF = 1.0 / 4.4482216152605
YAW_COUPLE_ARM_M = 0.1  # the yaw couple's forces act 0.1 m ahead of and behind the CG (see the XML)
FT = 0.3048
# ArduCopter X: motors 1 and 2 spin CCW (reaction torque yaws the body right, +z down), 3 and 4 CW
MOTOR_YAW_SIGN = np.array([1.0, 1.0, -1.0, -1.0])
YAW_SIGNS = tuple(MOTOR_YAW_SIGN.tolist())
# the external forces set every step: the four rotors, then the two sides of the yaw couple
ROTOR_FORCES = ("rotor1", "rotor2", "rotor3", "rotor4", "yaw_front", "yaw_aft")


@dataclass(frozen=True)
class QuadrotorParams:
    """Physical constants of the airframe (the XML holds mass, inertia and geometry)."""

    mass_kg: float = 1.5
    max_thrust_per_motor_n: float = 7.5  # about twice the hover thrust
    motor_time_constant_s: float = 0.04  # first-order lag from command to thrust
    yaw_torque_per_thrust_m: float = 0.016  # rotor drag torque over thrust
    drag_linear_n_per_mps: tuple[float, float, float] = (0.25, 0.25, 0.4)  # body x, y, z
    drag_quadratic_n_per_mps2: tuple[float, float, float] = (0.04, 0.04, 0.08)
    rate_hz: float = 400.0  # JSBSim integration rate
    home_lat_deg: float = 47.397742
    home_lon_deg: float = 8.545594
    home_alt_amsl_m: float = 488.0


@dataclass(frozen=True)
class WindSettings:
    """Steady wind plus gusts (a first-order Gauss-Markov process per axis); off by default."""

    north_mps: float = 0.0
    east_mps: float = 0.0
    down_mps: float = 0.0
    gust_std_mps: float = 0.0
    gust_time_constant_s: float = 2.0


@dataclass
class VehicleTruth:
    """The simulator's ground truth at one instant (what SIM_STATE reports)."""

    time_s: float
    position_ned_m: NDArray
    velocity_ned_mps: NDArray
    euler_rad: NDArray  # roll, pitch, yaw
    body_rates_radps: NDArray  # p, q, r (FRD)
    specific_force_body_mps2: NDArray  # what an accelerometer measures, (0, 0, -g) at rest
    height_agl_m: float
    on_ground: bool
    motor_thrust_n: NDArray = field(default_factory=lambda: np.zeros(4))


@contextlib.contextmanager
def _quiet_stdout():
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), 1)
            yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


class QuadrotorFdm:
    """One vehicle in its own FGFDMExec (a second model in one executive breaks property ties)."""

    def __init__(self, params: QuadrotorParams = QuadrotorParams(), wind: WindSettings = WindSettings(), seed: int = 0):
        self.params, self.wind = params, wind
        self._rng = np.random.default_rng(seed)
        self._gust = [0.0, 0.0, 0.0]  # m/s, NED
        require_jsbsim()
        jsbsim.FGJSBBase().debug_lvl = 0
        fdm = jsbsim.FGFDMExec(str(JSBSIM_ROOT))
        fdm.set_debug_level(0)
        with _quiet_stdout():  # JSBSim prints notes about default axis systems from C++
            loaded = fdm.load_model("quad450")
        if not loaded:
            raise RuntimeError(f"JSBSim could not load the quadrotor model from {JSBSIM_ROOT}")
        self.dt_s = 1.0 / params.rate_hz
        fdm.set_dt(self.dt_s)
        fdm["ic/lat-geod-deg"] = params.home_lat_deg
        fdm["ic/long-gc-deg"] = params.home_lon_deg
        fdm["ic/terrain-elevation-ft"] = params.home_alt_amsl_m / FT
        fdm["ic/h-agl-ft"] = 0.1 / FT
        fdm["ic/psi-true-deg"] = 0.0
        self.fdm = fdm
        nodes = fdm.get_property_manager()  # writes through a node: 0.16 us, through its name 1.5 us
        self._rotor_nodes = [nodes.get_node(f"external_reactions/{name}/magnitude") for name in ROTOR_FORCES]
        self._drag_nodes = [nodes.get_node(f"external_reactions/drag_{axis}/magnitude") for axis in "xyz"]
        self._wind_nodes = [nodes.get_node(f"atmosphere/wind-{axis}-fps", True) for axis in ("north", "east", "down")]
        self._air_nodes = [nodes.get_node(f"velocities/{axis}-aero-fps") for axis in "uvw"]
        self._thrust = [0.0] * 4  # N per rotor, after the motor lag
        self._apply_rotor_forces()  # forces must be set before run_ic, or the first step runs without them
        self._apply_drag()
        if not fdm.run_ic():
            raise RuntimeError("JSBSim failed to initialise the quadrotor")
        self._lat0 = np.deg2rad(params.home_lat_deg)
        self._lon0 = np.deg2rad(params.home_lon_deg)
        self._h0 = fdm["position/h-sl-meters"]
        for _ in range(int(0.5 * params.rate_hz)):  # settle on the skids
            fdm.run()
        self._h0 = fdm["position/h-sl-meters"]
        self.time_s = 0.0

    def step(self, motor_commands, steps: int = 1) -> None:
        """Advance `steps` JSBSim steps holding motor commands in [0, 1] (clipped; NaN counts as 0).

        The motor lag and rotor forces are updated every step; drag and wind once per call (they
        change slowly; a call spans one flight-controller period). Plain floats, not numpy: 800 calls
        a second under the firmware, and four-element arrays cost more than the JSBSim step itself."""
        p, fdm = self.params, self.fdm
        full_n = p.max_thrust_per_motor_n
        target = [min(max(u, 0.0), 1.0) * full_n if u == u else 0.0 for u in map(float, motor_commands)]
        self._update_wind(steps * self.dt_s)
        self._apply_drag()
        keep = p.motor_time_constant_s / (p.motor_time_constant_s + self.dt_s)  # first-order lag per step
        for _ in range(steps):
            self._thrust = [t + keep * (thrust - t) for t, thrust in zip(target, self._thrust)]
            self._apply_rotor_forces()
            fdm.run()
        self.time_s += steps * self.dt_s

    def _apply_rotor_forces(self) -> None:
        thrust_n = self._thrust
        yaw_nm = self.params.yaw_torque_per_thrust_m * sum(s * t for s, t in zip(YAW_SIGNS, thrust_n))
        couple_lbf = yaw_nm / (2 * YAW_COUPLE_ARM_M) * N_TO_LBF  # two equal, opposite side forces
        for node, value in zip(self._rotor_nodes, [t * N_TO_LBF for t in thrust_n] + [couple_lbf, couple_lbf]):
            node.set_double_value(value)

    def _apply_drag(self) -> None:
        p = self.params
        for node, air, linear, quadratic in zip(
            self._drag_nodes, self._air_nodes, p.drag_linear_n_per_mps, p.drag_quadratic_n_per_mps2
        ):
            v_mps = air.get_double_value() * FT  # the air-relative velocity along this body axis
            node.set_double_value((-linear * v_mps - quadratic * abs(v_mps) * v_mps) * N_TO_LBF)

    def _update_wind(self, dt_s: float) -> None:
        w = self.wind
        if w.gust_std_mps > 0:
            a = min(dt_s / w.gust_time_constant_s, 1.0)
            kick = w.gust_std_mps * math.sqrt(2 * a)
            noise = self._rng.normal(size=3).tolist()
            self._gust = [g + (-a * g + kick * n) for g, n in zip(self._gust, noise)]
        elif not (w.north_mps or w.east_mps or w.down_mps):
            return  # calm air: nothing to write
        for node, steady, gust in zip(self._wind_nodes, (w.north_mps, w.east_mps, w.down_mps), self._gust):
            node.set_double_value((steady + gust) / FT)

    def truth(self) -> VehicleTruth:
        fdm = self.fdm
        lat, lon = fdm["position/lat-geod-rad"], fdm["position/long-gc-rad"]
        north = (lat - self._lat0) * EARTH_RADIUS_M
        east = (lon - self._lon0) * EARTH_RADIUS_M * np.cos(self._lat0)
        down = self._h0 - fdm["position/h-sl-meters"]
        h_agl = fdm["position/h-agl-ft"] * FT
        vel = np.array([fdm["velocities/v-north-fps"], fdm["velocities/v-east-fps"], fdm["velocities/v-down-fps"]]) * FT
        return VehicleTruth(
            time_s=self.time_s,
            position_ned_m=np.array([north, east, down]),
            velocity_ned_mps=vel,
            euler_rad=np.array([fdm["attitude/phi-rad"], fdm["attitude/theta-rad"], wrap_pi(fdm["attitude/psi-rad"])]),
            body_rates_radps=np.array(
                [fdm["velocities/p-rad_sec"], fdm["velocities/q-rad_sec"], fdm["velocities/r-rad_sec"]]
            ),
            specific_force_body_mps2=np.array(
                [
                    fdm["accelerations/a-pilot-x-ft_sec2"],
                    fdm["accelerations/a-pilot-y-ft_sec2"],
                    fdm["accelerations/a-pilot-z-ft_sec2"],
                ]
            )
            * FT,
            height_agl_m=h_agl,
            on_ground=bool(h_agl < 0.12 and abs(vel[2]) < 0.3),
            motor_thrust_n=np.array(self._thrust),
        )
