"""Collect -> train -> fly the rectangle on the real ArduCopter firmware (ArduCopter 4.7 SITL), for
`scripts/ardupilot_rectangle.py` and the ArduCopter flight tests.

On ArduPilot's own physics (`physics="builtin"`) the firmware runs free (not lockstep): the
collection at `collect_speedup` (2 is safe: the excitation pilot needs well under a millisecond per
cycle), the MPC flight at `fly_speedup` 1 (the planner must keep up in wall time), wind as SIM_WIND_*.
On our JSBSim quadrotor (`physics="jsbsim"`, ArduPilot's JSON backend) both flights run in lockstep,
as fast as the three processes allow, wind and gusts our physics'. Every flight starts from a wiped
parameter set plus `params`. Metrics come from the flight log, judged by SIM_STATE (`logs.metrics`),
one object per pass of the mission when `episodes` > 1.
"""

from __future__ import annotations

import logging
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from autopilot.companion.flight import collect, fly
from autopilot.companion.missions import Fence, Mission
from autopilot.companion.settings import FlightSettings
from autopilot.companion.training import load_training_table, train_from_logs
from autopilot.experiments.pipeline import RECTANGLE
from autopilot.learning.model_file import load_model
from autopilot.learning.validation import multistep_rmse, split_episodes
from autopilot.outcomes import FlightResult
from autopilot.vocabulary import RECTANGLE_FENCE_M
from logs import topics
from logs.metrics import flight_metrics
from logs.reader import read_log
from sim.ardupilot import BOOT_SPEEDUP, arducopter_process
from sim.quadrotor_fdm import WindSettings

log = logging.getLogger(__name__)

FENCE_BOX_M = RECTANGLE_FENCE_M  # the companion's fence around the rectangle, as README's example
REPORT_KEYS = (
    "waypoints_reached",
    "waypoints_total",
    "max_speed_mps",
    "max_speed_flight_mps",
    "fence_breach_m",
    "fence_breach_s",
    "fallback_fraction",
    "deadline_misses",
    "leg_time_ratio_max",
    "max_overshoot_m",
    "cycle_ms_p99",
    "command_ripple_rad",
)


def wind_params(wind: tuple[float, float] | None, turbulence_mps: float = 0.0) -> dict[str, float]:
    """ArduPilot SITL wind parameters for a wind (north, east) m/s it blows *towards*.

    SIM_WIND_DIR is taken as where the wind comes *from*, in degrees (the meteorological convention
    of MAVLink's WIND message); not yet checked against a flight's drift."""
    if wind is None or (wind[0] == 0 and wind[1] == 0):
        return {}
    speed = float(np.hypot(*wind))
    from_deg = (float(np.degrees(np.arctan2(wind[1], wind[0]))) + 180.0) % 360.0
    return {"SIM_WIND_SPD": speed, "SIM_WIND_DIR": from_deg, "SIM_WIND_TURB": turbulence_mps}


