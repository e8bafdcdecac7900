"""The log tools read any log the recorder wrote, non-finite wire values included."""

import json

import pytest
from pymavlink.dialects.v20 import ardupilotmega as M  # noqa: N812  (as ArduPilot code calls it)

from autopilot.cli import main
from logs.metrics import flight_metrics
from logs.recorder import Recorder


def test_inspect_json_on_nan_and_inf_fields_is_strict_json(tmp_path, capsys):
    path = tmp_path / "nan.mcap"
    mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
    nan, inf = float("nan"), float("inf")
    with Recorder(path) as rec:
        home = M.MAVLink_home_position_message(473977420, 85455940, 0, 0, 0, 0, [1, 0, 0, 0], 0, 0, 0)
        rec.record_mavlink("in", home, 1.0)
        for k, (vn, ve) in enumerate([(0.5, 0.0), (nan, inf), (0.7, 0.1)]):
            s = M.MAVLink_sim_state_message(
                1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, vn, ve, 0, 473977420, 85455940
            )
            s.pack(mav)
            rec.record_mavlink("in", s, 1.1 + k * 0.04)
        rec.record("/state", {"t_vehicle_s": 1.2, "cycle": 0, "names": ["vx_mps"], "values": [nan]}, 1.2)
    assert main(["logs", "inspect", str(path), "--json"]) == 0
    out = capsys.readouterr().out

    def refuse(name):
        raise ValueError(f"non-standard JSON constant {name}")

    summary = json.loads(out, parse_constant=refuse)
    assert summary["messages"] >= 5
    m = flight_metrics(path)
    assert m["truth_source"] == "SIM_STATE"
    assert m["max_speed_mps"] == pytest.approx(0.7, abs=1e-6)  # the broken sample is skipped, not fatal


def test_command_ripple_is_the_peak_to_peak_at_constant_speed_only():
    import numpy as np

    from logs.metrics import command_ripple

    t = np.arange(0.0, 10.0, 0.04)
    targets = np.stack([0.004 * np.sin(2 * np.pi * 2.5 * t), np.zeros_like(t)], axis=1)  # 2.5 Hz, 0.008 p2p
    cruise = np.stack([np.full_like(t, 0.9), np.zeros_like(t)], axis=1)
    ripple, windows = command_ripple(t, targets, t, cruise, 0.0, 10.0)
    assert ripple == pytest.approx(0.008, abs=6e-4) and windows > 200  # sampled at 25 Hz: 0.0076
    accelerating = np.stack([0.2 * t, np.zeros_like(t)], axis=1)  # 0.1 m/s per half second: not constant
    assert command_ripple(t, targets, t, accelerating, 0.0, 10.0) == (None, 0)
    hovering = np.zeros_like(cruise)
    assert command_ripple(t, targets, t, hovering, 0.0, 10.0) == (None, 0)


def _path(points, step=0.01):
    """A path through `points` at constant speed (1 m/s), sampled every `step` s."""
    import numpy as np

    xy, t = [np.asarray(points[0], float)], [0.0]
    for a, b in zip(points[:-1], points[1:]):
        a, b = np.asarray(a, float), np.asarray(b, float)
        n = max(1, int(np.linalg.norm(b - a) / step))
        for k in range(1, n + 1):
            xy.append(a + (b - a) * k / n)
            t.append(t[-1] + np.linalg.norm(b - a) / n)
    return np.asarray(t), np.asarray(xy)


