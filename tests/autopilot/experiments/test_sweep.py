"""The sweep runner on both engines: the process pool and a real local Ray instance (a simulated
two-node cluster from Ray's own test helpers, joined by address)."""

import json
from pathlib import Path

import pytest

from autopilot.experiments.sweep import Job, read_results, run_sweep

ROOT = Path(__file__).resolve().parents[3]
JOBS = "tests.autopilot.experiments.sweep_jobs"
CARTPOLE = "autopilot.experiments.cartpole:run_cartpole"
TIMING_KEYS = {"learn_s", "plan_ms", "plan_ms_median", "plan_ms_p99", "plan_ms_max"}


@pytest.fixture
def importable(monkeypatch):
    """Workers (Ray's, started from this process) import the test jobs from the checkout."""
    monkeypatch.setenv("PYTHONPATH", str(ROOT))


@pytest.fixture(scope="module")
def ray_cluster():
    """Two simulated Ray nodes of one CPU each on this machine (ray.cluster_utils.Cluster)."""
    ray = pytest.importorskip("ray", reason="the cluster extra (ray) is not installed")
    from ray.cluster_utils import Cluster

    mp = pytest.MonkeyPatch()
    mp.setenv("PYTHONPATH", str(ROOT))  # inherited by the nodes' raylets and so by their workers
    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1, "include_dashboard": False})
    cluster.add_node(num_cpus=1)
    cluster.wait_for_nodes()
    yield cluster
    if ray.is_initialized():
        ray.shutdown()
    cluster.shutdown()
    mp.undo()


def squares(n: int, calls: Path) -> list[Job]:
    return [Job(f"{JOBS}:square", {"x": x, "calls_dir": str(calls)}) for x in range(n)]


def without_timing(record: dict) -> dict:
    return {**record, "episodes": [{k: v for k, v in e.items() if k not in TIMING_KEYS} for e in record["episodes"]]}


def test_job_key_is_its_function_and_arguments():
    a = Job("m:f", {"seed": 1, "episodes": 2})
    assert a.key == Job("m:f", {"episodes": 2, "seed": 1}).key
    assert a.key != Job("m:f", {"seed": 1, "episodes": 3}).key
    assert json.loads(a.key) == {"function": "m:f", "seed": 1, "episodes": 2}


def test_bad_requests_are_refused(tmp_path):
    with pytest.raises(ValueError, match="unknown engine"):
        run_sweep([], tmp_path / "r.jsonl", engine="dask")
    with pytest.raises(ValueError, match="needs --engine ray"):
        run_sweep([], tmp_path / "r.jsonl", engine="processes", address="auto")
    with pytest.raises(ValueError, match="duplicate"):
        run_sweep([Job("m:f", {"x": 1})] * 2, tmp_path / "r.jsonl", engine="processes")


def test_results_file_cut_by_a_kill_keeps_the_finished_lines(tmp_path):
    path = tmp_path / "r.jsonl"
    path.write_text(json.dumps({"key": "a", "result": {"v": 1}}) + "\n" + '{"key": "b", "res')
    assert read_results(path) == {"a": {"v": 1}}
    path.write_text("garbage\n" + json.dumps({"key": "a", "result": {"v": 1}}) + "\n")
    with pytest.raises(ValueError, match="line 1: not a sweep result"):
        read_results(path)


def test_processes_stream_results_and_a_restart_skips_finished_jobs(tmp_path):
    calls = tmp_path / "calls"
    calls.mkdir()
    results = tmp_path / "runs.jsonl"
    first = run_sweep(squares(3, calls), results, engine="processes", workers=2, progress=False)
    assert [r["square"] for r in first.ordered(squares(3, calls))] == [0, 1, 4]
    assert first.skipped == 0 and not first.failed
    assert all(r["blas_threads"] == "1" for r in first.results.values())
    assert len(results.read_text().splitlines()) == 3
    assert len(list(calls.iterdir())) == 3

    with open(results, "a") as f:
        f.write('{"key": "cut short by a ki')  # the sweep was killed mid-line
    again = run_sweep(squares(5, calls), results, engine="processes", workers=2, progress=False)
    assert again.skipped == 3
    assert [r["square"] for r in again.ordered(squares(5, calls))] == [0, 1, 4, 9, 16]
    assert len(list(calls.iterdir())) == 5  # only the two new jobs ran
    assert len(results.read_text().splitlines()) == 5  # the unfinished line was dropped
    assert set(read_results(results)) == {j.key for j in squares(5, calls)}
    whole = results.read_text()
    results.write_text(whole.rstrip("\n"))  # the last record whole but its newline lost: kept
    assert run_sweep(squares(5, calls), results, engine="processes", progress=False).skipped == 5
    assert results.read_text() == whole