def run_ardupilot_rectangle(
    out_dir: Path,
    seed: int = 0,
    collect_s: float = 300.0,
    episodes: int = 1,
    wind: tuple[float, float] | None = None,
    turbulence_mps: float = 0.0,
    instance: int = 0,
    collect_speedup: float = 2.0,
    fly_speedup: float = 1.0,
    restarts: int = 10,
    model: Path | None = None,
    training_logs: tuple[Path, ...] = (),
    waypoints=RECTANGLE,
    fence: Fence | None = None,
    physics: str = "builtin",
    settings: FlightSettings | None = None,
) -> dict:
    """One seed: collect (unless `model` is given, trained on `training_logs`), train, fly; returns
    {"passes": [...], ...}. With `episodes` > 1 the models are re-learned after each pass from the
    collection (or `training_logs`) plus the flight so far (Algorithm 1). `fence`: default the box
    FENCE_BOX_M around the rectangle; `turbulence_mps`: SIM_WIND_TURB on ArduPilot's physics, the
    gusts' standard deviation on ours (`physics="jsbsim"`, in lockstep). `settings`: how the companion
    flies both flights (default FlightSettings(): the 1 m/s box; on our physics with `lockstep`)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    settings = settings or FlightSettings()
    fence = Fence.box(*FENCE_BOX_M) if fence is None else fence
    if physics == "jsbsim":
        north, east = wind if wind is not None else (0.0, 0.0)
        weather = WindSettings(north_mps=north, east_mps=east, gust_std_mps=turbulence_mps if wind else 0.0)
        params, process = {}, dict(physics="jsbsim", lockstep=True, wind=weather, seed=seed)
        collect_speedup = fly_speedup = 20.0  # the pace of boot and landing; the flights are lockstep
        settings = replace(settings, lockstep=True)  # the vehicle waits: each cycle plans to its end
    else:
        params, process = wind_params(wind, turbulence_mps), dict(boot_speedup=BOOT_SPEEDUP)  # the boot faster
    t0 = time.perf_counter()
    if model is None:
        log.info("[seed %d] collecting %.0f s on ArduCopter SITL (speedup %g)", seed, collect_s, collect_speedup)
        sitl_log = out_dir / "collect.sitl"
        with arducopter_process(instance, collect_speedup, params=params, log_path=sitl_log, **process) as ac:
            summary, collect_log = collect(ac.url, settings, collect_s, out_dir / "collect.mcap", seed)
        if summary.result != FlightResult.COMPLETE:
            raise RuntimeError(f"the collection flight ended early: {summary.result}")
        log.info("[seed %d] training", seed)
        model = out_dir / "model.npz"
        train_from_logs([collect_log], model, restarts, seed)
        logs = [collect_log]
    else:
        logs = list(training_logs)
    t1 = time.perf_counter()
    log.info("[seed %d] flying the rectangle (speedup %g, %d pass(es))", seed, fly_speedup, episodes)
    first = load_model(model)
    with arducopter_process(instance, fly_speedup, params=params, log_path=out_dir / "fly.sitl", **process) as ac:
        summary, fly_log = fly(
            ac.url,
            settings,
            first,
            Mission(waypoints, fence),
            out_dir / "fly.mcap",
            episodes=episodes,
            training_logs=tuple(logs),
            force=True,  # judged here by what the vehicle does; the check's verdict is reported
        )
    t2 = time.perf_counter()
    passes = pass_metrics(fly_log, model)
    return {
        "seed": seed,
        "result": summary.result,
        "passes": passes,
        "model": str(model),
        "logs": {"collect": str(logs[0]) if logs else None, "fly": str(fly_log)},
        "wall_s": {"collect_train": t1 - t0, "fly": t2 - t1},
    }


def pass_metrics(fly_log: Path, first_model: Path) -> list[dict]:
    """The report of each pass over the mission in a `fly --episodes` log: each pass from the end of
    the previous one (the hover while re-learning included) to its mission_complete (its overshoot
    and fence up to the next pass or the end of the log), after the flight's preamble (home,
    fence); a flight that did not complete is one pass up to the end."""
    records = list(read_log(fly_log))
    cuts = [
        i + 1
        for i, m in enumerate(records)
        if m.topic == topics.MISSION
        and m.data.get("event") == "mission_complete"
        and m.data.get("waypoint_index", 0) > 0
    ]
    cuts = cuts or [len(records)]
    changes = [m.data["model"] for m in records if m.topic == topics.MISSION and m.data.get("event") == "model_changed"]
    models = [str(first_model)] + changes
    table = load_training_table(fly_log)
    out = []
    first_mission = next(
        (i for i, m in enumerate(records) if m.topic == topics.MISSION and m.data.get("event") == "mission"), 0
    )
    preamble = records[:first_mission]
    start = first_mission
    for k, cut in enumerate(cuts):
        # on to the next pass (or the end of the log): the last waypoint's overshoot ends where the
        # vehicle stopped after it, and the fence is judged through the hover or the landing
        end = next(
            (
                i
                for i in range(cut, len(records))
                if records[i].topic == topics.MISSION and records[i].data.get("event") in ("episode", "mission")
            ),
            len(records),
        )
        m = flight_metrics(fly_log, preamble + records[start:end])
        used = load_model(models[min(k, len(models) - 1)])
        row = {key: m.get(key) for key in REPORT_KEYS if key != "fallback_fraction"}
        row["fallback_fraction"] = m.get("fallbacks", 0) / max(m.get("cycles", 0), 1)
        row["truth_source"] = m.get("truth_source")
        row["effectiveness_sign_ok_fraction"] = (used.check or {}).get("effectiveness_sign_ok_fraction")
        row["model_check_passed"] = (used.check or {}).get("passed")
        row["model"] = models[min(k, len(models) - 1)]
        row["heldout_velocity_rmse_mps"] = _velocity_rmse(used, table, records, start, cut)
        out.append(row)
        start = cut
    return out


def _velocity_rmse(model, table: dict, records: list, start: int, cut: int) -> float | None:
    """The 25-step open-loop velocity RMSE of `model` on this pass's own flight (data it never saw)."""
    times = [m.data["t_vehicle_s"] for m in records[start:cut] if m.topic == topics.STATE]
    if len(times) < 30:
        return None
    keep = (table["t_vehicle_s"] >= times[0]) & (table["t_vehicle_s"] <= times[-1])
    part = {k: v[keep] for k, v in table.items()}
    S, U = split_episodes(part, model.layout)
    rmse = multistep_rmse(model, S, U, horizons=(25,))
    if not rmse:
        return None
    return float(np.sqrt((rmse[25]["vx_mps"] ** 2 + rmse[25]["vy_mps"] ** 2) / 2))


def worst(rows: list[dict]) -> dict:
    """Each key's worst value over rows: the minimum of waypoints_reached and the effectiveness sign
    fraction, the maximum of the others (None where no row has a number)."""
    out = {}
    lowest = ("waypoints_reached", "effectiveness_sign_ok_fraction")
    for key in REPORT_KEYS + ("effectiveness_sign_ok_fraction", "heldout_velocity_rmse_mps"):
        values = [r[key] for r in rows if isinstance(r.get(key), int | float)]
        out[key] = (min(values) if key in lowest else max(values)) if values else None
    return out
