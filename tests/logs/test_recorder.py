import os
import signal
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from autopilot.cli import main
from logs.reader import read_log
from logs.recorder import Recorder
from tests.logs.foxglove_decode import decode_foxglove


def test_round_trip_with_numpy_values_and_inspect(tmp_path, capsys):
    path = tmp_path / "flight.mcap"
    with Recorder(path) as rec:
        for k in range(50):
            rec.record(
                "/state",
                {"t_vehicle_s": k * 0.04, "names": ["vx_mps", "vy_mps"], "values": np.array([0.6, 0.8])},
                t_vehicle_s=k * 0.04,
            )
            rec.record(
                "/planner/cycle",
                {
                    "t_vehicle_s": k * 0.04,
                    "status": "optimal",
                    "plan_ms": 5.0 + k % 3,
                    "relaxed_stages": 0,
                    "deadline_hit": False,
                },
            )
        rec.record("/mission", {"t_vehicle_s": 1.0, "event": "waypoint_reached", "waypoint_index": 0})
        with pytest.raises(ValueError, match="unknown log topic"):
            rec.record("/bogus", {})
    msgs = list(read_log(path))
    assert [m.topic for m in msgs].count("/state") == 50
    state = next(m for m in msgs if m.topic == "/state")
    assert state.data["values"] == [0.6, 0.8] and state.vehicle_ns == 0
    assert msgs[-1].topic == "/recorder" and msgs[-1].data["dropped"] == 0
    assert main(["logs", "inspect", str(path)]) == 0
    out = capsys.readouterr().out
    assert (
        "/planner/cycle" in out
        and "max horizontal speed |v| (estimate) 1.00 m/s" in out
        and "waypoint 1 (index 0)" in out
    )


def test_full_queue_drops_are_counted(tmp_path):
    rec = Recorder(tmp_path / "f.mcap", queue_size=1)
    sent = 2000
    ok = sum(rec.record("/log", {"t_vehicle_s": 0.0, "level": "info", "text": "x" * 100}) for _ in range(sent))
    rec.close()
    assert rec.dropped == sent - ok and rec.dropped > 0
    from logs.reader import read_log

    assert rec.written == 2 * ok + 1  # each /log also as /foxglove/log, + the closing counters
    assert rec.written == sum(1 for _ in read_log(tmp_path / "f.mcap", derived=True))  # one count: the file


