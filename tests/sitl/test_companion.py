"""The companion flying the SITL over real sockets, judged by the simulator's ground truth (SIM_STATE).

The module's fixture runs the whole pipeline once (a 90 s collection, 3 restarts): collect ->
train -> fly the rectangle. The other tests reuse its model.
"""

import json
import os
import pickle
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from autopilot.companion.flight import fly  # noqa: E402
from autopilot.companion.journal import PLAN_LOG_EVERY  # noqa: E402
from autopilot.companion.missions import Mission, Waypoint  # noqa: E402
from autopilot.companion.settings import FlightSettings  # noqa: E402
from autopilot.experiments.pipeline import run_pipeline  # noqa: E402
from autopilot.geometry import offset_latlon  # noqa: E402
from autopilot.learning.model_file import load_model  # noqa: E402
from logs.inspect import summarize  # noqa: E402
from logs.metrics import flight_metrics  # noqa: E402
from logs.reader import read_log  # noqa: E402
from sim.process import client_url, sitl_process  # noqa: E402
from tests.hostile import HostileLink  # noqa: E402
from tests.sitl.conftest import ROOT, free_udp_port  # noqa: E402

pytestmark = pytest.mark.sitl


@pytest.fixture(scope="module")
def pipeline(tmp_path_factory, worker_id):
    """Collect 90 s, train, fly: (the pipeline's result, its directory). This file's tests are spread
    over the workers (tests/conftest.py): the first to need it builds it, the others wait for it
    and read it (pytest-xdist's pattern: the run's directory, a file lock)."""
    from filelock import FileLock

    # this run's directory: every worker's parent, or the run's own without workers (-n 0)
    shared = tmp_path_factory.getbasetemp() if worker_id == "master" else tmp_path_factory.getbasetemp().parent
    out, done = shared / "pipeline", shared / "pipeline.pickle"
    with FileLock(str(shared / "pipeline.lock")):
        if not done.is_file():
            out.mkdir()
            done.write_bytes(pickle.dumps(run_pipeline(out, collect_s=90.0, restarts=3, seed=1)))
    return pickle.loads(done.read_bytes()), out


def sim_state_track(log) -> list[tuple]:
    """Every SIM_STATE (the simulator's truth) of a log: vehicle time, position, velocity."""
    keys = ("lat_int", "lon_int", "alt", "vn", "ve", "vd", "roll", "pitch", "yaw")
    return [
        (r.vehicle_ns, *(r.data["fields"][k] for k in keys))
        for r in read_log(log, topics=["/mavlink/in"])
        if r.data["type"] == "SIM_STATE"
    ]


def test_the_same_seed_flies_the_same_flight_in_lockstep(pipeline, tmp_path):
    """In 2 m/s wind with 0.5 m/s gusts, lockstep from the first frame (`fly --lockstep`: the
    companion answers the frame markers, its clock is vehicle time): two legs of the rectangle flown
    twice on the same seed are the same flight, to the bit, from connection to landing: every
    SIM_STATE, every command. Nothing of the wall clock (this machine's load, the scheduler) gets in.
    (Two legs: a turn, the takeoff and the landing are in them; the whole rectangle doubles the time.)"""
    from autopilot.companion.missions import Fence
    from autopilot.experiments.pipeline import RECTANGLE
    from autopilot.vocabulary import RECTANGLE_FENCE_M

    r, _ = pipeline
    model, mission = load_model(r["model"]), Mission(RECTANGLE[:2], Fence.box(*RECTANGLE_FENCE_M))
    flights = []
    for k in range(2):
        with sitl_process(["--wind", "2,0", "--gust", "0.5", "--seed", "4"], speedup=20.0, lockstep=True) as sitl:
            summary, log = fly(sitl.url, FlightSettings(lockstep=True), model, mission, tmp_path / f"same{k}.mcap")
        assert summary.result == "complete"
        commands = [
            (m.vehicle_ns, m.data["fields"].get("q"), m.data["fields"].get("thrust"))
            for m in read_log(log, topics=["/mavlink/out"])
            if m.data["type"] == "SET_ATTITUDE_TARGET"
        ]
        flights.append((sim_state_track(log), commands, flight_metrics(log)))
    (truth_a, commands_a, m), (truth_b, commands_b, _) = flights
    assert m["waypoints_reached"] == 2 and m["max_speed_mps"] <= 1.05 and m["fence_breach_m"] == 0.0
    assert len(truth_a) > 300 and len(commands_a) > 150
    assert truth_a == truth_b
    assert commands_a == commands_b


