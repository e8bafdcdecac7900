import numpy as np
import pytest

from autopilot.cli import main
from logs.recorder import Recorder

NAMES = ["roll_rad", "pitch_rad", "vx_mps", "vy_mps", "x_m", "y_m"]


STATE8 = ["roll_rad", "pitch_rad", "roll_rate_radps", "pitch_rate_radps", "vx_mps", "vy_mps", "x_m", "y_m"]
EXPECTED = (
    "/world/vehicle",
    "/world/vehicle/body",
    "/world/flown_path",
    "/world/plan",
    "/world/waypoints",
    "/world/fence",
    "/series/position/x_m",
    "/series/velocity/vx_mps",
    "/series/velocity/limit_upper",
    "/series/attitude/roll_rad",
    "/series/attitude/roll_target_rad",
    "/series/cycle/compute_ms",
)


def fly_records(rec):
    rec.record("/mission", {"t_vehicle_s": 0.0, "event": "mission", "waypoints": [[2.0, 3.0, None], [-2.0, 3.0, -2.5]]})
    rec.record("/mission", {"t_vehicle_s": 0.0, "event": "fence", "vertices_ne": [[-3, -4], [3, -4], [3, 4], [-3, 4]]})
    for k in range(30):
        t = 0.04 * k
        values = [0.01, -0.02, 0, 0, 1.0, 0, t, 0.5 * t]
        rec.record(
            "/state", {"t_vehicle_s": t, "names": STATE8, "values": values, "altitude_m": 2.0, "heading_rad": 0.0}
        )
        rec.record(
            "/command",
            {
                "t_vehicle_s": t,
                "kind": "attitude_target",
                "fields": {"roll_target_rad": 0.02, "pitch_target_rad": -0.1},
            },
        )
        plan = np.column_stack([np.zeros((5, 6)), t + np.arange(5) * 0.04, np.full(5, 0.5 * t)])
        rec.record("/planner/cycle", {"t_vehicle_s": t, "status": "optimal", "compute_ms": 6.0, "states": plan})


def entities_of(path):
    import rerun as rr

    return {str(chunk.entity_path) for chunk in rr.chunk.RrdReader(str(path)).stream()}


def test_rerun_recording_has_the_pose_paths_waypoints_fence_and_series(tmp_path):
    log = tmp_path / "flight.mcap"
    with Recorder(log) as rec:
        fly_records(rec)
    out = tmp_path / "flight.rrd"
    assert main(["logs", "rerun", str(log), "-o", str(out)]) == 0
    entities = entities_of(out)
    for e in EXPECTED:
        assert e in entities, (e, sorted(entities))


def test_live_rerun_sink_records_while_flying(tmp_path):
    from logs.rerun_export import RerunSink

    live = tmp_path / "live.rrd"
    with Recorder(tmp_path / "flight.mcap", sinks=[RerunSink(str(live), "test")]) as rec:
        fly_records(rec)
    entities = entities_of(live)
    for e in EXPECTED:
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


def test_live_rerun_sink_survives_a_message_it_cannot_log_and_close_is_bounded(tmp_path, monkeypatch):
    import threading

    from logs.rerun_export import RerunSink

    sink = RerunSink(str(tmp_path / "live.rrd"), "test")
    real_log = sink.logger.log

    def log(topic, message):
        if message.get("poison"):
            raise IndexError("a message Rerun cannot take")
        real_log(topic, message)

    monkeypatch.setattr(sink.logger, "log", log)
    with Recorder(tmp_path / "flight.mcap", sinks=[sink]) as rec:
        rec.record("/state", {"t_vehicle_s": 0.0, "poison": True})
        fly_records(rec)  # after the poisoned message: still recorded live
    assert sink.errors == 1 and isinstance(sink.error, IndexError)
    for e in EXPECTED:
        assert e in entities_of(tmp_path / "live.rrd"), e

    stuck = RerunSink(str(tmp_path / "stuck.rrd"), "stuck")
    release = threading.Event()
    monkeypatch.setattr(stuck.logger, "log", lambda *a: release.wait(30))  # a viewer that hangs
    for k in range(stuck._queue.maxsize + 10):
        stuck.write("/state", {"t_vehicle_s": k * 0.04})
    with pytest.raises(TimeoutError):
        stuck.close(timeout_s=0.5)
    release.set()
