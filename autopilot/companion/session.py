"""One flight of the companion as one object: a `FlightSession` over a connected vehicle, with its
collaborators given at construction and its phases as methods.

    session = FlightSession(vehicle, settings, journal, make_controller, make_monitor=..., mission=...,
                            backstop=AutopilotBackstop(), episodes=3, training_logs=[...])
    summary = await session.run()      # preflight -> arm -> fly (-> re-learn -> fly ...) -> land

- preflight: the vehicle's mission (when it is to be flown), the re-learning worker, the streams,
  the position estimate, the telemetry rates: everything on the ground, before anything arms;
- arm: GUIDED, the autopilot's own fence and hold speed (the backstop), arming with retries, takeoff; or taking
  over a vehicle already flying in a guided mode; then the controller, the monitor and the loop;
- fly: the control loop with the controller, once per episode (Algorithm 1: between episodes the
  models are re-learned while the vehicle holds the last waypoint);
- land: LAND and wait for disarm, then the vehicle's previous fence back; or nothing when the pilot
  has the vehicle.

`run_flight` opens everything a session needs from a URL (the link, the recorder, the journal, the
logging to /log, SIGINT / SIGTERM to stop) and closes it whatever happens.
"""

from __future__ import annotations

import asyncio
import logging
import math
import signal
from collections.abc import Callable
from pathlib import Path

from autopilot.companion.backstop import AutopilotBackstop
from autopilot.companion.commands import Commander
from autopilot.companion.controllers import Controller, HoldUntil
from autopilot.companion.estimate import StateEstimator
from autopilot.companion.ground_station import MissionChanges
from autopilot.companion.journal import FlightJournal
from autopilot.companion.loop import ControlLoop
from autopilot.companion.missions import Fence, Mission, waypoints_from_items
from autopilot.companion.monitor import SafetyMonitor
from autopilot.companion.preflight import (
    arm_with_retries,
    ask_for_streams,
    check_telemetry_rates,
    set_mode_with_retries,
    take_off,
    wait_until,
)
from autopilot.companion.relearning import Relearner
from autopilot.companion.safety import SafetyLayer
from autopilot.companion.settings import FlightSettings, FlightSummary
from autopilot.outcomes import AtEnd, FlightResult
from autopilot.vehicle import Attitude, CommandRefused, CommandTimeout, LocalPosition, Vehicle, VehicleError
from autopilot.vehicle.mission import download_mission
from autopilot.vocabulary import QUAD_STATES
from logs.recorder import Recorder

log = logging.getLogger(__name__)

ControllerFactory = Callable[[float, Mission | None], Controller]  # (heading_rad, mission) -> controller
MonitorFactory = Callable[[Controller, Mission | None], SafetyMonitor]


