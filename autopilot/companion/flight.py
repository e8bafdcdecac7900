"""`autopilot collect` and `autopilot fly`: one flight of the companion, from connect to disarm.

Both connect (`--connect URL`), record everything to an MCAP log, prepare the vehicle (streams,
EKF origin, GUIDED, arming with retries, takeoff), run the 25 Hz loop with their controller and
land. SIGINT or SIGTERM: level, LAND, wait for disarm, close the log. A pilot's mode change ends
the flight without landing (the pilot has the vehicle).
"""

from __future__ import annotations

import asyncio
import os
import signal
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from autopilot.companion.controllers import ExcitationPilot, HoldUntil, WaypointController
from autopilot.companion.missions import (
    DEFAULT_MAX_DISTANCE_M,
    Fence,
    Waypoint,
    check_mission,
    default_fence,
    waypoints_from_items,
)
from autopilot.companion.model_check import refusal
from autopilot.companion.monitor import MonitorLimits, SafetyMonitor
from autopilot.companion.planning import planner_for
from autopilot.companion.preflight import wait_until
from autopilot.companion.service import Companion
from autopilot.companion.settings import FlightSettings, FlightSummary
from autopilot.companion.training import retrain
from autopilot.companion.vehicle_fence import NoVehicleFence, arm_vehicle_fence, restore_vehicle_fence
from autopilot.learning.model_file import load_model
from autopilot.vehicle import Vehicle, VehicleError
from autopilot.vehicle.mission import download_mission
from autopilot.vocabulary import VX
from logs.recorder import Recorder


def default_log_path(kind: str) -> Path:
    return Path("runs") / "flights" / f"{kind}-{time.strftime('%Y%m%d-%H%M%S')}.mcap"


async def fly_once(
    connect: str,
    settings: FlightSettings,
    log_path: Path,
    make_controller,
    say=print,
    companion_ready=None,
    preflight=None,
    run=None,
    rerun: str = "none",
) -> tuple[FlightSummary, Path]:
    """Connect, prepare, fly `make_controller(companion)` until done, land; returns the summary."""
    recorder = Recorder(log_path, sinks=rerun_sinks(rerun, log_path, say))
    loop = asyncio.get_running_loop()
    vehicle = None
    summary = FlightSummary(result="not flown")
    try:
        try:
            vehicle = await Vehicle.connect(connect)
        except OSError as e:
            raise VehicleError(f"cannot open {connect}: {e}") from None
        companion = Companion(vehicle, settings, recorder, say)
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, companion.stop_requested.set)
        say(f"connected to system {vehicle.target_system} on {connect}; logging to {log_path}")
        if preflight is not None:
            await preflight(companion)  # e.g. download the vehicle's mission, before anything arms
        await companion.prepare()
        controller = make_controller(companion)
        if companion_ready is not None:
            companion_ready(companion, controller)
        summary = await (companion.fly(controller) if run is None else run(companion, controller))
        if summary.result in ("complete", "stopped", "timeout", "safety"):
            await companion.land_and_disarm()
            for hook in companion.after_landing:
                try:
                    await hook(companion)
                except (VehicleError, TimeoutError) as e:
                    say(f"after landing: {e}")
        elif summary.result == "pilot":
            say("the pilot has the vehicle: not landing")
    finally:
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.remove_signal_handler(sig)
        if vehicle is not None:
            await vehicle.close()
        recorder.close()
        if vehicle is None:  # never connected: nothing was recorded, leave no empty files behind
            for path in [log_path] + [Path(k.path) for k in recorder.sinks if getattr(k, "path", None)]:
                path.unlink(missing_ok=True)
            say(f"no log written (not connected to {connect})")
        else:
            say(f"log: {log_path} ({recorder.written} messages, {recorder.dropped} dropped)")
            for sink in recorder.sinks:
                if getattr(sink, "dropped", 0):
                    say(f"rerun: {sink.dropped} messages dropped by the live recording (the MCAP log has them)")
                if getattr(sink, "errors", 0) or getattr(sink, "error", None):
                    say(f"rerun: the live recording failed {sink.errors} times ({sink.error}); the MCAP log is whole")
    return summary, log_path


def rerun_sinks(target: str, log_path: Path, say=print) -> list:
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
        say(f"rerun: cannot open {where} ({e}); recording the MCAP log only")
        return []
    say(f"rerun: live recording to {where}")
    return [sink]


def collect(
    connect: str,
    settings: FlightSettings,
    duration_s: float,
    log_path: Path,
    seed: int = 0,
    say=print,
    rerun: str = "none",
    progress=None,
):
    """Fly the excitation pattern for `duration_s` of vehicle time; returns (summary, log path).
    `progress(seconds flown, samples)` is called every control cycle."""

    make = lambda c: ExcitationPilot(duration_s, settings.altitude_m, seed, settings.period_s, on_step=progress)  # noqa: E731
    return asyncio.run(fly_once(connect, settings, log_path, make, say, rerun=rerun))


