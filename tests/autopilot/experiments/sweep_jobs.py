"""Small jobs for the sweep tests, importable by every worker (the tests put the checkout on
PYTHONPATH before a worker starts)."""

import os
import signal
from pathlib import Path


def square(x: int, calls_dir: str) -> dict:
    """x squared; leaves a file per call in calls_dir, so a test can count the calls."""
    Path(calls_dir, f"call-{x}-{os.getpid()}-{len(os.listdir(calls_dir))}").touch()
    return {"x": x, "square": x * x, "blas_threads": os.environ.get("OPENBLAS_NUM_THREADS")}


def die_once(x: int, marker_dir: str) -> dict:
    """Kills its own worker process (SIGKILL, as the OOM killer or a lost node would) the first time it
    runs for this x; returns on the retry."""
    marker = Path(marker_dir, f"died-{x}")
    if not marker.exists():
        marker.touch()
        os.kill(os.getpid(), signal.SIGKILL)
    return {"x": x, "survived": True}


def always_die(x: int) -> dict:
    os.kill(os.getpid(), signal.SIGKILL)
    return {}


def fail(x: int) -> dict:
    raise ValueError(f"job {x} cannot be done")


def meet(x: int, marker_dir: str, others: int, timeout_s: float) -> dict:
    """Leaves a marker and waits until `others` other jobs left theirs (or `timeout_s`): whether the
    jobs ran at the same time."""
    import time

    Path(marker_dir, f"meet-{x}").touch()
    deadline = time.monotonic() + timeout_s
    while len(list(Path(marker_dir).glob("meet-*"))) < others + 1:
        if time.monotonic() > deadline:
            return {"x": x, "met": False}
        time.sleep(0.01)  # polling the folder: the other job is another process
    return {"x": x, "met": True}


def busy(x: int, seconds: float) -> dict:
    """Work for `seconds` (standing in for a flight); returns when it ran, wall clock."""
    import time

    start = time.time()
    time.sleep(seconds)  # the job's work, simulated: not waiting for a condition
    return {"x": x, "start": start, "end": time.time()}