def test_facing_120_degrees_a_disk_holds_the_horizontal_speed_the_box_does_not(pipeline, tmp_path):
    """Two legs of the rectangle flown facing 120 deg (its edges diagonal in the vehicle's axes): with
    the paper's per-axis box the true horizontal speed passes the limit; with `speed_shape="disk"`
    (a second-order cone in every QP, the monitor and the metrics judging |v|) it stays within it."""
    from autopilot.companion.missions import Fence
    from autopilot.experiments.pipeline import RECTANGLE
    from autopilot.vocabulary import RECTANGLE_FENCE_M

    r, _ = pipeline
    model, mission = load_model(r["model"]), Mission(RECTANGLE[:2], Fence.box(*RECTANGLE_FENCE_M))
    flown = {}
    for shape in ("box", "disk"):
        with sitl_process(speedup=20.0, lockstep=True, log_path=tmp_path / f"sitl_{shape}.log") as sitl:
            settings = FlightSettings(heading_deg=120.0, speed_shape=shape, lockstep=True)
            summary, log = fly(sitl.url, settings, model, mission, tmp_path / f"{shape}.mcap", force=True)
        flown[shape] = (summary, flight_metrics(log))
    summary, m = flown["disk"]
    assert summary.result == "complete" and m["truth_source"] == "SIM_STATE" and m["waypoints_reached"] == 2
    assert m["max_horizontal_speed_mps"] == m["max_speed_mps"] <= 1.05 and m["fence_breach_m"] == 0.0
    assert m["fallbacks"] <= 0.01 * m["cycles"]
    summary, m = flown["box"]
    assert m["max_speed_mps"] <= 1.05 < 1.1 < m["max_horizontal_speed_mps"]  # inside its box, not the disk
    # a normal flight: the monitor's stop margin (it grows with the speed) must not hold it at 1.3 m/s
    assert summary.result == "complete" and m["waypoints_reached"] == 2 and m["fence_breach_m"] == 0.0


