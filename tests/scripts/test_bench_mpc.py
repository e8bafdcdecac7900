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
    assert result["cartpole_stage_steps"] == [1] * 100  # eq. (8) as written, as the paper's experiment plans it


def companion_bench(*options: str) -> tuple[dict, list[str]]:
    """A short `bench_mpc.py --only companion` with `options` (the last two: an option and its value):
    (its JSON, its command line)."""
    cmd = [sys.executable, "scripts/bench_mpc.py", "--runs", "1", "--quad-cycles", "20", "--quad-samples", "600"]
    cmd += ["--cpu", "-1", "--only", "companion", *options]
    out = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    return json.loads(out.stdout), cmd


def test_bench_mpc_with_a_slower_computer_scales_the_cycles_and_shrinks_the_budget():
    result, cmd = companion_bench("--cpu-slowdown", "3")
    assert result["cpu_slowdown"] == 3.0 and "quad_cycle_ms_median" not in result
    assert result["companion_quad_cycle_ms_median"] > 0
    bad = subprocess.run(cmd[:-1] + ["0.5"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "--cpu-slowdown must be >= 1" in bad.stderr


def test_profile_mpc_prints_one_json_object_with_the_parts_of_a_cycle():
    cmd = [sys.executable, "scripts/profile_mpc.py", "--cycles", "20", "--warmup", "5", "--samples", "600"]
    cmd += ["--resolve", "5", "--cpu", "-1"]
    out = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    result = json.loads(out.stdout)
    assert set(result["cycle_cpu_ms"]) == {"cycle", "linearize", "qp_fill", "update", "solve", "rest"}
    inner = result["clarabel_solve_inner_ms"]
    assert inner["kkt_update"]["median"] > 0 and inner["kkt_solve"]["median"] > 0
    assert result["kkt_dimension"] == result["qp_variables"] + result["qp_rows"]


def test_bench_qp_variants_prints_one_json_object_with_every_variant():
    cmd = [sys.executable, "scripts/bench_qp_variants.py", "--qps", "5", "--samples", "600", "--cpu", "-1"]
    out = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    variants = json.loads(out.stdout)["variants"]
    assert variants["settings: today"]["not_solved"] == 0
    assert variants["settings: today"]["first_action_change_rad_max"] == 0.0
    assert variants["structure: no rate bounds"]["rows"] < variants["settings: today"]["rows"]


def test_bench_mpc_plans_the_quadrotor_over_a_shorter_horizon_and_refuses_a_bad_one():
    result, cmd = companion_bench("--dense-dynamics", "--quad-horizon", "30")
    assert result["quad_dense_dynamics"] is True
    assert result["quad_horizon"] == 30 and result["companion_quad_cycle_ms_median"] > 0
    bad = subprocess.run(cmd[:-1] + ["5"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "--quad-horizon takes 10..400 steps" in bad.stderr


def test_bench_mpc_condenses_the_companions_qp_by_default_and_plans_without_blocks_on_request():
    result, cmd = companion_bench("--blocks-after", "0")
    assert result["quad_blocks_after_step"] == 0 and result["companion_quad_cycle_ms_median"] > 0
    default, _ = companion_bench()
    assert default["quad_blocks_after_step"] == 20 and default["quad_block_steps"] == 4
    assert default["companion_quad_max_speed_mps"] < 1.02
    bad = subprocess.run(cmd[:-1] + ["5"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "--blocks-after takes 0 (no blocks) or at least 10 steps" in bad.stderr


def test_bench_mpc_plans_the_cart_pole_as_written_by_default_and_with_blocks_on_request():
    cmd = [sys.executable, "scripts/bench_mpc.py", "--runs", "1", "--quad-cycles", "5", "--cartpole-cycles", "20"]
    cmd += ["--quad-samples", "300", "--cpu", "-1", "--cartpole-blocks-after", "25"]
    out = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    result = json.loads(out.stdout)
    assert result["cartpole_stage_steps"] == [1] * 25 + [3] * 25 and result["cartpole_cycle_ms_median"] > 0
    bad = subprocess.run(cmd[:-1] + ["5"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "--cartpole-blocks-after takes 0 (no blocks) or at least 10 steps" in bad.stderr