def test_processes_retry_a_killed_worker_and_report_what_cannot_be_done(tmp_path):
    jobs = [Job(f"{JOBS}:die_once", {"x": x, "marker_dir": str(tmp_path)}) for x in range(3)]
    jobs += [Job(f"{JOBS}:fail", {"x": 9}), Job(f"{JOBS}:always_die", {"x": 8})]
    out = run_sweep(jobs, tmp_path / "runs.jsonl", engine="processes", workers=2, retries=2, progress=False)
    assert [r["survived"] for r in out.ordered(jobs[:3])] == [True] * 3
    assert out.retried >= 3
    assert out.failed[jobs[3].key] == "ValueError: job 9 cannot be done"
    assert "died 3 times" in out.failed[jobs[4].key]
    assert set(read_results(tmp_path / "runs.jsonl")) == {j.key for j in jobs[:3]}


@pytest.mark.slow
def test_cartpole_runs_are_the_same_on_ray_and_on_the_process_pool(tmp_path, importable):
    """2 runs x 2 episodes without a deadline (so that wall time plays no part): identical episodes."""
    pytest.importorskip("ray", reason="the cluster extra (ray) is not installed")
    jobs = [Job(CARTPOLE, {"selection": "ard", "episodes": 2, "seed": s, "deadline_s": None}) for s in (0, 1)]
    on_ray = run_sweep(jobs, tmp_path / "ray.jsonl", engine="ray", workers=2, progress=False)
    on_pool = run_sweep(jobs, tmp_path / "pool.jsonl", engine="processes", workers=2, progress=False)
    assert not on_ray.failed and not on_pool.failed
    ray_runs, pool_runs = on_ray.ordered(jobs), on_pool.ordered(jobs)
    assert len(ray_runs) == 2 and all(len(r["episodes"]) == 2 for r in ray_runs)
    assert [without_timing(r) for r in ray_runs] == [without_timing(r) for r in pool_runs]
    assert ray_runs[0]["episodes"] != ray_runs[1]["episodes"]  # the seeds matter


@pytest.mark.slow
def test_ray_cluster_retries_a_killed_worker_and_completes(tmp_path, ray_cluster):
    jobs = [Job(f"{JOBS}:die_once", {"x": x, "marker_dir": str(tmp_path)}) for x in range(4)]
    jobs.append(Job(f"{JOBS}:fail", {"x": 9}))
    out = run_sweep(jobs, tmp_path / "runs.jsonl", engine="ray", address=ray_cluster.address, progress=False)
    assert [r["survived"] for r in out.ordered(jobs[:4])] == [True] * 4
    assert out.retried == 4
    assert out.failed == {jobs[4].key: "ValueError: job 9 cannot be done"}
    assert len(list(tmp_path.glob("died-*"))) == 4

    again = run_sweep(jobs[:4], tmp_path / "runs.jsonl", engine="ray", address=ray_cluster.address, progress=False)
    assert again.skipped == 4 and again.retried == 0


def test_processes_run_as_many_jobs_at_once_as_their_cores_fit(tmp_path):
    together = [
        Job(f"{JOBS}:meet", {"x": x, "marker_dir": str(tmp_path), "others": 1, "timeout_s": 60}) for x in (0, 1)
    ]
    out = run_sweep(together, tmp_path / "one.jsonl", engine="processes", workers=2, progress=False)
    assert [r["met"] for r in out.ordered(together)] == [True, True]  # one core each: both at once on two
    jobs = [Job(f"{JOBS}:busy", {"x": x, "seconds": 0.2}, cpus=2.0) for x in range(2)]
    out = run_sweep(jobs, tmp_path / "two.jsonl", engine="processes", workers=2, progress=False)
    (_, first_end), (second_start, _) = sorted((r["start"], r["end"]) for r in out.ordered(jobs))
    assert second_start >= first_end  # two cores each: one at a time
    assert Job("m:f", {"x": 1}, cpus=2).key == Job("m:f", {"x": 1}).key  # resources are not the job


def test_a_sweep_without_an_address_runs_on_a_ray_of_its_own_beside_a_running_cluster(tmp_path, ray_cluster):
    """A Ray cluster already running on this machine (another user's, another test's): a sweep without
    `--address` starts its own local instance (ray.init would join the cluster and refuse num_cpus)."""
    import ray

    if ray.is_initialized():
        ray.shutdown()  # as a fresh `scripts/quad_sweep.py` process starts
    calls = tmp_path / "calls"
    calls.mkdir()
    out = run_sweep(squares(3, calls), tmp_path / "runs.jsonl", engine="ray", workers=1, progress=False)
    assert [r["square"] for r in out.ordered(squares(3, calls))] == [0, 1, 4] and not out.failed
    assert not ray.is_initialized()  # its own instance, shut down after the sweep