def test_latency_compensation_flies_a_late_link_like_a_prompt_one(pipeline, tmp_path):
    """The SITL's telemetry 80 ms late (lockstep: vehicle time): the companion measures the state's
    age with TIMESYNC (the latency plus the frame's phase), and the planner, starting from the
    state predicted forward by the age beyond the training data's, flies the rectangle inside the
    box without overshoot and with steadier targets than the same flight uncompensated."""
    from autopilot.companion.missions import Fence
    from autopilot.experiments.pipeline import RECTANGLE
    from autopilot.vocabulary import RECTANGLE_FENCE_M

    r, _ = pipeline
    model = load_model(r["model"])
    # the collection's, recorded by training: within a period (lockstep; 0 or 10 ms on a quiet machine,
    # 20 ms once in a loaded clean-clone run), well short of the 80 ms flown here
    assert 0.0 <= model.check["training"]["state_age_s"] < 0.04
    flown = {}
    for comp_s in (0.2, 0.0):
        with sitl_process(["--latency", "0.08"], speedup=20.0, log_path=tmp_path / f"sitl_{comp_s}.log") as sitl:
            mission = Mission(RECTANGLE, Fence.box(*RECTANGLE_FENCE_M))
            settings = FlightSettings(max_compensated_age_s=comp_s, lockstep=True)
            summary, log = fly(sitl.url, settings, model, mission, tmp_path / f"comp_{comp_s}.mcap")
        ages = [m.data["age_s"] for m in read_log(log, ["/state"]) if m.data.get("in_air")]
        flown[comp_s] = (summary, flight_metrics(log), sorted(ages)[len(ages) // 2])
    summary, m, age_s = flown[0.2]
    print({k: m[k] for k in ("max_speed_mps", "max_overshoot_m", "leg_time_ratio_max", "command_ripple_rad")})
    # the link's 80 ms and the frame's phase: 0-20 ms, or 40 ms where our SITL's lockstep takes its
    # other phase (bistable, docs/quadrotor.md); 0.12 s measured in two loaded runs
    assert 0.079 <= age_s <= 0.13
    assert summary.result == "complete" and m["truth_source"] == "SIM_STATE" and m["waypoints_reached"] == 4
    assert m["max_speed_mps"] <= 1.05 and m["fence_breach_m"] == 0.0 and m["max_overshoot_m"] <= 0.02
    _, off, off_age_s = flown[0.0]
    keys = ("max_speed_mps", "max_overshoot_m", "leg_time_ratio_max", "command_ripple_rad")
    print({k: off[k] for k in keys}, "age", off_age_s)
    # steadier: 0.51-0.80 of the uncompensated ripple in most runs measured, 0.92 in one under the
    # suite's load. The uncompensated flight's ripple depends on our SITL's lockstep phase (0-40 ms),
    # which varies (0.0235-0.033 rad), so the test asks only for steadier, not by how much
    assert m["command_ripple_rad"] < off["command_ripple_rad"]


def test_pipeline_flies_the_rectangle_inside_the_box(pipeline):
    r, _ = pipeline
    m = r["metrics"]
    print(m)  # shown when an assertion fails
    assert r["flight"]["result"] == "complete"
    assert r["model_check"]["passed"], r["model_check"]["reasons"]  # a model trained on our SITL's data passes
    assert r["model_check"]["effectiveness_sign_ok_fraction"] >= 0.99
    assert m["truth_source"] == "SIM_STATE"
    assert m["waypoints_reached"] == m["waypoints_total"] == 4
    assert max(m["waypoint_distance_m"]) <= 0.10 + 0.02  # true distance when the estimate said 10 cm
    assert m["max_speed_mps"] <= 1.05
    assert m["leg_time_ratio_max"] < 2.0
    # a log a companion computer's SD card can keep: <= 100 kB per second of flight, with what the
    # figures and training need (every /state and /command, the plan 5 times a second)
    fly_log = Path(r["logs"]["fly"])
    s = summarize(fly_log)
    assert fly_log.stat().st_size / s["vehicle_duration_s"] <= 100_000
    plans = [m.data for m in read_log(fly_log, topics=["/planner/cycle"])]
    full = [d for d in plans if "states" in d]
    assert all("action" in d for d in plans) and len(plans) / 5 - 1 <= len(full) <= len(plans) / 5 + 1


def _fly(url, model, waypoints, log, wrap=None, **settings):
    return fly(url, FlightSettings(**settings), model, Mission(waypoints), log, wrap_controller=wrap)


def once_past(x_m, action):
    """A `wrap_controller` for `fly` that, once the vehicle is past x = `x_m`, runs
    `action(controller, state, cycle)` right after that cycle's step; returns (wrap, record)."""
    record = {}

    def wrap(controller):
        step = controller.step

        def step_then_act(state, cycle):
            out = step(state, cycle)
            if not record and state.values[6] > x_m:
                record.update(cycle=cycle, t=state.t_s, result=action(controller, state, cycle))
            return out

        controller.step = step_then_act
        return controller

    return wrap, record


def test_waypoint_changed_mid_leg_is_taken_in_the_next_cycle(pipeline, tmp_path):
    r, _ = pipeline
    model = load_model(r["model"])
    # mid-leg towards (3, 0)
    ready, changed = once_past(0.8, lambda controller, state, cycle: controller.set_waypoints([Waypoint(0.0, 1.5)]))

    with sitl_process() as sitl:
        url = sitl.url
        summary, log = _fly(url, model, [Waypoint(3.0, 0.0)], tmp_path / "change.mcap", ready, lockstep=True)
    assert summary.result == "complete"
    cycles = {m.data["cycle"]: m.data for m in read_log(log, topics=["/planner/cycle"])}
    # the first plan logged in full after the change (the log keeps every PLAN_LOG_EVERY-th) ends at the
    # new waypoint, not the old one
    after = [k for k in range(changed["cycle"] + 1, changed["cycle"] + 1 + PLAN_LOG_EVERY) if "states" in cycles[k]]
    nxt = cycles[after[0]]
    x_T, y_T = nxt["states"][-1][6], nxt["states"][-1][7]
    assert abs(x_T - 0.0) < 0.5 and abs(y_T - 1.5) < 0.5
    reached = [m.data for m in read_log(log, topics=["/mission"]) if m.data["event"] == "waypoint_reached"]
    assert [(d["north_m"], d["east_m"]) for d in reached] == [(0.0, 1.5)]


def test_link_outage_stops_commanding_then_resumes(pipeline, tmp_path):
    r, _ = pipeline
    model = load_model(r["model"])
    # free-running at twice real time: the outage (4 s of vehicle time) lasts 2 wall seconds, past
    # the companion's 1 s (wall) link timeout
    sim = ["--position-delay", "2", "--outage", "8,4"]
    with sitl_process(sim, speedup=2.0, lockstep=False) as sitl:
        url = sitl.url
        summary, log = _fly(url, model, [Waypoint(3.0, 0.0)], tmp_path / "outage.mcap")
    assert summary.result == "complete" and summary.link_losses == 1
    events = [m.data["event"] for m in read_log(log, topics=["/mission"])]
    assert events.index("link_lost") < events.index("link_back") < events.index("waypoint_reached")
    lost_t = next(m.data["t_vehicle_s"] for m in read_log(log, topics=["/mission"]) if m.data["event"] == "link_lost")
    back_t = next(m.data["t_vehicle_s"] for m in read_log(log, topics=["/mission"]) if m.data["event"] == "link_back")
    sent = [m for m in read_log(log, topics=["/command"]) if lost_t < m.data["t_vehicle_s"] < back_t]
    assert sent == []  # nothing commanded while the link was down


def test_mode_change_to_alt_hold_stops_commanding(pipeline, tmp_path):
    r, _ = pipeline
    model = load_model(r["model"])
    port = free_udp_port()
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)
    # DO_SET_MODE ALT_HOLD from the ground station
    ready, _ = once_past(
        0.5, lambda controller, state, cycle: gcs.mav.command_long_send(1, 1, 176, 0, 1, 2, 0, 0, 0, 0, 0)
    )

    try:
        with sitl_process(["--link", f"udpout:127.0.0.1:{port}"]) as sitl:
            url = sitl.url
            assert gcs.wait_heartbeat(timeout=10) is not None  # the GCS learns where the vehicle is
            summary, log = _fly(url, model, [Waypoint(3.0, 0.0)], tmp_path / "pilot.mcap", ready, lockstep=True)
    finally:
        gcs.close()
    assert summary.result == "pilot"
    beats = [m for m in read_log(log, topics=["/mavlink/in"]) if m.data["type"] == "HEARTBEAT"]
    t_alt_hold = min(m.vehicle_ns for m in beats if m.data["fields"]["custom_mode"] == 2) / 1e9
    targets = [m for m in read_log(log, topics=["/mavlink/out"]) if m.data["type"] == "SET_ATTITUDE_TARGET"]
    assert targets and max(m.vehicle_ns for m in targets) / 1e9 <= t_alt_hold + 1e-6
    assert all(m.data["fields"]["custom_mode"] == 2 for m in beats if m.vehicle_ns / 1e9 > t_alt_hold)  # never fought


def _count(log, topic) -> int:
    """Messages of a topic in a log being written (0 before the recorder's first flush)."""
    try:
        return sum(1 for _ in read_log(log, topics=[topic]))
    except (ValueError, OSError):
        return 0


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_stop_signal_to_autopilot_fly_lands_and_leaves_readable_logs(pipeline, tmp_path, sig):
    r, _ = pipeline
    log = tmp_path / "stopped.mcap"
    with sitl_process() as sitl:
        url = sitl.url
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "autopilot.cli",
                "fly",
                "--connect",
                url,
                "--model",
                r["model"],
                "--waypoint",
                "3,0",
                "--log",
                str(log),
            ],
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        lines = []
        deadline = time.time() + 60
        while time.time() < deadline:
            line = proc.stdout.readline()
            lines.append(line)
            if "holding heading" in line:
                break
        while time.time() < deadline and _count(log, "/state") <= 5:  # mid-flight: the loop is recording
            time.sleep(0.1)
        proc.send_signal(sig)
        out, _ = proc.communicate(timeout=120)
    text = "".join(lines) + out
    assert proc.returncode == 1, text  # the flight was stopped: not a success
    assert "landing" in text and "landed and disarmed" in text
    assert "the flight ended early: stopped by Ctrl-C or SIGTERM (landed)" in text
    summary = next(json.loads(t) for t in reversed(text.strip().splitlines()) if t.startswith("{"))
    assert summary["result"] == "stopped"
    s = summarize(log)
    assert s["complete"] and s["dropped"] == 0 and s["topics"]["/state"]["count"] > 5


