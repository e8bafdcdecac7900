"""Sweeps: many independent jobs (a cart pole run, a quadrotor collect -> train -> fly), each with
the cores it needs (`Job.cpus`) and BLAS pinned to one thread, run on Ray (the `cluster` extra:
this machine's cores, or a cluster with `address`) or on this machine's process pool.

Results stream back as jobs finish and are appended to a JSONL file, one line per job:
`{"key": ..., "job": {...}, "result": {...}}`. A stopped sweep keeps every job that finished; a
restarted one reads the file and skips them. The key is the job's function and arguments, so a
changed argument (more episodes, another wind) is a new job, never a stale result.

A worker that dies (killed, out of memory, a lost node or raylet) is retried, up to `retries` times
per job: resubmitted on Ray, in a fresh pool on the process engine. A job that raises is not retried
(the same seed raises again); it is reported in `SweepOutcome.failed` and the sweep goes on.
"""

from __future__ import annotations

import contextlib
import importlib
import importlib.util
import json
import multiprocessing
import os
import signal
import sys
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path

from autopilot.experiments.progress import Progress

ENGINES = ("ray", "processes")
DEFAULT_RETRIES = 3
PINNED_ENV = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


@dataclass(frozen=True)
class Job:
    """One independent piece of work: `function` ("module:name", importable on every worker) called
    with keyword arguments `kwargs` (JSON values); it returns a JSON-ready dict. `cpus`: the cores it
    keeps busy (a flight job runs a simulator process beside the companion); not part of its key."""

    function: str
    kwargs: dict = field(default_factory=dict)
    cpus: float = 1.0

    @property
    def key(self) -> str:
        return json.dumps({"function": self.function, **self.kwargs}, sort_keys=True)


@dataclass
class SweepOutcome:
    results: dict[str, dict]  # key -> result, for every job that finished (now or in an earlier run)
    skipped: int  # jobs found finished in the results file
    failed: dict[str, str]  # key -> what went wrong, for jobs that raised or died more than `retries` times
    retried: int  # worker deaths survived

    def ordered(self, jobs: Iterable[Job]) -> list[dict]:
        """The results of `jobs` that finished, in the order of `jobs`."""
        return [self.results[j.key] for j in jobs if j.key in self.results]


def default_engine() -> str:
    """The engine to use by default: "ray" where the cluster extra is installed, else "processes"."""
    return "ray" if importlib.util.find_spec("ray") is not None else "processes"


def read_results(path: Path) -> dict[str, dict]:
    """key -> result from a sweep's JSONL file (missing file: none). A line cut short by a kill (the
    last one) is ignored; any other malformed line is an error naming the file and line."""
    if not path.exists():
        return {}
    lines = path.read_text().splitlines()
    out = {}
    for n, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
            out[rec["key"]] = rec["result"]
        except (json.JSONDecodeError, KeyError, TypeError) as e:
            if n == len(lines):
                print(f"sweep: {path}: ignoring the unfinished last line", file=sys.stderr)
                continue
            raise ValueError(f"{path}, line {n}: not a sweep result ({e}); move the file away to start over") from None
    return out


def run_job(function: str, kwargs: dict) -> dict:
    """Run one job on this worker, BLAS pinned to one thread (the method runs on one core)."""
    os.environ.update(PINNED_ENV)
    from threadpoolctl import threadpool_limits

    module, name = function.split(":")
    fn: Callable[..., dict] = getattr(importlib.import_module(module), name)
    with threadpool_limits(1):
        return fn(**kwargs)


