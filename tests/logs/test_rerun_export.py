import numpy as np

from autopilot.cli import main
from logs.recorder import Recorder

NAMES = ["roll_rad", "pitch_rad", "vx_mps", "vy_mps", "x_m", "y_m"]


def test_rerun_recording_has_the_path_plan_and_series(tmp_path):
    import rerun as rr

    log = tmp_path / "flight.mcap"
    with Recorder(log) as rec:
        for k in range(30):
            t = 0.04 * k
            rec.record("/state", {"t_vehicle_s": t, "names": NAMES, "values": [0, 0, 1.0, 0, t, 0.5 * t]})
            plan = np.column_stack([np.zeros((5, 4)), t + np.arange(5) * 0.04, np.full(5, 0.5 * t)])
            rec.record("/planner/cycle", {"t_vehicle_s": t, "status": "optimal", "cycle_ms": 6.0, "states": plan})
        rec.record(
            "/mission", {"t_vehicle_s": 0.0, "event": "waypoint", "waypoint_index": 0, "north_m": 2.0, "east_m": 3.0}
        )
    out = tmp_path / "flight.rrd"
    assert main(["logs", "rerun", str(log), "-o", str(out)]) == 0
    entities = set()
    for chunk in rr.chunk.RrdReader(str(out)).stream():
        entities.add(str(chunk.entity_path))
    for e in (
        "/world/vehicle",
        "/world/flown_path",
        "/world/plan",
        "/state/x_m",
        "/planner/cycle_ms",
        "/world/waypoints/0",
    ):
        assert e in entities, (e, sorted(entities))


def test_flight_plot_tool_writes_figures_4_and_5(tmp_path):
    log = tmp_path / "flight.mcap"
    with Recorder(log) as rec:
        for k in range(100):
            t = 0.04 * k
            v = min(1.0, t)  # accelerate, then constant
            rec.record("/state", {"t_vehicle_s": t, "names": NAMES, "values": [0, 0, v, 0, 0.5 * min(t, 1) ** 2, 0]})
        rec.record(
            "/mission", {"t_vehicle_s": 0.0, "event": "waypoint", "waypoint_index": 0, "north_m": 2.0, "east_m": 3.0}
        )
    assert main(["logs", "plot", str(log), "-o", str(tmp_path / "figs")]) == 0
    for name in ("fig4_path.png", "fig5_position_velocity.png"):
        assert (tmp_path / "figs" / name).stat().st_size > 10_000
    empty = tmp_path / "empty.mcap"
    Recorder(empty).close()
    assert main(["logs", "plot", str(empty)]) == 2  # a clear error, not a traceback
