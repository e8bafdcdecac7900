"""The rectangle on the real ArduCopter firmware, judged by its SIM_STATE ground truth.

One flight is free-running on ArduPilot's own multicopter physics (the ground truth that our physics
hides nothing); the others fly the firmware over our JSBSim quadrotor in lockstep (`physics="jsbsim"`,
ArduPilot's JSON backend), several times faster than real time and independent of the machine's load."""

from pathlib import Path

import pytest

from autopilot.companion.flight import collect, fly
from autopilot.companion.missions import Fence, Mission
from autopilot.companion.settings import FlightSettings
from autopilot.companion.training import train_from_logs
from autopilot.experiments.ardupilot import FENCE_BOX_M
from autopilot.experiments.pipeline import RECTANGLE
from logs.inspect import format_summary, summarize
from logs.metrics import flight_metrics
from logs.reader import read_log
from sim.ardupilot import BOOT_SPEEDUP, arducopter_process

pytestmark = pytest.mark.ardupilot

DATA = Path(__file__).resolve().parents[1] / "data" / "arducopter_excitation.npz"
JSBSIM_DATA = DATA.with_name("arducopter_jsbsim_excitation.npz")  # the firmware over our physics
LOCKSTEP = dict(physics="jsbsim", lockstep=True, speedup=20.0)  # boot and landing free-running at 20x


def fly_rectangle(model, instance: int, tmp_path, name: str, force: bool = False, router=None, **process):
    """The rectangle with the fence on ArduCopter SITL instance `instance` (at speedup 1 on its own
    physics unless `process` says otherwise: `**LOCKSTEP`); `router(url) -> (companion url, stop)` puts
    something between them. Returns (summary, log, metrics)."""
    process = {"speedup": 1.0, **process}
    if process.get("physics", "builtin") == "builtin":
        process.setdefault("boot_speedup", BOOT_SPEEDUP)  # the boot at 10x; from the prearm checks on, real time
    with arducopter_process(instance=instance, log_path=tmp_path / "arducopter.log", **process) as ac:
        url, stop = (ac.url, None) if router is None else router(ac.url)
        try:
            mission = Mission(RECTANGLE, Fence.box(*FENCE_BOX_M))
            settings = FlightSettings(lockstep=process.get("lockstep", False))
            summary, log = fly(url, settings, model, mission, tmp_path / f"{name}.mcap", force=force)
        finally:
            if stop is not None:
                stop()
        if ac.boot is not None:
            assert ac.boot.done.is_set(), ac.boot.error  # the speedup was set back after the boot
    m = flight_metrics(log)
    print(m)  # shown when an assertion fails
    if ac.boot is not None:  # and the flight ran at it: vehicle time against wall time, armed to landed
        states = [(r.wall_ns / 1e9, r.data["t_vehicle_s"]) for r in read_log(log, topics=["/state"])]
        (w0, v0), (w1, v1) = states[0], states[-1]
        assert abs((v1 - v0) / (w1 - w0) - process["speedup"]) < 0.1 * process["speedup"], (v1 - v0, w1 - w0)
    return summary, log, m


def test_learned_mpc_flies_the_rectangle_inside_the_box_and_fence(arducopter_binary, instance, tmp_path, trained):
    """A model trained on 200 s of ArduCopter excitation data (the default VFE, linear prior mean)
    flies the rectangle at real time: every waypoint, true speed within the box, never outside the fence."""
    model = trained(DATA)
    assert model.check["passed"], model.check["reasons"]
    summary, log, m = fly_rectangle(model, instance, tmp_path, "fly")
    assert summary.result == "complete"
    assert m["truth_source"] == "SIM_STATE"
    assert m["waypoints_reached"] == m["waypoints_total"] == 4
    assert m["max_speed_mps"] <= 1.05
    assert m["fence_breach_m"] == 0.0
    assert m["fallbacks"] <= 0.01 * m["cycles"]
    assert m["leg_time_ratio_max"] <= 1.8


def test_collect_train_fly_on_our_physics_in_lockstep(arducopter_binary, instance, tmp_path):
    """The firmware over our JSBSim quadrotor, in lockstep: collect 90 s of excitation flight, train
    (the check passes: effectiveness sign, length-scales, held-out error, the planner against the
    model), fly the rectangle with that model: every waypoint, true speed within the box, never
    outside the fence, no fallback."""
    with arducopter_process(instance=instance, log_path=tmp_path / "arducopter.log", **LOCKSTEP) as ac:
        summary, log = collect(ac.url, FlightSettings(lockstep=True), 90.0, tmp_path / "collect.mcap", seed=3)
    assert summary.result == "complete"
    model = train_from_logs([log], tmp_path / "model.npz", restarts=3)
    assert model.check["passed"], model.check["reasons"]
    assert model.check["effectiveness_sign_ok_fraction"] >= 0.99
    summary, log, m = fly_rectangle(model, instance, tmp_path, "fly", **LOCKSTEP)
    assert summary.result == "complete" and m["truth_source"] == "SIM_STATE"
    assert m["waypoints_reached"] == 4 and m["max_speed_mps"] <= 1.05 and m["fence_breach_m"] == 0.0
    assert m["fallbacks"] == 0 and m["leg_time_ratio_max"] <= 1.6