def test_sigint_during_a_collection_lands_and_keeps_the_samples(tmp_path):
    log = tmp_path / "collect.mcap"
    with sitl_process() as sitl:
        cmd = [sys.executable, "-m", "autopilot.cli", "collect", "--connect", sitl.url, "--duration", "120"]
        cmd += ["--log", str(log)]
        proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        deadline = time.time() + 60
        while time.time() < deadline and _count(log, "/state") <= 50:  # excitation under way
            time.sleep(0.1)
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=120)
    assert proc.returncode == 1 and "stopped by Ctrl-C or SIGTERM" in out, out
    assert "landed and disarmed" in out, out
    s = summarize(log)
    assert s["complete"] and s["topics"]["/state"]["count"] > 50  # what was flown is kept, readable


def test_sigint_while_relearning_lands_at_once(pipeline, tmp_path):
    """Ctrl-C while the models are re-learned between episodes (a worker process training, the
    vehicle hovering): the companion lands without waiting for the training."""
    r, _ = pipeline
    log = tmp_path / "relearn.mcap"
    with sitl_process() as sitl:
        cmd = [sys.executable, "-m", "autopilot.cli", "fly", "--connect", sitl.url, "--model", r["model"]]
        cmd += ["--waypoint", "1,0", "--episodes", "2", "--train-log", r["logs"]["collect"], "--log", str(log)]
        cmd += ["--rerun", "none"]
        proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        lines = []
        deadline = time.time() + 120
        while time.time() < deadline:
            line = proc.stdout.readline()
            lines.append(line)
            if "re-learning the models" in line or not line:
                break
        t0 = time.time()
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=120)
        landed_s = time.time() - t0
    text = "".join(lines) + out
    assert "re-learning the models" in text, text
    assert proc.returncode == 1 and "stopped by Ctrl-C" in text, text
    assert "landed and disarmed" in text
    assert "flying with the re-learned model" not in text
    assert landed_s < 30.0, text  # lockstep landing from 2 m: seconds, not a training's worth


def test_malformed_plan_file_is_refused_before_anything_arms(pipeline, tmp_path):
    r, _ = pipeline
    bad = tmp_path / "bad.plan"
    bad.write_text(
        '{"fileType": "Plan", "mission": {"plannedHomePosition": [47.0, 8.0, 488], "items": [{"type": '
        '"SimpleItem", "command": 16, "params": [0, 0, 0, null, "north", 8.0, 5]}]}}'
    )
    # a port nobody serves: the plan must be refused before any connection is attempted
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "autopilot.cli",
            "fly",
            "--connect",
            "tcp:127.0.0.1:1",
            "--model",
            r["model"],
            "--plan",
            str(bad),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    assert "bad.plan: mission item 1: latitude, longitude and altitude must be numbers" in proc.stderr
    assert "connected" not in proc.stdout