def run_sweep(
    jobs: list[Job],
    results_path: Path,
    engine: str | None = None,
    address: str | None = None,
    workers: int | None = None,
    retries: int = DEFAULT_RETRIES,
    title: str = "jobs",
    progress: bool = True,
    on_result: Callable[[Job, dict], None] | None = None,
) -> SweepOutcome:
    """Run the jobs not yet in `results_path`, appending each result as it finishes.

    engine: "ray" or "processes" (default: `default_engine()`). address: a Ray cluster to join
    ("auto" or HOST:PORT); without it Ray starts a local instance on `workers` CPUs (default: all).
    """
    engine = engine or default_engine()
    if engine not in ENGINES:
        raise ValueError(f"unknown engine {engine!r}: use one of {', '.join(ENGINES)}")
    if address is not None and engine != "ray":
        raise ValueError("--address joins a Ray cluster: it needs --engine ray")
    keys = [j.key for j in jobs]
    if len(set(keys)) != len(keys):
        raise ValueError("the sweep has duplicate jobs (same function and arguments)")
    _drop_unfinished_line(results_path)
    done = read_results(results_path)
    todo = [j for j in jobs if j.key not in done]
    outcome = SweepOutcome({k: v for k, v in done.items() if k in set(keys)}, len(jobs) - len(todo), {}, 0)
    if outcome.skipped:
        print(f"sweep: {outcome.skipped} of {len(jobs)} jobs already in {results_path}, skipped", file=sys.stderr)
    if not todo:
        return outcome
    results_path.parent.mkdir(parents=True, exist_ok=True)
    runner = _run_ray if engine == "ray" else _run_processes
    finished = 0

    def report(label: str) -> None:  # a bar on a terminal, else one plain line per finished job
        nonlocal finished
        finished += 1
        bar.update(label)
        if progress and not bar.enabled:
            print(f"sweep: {finished}/{len(todo)} {label}", file=sys.stderr, flush=True)

    with open(results_path, "a") as out, Progress(len(todo), title, enabled=progress) as bar:
        for job, result, error in runner(todo, address, workers, retries, outcome):
            if error is not None:
                outcome.failed[job.key] = error
                report(f"failed ({_label(job)}): {error[:80]}")
                continue
            record = {"key": job.key, "job": {"function": job.function, **job.kwargs}, "result": result}
            out.write(json.dumps(record) + "\n")  # one write: a kill leaves a whole line or a cut one
            out.flush()
            outcome.results[job.key] = result
            if on_result is not None:
                try:
                    on_result(job, result)
                except Exception as e:  # noqa: BLE001  (a report's bug must not stop the sweep; the result is kept)
                    print(f"sweep: reporting {_label(job)} failed: {type(e).__name__}: {e}", file=sys.stderr)
            report(_label(job))
    return outcome


def _drop_unfinished_line(path: Path) -> None:
    """A last line without its newline: ended if it is a whole record, else cut (a kill mid-write),
    so that the next result starts a line of its own."""
    if not path.exists():
        return
    data = path.read_bytes()
    if not data or data.endswith(b"\n"):
        return
    last = data[data.rfind(b"\n") + 1 :]
    try:
        json.loads(last)["key"]
        path.write_bytes(data + b"\n")
    except (ValueError, KeyError, TypeError):
        path.write_bytes(data[: len(data) - len(last)])


def _label(job: Job) -> str:
    """The job's short arguments, for the progress line and messages."""
    short = {k: v for k, v in job.kwargs.items() if isinstance(v, int | float | str | list) and len(str(v)) < 24}
    return ", ".join(f"{k} {','.join(map(str, v)) if isinstance(v, list) else v}" for k, v in short.items())


def _worker_died(job: Job, attempts: dict, retries: int, outcome: SweepOutcome, cause: str = "") -> str | None:
    """Count one dead worker of `job`: None when it is to run again, else why it is given up."""
    attempts[job.key] += 1
    if attempts[job.key] > retries:
        return f"its worker died {attempts[job.key]} times{cause}"
    outcome.retried += 1
    print(f"sweep: a worker died{cause}; retrying {_label(job)}", file=sys.stderr)
    return None


