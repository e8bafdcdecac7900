"""`autopilot collect` and `autopilot fly`: one flight of the companion, from connect to disarm
(`session.run_flight`, one `FlightSession`).

Both connect (`--connect URL`), record everything to an MCAP log, prepare the vehicle (streams,
EKF origin, GUIDED, arming with retries, takeoff), run the 25 Hz loop with their controller and
land. SIGINT or SIGTERM: level, LAND, wait for disarm, close the log. A pilot's mode change ends
the flight without landing (the pilot has the vehicle).
"""

from __future__ import annotations

import logging
import math
import time
from functools import partial
from pathlib import Path

import numpy as np

from autopilot.companion.backstop import AutopilotBackstop
from autopilot.companion.controllers import Controller, ExcitationPilot, WaypointController
from autopilot.companion.estimate import QuadState
from autopilot.companion.missions import Fence, Mission, Waypoint
from autopilot.companion.model_check import refusal, speed_refusal
from autopilot.companion.monitor import MonitorLimits, SafetyMonitor
from autopilot.companion.planning import planner_for
from autopilot.companion.session import run_flight
from autopilot.companion.settings import FlightSettings, FlightSummary
from autopilot.control.presets import speed_limit_of
from autopilot.learning.dynamics import DynamicsModel
from autopilot.link import lockstep

log = logging.getLogger(__name__)

# the speed limit of the autopilot's own holds (the monitor's), below the 1 m/s velocity box with the
# margin of its position controller's overshoot
HOLD_SPEED_MPS = 0.8


def default_log_path(kind: str) -> Path:
    return Path("runs") / "flights" / f"{kind}-{time.strftime('%Y%m%d-%H%M%S')}.mcap"


def collect(
    connect: str,
    settings: FlightSettings,
    duration_s: float,
    log_path: Path,
    seed: int = 0,
    rerun="none",
    progress=None,
    key: bytes | None = None,
) -> tuple[FlightSummary, Path]:
    """Fly the excitation pattern for `duration_s` of vehicle time; returns (summary, log path).
    `progress(seconds flown, samples)` is called every control cycle; `key`: MAVLink 2 signing.
    Fast runs across a field (`settings.field_m` > 0) fly inside the autopilot's own fence around it
    (`field_fence`, restored after landing)."""
    pilot = partial(excitation_pilot, duration_s, settings, seed, progress)
    session = dict(make_controller=pilot)
    if settings.field_m > 0:
        session.update(backstop=AutopilotBackstop(fence=True), field_fence=field_fence(settings.field_m))
    return lockstep.run(run_flight(connect, settings, log_path, rerun, key, **session), settings.lockstep)


FIELD_FENCE_MARGIN_M = 3.0  # beyond the field's corners: the runs brake into their end points (tests: < 2 m)


def field_fence(field_m: float) -> Fence:
    """The box around the fast runs' field: +-`field_m` in the heading frame, any heading (its corners
    at sqrt 2 `field_m`), plus FIELD_FENCE_MARGIN_M; the backstop arms the autopilot's fence 1 m outside it."""
    half_m = math.sqrt(2.0) * field_m + FIELD_FENCE_MARGIN_M
    return Fence.box(-half_m, half_m, -half_m, half_m)


def fly(
    connect: str,
    settings: FlightSettings,
    model: DynamicsModel,
    mission: Mission,
    log_path: Path,
    *,
    episodes: int = 1,
    training_logs: tuple = (),
    rerun: str = "none",
    force: bool = False,
    model_name: str = "the model",
    vehicle_fence: bool = True,
    wrap_controller=None,
    key: bytes | None = None,
) -> tuple[FlightSummary, Path]:
    """Fly `mission` with the learned-GP MPC; returns (summary, log path). A model that failed its
    check (`model_check.refusal`), or whose data is far slower than the speed limit (`speed_refusal`),
    is refused before connecting (ValueError) unless `force`; so is a mission that is not inside its
    fence or too far from home. `episodes` > 1: the paper's learning loop (re-learned from
    `training_logs` plus this flight between passes). `vehicle_fence`: the
    autopilot's own fence 1 m outside the companion's while flying (its holds fly at HOLD_SPEED_MPS
    at most either way). `key`: MAVLink 2 signing (unsigned frames refused). `wrap_controller(controller)`:
    a controller around the MPC's (tests)."""
    for reason in (refusal(model), speed_refusal(model, settings.speed_limit_mps)):
        if reason is not None and not force:
            raise ValueError(f"{model_name}: {reason}. Not flying it (--force flies it anyway)")
        if reason is not None:
            log.warning("warning: %s: %s; flying it anyway (--force)", model_name, reason)
    if mission.waypoints is not None:
        mission = mission.fenced()  # checked, and the default fence announced, before anything connects
    warn_if_slow(*planning_cycle_s(model, settings, mission), settings.period_s, settings.lockstep)
    controller = partial(mpc_controller, model, settings, wrap_controller or (lambda c: c))
    session = dict(make_controller=controller, make_monitor=partial(mpc_monitor, model), mission=mission)
    backstop = AutopilotBackstop(fence=vehicle_fence, hold_speed_mps=HOLD_SPEED_MPS)
    session.update(backstop=backstop, episodes=episodes, training_logs=training_logs)
    return lockstep.run(run_flight(connect, settings, log_path, rerun, key, **session), settings.lockstep)