def fly(
    connect: str,
    settings: FlightSettings,
    model,
    waypoints: list[Waypoint] | None,
    log_path: Path,
    fence: Fence | None = None,
    at_end: str = "land",
    budget_s: float = 0.03,
    say=print,
    companion_ready=None,
    episodes: int = 1,
    training_logs: tuple = (),
    rerun: str = "none",
    force: bool = False,
    model_name: str = "the model",
    max_distance_m: float | None = DEFAULT_MAX_DISTANCE_M,
    vehicle_fence: bool = True,
):
    """Fly a waypoint mission with the learned-GP MPC; returns (summary, log path).
    `waypoints` None: fly the mission stored on the vehicle (downloaded before arming).
    `episodes` > 1: the paper's learning loop. After each pass over the mission the models are
    re-learned from `training_logs` plus this flight's log, in a separate process, while the
    vehicle holds the last waypoint with the current model; then the mission is flown again; a
    re-learned model that fails its check is not flown (the current one stays).
    A model that failed its check (`model_check.refusal`) is refused before connecting (ValueError)
    unless `force`. Without a `fence` the flight arms the default one (`missions.default_fence`,
    around home and the waypoints) and says so; waypoints farther than `max_distance_m` from home
    are refused, before connecting, as are ground stations' mission changes outside the fence.
    `vehicle_fence`: before arming, the autopilot's own fence is set 1 m outside the companion's
    (`vehicle_fence.arm_vehicle_fence`) and the vehicle's previous one restored after landing;
    False leaves the vehicle's fence as it is."""
    if episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {episodes}")
    reason = refusal(model)
    if reason is not None and not force:
        raise ValueError(f"{model_name}: {reason}. Not flying it (--force flies it anyway)")
    if reason is not None:
        say(f"warning: {model_name}: {reason}; flying it anyway (--force)")
    preflight = None

    def arm_fence():
        nonlocal fence
        if fence is None:
            fence = default_fence(waypoints)
            n0, n1, e0, e1 = fence.vertices[:, 0].min(), fence.vertices[:, 0].max(), *fence.vertices[[0, 2], 1]
            say(f"no fence given: flying inside the default fence N {n0:g}..{n1:g} m, E {e0:g}..{e1:g} m from home")

    if waypoints is None:

        async def preflight(companion: Companion):
            items = await download_mission(companion.vehicle)
            home = await vehicle_home(companion, items)
            waypoints[:] = waypoints_from_items(items, home)
            check_mission(waypoints, fence, max_distance_m=max_distance_m)
            arm_fence()
            say(f"flying the vehicle's mission: {len(waypoints)} waypoint(s)")

        waypoints = []
    else:
        check_mission(waypoints, fence, max_distance_m=max_distance_m)
        arm_fence()

    async def backstop(companion: Companion) -> None:
        """The autopilot's fence, 1 m outside the companion's, uploaded and read back before arming."""
        await wait_until(lambda: companion.status.home_e7 is not None, 30.0, "waiting for the vehicle's home")
        try:
            armed = await arm_vehicle_fence(companion.vehicle, fence, companion.status.home_e7)
        except NoVehicleFence as e:
            companion.log(f"the vehicle has no geofence ({e}): flying without the autopilot's backstop", "warning")
            companion.event("vehicle_fence", vertices_ne=None, params=None)
            return
        n = armed["vertices_ne"]
        companion.log(
            f"the autopilot's fence: {len(n)} vertices 1 m outside the companion's, "
            f"FENCE_TYPE {armed['now']['FENCE_TYPE']:g}, FENCE_ACTION {armed['now']['FENCE_ACTION']:g} (brake), enabled"
        )
        companion.event("vehicle_fence", vertices_ne=n, params=armed["now"])

        async def restore(c: Companion) -> None:
            await restore_vehicle_fence(c.vehicle, armed["previous"])
            c.log("the vehicle's previous fence is restored")

        companion.after_landing.append(restore)

    def make(companion: Companion):
        heading = companion.estimator.heading_rad
        planner = planner_for(model, heading, fence)
        controller = WaypointController(
            planner, waypoints, heading, settings.altitude_m, at_end, budget_s=budget_s, model=model
        )

        def change_mission(new_waypoints):  # from a ground station (DO_REPOSITION, mission upload)
            try:
                check_mission(new_waypoints, fence, max_distance_m=max_distance_m)
            except ValueError as e:
                return str(e)
            controller.set_waypoints(new_waypoints)
            return None

        companion.mission_listener = change_mission
        # the runtime monitor: judges the measured state, not the model (autopilot.companion.monitor)
        limits = MonitorLimits(speed_limit_mps=float(planner.problem.state_upper[VX]))
        companion.monitor = SafetyMonitor(heading, fence, model.data_min, model.data_max, limits)
        if fence is not None and fence.vertices is not None:
            companion.event("fence", vertices_ne=fence.vertices.tolist())
        return controller

    workers: list[ProcessPoolExecutor] = []  # the re-learning worker, started on the ground

    async def learning_loop(companion: Companion, controller: WaypointController) -> FlightSummary:
        try:
            return await _learning_loop(companion, controller)
        finally:
            for pool in workers:
                end_pool(pool)

    async def _learning_loop(companion: Companion, controller: WaypointController) -> FlightSummary:
        total = FlightSummary()
        mission = list(controller.waypoints)
        for episode in range(episodes):
            if episodes > 1:
                companion.log(f"episode {episode + 1}/{episodes}")
                companion.event("episode", episode=episode)
            controller.at_end = "land" if episode < episodes - 1 else at_end
            controller.set_waypoints(mission)
            summary = await companion.fly(controller)
            total.merge(summary)
            if summary.result != "complete" or episode == episodes - 1:
                break
            # re-learn off the control loop, holding the last waypoint meanwhile
            controller.at_end = "hover"
            controller.set_waypoints(mission[-1:])
            out = log_path.with_name(f"{log_path.stem}-model{episode + 1}.npz")
            job = [str(p) for p in training_logs] + [str(log_path)]
            companion.log(f"re-learning the models from {len(job)} log(s) while hovering")
            future = asyncio.get_running_loop().run_in_executor(workers[0], retrain, job, str(out), episode)
            hold = await companion.fly(HoldUntil(controller, future))
            total.merge(hold)
            if hold.result != "complete":
                break  # stopped, pilot, link: the worker is ended (finally below), never waited for
            try:
                new_model = load_model(future.result())
            except Exception as e:  # noqa: BLE001  (training failed: fly on with the current model)
                companion.log(f"re-learning failed ({type(e).__name__}: {e}); keeping the current model", "error")
                companion.event("model_rejected", model=str(out), reason=str(e))
                continue
            if (why := refusal(new_model)) is not None:
                companion.log(f"the re-learned model {out} is not flown ({why}); keeping the current one", "warning")
                companion.event("model_rejected", model=str(out), reason=why)
                continue
            controller.set_model(new_model)
            if companion.monitor is not None:  # "outside the training data" now means the new data
                companion.monitor.data_min, companion.monitor.data_max = new_model.data_min, new_model.data_max
            companion.log(f"flying with the re-learned model {out}")
            companion.event("model_changed", model=str(out), episode=episode + 1)
        return total

    run = learning_loop if episodes > 1 else None
    mission_preflight = preflight

    async def preflight_all(companion: Companion) -> None:
        if mission_preflight is not None:
            await mission_preflight(companion)
        if episodes > 1:  # fork the worker now, on the ground: forking a big process in flight costs a deadline
            pool = ProcessPoolExecutor(1, initializer=_relearning_worker)
            workers.append(pool)
            await asyncio.get_running_loop().run_in_executor(pool, os.getpid)
        if vehicle_fence:
            companion.before_arming.append(backstop)

    return asyncio.run(fly_once(connect, settings, log_path, make, say, companion_ready, preflight_all, run, rerun))