def test_pipeline_in_wind_with_gusts_reaches_every_waypoint_inside_the_box(tmp_path):
    r = run_pipeline(tmp_path, collect_s=90.0, restarts=3, seed=1, sim_args=["--wind", "2,0", "--gust", "0.5"])
    m = r["metrics"]
    print(m)  # shown when an assertion fails
    assert r["flight"]["result"] == "complete"
    assert m["waypoints_reached"] == m["waypoints_total"] == 4
    assert max(m["waypoint_distance_m"]) <= 0.12
    assert m["max_speed_mps"] <= 1.05


def test_training_samples_from_the_log_and_from_its_tlog_agree(pipeline, tmp_path):
    import numpy as np

    from logs.mavlink_log import export_tlog
    from logs.training_source import samples_from_mcap, samples_from_tlog

    r, _ = pipeline
    mcap = Path(r["logs"]["collect"])
    a = samples_from_mcap(mcap)
    assert len(a["x_m"]) > 0.9 * r["collect_samples"]  # one sample per control cycle in the air
    assert np.all(np.isfinite(np.column_stack(list(a.values()))))
    tlog = tmp_path / "collect.tlog"
    export_tlog(mcap, tlog)
    b = samples_from_tlog(tlog)
    assert abs(len(b["x_m"]) - len(a["x_m"])) < 0.05 * len(a["x_m"])
    for name in ("vx_mps", "roll_rad", "roll_target_rad"):  # the same flight, resampled from the raw stream
        assert abs(np.std(b[name]) - np.std(a[name])) < 0.1 * np.std(a[name])


def _upload(gcs, points_ne, home, component=1):
    """A pymavlink ground station uploads home + NAV_WAYPOINTs (relative altitude 2 m) to the
    vehicle (component 1) or, routed through it, to the companion (component 191)."""
    items = [home] + [offset_latlon(n, e, home) for n, e in points_ne]
    gcs.mav.mission_count_send(1, component, len(items), 0)
    while True:
        msg = gcs.recv_match(type=["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], blocking=True, timeout=5)
        assert msg is not None, "the vehicle stopped asking for items"
        if msg.get_type() == "MISSION_ACK":
            assert msg.type == 0
            return
        lat, lon = items[msg.seq]
        gcs.mav.mission_item_int_send(
            1, component, msg.seq, 6, 16, 0, 1, 0, 0, 0, 0, int(lat * 1e7), int(lon * 1e7), 2.0, 0
        )


def test_vehicle_mission_then_do_reposition_from_a_ground_station(pipeline, tmp_path):
    from sim.quadrotor_fdm import QuadrotorParams

    r, _ = pipeline
    model = load_model(r["model"])
    home = (QuadrotorParams().home_lat_deg, QuadrotorParams().home_lon_deg)
    port = free_udp_port()
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)
    new_n, new_e = -1.0, 1.5
    lat, lon = offset_latlon(new_n, new_e, home)

    def reposition(controller, state, cycle):  # on the way to the vehicle mission's (3, 0)
        gcs.mav.command_int_send(1, 191, 6, 192, 0, 0, -1, 0, 0, 0, int(lat * 1e7), int(lon * 1e7), 2.0)

    ready, _ = once_past(1.0, reposition)

    try:
        with sitl_process(["--link", f"udpout:127.0.0.1:{port}"]) as sitl:
            url = sitl.url
            assert gcs.wait_heartbeat(timeout=10) is not None
            _upload(gcs, [(3.0, 0.0)], home)
            summary, log = _fly(url, model, None, tmp_path / "gcs.mcap", ready, lockstep=True)
            acks = []
            while (m := gcs.recv_match(type="COMMAND_ACK", blocking=False)) is not None:
                acks.append(m)
    finally:
        gcs.close()
    assert summary.result == "complete"
    assert any(a.command == 192 and a.result == 0 for a in acks)  # the companion accepted it
    missions = [m.data for m in read_log(log, topics=["/mission"]) if m.data["event"] == "mission"]
    assert [w[:2] for w in missions[0]["waypoints"]] == [pytest.approx([3.0, 0.0], abs=0.02)]
    assert [w[:2] for w in missions[1]["waypoints"]] == [pytest.approx([new_n, new_e], abs=0.02)]
    reached = [m.data for m in read_log(log, topics=["/mission"]) if m.data["event"] == "waypoint_reached"]
    assert len(reached) == 1 and reached[0]["north_m"] == pytest.approx(new_n, abs=0.02)


def test_mission_uploaded_to_the_companion_replaces_the_mission(pipeline, tmp_path):
    import threading

    from sim.quadrotor_fdm import QuadrotorParams

    r, _ = pipeline
    model = load_model(r["model"])
    home = (QuadrotorParams().home_lat_deg, QuadrotorParams().home_lon_deg)
    port = free_udp_port()
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)

    def start_upload(controller, state, cycle):
        thread = threading.Thread(target=_upload, args=(gcs, [(0.0, 1.0), (-1.0, 1.0)], home, 191))
        thread.start()
        return thread

    ready, upload = once_past(1.0, start_upload)

    try:
        with sitl_process(["--link", f"udpout:127.0.0.1:{port}"]) as sitl:
            url = sitl.url
            assert gcs.wait_heartbeat(timeout=10) is not None
            summary, log = _fly(url, model, [Waypoint(3.0, 0.0)], tmp_path / "upload.mcap", ready, lockstep=True)
        upload["result"].join(timeout=10)
    finally:
        gcs.close()
    assert summary.result == "complete"
    reached = [m.data for m in read_log(log, topics=["/mission"]) if m.data["event"] == "waypoint_reached"]
    assert [(round(d["north_m"], 1), round(d["east_m"], 1)) for d in reached] == [(0.0, 1.0), (-1.0, 1.0)]