def test_overshoot_is_right_for_any_turn_angle_and_cross_track_is_measured():
    import numpy as np

    from logs.metrics import leg_metrics

    # a pentagon flown exactly through its corners: no overshoot although every turn is 72 degrees sharp
    # of a reversal (along the previous leg alone this counted the next leg's progress)
    angles = np.deg2rad(90 + 72 * np.arange(5))
    pent = [np.array([2 * np.cos(a), 2 * np.sin(a)]) for a in angles]
    t, xy = _path([pent[-1]] + pent)
    reached = {i: float(t[1:][np.argmin(np.linalg.norm(xy[1:] - w, axis=1))]) for i, w in enumerate(pent)}
    legs, over, cross = leg_metrics(t, xy, np.array(pent), pent[-1], 0.0, reached, 1.0, 0.35)
    assert max(over) < 1e-9 and max(c[0] for c in cross) < 1e-9
    assert max(leg["past_along_leg_m"] for leg in legs) > 0.5  # the old definition's false overshoot
    # a rectangle corner overshot by 0.2 m straight on, then a return to the corner and the next leg;
    # the first leg flown 0.1 m to the side of its line
    wps = np.array([[2.0, 0.0], [2.0, 3.0]])
    t, xy = _path([[0.0, 0.0], [1.0, 0.1], [2.0, 0.0], [2.2, 0.0], [2.0, 0.0], [2.0, 3.0]])
    reached = {0: float(t[np.argmin(np.linalg.norm(xy - wps[0], axis=1))]), 1: float(t[-1])}
    legs, over, cross = leg_metrics(t, xy, wps, np.zeros(2), 0.0, reached, 1.0, 0.35)
    assert over[0] == pytest.approx(0.2 / np.sqrt(2), abs=0.01)  # along the corner's outward bisector
    assert legs[0]["past_along_leg_m"] == pytest.approx(0.2, abs=0.01)
    assert cross[0][0] == pytest.approx(0.1, abs=0.005) and 0.0 < cross[0][1] < 0.1
    # the last waypoint: 0.05 m past it when the vehicle stopped, then a landing drifted 0.3 m further
    t, xy = _path([[0.0, 0.0], [2.0, 0.0], [2.05, 0.0], [2.35, 0.0]])
    reached = {0: float(t[np.argmin(np.linalg.norm(xy - wps[0], axis=1))])}
    stopped_t = float(t[np.argmin(np.linalg.norm(xy - [2.05, 0.0], axis=1))])
    _, over, _ = leg_metrics(t, xy, wps[:1], np.zeros(2), 0.0, reached, 1.0, 0.35, end_t=stopped_t)
    assert over[0] == pytest.approx(0.05, abs=0.01)
    _, over, _ = leg_metrics(t, xy, wps[:1], np.zeros(2), 0.0, reached, 1.0, 0.35)
    assert over[0] == pytest.approx(0.35, abs=0.01)  # to the end of the log: the drift counted


def test_the_vehicle_fence_gap_is_the_longest_stretch_without_fence_status():
    from logs.metrics import _longest_gap

    assert _longest_gap([0.5, 1.5, 2.5, 3.5], 0.0, 4.0) == pytest.approx(1.0)  # armed throughout, 1 Hz
    assert _longest_gap([0.5, 1.5, 2.5], 0.0, 10.0) == pytest.approx(7.5)  # the fence went off at 2.5 s
    assert _longest_gap([], 0.0, 10.0) == 10.0  # never armed
    assert _longest_gap([-5.0, 20.0], 0.0, 10.0) == 10.0  # only outside the mission
    assert _longest_gap([1.0], None, None) is None  # no mission
    assert _longest_gap([], 5.0, 4.0) == 0.0  # an end before the start: never negative


def test_leg_times_use_the_missions_own_limits():
    """The minimum leg time comes from the mission's speed and tilt limits (the /mission event),
    whatever other mission events (the vehicle's fence) the log holds."""
    import math

    from logs.reader import LogMessage

    names = ["roll_rad", "pitch_rad", "roll_rate_radps", "pitch_rate_radps", "vx_mps", "vy_mps", "x_m", "y_m"]

    def at(t, topic, data):
        return LogMessage(topic, int(t * 1e9), int(t * 1e9), {"t_vehicle_s": t, **data})

    mission = {"event": "mission", "waypoints": [[1.0, 0.0, None]], "speed_limit_mps": 0.5, "tilt_limit_rad": 0.1}
    records = [at(0.0, "/mission", mission), at(0.0, "/mission", {"event": "vehicle_fence", "vertices_ne": None})]
    for k in range(101):
        t = 0.04 * k
        records.append(at(t, "/state", {"names": names, "values": [0, 0, 0, 0, 0.25, 0, 0.25 * t, 0]}))
    records.append(at(4.0, "/mission", {"event": "waypoint_reached", "waypoint_index": 0}))
    m = flight_metrics("unused.mcap", records)
    assert m["leg_min_times_s"][0] == pytest.approx(1.0 / 0.5 + 0.5 / (9.80665 * math.tan(0.1)), rel=1e-3)
    assert "vehicle_fence_gap_s" not in m  # the vehicle had no fence to judge