def _run_processes(
    jobs: list[Job], address, workers: int | None, retries: int, outcome: SweepOutcome
) -> Iterator[tuple[Job, dict | None, str | None]]:
    """This machine's processes, each job in a one-worker pool of its own, as many at once as their
    `cpus` fit in `workers` cores (one at least): a worker that dies breaks only its own job's pool,
    which is then retried in a fresh one."""
    attempts = {j.key: 0 for j in jobs}
    queue = list(reversed(jobs))
    running: dict = {}  # future -> (job, its pool)
    cores = workers or os.cpu_count() or 1
    try:
        while queue or running:
            while queue and (not running or sum(j.cpus for j, _ in running.values()) + queue[-1].cpus <= cores):
                job = queue.pop()
                pid = multiprocessing.Value("i", 0)  # the worker's, so that a stop can end it
                pool = ProcessPoolExecutor(max_workers=1, initializer=_note_pid, initargs=(pid,))
                running[pool.submit(run_job, job.function, job.kwargs)] = (job, (pool, pid))
            finished, _ = wait(running, return_when=FIRST_COMPLETED)
            for fut in finished:
                job, (pool, _) = running.pop(fut)
                pool.shutdown(wait=False)
                try:
                    yield job, fut.result(), None
                except BrokenProcessPool:
                    if (gave_up := _worker_died(job, attempts, retries, outcome)) is not None:
                        yield job, None, gave_up
                    else:
                        queue.append(job)
                except Exception as e:  # the job itself raised: the same seed would raise again
                    yield job, None, f"{type(e).__name__}: {e}"
    finally:
        for _, (pool, pid) in running.values():  # stopped early (Ctrl-C, SIGTERM, an error): end the workers too
            if pid.value:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid.value, signal.SIGTERM)
            pool.shutdown(wait=False, cancel_futures=True)


def _note_pid(pid) -> None:
    """A process worker's initializer: its pid, for the parent to end it (the pool has no public handle)."""
    pid.value = os.getpid()


def _run_ray(
    jobs: list[Job], address: str | None, workers: int | None, retries: int, outcome: SweepOutcome
) -> Iterator[tuple[Job, dict | None, str | None]]:
    """Ray tasks asking for their jobs' `cpus` (at most the largest node's), results taken as they
    finish (ray.wait). A task whose worker or node died is submitted again, up to `retries` times
    (counted here, so both engines say the same)."""
    try:
        import ray
        from ray.exceptions import (
            LocalRayletDiedError,
            NodeDiedError,
            OutOfMemoryError,
            RayTaskError,
            WorkerCrashedError,
        )
    except ImportError:
        raise RuntimeError("the ray engine needs the cluster extra: pip install -e '.[cluster]'") from None
    started_here = not ray.is_initialized()
    if started_here:
        # without an address, a Ray instance of its own ("local"), even where a cluster already runs
        # on this machine (ray.init would join that one and refuse num_cpus)
        local = {"address": "local", "num_cpus": workers or os.cpu_count(), "include_dashboard": False}
        init = {"address": address} if address else local
        ray.init(**init, runtime_env={"env_vars": PINNED_ENV}, log_to_driver=False, configure_logging=False)
    try:
        task = ray.remote(max_retries=0)(run_job)
        largest = max(node["Resources"].get("CPU", 0) for node in ray.nodes() if node["Alive"])
        submit = lambda j: task.options(num_cpus=min(j.cpus, largest)).remote(j.function, j.kwargs)  # noqa: E731
        attempts = {j.key: 0 for j in jobs}
        refs = {submit(j): j for j in jobs}
        while refs:
            finished, _ = ray.wait(list(refs), num_returns=1)
            job = refs.pop(finished[0])
            try:
                yield job, ray.get(finished[0]), None
            except RayTaskError as e:  # the job itself raised: the same seed would raise again
                yield job, None, f"{type(e.cause).__name__}: {e.cause}"
            except (WorkerCrashedError, NodeDiedError, OutOfMemoryError, LocalRayletDiedError) as e:
                if (gave_up := _worker_died(job, attempts, retries, outcome, f" ({type(e).__name__})")) is not None:
                    yield job, None, gave_up
                else:
                    refs[submit(job)] = job
            except ray.exceptions.RayError as e:  # anything else Ray reports: fail this job, go on
                yield job, None, f"{type(e).__name__}: {e}"
    finally:
        if started_here:
            ray.shutdown()