def test_hostile_messages_in_flight_neither_stop_nor_hijack_the_companion(pipeline, tmp_path):
    """Mid-leg, over real sockets: a DO_REPOSITION from a system that is not an allowed ground
    station (altitude 1e9 m), a mission upload whose item has x = inf, a HOME_POSITION spoofed as the
    vehicle that moves home 1000 km, garbage bytes. The flight completes the mission it was given."""
    import threading

    r, _ = pipeline
    model = load_model(r["model"])
    port, port2 = free_udp_port(), free_udp_port()
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)
    rogue = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port2}", source_system=77, source_component=190)
    spoof = mavutil.mavlink.MAVLink(None, srcSystem=1, srcComponent=1)  # pretends to be the vehicle

    def inf_upload():
        gcs.mav.mission_count_send(1, 191, 2, 0)
        gcs.recv_match(type=["MISSION_REQUEST_INT", "MISSION_REQUEST"], blocking=True, timeout=5)
        gcs.mav.mission_item_send(1, 191, 0, 6, 16, 0, 1, 0, 0, 0, 0, float("inf"), 8.0, 2.0)
        return gcs.recv_match(type="MISSION_ACK", blocking=True, timeout=5)

    def attack(controller, state, cycle):
        rogue.mav.command_int_send(1, 191, 6, 192, 0, 0, -1, 0, 0, 0, 473977420, 85455940, 1e9)
        rogue.write(bytes(range(256)) * 4)  # garbage on the wire
        rogue.write(spoof.home_position_encode(int(10e7), int(10e7), 0, 0, 0, 0, [1, 0, 0, 0], 0, 0, 0).pack(spoof))
        result = {}
        thread = threading.Thread(target=lambda: result.update(ack=inf_upload()))
        thread.start()
        return thread, result

    ready, attacked = once_past(0.5, attack)
    try:
        links = ["--link", f"udpout:127.0.0.1:{port}", "--link", f"udpout:127.0.0.1:{port2}"]
        with sitl_process(links) as sitl:
            assert gcs.wait_heartbeat(timeout=10) is not None and rogue.wait_heartbeat(timeout=10) is not None
            summary, log = _fly(sitl.url, model, [Waypoint(3.0, 0.0)], tmp_path / "hostile.mcap", ready, lockstep=True)
        thread, result = attacked["result"]
        thread.join(timeout=10)
    finally:
        gcs.close()
        rogue.close()
    assert summary.result == "complete"
    reached = [m.data for m in read_log(log, topics=["/mission"]) if m.data["event"] == "waypoint_reached"]
    assert [(d["north_m"], d["east_m"]) for d in reached] == [(3.0, 0.0)]  # the mission it was given
    texts = [m.data["text"] for m in read_log(log, topics=["/log"])]
    assert any("ignored COMMAND_INT from system 77" in t for t in texts), texts
    assert any("refused a HOME_POSITION" in t for t in texts), texts
    assert result["ack"] is not None and result["ack"].type == mavutil.mavlink.MAV_MISSION_INVALID
    assert not any(m.data["type"] == "SET_POSITION_TARGET_LOCAL_NED" for m in read_log(log, topics=["/mavlink/out"]))


def mavproxy_between(master_url: str, out_port: int, workdir: Path):
    """MAVProxy routing `master_url` to udp 127.0.0.1:`out_port`, with its default stream settings
    (it asks for every stream at 4 Hz, again every 15 s)."""
    exe = Path(sys.executable).with_name("mavproxy.py")
    cmd = [
        sys.executable,
        str(exe),
        "--master",
        master_url.replace("tcp:", "tcp:", 1),
        "--out",
        f"udp:127.0.0.1:{out_port}",
    ]
    cmd += ["--daemon", "--non-interactive", "--state-basedir", str(workdir)]
    return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=workdir)