def _relearning_worker() -> None:
    """A re-learning worker: the lowest priority (the control loop must win the cores), and none of the
    parent's signal handling. A forked child inherits asyncio's wakeup fd: a SIGTERM to the worker
    would otherwise reach the parent's loop as its own SIGTERM and stop the flight."""
    os.nice(19)
    signal.set_wakeup_fd(-1)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's: it ends this worker


def end_pool(pool: ProcessPoolExecutor) -> None:
    """Shut a worker pool down without waiting for its work (Ctrl-C during re-learning must land at
    once): the workers are terminated (ProcessPoolExecutor has no public handle on them)."""
    for proc in list(getattr(pool, "_processes", {}).values()):
        if proc.is_alive():
            proc.terminate()
    pool.shutdown(wait=False, cancel_futures=True)


async def vehicle_home(companion: Companion, items: list) -> tuple[float, float]:
    """Home (degE7) from HOME_POSITION (asked for, 3 s), else the mission's item 0 (ArduPilot's home)."""
    try:
        await companion.vehicle.set_message_interval("HOME_POSITION", 0.5)
        for _ in range(60):
            if companion.status.home_e7 is not None:
                return companion.status.home_e7
            await asyncio.sleep(0.05)
    except VehicleError:
        pass
    if items and items[0].seq == 0 and (items[0].x or items[0].y):
        return (items[0].x, items[0].y)
    raise VehicleError("the vehicle reports no home position: cannot place its mission")
