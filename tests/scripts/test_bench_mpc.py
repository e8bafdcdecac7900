"""scripts/bench_mpc.py runs end to end on a small budget and prints one JSON object (its numbers
are the benchmark's to judge, not this test's)."""

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_bench_mpc_prints_one_json_object_with_every_system():
    cmd = [sys.executable, "scripts/bench_mpc.py", "--runs", "1", "--quad-cycles", "20", "--cartpole-cycles", "20"]
    cmd += ["--quad-samples", "600", "--cpu", "-1"]
    out = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    result = json.loads(out.stdout)
    for prefix in ("analytic_cartpole_", "cartpole_", "analytic_quad_", "quad_", "companion_quad_"):
        assert result[f"{prefix}cycle_ms_median"] > 0
    assert set(result["companion_quad_status_counts"]) == {"optimal", "relaxed", "fallback"}