def test_flight_through_mavproxy_with_default_stream_settings(pipeline, tmp_path):
    """Free-running at real time (MAVProxy asks for every stream at 4 Hz every 15 s of wall time,
    so its requests land in the rectangle's 25 s): the companion notices the slow stream, asks
    again and completes the mission. (At twice real time, the rectangle flown twice, the companion's
    cycle on a loaded 2-core machine was half the vehicle's period late, and the speed overshot.)"""
    from autopilot.experiments.pipeline import RECTANGLE

    r, _ = pipeline
    model = load_model(r["model"])
    port = free_udp_port()
    with sitl_process(speedup=1.0, lockstep=False) as sitl:
        router = mavproxy_between(sitl.url, port, tmp_path)
        try:
            summary, log = _fly(f"udpin:127.0.0.1:{port}", model, RECTANGLE, tmp_path / "mavproxy.mcap")
        finally:
            router.terminate()
            router.wait(timeout=10)
    texts = [m.data["text"] for m in read_log(log, topics=["/log"])]
    print("\n".join(texts))
    assert summary.result == "complete"
    reached = [m.data for m in read_log(log, topics=["/mission"]) if m.data["event"] == "waypoint_reached"]
    assert len(reached) == 4
    assert any("asking the vehicle again" in t or "asking for the streams again" in t for t in texts)


def test_companion_fuzz_100k_hostile_frames_in_flight(pipeline, tmp_path):
    """100 000 hostile frames injected between the vehicle and the companion during the rectangle,
    flown twice (`autopilot fly`, our SITL at real time; once takes less than the 25 s of the fuzz):
    the mission completes as planned (exit code 0, every waypoint in order, no hijack), inside the box
    and the fence, and every target sent is finite and within the attitude and thrust limits."""
    import math

    from autopilot.experiments.pipeline import RECTANGLE

    mission = list(RECTANGLE) * 2
    from autopilot.geometry import quaternion_to_euler

    r, _ = pipeline
    log = tmp_path / "fuzz.mcap"
    companion_port = free_udp_port()
    with HostileLink(companion_port) as link:
        with sitl_process(speedup=1.0, lockstep=False, link=f"udpout:127.0.0.1:{link.vehicle_port}"):
            cmd = [sys.executable, "-m", "autopilot.cli", "fly", "--connect", f"udpin:127.0.0.1:{companion_port}"]
            cmd += ["--model", r["model"], "--fence", "-3,3,-4,4", "--log", str(log), "--rerun", "none"]
            for w in mission:
                cmd += ["--waypoint", f"{w.north_m},{w.east_m}"]
            out = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)
    print(out.stdout[-3000:], out.stderr[-3000:])
    assert out.returncode == 0, out.stderr[-2000:]
    assert link.sent == 100_000 and link.finished_wall_s is not None
    records = list(read_log(log))
    complete = next(m for m in records if m.topic == "/mission" and m.data["event"] == "mission_complete")
    assert link.finished_wall_s < complete.wall_ns / 1e9  # all of them while the mission flew
    m = flight_metrics(log)
    print(m)
    assert m["waypoints_reached"] == 8 and m["max_speed_mps"] <= 1.05 and m["fence_breach_m"] == 0.0
    assert m["max_speed_flight_mps"] <= 1.05  # by SIM_STATE in every phase: commanding, holding, landing
    assert m["refused"].get("SIM_STATE_implausible", 0) + m["refused"].get("SIM_STATE_impossible", 0) > 100
    counters = m["counters"]
    assert counters["refused_position"] > 100 and counters["bad_frames"] > 1000 and counters["watcher_errors"] == 0
    inspect = [sys.executable, "-m", "autopilot.cli", "logs", "inspect", str(log)]
    text = subprocess.run(inspect, capture_output=True, text=True, cwd=ROOT).stdout
    print(text)
    assert "refused or caught in flight:" in text and "refused position" in text
    assert "not taken as ground truth:" in text
    s = summarize(log)
    assert s["vehicle_duration_s"] < 600 and s["flight"]["max_overshoot_m"] < 1.0  # true figures, none absurd
    reached = [d.data for d in records if d.topic == "/mission" and d.data["event"] == "waypoint_reached"]
    assert [(w["north_m"], w["east_m"]) for w in reached] == [(w.north_m, w.east_m) for w in mission]
    texts = [d.data["text"] for d in records if d.topic == "/log"]
    assert any("refused a HOME_POSITION outside the Earth" in t for t in texts)  # the frames reached it
    assert any("not an allowed ground station" in t for t in texts)
    targets = 0
    for d in records:
        if d.topic != "/mavlink/out":
            continue
        f = d.data["fields"]
        numbers = [v for v in f.values() if isinstance(v, float)] + [v for v in f.get("q", []) if isinstance(v, float)]
        assert all(math.isfinite(v) for v in numbers), d.data
        assert not any(v in ("nan", "inf", "-inf") for v in f.values() if isinstance(v, str)), d.data
        if d.data["type"] == "SET_ATTITUDE_TARGET":
            targets += 1
            assert 0.0 <= f["thrust"] <= 1.0
            roll, pitch, _ = quaternion_to_euler(f["q"])
            assert abs(roll) <= 0.35 + 1e-6 and abs(pitch) <= 0.35 + 1e-6, f  # the planner's action limit
    assert targets > 500


