"""The SITL vehicle: JSBSim quadrotor + ArduCopter-like flight controller + MAVLink endpoint.

MAVLink 2 as ArduCopter speaks it (sysid 1, compid 1; see shared mavlink-conventions): HEARTBEAT
at 1 Hz and STATUSTEXT always, every other stream off until asked (SET_MESSAGE_INTERVAL,
REQUEST_DATA_STREAM) with rates per link; COMMAND_ACK for every COMMAND_LONG / COMMAND_INT;
SET_MODE and DO_SET_MODE; arming (both force codes); NAV_TAKEOFF, NAV_LAND; SET_ATTITUDE_TARGET
(GUIDED, GUIDED_NOGPS) and SET_POSITION_TARGET_LOCAL_NED (GUIDED); a small parameter set;
ArduCopter's geofence (FENCE_* parameters, the fence uploaded as MAV_MISSION_TYPE_FENCE, breach
actions, FENCE_STATUS); SIM_STATE with the ground truth. Every timestamp is vehicle time. Bad
input (garbage, NaN targets, messages for other systems) is dropped and counted, never acted on.

`SitlVehicle` is the composition of its seams, each a module:
  sim/clock.py       the clock: free-running at the speedup, or lockstep with the attitude targets
  sim/faults.py      the fault model for tests (seeded): per-link loss, latency and outage, sensor noise
  sim/estimate.py    the vehicle's position estimate, and a GPS glitch's slide of it (SIM_GPS1_GLTCH_X/Y)
  sim/routing.py     routing between links, as ArduPilot routes MAVLink
  sim/commands.py    command handlers (COMMAND_LONG/INT, modes, arming, intervals, params, targets)
  sim/telemetry.py   HEARTBEAT, the telemetry encoders (message id -> encoder), per-link streams
  sim/mission_store.py  missions and the fence, uploaded and downloaded with the mission protocol (AUTO is not built)
  sim/fence.py       the geofence: its parameters, breach check every period, the response to a breach

Not yet built (see the issue): BRAKE's exact deceleration (ours stops as the velocity loop allows, then
holds where it stopped), ArduPilot's unsigned-on-channel-0 exception.
"""

from __future__ import annotations

import asyncio
import math
from dataclasses import dataclass, field

import numpy as np

from autopilot.link import Link, open_link
from autopilot.link.codec import MavCodec
from autopilot.link.lockstep import MARKER_COMPONENT, is_answer, marker
from autopilot.link.modes import GUIDED_MODES
from autopilot.vocabulary import QUAD_DT_S
from sim.clock import Clock, Lockstep
from sim.commands import handle, set_mode
from sim.dataflash import DataflashWriter
from sim.estimate import GLITCH_PARAMS, PositionEstimate
from sim.faults import FaultyLink, LinkFaults, SensorNoise
from sim.fence import Fence
from sim.fence import default_params as fence_params
from sim.flight_controller import FlightController
from sim.mission_store import MissionStore
from sim.quadrotor_fdm import QuadrotorFdm, QuadrotorParams, VehicleTruth, WindSettings
from sim.routing import COMPID, SYSID, route
from sim.telemetry import SIM_STATE, Snapshot, Streams, encode, heartbeat

__all__ = ["LinkFaults", "LinkState", "SensorNoise", "SitlSettings", "SitlVehicle", "run_sitl"]

HEARTBEAT_PERIOD_S = 1.0
STATUSTEXT_LENGTH = 50  # characters in one STATUSTEXT


@dataclass(frozen=True)
class SitlSettings:
    """Everything `python -m sim` can set: links, time, seed, wind, faults, noise, lockstep."""

    links: tuple[str, ...] = ("tcpin:127.0.0.1:5760",)
    speedup: float = 1.0  # simulated seconds per wall second
    position_estimate_delay_s: float = 5.0  # arming refused and no LOCAL_POSITION_NED until then
    seed: int = 0
    wind: WindSettings = WindSettings()
    frame_s: float = 0.01  # simulated time advanced per scheduler tick
    controller_rate_hz: float = 100.0  # flight-controller loop rate; JSBSim steps at 400 Hz beneath it
    signing_key: bytes | None = None  # MAVLink 2 signing on every link (unsigned frames are dropped)
    link_faults: tuple[LinkFaults, ...] = ()  # per link, in the order of `links` (missing: none)
    noise: SensorNoise = SensorNoise()
    lockstep: bool = False  # in guided modes with attitude targets streaming, each target releases one frame
    lockstep_frame_s: float = QUAD_DT_S  # vehicle time per lockstep frame (the companion's control period)
    lockstep_timeout_s: float = 1.0  # wall-clock bound: a frame runs anyway after this long
    dataflash_path: str | None = None  # write the flight controller's own DataFlash log (.BIN) here

    def __post_init__(self) -> None:
        if not (self.speedup > 0 and math.isfinite(self.speedup)):
            raise ValueError(f"speedup must be a positive number, got {self.speedup}")
        if not self.links:
            raise ValueError("at least one link is needed")
        if not 10.0 <= self.controller_rate_hz <= 400.0:
            raise ValueError(f"controller_rate_hz must be within 10..400, got {self.controller_rate_hz}")

    def faults_of(self, i: int) -> LinkFaults:
        return self.link_faults[i] if i < len(self.link_faults) else LinkFaults()