def excitation_pilot(duration_s, settings: FlightSettings, seed: int, progress, heading_rad: float, mission):
    """The collection's pilot: the pull to home below 0.9 of the speed limit, or fast runs across
    the field at up to the limit (`FlightSettings.field_m`)."""
    field_m, v = settings.field_m, settings.speed_limit_mps
    top_mps = v if field_m > 0 else 0.9 * v
    return ExcitationPilot(
        duration_s,
        settings.altitude_m,
        seed,
        settings.period_s,
        max_speed_mps=top_mps,
        field_m=field_m,
        on_step=progress,
    )


def mpc_controller(model, settings: FlightSettings, wrap, heading_rad: float, mission: Mission) -> Controller:
    """The learned-GP MPC over the mission's waypoints, planning inside its fence."""
    planner = planner_for(
        model, heading_rad, mission.fence, speed_limit_mps=settings.speed_limit_mps, speed_shape=settings.speed_shape
    )
    waypoints = list(mission.waypoints)
    budget_s = None if settings.lockstep else settings.planning_budget_s  # lockstep: the vehicle waits
    return wrap(
        WaypointController(
            planner,
            waypoints,
            heading_rad,
            settings.altitude_m,
            mission.at_end,
            budget_s=budget_s,
            model=model,
            max_compensated_age_s=settings.max_compensated_age_s,
        )
    )


START_CHECK_CYCLES = 50  # planning cycles timed before connecting (about 0.3 s on this project's machine)


def planning_cycle_s(model, settings: FlightSettings, mission: Mission, cycles: int = START_CHECK_CYCLES):
    """The planning cycle on this computer, measured before connecting: `cycles` cycles of the
    mission's first leg (2 m ahead for the vehicle's own mission) as the loop runs them
    (`WaypointController.step`, its budget, estimate and tightening), from a hover at home, the
    model's own prediction standing in for the vehicle. Returns (median, p99) in seconds."""
    if mission.waypoints:
        check = Mission(mission.waypoints[:1], mission.fence, max_distance_m=None)
    else:
        check = Mission((Waypoint(2.0, 0.0),), None, max_distance_m=None)
    controller = mpc_controller(model, settings, lambda c: c, 0.0, check)
    x, times = np.zeros(model.layout.p), []  # the model's state (with its target history)
    for k in range(cycles):
        t0 = time.perf_counter()
        action, _ = controller.step(QuadState(k * settings.period_s, x, settings.altitude_m, 0.0, 0.0), k)
        times.append(time.perf_counter() - t0)
        x = model.predict(x[None], np.asarray(action, dtype=float)[None])[0]
    return float(np.median(times)), float(np.percentile(times, 99))


def slow_cycle_warning(median_s: float, p99_s: float, period_s: float) -> str | None:
    """The warning when the planning cycle's p99 leaves less than half of the control period."""
    if p99_s <= 0.5 * period_s:
        return None
    return (
        f"warning: the planning cycle takes {median_s * 1e3:.1f} ms (median), {p99_s * 1e3:.1f} ms (p99) on this "
        f"computer: more than half of the {period_s * 1e3:.0f} ms control period. Expect late targets and "
        "fallback plans (scripts/bench_mpc.py --cpu-slowdown N shows how a flight degrades)"
    )


def warn_if_slow(median_s: float, p99_s: float, period_s: float, lockstep: bool = False) -> None:
    """The warning, or the numbers; in lockstep only the numbers (the simulator waits for each cycle)."""
    message = slow_cycle_warning(median_s, p99_s, period_s)
    if message is not None and not lockstep:
        log.warning("%s", message)
    else:
        waits = "; the simulator waits for each (lockstep)" if lockstep else ""
        log.info("planning cycle on this computer: %.1f ms median, %.1f ms p99%s", median_s * 1e3, p99_s * 1e3, waits)


def mpc_monitor(model, controller: WaypointController, mission: Mission) -> SafetyMonitor:
    """The runtime monitor: judges the measured state, not the model (autopilot.companion.monitor)."""
    speed_limit_mps, speed_shape = speed_limit_of(controller.problem)
    limits = MonitorLimits(speed_limit_mps=speed_limit_mps, speed_shape=speed_shape)
    return SafetyMonitor(controller.heading_rad, mission.fence, model.data_min, model.data_max, limits)