class FlightSession:
    def __init__(
        self,
        vehicle: Vehicle,
        settings: FlightSettings,
        journal: FlightJournal,
        make_controller: ControllerFactory,
        *,
        make_monitor: MonitorFactory | None = None,
        mission: Mission | None = None,
        backstop: AutopilotBackstop | None = None,
        field_fence: Fence | None = None,
        episodes: int = 1,
        training_logs: tuple = (),
        stop: asyncio.Event | None = None,
    ) -> None:
        """`mission` None: no waypoints (an excitation flight); its waypoints None: the vehicle's own.
        `field_fence`: without a mission, the fence the backstop arms around an excitation's field.
        `episodes` > 1: re-learn from `training_logs` plus this flight's log between passes."""
        if episodes < 1:
            raise ValueError(f"--episodes must be >= 1, got {episodes}")
        self.vehicle, self.settings, self.journal = vehicle, settings, journal
        self.make_controller, self.make_monitor = make_controller, make_monitor
        self.mission, self.backstop, self.episodes = mission, backstop, episodes
        self.field_fence = field_fence
        self.stop = stop or asyncio.Event()  # set by SIGINT / SIGTERM: land and finish
        heading = 0.0 if settings.heading_deg is None else math.radians(settings.heading_deg)
        self.estimator = StateEstimator(heading, clock=lambda: vehicle.time_s)
        vehicle.telemetry.watch(Attitude, self.estimator.update_attitude)
        vehicle.telemetry.watch(LocalPosition, self.estimator.update_position)
        self.commander = Commander(vehicle, journal, self.estimator)
        log_path = journal.recorder.path if journal.recorder is not None else Path("flight.mcap")
        self.relearner = Relearner(training_logs, log_path, journal) if episodes > 1 else None
        self.controller: Controller | None = None  # built when the heading is known (`arm`)
        self.monitor: SafetyMonitor | None = None
        self.loop: ControlLoop | None = None

    async def run(self) -> FlightSummary:
        """preflight -> arm -> fly -> land; the worker is ended whatever happens."""
        summary = FlightSummary(result=FlightResult.NOT_FLOWN)
        try:
            await self.preflight()
            await self.arm()
            summary = await self.fly()
            await self.land(summary)
            return summary
        except (VehicleError, TimeoutError, ValueError) as e:
            await self._land_after_failure(e)
            raise
        finally:
            self.vehicle.requests.serve(None)
            if self.relearner is not None:
                self.relearner.close()
            summary.counters = self.counters()
            self.journal.event("counters", **summary.counters)

    def counters(self) -> dict[str, int]:
        """What was refused or failed on the way, by kind: nothing swallowed goes unreported."""
        v, link = self.vehicle, self.vehicle.link.stats
        return {
            "bad_frames": link.bad_data,  # garbage, bad CRC, truncated
            "bad_signature": link.bad_signature,  # unsigned or wrongly signed, with signing on
            "unknown_messages": link.unknown,
            "rx_dropped": link.rx_dropped,  # read too slowly
            "other_systems": v.ignored,
            "refused_ground_station": v.requests.refused,
            "refused_messages": sum(v.telemetry.refused.values()),  # non-finite or impossible fields
            "refused_home": v.status.home_refused,
            "clock_rejected": v.clock_rejected,
            "timesync_refused": v.state_age.refused,  # not to a request of ours, or an implausible age
            **{f"refused_{k}": n for k, n in sorted(self.estimator.refused.items())},  # the physics gate
            "state_resets": self.estimator.resets,
            "watcher_errors": v.watcher_errors,  # bugs
            "tap_errors": v.tap_errors,
        }

    # -- the phases ----------------------------------------------------------------------------
    async def preflight(self) -> None:
        """On the ground: the vehicle's mission, the re-learning worker, streams, position, rates."""
        v, s = self.vehicle, self.settings
        if self.mission is not None and self.mission.waypoints is None:
            items = await download_mission(v)
            waypoints = waypoints_from_items(items, await vehicle_home(v, items))
            self.mission = self.mission.with_waypoints(waypoints)
            log.info("flying the vehicle's mission: %d waypoint(s)", len(waypoints))
        if self.mission is not None and self.mission.fence is None:
            self.mission = self.mission.fenced()
        if self.relearner is not None:
            self.relearner.start()  # fork the worker now, on the ground: forking in flight costs a deadline
        await ask_for_streams(v, s)
        log.info("waiting for the vehicle's position estimate (LOCAL_POSITION_NED)")
        await wait_until(
            lambda: self.estimator.position is not None and v.status.heartbeat is not None,
            s.position_timeout_s,
            "waiting for LOCAL_POSITION_NED (is the EKF origin set?)",
            self.stop,
        )
        await check_telemetry_rates(v, s)

    async def arm(self) -> None:
        """GUIDED, the backstop, arming, takeoff (or take over a vehicle flying guided); then the
        controller for the held heading, the monitor and the loop."""
        v, s, status = self.vehicle, self.settings, self.vehicle.status
        estimate = self.estimator.estimate()
        if status.armed and status.in_air(estimate.altitude_m if estimate else None) and status.guided:
            log.info("already flying in %s: taking over from here", status.mode_name)
            status.lock_home()
        else:
            await set_mode_with_retries(v, "GUIDED", s.arm_timeout_s)
            fence = self.mission.fence if self.mission is not None else self.field_fence
            if self.backstop is not None and fence is not None:
                await self.backstop.arm(v, fence, self.journal)
            await arm_with_retries(v, s.arm_timeout_s, self.stop)
            self.journal.event("home", home_e7=status.home_e7)  # locked at arming: the mission's frame
            await take_off(v, self.estimator, s, self.stop)
        if s.mode == "GUIDED_NOGPS" and status.mode_name != "GUIDED_NOGPS":
            await v.set_mode("GUIDED_NOGPS")
        if s.heading_deg is None:
            self.estimator.hold_heading(self.estimator.attitude.yaw_rad)
        log.info("holding heading %.1f deg; x forward, y right", math.degrees(self.estimator.heading_rad))
        self.controller = self.make_controller(self.estimator.heading_rad, self.mission)
        safety = None
        if self.make_monitor is not None:
            self.monitor = self.make_monitor(self.controller, self.mission)
            stand_down = self.stand_down_fence if self.backstop is not None else None
            safety = SafetyLayer(self.monitor, self.commander, self.journal, s, self.estimator, stand_down)
        if self.mission is not None:
            if self.mission.fence.vertices is not None:
                self.journal.event("fence", vertices_ne=self.mission.fence.vertices.tolist())
            self.vehicle.requests.serve(MissionChanges(self.mission, status, self.controller.set_waypoints))
        self.loop = ControlLoop(v, s, self.journal, self.estimator, self.commander, safety, self.stop)

    async def fly(self) -> FlightSummary:
        """The loop with the controller, once per episode, re-learning between them (Algorithm 1)."""
        total = FlightSummary()
        for episode in range(self.episodes):
            last = episode == self.episodes - 1
            if self.episodes > 1:
                log.info("episode %d/%d", episode + 1, self.episodes)
                self.journal.event("episode", episode=episode)
                self.controller.at_end = self.mission.at_end if last else AtEnd.LAND
                self.controller.set_waypoints(list(self.mission.waypoints))
            summary = await self.loop.run(self.controller)
            total.merge(summary)
            if summary.result != FlightResult.COMPLETE or last:
                break
            hold = await self.relearn(episode)
            total.merge(hold)
            if hold.result != FlightResult.COMPLETE:
                break  # stopped, pilot, link: the worker is ended (run's finally), never waited for
        return total

    async def relearn(self, episode: int) -> FlightSummary:
        """Algorithm 1, line 2, in flight: re-learn while the vehicle holds the last waypoint with the
        current model; a re-learned model that passes its check flies the next pass."""
        c = self.controller
        c.at_end = AtEnd.HOVER
        c.set_waypoints(list(self.mission.waypoints[-1:]))
        self.relearner.target_history = c.problem.p > len(QUAD_STATES)  # the states the planner was built with
        future = self.relearner.learn(episode)
        hold = await self.loop.run(HoldUntil(c, future))
        if hold.result == FlightResult.COMPLETE and (model := self.relearner.adopt(future, episode)) is not None:
            c.set_model(model)
            if self.monitor is not None:
                self.monitor.set_data_range(model.data_min, model.data_max)
        return hold

    async def stand_down_fence(self, reason: str) -> None:
        """The descent on a degraded estimate has begun: the autopilot's fence, which judges the same
        estimate, only reports until the backstop is restored after landing."""
        await self.backstop.stand_down_fence(self.vehicle, self.journal, reason)

    async def land(self, summary: FlightSummary) -> None:
        """LAND and wait for disarm when the companion still has the vehicle; then the backstop's
        fence is restored. When the pilot has it: nothing."""
        if summary.result.companion_lands:
            await self.land_and_disarm()
            if self.backstop is not None:
                try:
                    await self.backstop.restore(self.vehicle)
                except (VehicleError, TimeoutError) as e:
                    log.warning("after landing: %s", e)
        elif summary.result == FlightResult.PILOT:
            log.info("the pilot has the vehicle: not landing")

    async def _land_after_failure(self, error: Exception) -> None:
        """A flight that failed with the vehicle armed: the companion lands it, or says plainly that it
        could not (the pilot must take it). Never a silent exit with an armed vehicle."""
        if not self.vehicle.status.armed:
            return
        log.error("the flight failed with the vehicle armed (%s): landing it", error)
        try:
            await self.land_and_disarm()
        except (VehicleError, TimeoutError) as e:
            log.error("could not land the vehicle (%s): it is still armed, the pilot must take it", e)

    async def land_and_disarm(self, timeout_s: float = 90.0) -> None:
        """Level, LAND, wait for the vehicle to disarm (it does on touchdown in LAND)."""
        v = self.vehicle
        if not v.status.armed:
            return
        if v.status.guided and self.estimator.estimate() is not None:
            self.commander.attitude(0.0, 0.0, 0.5)
        try:
            await v.set_mode("LAND")
        except (CommandRefused, CommandTimeout) as e:
            log.error("LAND refused: %s; trying the NAV_LAND command", e)
            await v.land()
        log.info("landing")
        self.journal.event("landing")
        await wait_until(lambda: not v.status.armed, timeout_s, "waiting for the vehicle to land and disarm")
        log.info("landed and disarmed")