@dataclass
class LinkState(FaultyLink):
    """One of the vehicle's links: its faults, its own stream rates (per link, as ArduPilot) and its counters."""

    streams: Streams = field(default_factory=Streams)
    seen: set[tuple[int, int]] = field(default_factory=set)  # (system, component) heard here, for routing
    routed: int = 0  # messages forwarded to this link
    dropped: int = 0  # messages ignored (other systems, unknown, invalid)


class SitlVehicle:
    """The vehicle: airframe and flight controller, its links, their router, the command handlers, the telemetry
    and the clock. `start()` opens the links, `run()` flies until `stopped`, `close()` closes the links."""

    def __init__(self, settings: SitlSettings = SitlSettings()) -> None:
        self.settings = settings
        self.airframe = QuadrotorParams()
        self.fdm = QuadrotorFdm(self.airframe, settings.wind, settings.seed)
        self.fc = FlightController(self.airframe, settings.position_estimate_delay_s)
        self.substeps = max(1, round(self.airframe.rate_hz / settings.controller_rate_hz))  # JSBSim steps a period
        self.period_s = self.substeps * self.fdm.dt_s  # one flight-controller period
        self.time_s = 0.0
        self.links: list[LinkState] = []
        self.missions = MissionStore()
        self.fc.params.update(fence_params())  # served and set like the controller's own
        self.fc.params.update(GLITCH_PARAMS)  # SIM_GPS1_GLTCH_X / _Y, as ArduPilot's SITL
        self.estimate = PositionEstimate(self.fc.params, self.airframe.home_lat_deg)
        home_e7 = (self.airframe.home_lat_deg * 1e7, self.airframe.home_lon_deg * 1e7)
        self.fence = Fence(self.fc.params, home_e7, self.fc.say)
        self.fc.prearm_checks.append(lambda: self.fence.prearm_failure(self.fc.position_ok))
        self.mission_link: LinkState | None = None  # the link of the last mission message
        self.lockstep = Lockstep(settings.lockstep, settings.lockstep_frame_s, settings.lockstep_timeout_s)
        self.clock = Clock(settings.speedup, settings.frame_s, self.lockstep)
        self._markers = MavCodec((SYSID, MARKER_COMPONENT), settings.signing_key)  # the frame markers' own sender
        self.stopped = asyncio.Event()
        self._rng = np.random.default_rng(settings.seed + 1)  # faults and sensor noise
        self._next_heartbeat_s = 0.0
        self.dataflash = None if settings.dataflash_path is None else DataflashLog(settings.dataflash_path, self.fc)

    # -- running -----------------------------------------------------------------------------
    async def start(self) -> list[str]:
        """Open the links; returns the addresses served (with real ports)."""
        served = []
        for i, url in enumerate(self.settings.links):
            link = await open_link(url, source=(SYSID, COMPID), key=self.settings.signing_key)
            self.links.append(LinkState(link, self.settings.faults_of(i), self._rng, lambda: self.time_s))
            served.append(_served_address(link))
        return served

    async def run(self) -> None:
        """Advance the simulation in step with the wall clock (times the speedup) until stopped."""
        await self.clock.run(self, self.stopped)

    async def close(self) -> None:
        self.stopped.set()
        for ls in self.links:
            await ls.link.close()
        if self.dataflash is not None:
            self.dataflash.close()

    def has_client(self) -> bool:
        return any(ls.link.peers for ls in self.links)

    def send_marker(self, time_s: float) -> None:
        frame = self._markers.encode(marker(self._markers, time_s))
        for ls in self.links:
            ls.link.send_bytes(frame)  # past the link's faults

    def lockstep_engaged(self) -> bool:
        """Lockstep holds time while a guided mode is active and attitude targets are streaming."""
        return self.lockstep.engaged(self.fc.mode in GUIDED_MODES and self.fc.armed)

    def step(self) -> None:
        """One flight-controller period (control, then `substeps` JSBSim steps), then the messages due."""
        self.fdm.step(self.fc.update(self.estimate.of(self.fdm.truth()), self.period_s), self.substeps)
        self.time_s = self.fdm.time_s
        self.estimate.step(self.period_s)
        truth = self.fdm.truth()
        self._check_fence(self.estimate.of(truth))  # as ArduCopter's: on the vehicle's own estimate
        self._send_due(truth)
        if self.dataflash is not None:
            self.dataflash.step(self.estimate.of(truth))

    def _check_fence(self, truth: VehicleTruth) -> None:
        """The geofence every period (ArduCopter checks at 25 Hz), armed or not; it acts only when armed."""
        self.fence.load(self.missions.fence)
        new = self.fence.check(truth.position_ned_m, self.fc.position_ok, self.fc.landed, self.time_s)
        self.fence.respond(new, self.fc, lambda mode: set_mode(self, mode))

    # -- incoming ------------------------------------------------------------------------------
    def poll(self) -> None:
        """Route or handle every message that arrived and survived the faults."""
        for ls in self.links:
            for msg in ls.receive():
                if self.lockstep.marker_s is not None and is_answer(msg, self.lockstep.marker_s):
                    self.lockstep.answer(self.lockstep.marker_s)
                    continue
                if route(msg, ls, self.links):
                    continue
                try:
                    handle(self, ls, msg)
                except (ValueError, TypeError, OverflowError):
                    ls.dropped += 1

    # -- outgoing ------------------------------------------------------------------------------
    def telemetry(self, ls: LinkState, mid: int, truth: VehicleTruth):
        """Message `mid` for link `ls` (None: not simulated, or nothing to send now)."""
        snapshot = Snapshot.of(ls.link.codec.mav, self.time_s, truth, self.fc, self.airframe, self.fence, self.estimate)
        return encode(mid, snapshot)

    def _send_due(self, truth: VehicleTruth) -> None:
        for ls in self.links:
            ls.flush()
        if self.mission_link is not None:
            for reply in self.missions.poll(self.time_s, self.mission_link.link.codec.mav):
                self.mission_link.send(reply)
        for severity, text in self.fc.status_texts:
            for ls in self.links:
                ls.send(ls.link.codec.mav.statustext_encode(severity, text.encode()[:STATUSTEXT_LENGTH]))
        self.fc.status_texts.clear()
        if self.fence.status_due:  # a new breach: FENCE_STATUS on every link at once, as AC_Fence::record_breach
            self.fence.status_due = False
            for ls in self.links:
                ls.send(self.fence.status(ls.link.codec.mav))
        if self.time_s >= self._next_heartbeat_s:
            self._next_heartbeat_s = self.time_s + HEARTBEAT_PERIOD_S
            for ls in self.links:
                ls.send(heartbeat(ls.link.codec.mav, self.fc))
        for ls in self.links:
            for mid in ls.streams.due(self.time_s):
                believed = self.estimate.of(truth)
                reported = truth if mid == SIM_STATE else self.settings.noise.measure(believed, self._rng)
                ls.send(self.telemetry(ls, mid, reported))