@pytest.mark.slow
def test_a_killed_recorder_leaves_a_readable_file(tmp_path):
    path = tmp_path / "crash.mcap"
    child = textwrap.dedent(f"""
        import time
        from logs.recorder import Recorder
        rec = Recorder({str(path)!r}, flush_s=0.2)
        k = 0
        while True:
            rec.record("/log", {{"t_vehicle_s": k * 0.01, "level": "info", "text": str(k)}})
            k += 1
            if k == 400:  # 2 s at 200 Hz
                print("recorded", flush=True)
            time.sleep(0.005)
    """)
    proc = subprocess.Popen([sys.executable, "-c", child], cwd=os.getcwd(), stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "recorded"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    msgs = list(read_log(path, topics=["/log"]))
    assert len(msgs) > 300  # 400 recorded, less what the last 0.2 s flush missed (about 40)
    texts = [int(m.data["text"]) for m in msgs]
    assert texts == list(range(len(texts)))  # nothing garbled, nothing out of order


def test_not_an_mcap_file(tmp_path):
    bad = tmp_path / "x.mcap"
    bad.write_bytes(b"hello")
    with pytest.raises(ValueError, match="not an MCAP"):
        list(read_log(bad))
    assert main(["logs", "inspect", str(bad)]) == 2


def test_foxglove_channels_use_the_well_known_schemas(tmp_path):
    from mcap.reader import make_reader

    path = tmp_path / "fox.mcap"
    with Recorder(path) as rec:
        names = ["roll_rad", "pitch_rad", "roll_rate_radps", "pitch_rate_radps", "vx_mps", "vy_mps", "x_m", "y_m"]
        rec.record(
            "/state",
            {
                "t_vehicle_s": 1.5,
                "names": names,
                "values": [0, 0, 0, 0, 0, 0, 1.0, 2.0],
                "altitude_m": 3.0,
                "yaw_rad": 0.0,
                "heading_rad": 0.0,
            },
            1.5,
        )
        rec.record("/log", {"t_vehicle_s": 1.5, "level": "warning", "text": "hello"}, 1.5)
        rec.record("/mission", {"t_vehicle_s": 1.5, "event": "mission", "waypoints": [[2.0, 3.0, None]]}, 1.5)
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    schema_of = {c.topic: summary.schemas[c.schema_id] for c in summary.channels.values()}
    for topic, name in (
        ("/foxglove/pose", "foxglove.PoseInFrame"),
        ("/foxglove/tf", "foxglove.FrameTransform"),
        ("/foxglove/log", "foxglove.Log"),
        ("/foxglove/scene", "foxglove.SceneUpdate"),
    ):
        assert (schema_of[topic].name, schema_of[topic].encoding) == (name, "protobuf")
    msgs = {topic: found[-1] for topic, found in decode_foxglove(path).items()}  # Foxglove's own decoding
    pose = msgs["/foxglove/pose"]["pose"]
    assert pose["position"] == {"x": 2.0, "y": 1.0, "z": 3.0}  # ENU: east 2, north 1, up 3
    # level flight heading north: body x (forward) points north = ENU +y, a yaw of +90 deg
    q = pose["orientation"]
    assert abs(q["w"] - 2**-0.5) < 1e-9 and abs(q["z"] - 2**-0.5) < 1e-9
    assert msgs["/foxglove/tf"]["child_frame_id"] == "base_link" and msgs["/foxglove/tf"]["translation"]["y"] == 1.0
    log = msgs["/foxglove/log"]
    assert (log["level"], log["message"]) == ("WARNING", "hello") and log["timestamp"] == "1970-01-01T00:00:01.500Z"
    cube = msgs["/foxglove/scene"]["entities"][0]["cubes"][0]["pose"]["position"]
    assert cube == {"x": 3.0, "y": 2.0, "z": 3.0}
    assert [m.topic for m in read_log(path)] == ["/state", "/log", "/mission", "/recorder"]  # JSON only
    assert len(list(read_log(path, derived=True))) == rec.written


def test_planner_cycles_with_numpy_plans_derive_a_scene_without_drops(tmp_path):
    path = tmp_path / "plan.mcap"
    with Recorder(path) as rec:
        for k in range(3):
            rec.record("/planner/cycle", {"t_vehicle_s": 0.3 * k, "status": "optimal", "states": np.zeros((101, 8))})
    assert rec.dropped == 0 and rec.error is None
    scenes = decode_foxglove(path)["/foxglove/scene"]
    assert len(scenes) == 3 and len(scenes[0]["entities"][0]["lines"][0]["points"]) == 101
    assert scenes[0]["entities"][0]["lines"][0]["type"] == "LINE_STRIP"


class _Boom:
    """Serializes by raising IndexError (as a malformed decoded message once did)."""

    def tolist(self):
        raise IndexError("list index out of range")


def test_a_message_that_fails_to_serialize_is_dropped_and_the_writer_lives(tmp_path):
    from logs.reader import read_log
    from logs.recorder import Recorder

    rec = Recorder(tmp_path / "boom.mcap")
    rec.record("/log", {"t_vehicle_s": 1.0, "level": "info", "text": _Boom()})
    rec.record("/log", {"t_vehicle_s": 2.0, "level": "info", "text": "after"})
    rec.close()
    assert rec.dropped == 1 and isinstance(rec.error, IndexError)
    texts = [m.data["text"] for m in read_log(tmp_path / "boom.mcap", topics=["/log"])]
    assert texts == ["after"]


def test_close_does_not_block_when_the_writer_thread_died(tmp_path):
    import time

    from logs.reader import read_log
    from logs.recorder import Recorder

    class Dies:
        def write(self, topic, message):
            raise KeyboardInterrupt  # a BaseException: escapes the per-message handling

        def close(self):
            pass

    rec = Recorder(tmp_path / "dead.mcap", queue_size=10, sinks=[Dies()])
    rec.record("/log", {"t_vehicle_s": 1.0, "level": "info", "text": "first"})
    rec._thread.join(timeout=5)
    assert not rec._thread.is_alive()
    for k in range(20):  # fills the queue: nobody drains it any more
        rec.record("/log", {"t_vehicle_s": 2.0, "level": "info", "text": str(k)})
    t0 = time.monotonic()
    rec.close(timeout_s=2.0)
    assert time.monotonic() - t0 < 3.0
    assert isinstance(rec.error, KeyboardInterrupt)
    assert [m.data["text"] for m in read_log(tmp_path / "dead.mcap", topics=["/log"])] == ["first"]


def test_the_scene_follows_the_plans_the_log_carries():
    """The service logs the plan every 5th cycle: each of those updates the Foxglove scene, the others
    do not (the scene keeps the last plan)."""
    from autopilot.companion.journal import PLAN_LOG_EVERY
    from logs.foxglove import FoxgloveDerivation

    fox = FoxgloveDerivation()
    scenes = []
    for k in range(100):
        d = {"t_vehicle_s": 10.0 + 0.04 * k, "status": "optimal"}
        if k % PLAN_LOG_EVERY == 0:
            d["states"] = np.zeros((101, 8))
        scenes += [k for topic, _ in fox.derive("/planner/cycle", d) if topic == "/foxglove/scene"]
    assert scenes == list(range(0, 100, PLAN_LOG_EVERY))