async def vehicle_home(vehicle: Vehicle, items: list) -> tuple[float, float]:
    """Home (degE7) from HOME_POSITION (asked for, 3 s), else the mission's item 0 (ArduPilot's home)."""
    try:
        await vehicle.set_message_interval("HOME_POSITION", 0.5)
        for _ in range(60):
            if vehicle.status.home_e7 is not None:
                return vehicle.status.home_e7
            await asyncio.sleep(0.05)
    except VehicleError:
        pass
    if items and items[0].is_home and (items[0].x or items[0].y):
        return (items[0].x, items[0].y)
    raise VehicleError("the vehicle reports no home position: cannot place its mission")


async def run_flight(
    connect: str, settings: FlightSettings, log_path: Path, rerun: str = "none", key: bytes | None = None, **session
) -> tuple[FlightSummary, Path]:
    """Connect to `connect` (signed with `key`: unsigned frames are refused), record everything to
    `log_path` (and a live Rerun recording, `rerun`), run one `FlightSession(vehicle, settings,
    journal, **session)`, close everything."""
    recorder = Recorder(log_path, sinks=rerun_sinks(rerun, log_path))
    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    vehicle = None
    summary = FlightSummary(result=FlightResult.NOT_FLOWN)
    logger = logging.getLogger("autopilot")
    level = logger.level
    logger.setLevel(min(level or logging.INFO, logging.INFO))  # the journal keeps the info lines
    handler = None
    try:
        try:
            vehicle = await Vehicle.connect(connect, key=key, gcs_sysids=settings.gcs_sysids)
        except OSError as e:
            raise VehicleError(f"cannot open {connect}: {e}") from None
        vehicle.taps.append(lambda direction, msg: recorder.record_mavlink(direction, msg, vehicle.time_s))
        journal = FlightJournal(recorder, vehicle)
        handler = journal.handler()
        logger.addHandler(handler)
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)
        log.info("connected to system %d on %s; logging to %s", vehicle.target_system, connect, log_path)
        summary = await FlightSession(vehicle, settings, journal, stop=stop, **session).run()
    finally:
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.remove_signal_handler(sig)
        if handler is not None:
            logger.removeHandler(handler)
        logger.setLevel(level)
        if vehicle is not None:
            await vehicle.close()
        recorder.close()
        _report_recording(recorder, vehicle is not None, connect, log_path)
    return summary, log_path