class DataflashLog:
    """The flight controller's DataFlash log as ArduCopter writes it with LOG_BITMASK bit 0
    (ATTITUDE_FAST): ANG and RATE every period, XKF1 at 25 Hz, MODE and ARM when they change, PARM at
    the start (ATC_RATE_FF_ENAB 0: this controller has no input shaping, its target is the input)."""

    XKF1_PERIOD_S = 0.04

    def __init__(self, path: str, fc: FlightController) -> None:
        self.writer, self.fc = DataflashWriter(path), fc
        self.writer.params(0.0, {**fc.params, "LOG_BITMASK": 176127, "ATC_RATE_FF_ENAB": 0, "ATC_INPUT_TC": 0.0})
        self._mode = self._armed = None
        self._next_xkf1_s = 0.0

    def step(self, est: VehicleTruth) -> None:
        w, fc, t = self.writer, self.fc, est.time_s
        if fc.mode != self._mode:
            self._mode = fc.mode
            w.write("MODE", t, fc.mode, fc.mode, 0)
        if fc.armed != self._armed:
            self._armed = fc.armed
            w.write("ARM", t, int(fc.armed), 0, 0, 0)
        target, euler, rates = (np.degrees(a) for a in (fc.euler_target_rad, est.euler_rad, est.body_rates_radps))
        w.write("ANG", t, target[0], euler[0], target[1], euler[1], target[2], euler[2])
        w.write("RATE", t, 0.0, rates[0], 0.0, rates[1], 0.0, rates[2])
        if t >= self._next_xkf1_s - 1e-9:
            self._next_xkf1_s = t + self.XKF1_PERIOD_S
            (vn, ve, vd), (pn, pe, pd) = est.velocity_ned_mps, est.position_ned_m
            w.write("XKF1", t, 0, euler[0], euler[1], euler[2], vn, ve, vd, pn, pe, pd)

    def close(self) -> None:
        self.writer.close()


def _served_address(link: Link) -> str:
    """Where the link is: a listener's real address (port 0 asks for any free one), else the URL's."""
    local = link.local_address
    if link.address.kind in ("udpin", "tcpin") and local:
        return f"{link.address.kind}:{local[0]}:{local[1]}"
    return str(link.address)


async def run_sitl(settings: SitlSettings, on_ready=None) -> None:
    """Start the vehicle, report the addresses, run until cancelled; closes the links."""
    vehicle = SitlVehicle(settings)
    served = await vehicle.start()
    if on_ready is not None:
        on_ready(served, vehicle)
    try:
        await vehicle.run()
    finally:
        await vehicle.close()
