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
