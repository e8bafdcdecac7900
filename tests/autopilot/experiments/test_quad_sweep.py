"""The quadrotor sweep: the summary over seeds (known answers) and the script end to end on Ray,
each job a real collect -> train -> fly on our SITL in a child process of a Ray worker."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from autopilot.experiments.quad_sweep import fly_condition, markdown_table, summarize, wind_label

ROOT = Path(__file__).resolve().parents[3]


def row(seed, wind="calm", vehicle="sitl", **kw):
    base = {"vehicle": vehicle, "wind": wind, "seed": seed, "result": "complete", "waypoints_reached": 4}
    base.update(waypoints_total=4, max_speed_mps=0.9, fence_breach_m=0.0, effectiveness_sign_ok_fraction=1.0)
    return {**base, **kw}


def test_summary_gives_median_and_worst_per_condition():
    rows = [
        row(0, max_speed_mps=0.90),
        row(1, max_speed_mps=0.95, waypoints_reached=3, result="pilot"),
        row(2, max_speed_mps=1.10, effectiveness_sign_ok_fraction=0.97),
        row(0, wind="2,0", max_speed_mps=0.93),
    ]
    rows.append(row(0, wind="2,0", loss=0.05, latency_s=0.04, max_speed_mps=0.99))
    calm, windy, faulty = summarize(rows)
    assert (calm["wind"], calm["seeds"], calm["completed"]) == ("calm", [0, 1, 2], 2)
    assert (faulty["wind"], faulty["loss"], faulty["max_speed_mps"]["worst"]) == ("2,0", 0.05, 0.99)
    assert calm["max_speed_mps"] == {"median": 0.95, "worst": 1.10}
    assert calm["waypoints_reached"] == {"median": 4, "worst": 3}  # fewer is worse
    assert calm["effectiveness_sign_ok_fraction"]["worst"] == 0.97
    assert calm["leg_time_ratio_max"] == {"median": None, "worst": None}  # no run had one
    assert windy["seeds"] == [0] and windy["max_speed_mps"]["worst"] == 0.93
    table = markdown_table([calm, windy, faulty]).splitlines()
    assert len(table) == 5 and "| sitl | calm | none | 0,1,2 | 2/3 | 4 (3) of 4 | 0.950 (1.100) |" in table[2]
    assert "| sitl | 2,0 | 5% loss, 40 ms | 0 |" in table[4]


def test_wind_labels_and_a_bad_vehicle():
    assert wind_label(None) == wind_label([0, 0]) == "calm" and wind_label([2.0, -1.5]) == "2,-1.5"
    with pytest.raises(ValueError, match="unknown vehicle"):
        fly_condition("boat", 0, "/nonexistent")


def test_script_refuses_bad_options():
    def run(*args):
        return subprocess.run(
            [sys.executable, "scripts/quad_sweep.py", *args], cwd=ROOT, capture_output=True, text=True
        )

    for args, why in (
        (["--wind", "2"], "expected N,E"),
        (["--vehicles", "boat"], "vehicles among"),
        (["--engine", "processes", "--address", "auto"], "needs --engine ray"),
        (["--plan", "nowhere.plan"], "no such file"),
        (["--loss", "2"], "--loss takes 0..1"),
    ):
        out = run(*args)
        assert out.returncode == 2 and why in out.stderr, (args, out.stderr)


@pytest.mark.sitl
def test_sweep_script_flies_our_sitl_on_ray_and_a_restart_skips_it(tmp_path):
    pytest.importorskip("ray", reason="the cluster extra (ray) is not installed")
    cmd = [sys.executable, "scripts/quad_sweep.py", "--seeds", "0", "--wind", "0,0", "--collect", "30"]
    cmd += ["--restarts", "1", "--engine", "ray", "--workers", "1", "--out", str(tmp_path)]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300, env=env)
    assert out.returncode == 0, out.stderr[-2000:]
    result = json.loads(out.stdout)
    (run,) = result["runs"]
    assert (run["vehicle"], run["wind"], run["result"]) == ("sitl", "calm", "complete")
    assert run["waypoints_reached"] == run["waypoints_total"] == 4
    assert run["max_speed_mps"] <= 1.05 and run["fence_breach_m"] == 0.0  # judged by SIM_STATE
    assert (tmp_path / "table.md").read_text().startswith("| vehicle | wind |")
    (folder,) = tmp_path.glob("sitl-calm-seed0-*")  # the job's folder, tagged with its arguments' hash
    assert (folder / "fly.mcap").exists()

    again = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120, env=env)
    assert again.returncode == 0 and "1 of 1 jobs already in" in again.stderr
    assert json.loads(again.stdout)["runs"] == result["runs"]


def test_the_ardupilot_reports_worst_is_the_minimum_of_reached_and_sign_and_the_maximum_else():
    from autopilot.experiments.ardupilot import worst

    rows = [
        {"waypoints_reached": 4, "max_speed_mps": 0.95, "effectiveness_sign_ok_fraction": 1.0, "deadline_misses": 0},
        {"waypoints_reached": 3, "max_speed_mps": 1.02, "effectiveness_sign_ok_fraction": 0.98, "deadline_misses": 2},
    ]
    w = worst(rows)
    assert (w["waypoints_reached"], w["effectiveness_sign_ok_fraction"]) == (3, 0.98)
    assert (w["max_speed_mps"], w["deadline_misses"]) == (1.02, 2)
    assert w["fence_breach_m"] is None  # no row had it