def test_monitor_holds_arducopter_flown_on_a_wrong_model(arducopter_binary, instance, tmp_path, trained):
    """The pitch target's effect learned with the wrong sign (fly --force): the safety monitor,
    judging measurements only, hands the vehicle to ArduCopter's position hold; SIM_STATE says it
    stayed near the box and inside the fence."""
    model = trained(JSBSIM_DATA, flip_pitch=True, restarts=2)
    assert not model.check["passed"]
    summary, log, m = fly_rectangle(model, instance, tmp_path, "wrong", force=True, **LOCKSTEP)
    assert m["truth_source"] == "SIM_STATE"
    assert summary.safety_trips >= 1
    assert m["max_speed_mps"] <= 1.5
    assert m["fence_breach_m"] <= 1.0
    assert m["vehicle_fence_gap_s"] <= 3.0  # ArduCopter sent FENCE_STATUS all along: its fence stayed armed
    assert summary.result in ("safety", "complete")
    text = format_summary(summarize(log))
    assert "monitor interventions" in text and "intervention at t =" in text and "(armed throughout)" in text
    # the autopilot's own fence (1 m outside the companion's) was armed before the vehicle was
    fences = [r.data for r in read_log(log, topics=["/mission"]) if r.data["event"] == "vehicle_fence"]
    assert fences and fences[0]["params"]["FENCE_ENABLE"] == 1 and int(fences[0]["params"]["FENCE_TYPE"]) & 4
    texts = [r.data["text"] for r in read_log(log, topics=["/log"])]
    assert texts.index(next(t for t in texts if t.startswith("the autopilot's fence"))) < texts.index("armed")


def test_rectangle_through_mavproxy_with_default_stream_settings(arducopter_binary, instance, tmp_path, trained):
    """MAVProxy between ArduCopter (over our physics, in lockstep) and the companion asks for every
    stream at 4 Hz (again every 15 s); the companion asks again for what it needs and flies the
    rectangle without a safety trip: an attitude that arrives before its position after the gap is
    no stale state, and a stream 2.5 periods late is asked for at once. (Two legs were too short for
    MAVProxy's slow stream to show.)"""
    from tests.sitl.conftest import free_udp_port
    from tests.sitl.test_companion import mavproxy_between

    port = free_udp_port()

    def through_mavproxy(url):
        proxy = mavproxy_between(url, port, tmp_path)
        return f"udpin:127.0.0.1:{port}", lambda: (proxy.terminate(), proxy.wait(timeout=10))

    summary, log, m = fly_rectangle(
        trained(JSBSIM_DATA), instance, tmp_path, "mavproxy", router=through_mavproxy, **LOCKSTEP
    )
    assert summary.result == "complete" and m["truth_source"] == "SIM_STATE" and m["safety_trips"] == []
    assert m["waypoints_reached"] == 4 and m["max_speed_mps"] <= 1.05 and m["fence_breach_m"] == 0.0
    texts = [r.data["text"] for r in read_log(log, topics=["/log"])]
    assert any("asking the vehicle again" in t or "asking for the streams again" in t for t in texts)


def test_facing_120_degrees_the_disk_speed_limit_holds_on_the_firmware(arducopter_binary, instance, tmp_path, trained):
    """Two legs of the rectangle facing 120 deg (both diagonal in the vehicle's axes) with
    `speed_shape="disk"` over our physics in lockstep: the true horizontal speed (SIM_STATE) within
    the limit, every waypoint, inside the fence."""
    model = trained(JSBSIM_DATA)
    with arducopter_process(instance=instance, log_path=tmp_path / "arducopter.log", **LOCKSTEP) as ac:
        mission = Mission(RECTANGLE[:2], Fence.box(*FENCE_BOX_M))
        settings = FlightSettings(heading_deg=120.0, speed_shape="disk", lockstep=True)
        summary, log = fly(ac.url, settings, model, mission, tmp_path / "disk.mcap")
    m = flight_metrics(log)
    print(m)
    assert summary.result == "complete" and m["truth_source"] == "SIM_STATE" and m["waypoints_reached"] == 2
    assert m["max_horizontal_speed_mps"] == m["max_speed_mps"] <= 1.05 and m["fence_breach_m"] == 0.0
    assert m["fallbacks"] == 0 and m["leg_time_ratio_max"] <= 1.6
    text = format_summary(summarize(log))
    assert "max |v| " in text and "above the speed limit |v|" in text
