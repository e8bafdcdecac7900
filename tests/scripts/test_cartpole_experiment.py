import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_experiment_script_writes_results_and_figures(tmp_path):
    out = subprocess.run(
        [
            sys.executable,
            "scripts/cartpole_experiment.py",
            "--runs",
            "1",
            "--episodes",
            "2",
            "--modes",
            "manual",
            "--workers",
            "1",
            "--engine",
            "processes",
            "--out",
            str(tmp_path),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    )
    summary = json.loads(out.stdout)
    assert summary["runs"] == 1 and summary["modes"] == ["manual"]
    assert len(summary["manual"]["success_rate"]) == 2
    assert (tmp_path / "fig2_success_rate.png").exists() and (tmp_path / "fig3_final_distance.png").exists()
    saved = json.loads((tmp_path / "results.json").read_text())
    assert len(saved["runs"]) == 1
    (line,) = (tmp_path / "runs.jsonl").read_text().splitlines()  # the sweep's record, for a restart
    assert json.loads(line)["result"] == saved["runs"][0]


def test_experiment_script_rejects_bad_options():
    out = subprocess.run(
        [sys.executable, "scripts/cartpole_experiment.py", "--modes", "bogus"], cwd=ROOT, capture_output=True, text=True
    )
    assert out.returncode == 2 and "unknown mode" in out.stderr


def test_summarize_refuses_a_file_that_mixes_sweeps(tmp_path):
    job = {"function": "autopilot.experiments.cartpole:run_cartpole", "selection": "ard", "seed": 0}
    lines = [
        {"key": "a", "job": {**job, "episodes": 2, "deadline_s": None}, "result": {"selection": "ard", "seed": 0}},
        {"key": "b", "job": {**job, "episodes": 5, "deadline_s": None}, "result": {"selection": "ard", "seed": 0}},
    ]
    f = tmp_path / "runs.jsonl"
    f.write_text("".join(json.dumps(line) + "\n" for line in lines))
    out = subprocess.run(
        [sys.executable, "scripts/cartpole_experiment.py", "--summarize", str(f), "--out", str(tmp_path)],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert out.returncode == 2 and "2 different settings" in out.stderr
