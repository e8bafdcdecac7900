import json
import math

import numpy as np
import pytest

from autopilot.companion.missions import Fence, check_mission, load_plan, parse_fence, parse_waypoint
from autopilot.geometry import from_heading_frame, to_heading_frame


def plan_file(tmp_path, items, fence=None):
    plan = {
        "fileType": "Plan",
        "mission": {"plannedHomePosition": [47.0, 8.0, 488.0], "items": items},
        "geoFence": {"polygons": [] if fence is None else [{"inclusion": True, "polygon": fence}]},
    }
    path = tmp_path / "m.plan"
    path.write_text(json.dumps(plan))
    return path


def wp(lat, lon, alt=3.0, command=16):
    return {"type": "SimpleItem", "command": command, "frame": 3, "params": [0, 0, 0, None, lat, lon, alt]}


def test_plan_waypoints_and_fence_in_metres_from_home(tmp_path):
    # an independent reference for the loader: the equirectangular formula written out
    dlat = math.degrees(2.0 / 6378137.0)  # 2 m north
    dlon = math.degrees(3.0 / (6378137.0 * math.cos(math.radians(47.0))))  # 3 m east
    fence = [
        [47.0 - 2 * dlat, 8.0 - 2 * dlon],
        [47.0 + 2 * dlat, 8.0 - 2 * dlon],
        [47.0 + 2 * dlat, 8.0 + 2 * dlon],
        [47.0 - 2 * dlat, 8.0 + 2 * dlon],
    ]
    path = plan_file(tmp_path, [wp(0, 0, 3, command=22), wp(47.0 + dlat, 8.0 + dlon), wp(0, 0, 0, command=21)], fence)
    waypoints, f, lands = load_plan(path)
    assert lands and len(waypoints) == 1
    assert waypoints[0].north_m == pytest.approx(2.0, abs=1e-6) and waypoints[0].east_m == pytest.approx(3.0, abs=1e-6)
    assert waypoints[0].down_m == -3.0
    assert f.contains(0, 0, 1.9) and not f.contains(4.1, 0) and not f.contains(0, -6.1)
    assert f.margin_m(2.0, 3.0) == pytest.approx(2.0, abs=1e-6)  # 2 m from the north edge


@pytest.mark.parametrize(
    "text, message",
    [
        ("not json", "invalid JSON"),
        ('{"fileType": "Plan"}', "needs fileType 'Plan' and a 'mission'"),
        ('{"fileType": "Plan", "mission": {"items": []}}', "plannedHomePosition"),
        ('{"fileType": "Plan", "mission": {"plannedHomePosition": [47, 8, 0], "items": []}}', "no NAV_WAYPOINT"),
        (
            '{"fileType": "Plan", "mission": {"plannedHomePosition": [47, 8, 0], "items": [{"type": "ComplexItem"}]}}',
            "mission item 1: only SimpleItem",
        ),
        (
            '{"fileType": "Plan", "mission": {"plannedHomePosition": [47, 8, 0], "items": [{"type": "SimpleItem", '
            '"command": 16, "params": [0, 0, 0, 0, 47, 8, -1]}]}}',
            "mission item 1: waypoint D",
        ),
    ],
)
def test_malformed_plans_say_what_is_wrong(tmp_path, text, message):
    path = tmp_path / "bad.plan"
    path.write_text(text)
    with pytest.raises(ValueError, match=message):
        load_plan(path)


def test_fence_checks_and_parsing():
    box = parse_fence("-3,3,-4,4")
    check_mission([parse_waypoint("2,3")], box)
    with pytest.raises(ValueError, match="waypoint 1 .* not 0.2 m inside the fence"):
        check_mission([parse_waypoint("2.9,0")], box)
    with pytest.raises(ValueError, match="not convex"):
        Fence.polygon(np.array([[0, 0], [2, 0], [1, 0.2], [2, 2], [0, 2]]))
    for bad in ("1,2,3", "a,b", "1,nan"):
        with pytest.raises(ValueError):
            parse_waypoint(bad) if bad != "1,2,3" else parse_fence(bad)


def test_heading_frame_round_trip_and_axes():
    x, y = to_heading_frame(1.0, 0.0, math.pi / 2)  # heading east: north is to the left
    assert (x, y) == pytest.approx((0.0, -1.0))
    assert from_heading_frame(*to_heading_frame(2.0, -3.0, 0.7), 0.7) == pytest.approx((2.0, -3.0))


def test_waypoint_beyond_max_distance_is_refused_before_connecting(capsys):
    from autopilot.cli import main

    rc = main(["fly", "--model", "nonexistent.npz", "--waypoint", "100,100", "--connect", "tcp:127.0.0.1:9"])
    assert rc == 2
    err = capsys.readouterr().err
    assert "141 m from home, farther than --max-distance 100 m" in err


@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_non_finite_waypoints_are_refused(bad):
    from autopilot.companion.missions import Waypoint, check_mission

    with pytest.raises(ValueError, match="must be finite numbers"):
        check_mission([Waypoint(1.0, bad)], None)
    with pytest.raises(ValueError, match="must be finite numbers"):
        check_mission([Waypoint(1.0, 1.0, bad)], None)
    with pytest.raises(ValueError, match="outside 0..100 m"):
        check_mission([Waypoint(1.0, 1.0, -1e9)], None)


def test_default_fence_surrounds_home_and_waypoints():
    from autopilot.companion.missions import Waypoint, default_fence

    fence = default_fence([Waypoint(2.0, 3.0), Waypoint(-1.0, 5.0)])
    assert fence.contains(0.0, 0.0, 1.99) and fence.contains(2.0, 3.0, 1.99) and fence.contains(-1.0, 5.0, 1.99)
    assert not fence.contains(4.1, 0.0) and not fence.contains(0.0, 7.1)


def test_a_flight_without_a_fence_arms_the_default_one(tmp_path, caplog):
    """Announced (and checked against) before anything connects: the connect here then fails."""
    from autopilot.companion.flight import fly
    from autopilot.companion.missions import Mission, Waypoint
    from autopilot.companion.settings import FlightSettings
    from autopilot.vehicle import VehicleError

    model = _checked_model()
    caplog.set_level("INFO", logger="autopilot")
    with pytest.raises((VehicleError, OSError)):
        fly("tcp:127.0.0.1:9", FlightSettings(), model, Mission([Waypoint(2.0, 3.0)]), tmp_path / "f.mcap")
    said = [r.getMessage() for r in caplog.records]
    assert any("default fence N -2..4 m, E -2..5 m" in s for s in said), said


def _checked_model():
    """A tiny quadrotor model that carries a passed check (the check itself is tested elsewhere)."""
    import numpy as np

    from autopilot.learning.dynamics import DynamicsModel, train_dynamics
    from autopilot.learning.fitc import FitcSettings
    from autopilot.learning.presets import quadrotor_layout

    rng = np.random.default_rng(0)
    X, A = rng.normal(size=(60, 8)) * 0.2, rng.normal(size=(60, 2)) * 0.2
    X[:, 4:6] *= 5.0  # velocities up to about 1 m/s: data for the 1 m/s limit (`speed_refusal`)
    # the 8 measured states only, as model files from before the target history hold: they still fly
    layout = quadrotor_layout(target_history=False)
    m = train_dynamics(layout, X, A, X + 0.01, FitcSettings(num_restarts=1, num_inducing=5))
    return DynamicsModel(m.layout, m.gps, m.data_min, m.data_max, {"passed": True, "reasons": []})