def test_with_signing_the_fuzz_is_refused_unsigned_and_changes_nothing_else(pipeline, tmp_path):
    """`autopilot signing setup` gives our SITL a new key over its own TCP link (the trusted one);
    `autopilot fly --signing-key` then flies the rectangle through the hostile hop: its 20 000
    unsigned frames are refused as unsigned (bad_signature) before anything reads them, so no trip,
    no hold, no other refusal (garbage that is not a frame counts as bad or unknown frames, as without
    signing)."""
    from autopilot.experiments.pipeline import RECTANGLE

    r, _ = pipeline
    log, key = tmp_path / "signed.mcap", tmp_path / "companion.key"
    companion_port = free_udp_port()
    with HostileLink(companion_port, frames=20_000) as link:
        hop = f"udpout:127.0.0.1:{link.vehicle_port}"
        # free-running at real time: the fuzz's 20 000 frames take 5 s from arming on, the rectangle
        # about 25 s (at twice real time a loaded 2-core machine let the companion run late and hold)
        with sitl_process(["--link", "tcpin:127.0.0.1:0"], speedup=1.0, lockstep=False, link=hop) as sitl:
            trusted = client_url(sitl.served[1])  # the direct TCP link: the trusted one
            setup = [sys.executable, "-m", "autopilot.cli", "signing", "setup", "--connect", trusted]
            done = subprocess.run(
                setup + ["--key-file", str(key)], cwd=ROOT, capture_output=True, text=True, timeout=60
            )
            assert done.returncode == 0 and "signs with the key" in done.stdout, done.stdout + done.stderr
            cmd = [sys.executable, "-m", "autopilot.cli", "fly", "--connect", f"udpin:127.0.0.1:{companion_port}"]
            cmd += ["--model", r["model"], "--fence", "-3,3,-4,4", "--log", str(log), "--signing-key", str(key)]
            for w in RECTANGLE:
                cmd += ["--waypoint", f"{w.north_m},{w.east_m}"]
            out = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)
    print(out.stdout[-3000:], out.stderr[-3000:])
    assert out.returncode == 0, out.stderr[-2000:]
    assert link.sent == 20_000
    m = flight_metrics(log)
    print(m)
    assert m["waypoints_reached"] == 4 and m["safety_trips"] == [] and m["max_speed_flight_mps"] <= 1.05
    c = m["counters"]
    assert c["bad_signature"] > 5_000  # the fuzz's frames, refused unsigned
    # garbage that is no frame (bad_frames) or frames of ids no dialect knows (unknown_messages: their
    # signature cannot even be checked) are counted as without signing; nothing else may move
    untouched = {k: v for k, v in c.items() if k not in ("bad_signature", "bad_frames", "unknown_messages") and v}
    assert untouched == {}, untouched


def test_an_exception_in_the_companions_own_watcher_ends_the_flight_and_lands(pipeline, tmp_path, monkeypatch):
    """A bug, not hostile input: the estimator's attitude watcher raises mid-leg. The flight ends at
    once with `fault` (the reason in the log) and the companion lands the vehicle."""
    from autopilot.companion.estimate import StateEstimator
    from autopilot.outcomes import FlightResult

    r, _ = pipeline
    update = StateEstimator.update_attitude

    def buggy(self, sample):
        if self.position is not None and self.position.north_m > 0.8:  # mid-leg towards (3, 0)
            raise ZeroDivisionError("a bug in the companion")
        update(self, sample)

    monkeypatch.setattr(StateEstimator, "update_attitude", buggy)
    with sitl_process() as sitl:
        model = load_model(r["model"])
        summary, log = _fly(sitl.url, model, [Waypoint(3.0, 0.0)], tmp_path / "bug.mcap", lockstep=True)
    assert summary.result == FlightResult.FAULT and summary.counters["watcher_errors"] >= 1
    events = [m.data for m in read_log(log, topics=["/mission"])]
    names = [e["event"] for e in events]
    fault = next(e for e in events if e["event"] == "fault")
    assert "ZeroDivisionError" in fault["error"] and names.index("fault") < names.index("landing")
    assert "waypoint_reached" not in names  # it ended there, mid-leg
    m = flight_metrics(log)
    assert m["max_speed_flight_mps"] <= 1.05 and m["fence_breach_m"] == 0.0


def test_a_gps_glitch_mid_mission_descends_and_lands_inside_the_box_and_fence(pipeline, tmp_path):
    """Our SITL in lockstep, the same glitch as on ArduCopter (tests/ardupilot/test_gps_glitch.py):
    SIM_GPS1_GLTCH_X 3 m north for 10 s at the first waypoint, set from a second link. The vehicle's
    estimate slides (`sim.estimate`), its EKF_STATUS_REPORT says so, the companion descends on
    attitude targets and lands; SIM_STATE: inside the box and the fence, the estimate's report in the log."""
    from tests.gps_glitch import assert_descended_inside_the_box_and_fence, fly_through_a_glitch

    r, _ = pipeline
    side = free_udp_port()
    with sitl_process(["--link", f"udpout:127.0.0.1:{side}"]) as sitl:
        summary, log, glitch = fly_through_a_glitch(
            sitl.url, f"udpin:127.0.0.1:{side}", load_model(r["model"]), tmp_path / "glitch.mcap", lockstep=True
        )
    assert_descended_inside_the_box_and_fence(summary, log, glitch)
