"""Collect -> train -> fly on the SITL: the whole RL-RCO pipeline, for `autopilot demo`,
`scripts/quad_rectangle.py` and the flight tests.

Starts the SITL (`python -m sim`, what `autopilot sim` runs) as a separate process (lockstep: the
simulator advances 0.04 s per attitude target, so the flight is the same however fast this
machine is; free-running at `speedup` otherwise), connects over TCP on loopback, flies the
excitation pattern, trains the quadrotor models from that flight's log, flies the paper's
rectangle (+-2, +-3) m with the learned-GP MPC and computes the metrics from the log (ground truth from SIM_STATE).
"""

from __future__ import annotations

import logging
import time
from dataclasses import replace
from pathlib import Path

from autopilot.companion.flight import collect, fly
from autopilot.companion.missions import Fence, Mission, Waypoint
from autopilot.companion.settings import FlightSettings
from autopilot.companion.training import train_from_logs
from autopilot.control.presets import SPEED_SHAPES
from autopilot.experiments.progress import VEHICLE_TIME_BAR, Progress, collection_progress, progress_bar
from autopilot.learning.presets import quadrotor_layout
from autopilot.outcomes import FlightResult
from autopilot.vocabulary import RECTANGLE_NE_M
from logs.metrics import flight_metrics
from logs.rerun_export import export_rerun
from sim.process import sitl_process

log = logging.getLogger(__name__)

RECTANGLE = [Waypoint(n, e) for n, e in RECTANGLE_NE_M]  # the paper's rectangle (+-2, +-3) m


def add_mission_options(parser, half_size_help: str, shape: bool = True) -> None:
    """The experiment scripts' --speed-limit, --speed-shape (with `shape`) and --half-size options."""
    parser.add_argument(
        "--speed-limit", type=float, default=1.0, metavar="M_S", help="the velocity box, m/s (default 1, the paper's)"
    )
    if shape:
        parser.add_argument(
            "--speed-shape",
            choices=SPEED_SHAPES,
            default="box",
            help="the speed limit's shape: |vx|, |vy| in the heading frame (the paper's) or the horizontal speed "
            "(default box)",
        )
    parser.add_argument("--half-size", default=None, metavar="N,E", help=half_size_help)


def parse_half_size(text: str) -> tuple[float, float]:
    """--half-size 'N,E': a rectangle's half sizes in positive metres (ValueError in the option's words)."""
    try:
        half = tuple(float(v) for v in text.split(","))
    except ValueError:
        half = ()
    if len(half) != 2 or not all(0 < v <= 100 for v in half):
        raise ValueError(f"--half-size takes N,E, the rectangle's half sizes in metres (0..100), got {text!r}")
    return half


def rectangle(half_n_m: float, half_e_m: float, fence_outside_m: float = 1.0) -> tuple[list[Waypoint], Fence]:
    """The rectangle (+-half_n, +-half_e) m around home, in the paper's order (north-east corner
    first, then south, west, north), and a box fence `fence_outside_m` outside it."""
    if not (half_n_m > 0 and half_e_m > 0):
        raise ValueError(f"a rectangle's half sizes are positive metres, got {half_n_m:g}, {half_e_m:g}")
    corners = [(sn * half_n_m, se * half_e_m) for sn, se in ((1, 1), (-1, 1), (-1, -1), (1, -1))]
    d = fence_outside_m
    return [Waypoint(n, e) for n, e in corners], Fence.box(-half_n_m - d, half_n_m + d, -half_e_m - d, half_e_m + d)


def run_pipeline(
    out_dir: Path,
    collect_s: float = 180.0,
    restarts: int = 10,
    seed: int = 0,
    sim_args=(),
    waypoints=RECTANGLE,
    training: dict | None = None,
    link_faults=(),
    fence=None,
    progress: bool = False,
    settings: FlightSettings | None = None,
) -> dict:
    """Collect, train, fly; returns the flight summary, the metrics and where everything went.
    `training`: FitcSettings fields that override the quadrotor preset's (e.g. objective="fitc").
    `link_faults`: extra simulator arguments for the flight only (e.g. --loss 0.05 --latency 0.04):
    the rectangle is then flown on a fresh simulator free-running at real time (in lockstep a lost
    or late message stalls every frame), after a clean collection in lockstep.
    `fence`: the mission's fence (a `missions.Fence`; default: the default fence around the waypoints).
    `progress`: live progress lines for the collection (vehicle time) and the training (per restart),
    on a terminal only. `settings`: how the companion flies both flights (default FlightSettings(): the
    1 m/s box; a faster speed limit also makes the collection fly fast runs)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    settings = settings or FlightSettings()
    # the SITL below is in lockstep: the companion steps it frame by frame from its first connection
    # (`fly --lockstep`), so the same seed gives the same collection and flight, whatever the machine's load
    stepped = replace(settings, lockstep=True)
    t0 = time.perf_counter()
    with sitl_process(sim_args, log_path=out_dir / "sitl.log") as sitl:
        url = sitl.url
        log.info("[1/3] collecting %.0f s of excitation flight on the SITL (%s)", collect_s, url)
        # the Rerun recordings are built from the MCAP logs afterwards (the flights run in
        # lockstep, several times faster than real time: a live viewer would only slow them)
        with progress_bar(collect_s, "collecting", unit="s", enabled=progress, bar_format=VEHICLE_TIME_BAR) as bar:
            progress_s = collection_progress(bar, collect_s)
            collect_summary, collect_log = collect(
                url, stepped, collect_s, out_dir / "collect.mcap", seed, "none", progress_s
            )
        if collect_summary.result != FlightResult.COMPLETE:
            raise RuntimeError(f"the collection flight ended early: {collect_summary.result}")
        t1 = time.perf_counter()
        log.info("[2/3] training")
        with Progress(len(quadrotor_layout().learned) * restarts, "training", enabled=progress) as bar:
            restart = lambda state, k, n, nlml: bar.update(f"d({state})/dt restart {k}/{n}")  # noqa: E731
            model = train_from_logs(
                [collect_log], out_dir / "quadrotor_model.npz", restarts, seed, restart, **(training or {})
            )
        t2 = time.perf_counter()
        log.info("[3/3] flying the rectangle with the learned-GP MPC")
        # judged by what the vehicle does; the model check's verdict is in the model file and the log
        mission = Mission(waypoints, fence)
        if not link_faults:
            summary, fly_log = fly(url, stepped, model, mission, out_dir / "fly.mcap", force=True)
    if link_faults:
        flight_args = [*sim_args, *link_faults]
        with sitl_process(flight_args, speedup=1.0, lockstep=False, log_path=out_dir / "sitl_fly.log") as sitl:
            summary, fly_log = fly(sitl.url, settings, model, mission, out_dir / "fly.mcap", force=True)
    t3 = time.perf_counter()
    export_rerun(fly_log, fly_log.with_suffix(".rrd"))
    metrics = flight_metrics(fly_log)
    return {
        "flight": summary.as_dict(),
        "metrics": metrics,
        "collect_s": collect_s,
        "collect_samples": collect_summary.cycles,
        "wall_s": {"collect": t1 - t0, "train": t2 - t1, "fly": t3 - t2, "total": t3 - t0},
        "logs": {"collect": str(collect_log), "fly": str(fly_log), "rerun": str(fly_log.with_suffix(".rrd"))},
        "model": str(out_dir / "quadrotor_model.npz"),
        "model_check": {k: model.check.get(k) for k in ("passed", "reasons", "effectiveness_sign_ok_fraction")},
    }
