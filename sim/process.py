"""The SITL in a child process: `with sitl_process() as sitl:` connect to `sitl.url`.

The child is `python -m sim --announce json` (this checkout's `sim`); its first stdout line is the JSON
announcement of where it serves. Leaving the block terminates it (SIGTERM: it closes its links) and kills
it if it is still there 10 s later.
"""

from __future__ import annotations

import contextlib
import json
import os
import select
import subprocess
import sys
import tempfile
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]  # the folder holding this `sim` package
START_TIMEOUT_S = 60.0  # wall time for the child to announce
STOP_TIMEOUT_S = 10.0  # wall time between SIGTERM and SIGKILL
STDERR_TAIL_CHARS = 2000  # how much of the child's stderr an error quotes
CLIENT_KINDS = {"tcpin": "tcp", "udpin": "udpout", "udpout": "udpin"}  # served kind -> the client's


@dataclass(frozen=True)
class SitlProcess:
    url: str  # where a client reaches the first link (`link`)
    served: tuple[str, ...]  # every address the child serves, as it announced them
    proc: subprocess.Popen


def client_url(served: str) -> str:
    """The URL a client uses for a served address: tcpin -> tcp, udpin -> udpout, udpout -> udpin (it listens)."""
    kind, _, rest = served.partition(":")
    return f"{CLIENT_KINDS[kind]}:{rest}" if kind in CLIENT_KINDS else served


@contextlib.contextmanager
def sitl_process(
    extra_args: Sequence[str] = (),
    speedup: float = 5.0,
    lockstep: bool = True,
    log_path: Path | None = None,
    link: str = "tcpin:127.0.0.1:0",
) -> Iterator[SitlProcess]:
    """The SITL serving `link` (first, then any --link in `extra_args`); its stderr goes to `log_path`.

    For `link="udpout:HOST:PORT"` the client listens (url `udpin:HOST:PORT`): bind it before, or the
    first heartbeats are lost.

    Raises RuntimeError, quoting the end of the child's stderr, when it exits or stays silent
    (START_TIMEOUT_S) before announcing; ValueError, saying how to install it, without JSBSim.
    """
    from sim.quadrotor_fdm import require_jsbsim

    require_jsbsim()
    cmd = [sys.executable, "-m", "sim", "--announce", "json", "--link", link, "--speedup", str(speedup)]
    cmd += ["--lockstep"] if lockstep else []
    cmd += list(extra_args)
    with open(log_path, "w+") if log_path is not None else tempfile.TemporaryFile("w+") as stderr:
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=stderr, text=True, env=_child_env())
        try:
            served = _announcement(proc, stderr)
            yield SitlProcess(client_url(served[0]), served, proc)
        finally:
            _stop(proc)


def _child_env() -> dict[str, str]:
    """This environment with ROOT first on the path: the child runs the same `sim` as the parent."""
    path = [str(ROOT)] + ([os.environ["PYTHONPATH"]] if os.environ.get("PYTHONPATH") else [])
    return {**os.environ, "PYTHONPATH": os.pathsep.join(path)}


def _announcement(proc: subprocess.Popen, stderr) -> tuple[str, ...]:
    """The served addresses of the child's first stdout line; RuntimeError when there is none."""
    readable, _, _ = select.select([proc.stdout], [], [], START_TIMEOUT_S)
    line = proc.stdout.readline() if readable else ""
    try:
        return tuple(json.loads(line)["serving"])
    except (ValueError, KeyError, TypeError):
        pass
    if not readable:
        problem = f"did not announce within {START_TIMEOUT_S:.0f} s"
    elif not line:
        problem = f"exited with code {_stop(proc)} before announcing"
    else:
        problem = f"announced {line.strip()!r}, not the JSON announcement"
    _stop(proc)  # before reading its stderr: the file offset is shared with the child
    raise RuntimeError(f"the SITL {problem}; its stderr ends:\n{_tail(stderr)}")


def stop_process(proc: subprocess.Popen, timeout_s: float = STOP_TIMEOUT_S) -> int:
    """Terminate a child, kill it if it is still there after `timeout_s`; its exit code."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
    return proc.wait()


def _stop(proc: subprocess.Popen) -> int:
    """Stop the SITL child and close its stdout; its exit code."""
    code = stop_process(proc)
    if proc.stdout is not None:
        proc.stdout.close()
    return code


def _tail(stderr) -> str:
    stderr.flush()
    stderr.seek(0)
    return stderr.read()[-STDERR_TAIL_CHARS:]