def _report_recording(recorder: Recorder, connected: bool, connect: str, log_path: Path) -> None:
    if not connected:  # never connected: nothing was recorded, leave no empty files behind
        for path in [log_path] + [Path(k.path) for k in recorder.sinks if k.path]:
            path.unlink(missing_ok=True)
        log.info("no log written (not connected to %s)", connect)
        return
    log.info("log: %s (%d messages, %d dropped)", log_path, recorder.written, recorder.dropped)
    for sink in recorder.sinks:
        if sink.dropped:
            log.warning("rerun: %d messages dropped by the live recording (the MCAP log has them)", sink.dropped)
        if sink.errors or sink.error:
            log.warning(
                "rerun: the live recording failed %d times (%s); the MCAP log is whole", sink.errors, sink.error
            )


def rerun_sinks(target: str, log_path: Path) -> list:
    """The live Rerun sink for `--rerun`: none (the default), file (FLIGHT.rrd beside the MCAP log),
    spawn (a local viewer), connect[:URL] (a running viewer) or a path ending in .rrd (never an
    existing file: ValueError). `autopilot logs rerun LOG` builds the recording afterwards."""
    if target == "none":
        return []
    from logs.rerun_export import RerunSink

    where = str(log_path.with_suffix(".rrd")) if target == "file" else target
    if not (where == "spawn" or where.startswith("connect") or where.endswith(".rrd")):
        raise ValueError(f"--rerun takes file, none, spawn, connect[:URL] or a .rrd path, got {target!r}")
    if where.endswith(".rrd") and Path(where).exists():
        raise ValueError(f"{where} exists: not overwriting it (give another --rerun PATH.rrd, or remove it)")
    try:
        sink = RerunSink(where, str(log_path))
    except Exception as e:  # no viewer to spawn or connect to: fly anyway, the MCAP log has everything
        log.warning("rerun: cannot open %s (%s); recording the MCAP log only", where, e)
        return []
    log.info("rerun: live recording to %s", where)
    return [sink]
