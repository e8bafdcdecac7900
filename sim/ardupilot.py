"""The real ArduCopter SITL firmware in a child process: `with arducopter_process() as ac:` connect to `ac.url`.

The binary is `$ARDUCOPTER_SITL`, else `../shared/ardupilot/arducopter` beside this checkout (ArduPilot's
own `./waf copter` build for the `sitl` board); its default parameters are `$ARDUCOPTER_DEFAULTS`, else
`copter.parm` beside the binary (ArduPilot's Tools/autotest/default_params/copter.parm). It runs the real
flight code over ArduPilot's built-in multicopter physics (`--model +`), serves MAVLink on TCP
5760 + 10 N for instance N, waits for the first client before its clock starts and then runs
free (not lockstep) at `speedup`: the companion has to keep up in wall time.

`find_arducopter()` says where the binary is, or why there is none (tests skip with that reason).
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import socket
import subprocess
import tempfile
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

from sim.process import stop_process

ROOT = Path(__file__).resolve().parents[1]
SHARED_BINARY = ROOT.parent / "shared" / "ardupilot" / "arducopter"
DEFAULT_HOME = "47.397742,8.545594,488,0"  # lat, lon, alt (m), heading (deg): ArduPilot's CMAC-like default
START_TIMEOUT_S = 30.0  # wall time for the TCP port to listen
STOP_TIMEOUT_S = 5.0


@dataclass(frozen=True)
class ArduCopterProcess:
    url: str  # tcp:127.0.0.1:PORT
    proc: subprocess.Popen
    workdir: Path  # eeprom.bin, logs/, terrain/


def find_arducopter() -> tuple[Path | None, str]:
    """(binary, "") when there is one, else (None, why not)."""
    env = os.environ.get("ARDUCOPTER_SITL")
    path = Path(env) if env else SHARED_BINARY
    where = "$ARDUCOPTER_SITL" if env else "the default location"
    if not path.is_file():
        return None, f"no ArduCopter SITL binary at {path} ({where}); set ARDUCOPTER_SITL to your build"
    if not os.access(path, os.X_OK):
        return None, f"{path} is not executable"
    return path, ""


def defaults_for(binary: Path) -> Path | None:
    env = os.environ.get("ARDUCOPTER_DEFAULTS")
    path = Path(env) if env else binary.parent / "copter.parm"
    return path if path.is_file() else None


@contextlib.contextmanager
def arducopter_process(
    instance: int = 0,
    speedup: float = 1.0,
    home: str = DEFAULT_HOME,
    params: dict[str, float] | None = None,
    log_path: Path | None = None,
    extra_args: Sequence[str] = (),
) -> Iterator[ArduCopterProcess]:
    """ArduCopter SITL instance `instance`, parameters wiped to the defaults plus `params` (set at boot
    through an extra defaults file), its output to `log_path`. RuntimeError if it does not come up."""
    binary, why = find_arducopter()
    if binary is None:
        raise RuntimeError(why)
    port = 5760 + 10 * instance
    if _listening(port):
        raise RuntimeError(f"tcp port {port} is taken (another ArduCopter instance {instance}?): use another instance")
    with tempfile.TemporaryDirectory(prefix="arducopter-") as tmp:
        workdir = Path(tmp)
        defaults = [str(p) for p in (defaults_for(binary),) if p is not None]
        if params:
            extra = workdir / "extra.parm"
            extra.write_text("".join(f"{k} {v}\n" for k, v in params.items()))
            defaults.append(str(extra))
        cmd = [str(binary), "--model", "+", "--speedup", str(speedup), "--home", home, f"-I{instance}", "--wipe"]
        cmd += ["--defaults", ",".join(defaults)] if defaults else []
        cmd += list(extra_args)
        with open(log_path, "w") if log_path is not None else open(os.devnull, "w") as out:
            proc = subprocess.Popen(cmd, cwd=workdir, stdout=out, stderr=subprocess.STDOUT)
            try:
                deadline = time.monotonic() + START_TIMEOUT_S
                while not _listening(port):
                    if proc.poll() is not None:
                        raise RuntimeError(f"ArduCopter SITL exited with code {proc.returncode} before serving")
                    if time.monotonic() > deadline:
                        raise RuntimeError(f"ArduCopter SITL did not listen on tcp {port} within {START_TIMEOUT_S} s")
                    time.sleep(0.05)  # polling a port: there is no event to wait on
                yield ArduCopterProcess(f"tcp:127.0.0.1:{port}", proc, workdir)
            finally:
                stop_process(proc, STOP_TIMEOUT_S)


@contextlib.contextmanager
def reserve_instance(first: int = 10, count: int = 32) -> Iterator[int]:
    """An instance number no other job on this machine holds (a lock file in the temp folder, held
    until the block ends) whose TCP port is free: concurrent sweep jobs each get their own."""
    for instance in range(first, first + count):
        try:
            lock = open(Path(tempfile.gettempdir()) / f"rlrco-arducopter-{instance}.lock", "a")
        except OSError:  # another user's lock file in a shared temp folder
            continue
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            lock.close()
            continue
        if _listening(5760 + 10 * instance):
            lock.close()
            continue
        try:
            yield instance
            return
        finally:
            lock.close()  # releases the lock
    raise RuntimeError(f"no free ArduCopter SITL instance among {first}..{first + count - 1}")


def _listening(port: int) -> bool:
    """Whether something listens on 127.0.0.1:port, without connecting (a connect would start its clock)."""
    try:
        with open("/proc/net/tcp") as f:
            rows = f.read().splitlines()[1:]
    except OSError:  # not Linux: a bind test (fails while the port is taken)
        with socket.socket() as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                return True
            return False
    want = f":{port:04X}"
    return any(r.split()[1].endswith(want) and r.split()[3] == "0A" for r in rows)  # 0A: LISTEN
