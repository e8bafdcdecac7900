"""The real ArduCopter SITL firmware in a child process: `with arducopter_process() as ac:` connect to `ac.url`.

The binary is `$ARDUCOPTER_SITL`, else `../shared/ardupilot/arducopter` beside this checkout (ArduPilot's
own `./waf copter` build for the `sitl` board); its default parameters are `$ARDUCOPTER_DEFAULTS`, else
`copter.parm` beside the binary (ArduPilot's Tools/autotest/default_params/copter.parm). It runs the real
flight code over ArduPilot's built-in multicopter physics (`--model +`), serves MAVLink on TCP
5760 + 10 N for instance N, waits for the first client before its clock starts and then runs
free (not lockstep) at `speedup`: the companion has to keep up in wall time.

With `physics="jsbsim"` the firmware flies our JSBSim quadrotor instead (`sim.json_backend`, ArduPilot's
JSON backend, `sim/arducopter_jsbsim.parm` on top of the defaults): our airframe, drag, wind and gusts;
`lockstep=True` makes the physics wait for the companion's attitude targets as our SITL does. The
companion then connects through the physics process (`url`), which forwards its link to TCP 5760 + 10 N.

On ArduPilot's own physics `boot_speedup` runs the boot (until the prearm checks pass: nothing flies
yet) faster, then `speedup` from there, as MAVProxy's sitl_autospeedup module does (`SpeedupAfterBoot`).

`find_arducopter()` says where the binary is, or why there is none (tests skip with that reason).
"""

from __future__ import annotations

import contextlib
import fcntl
import logging
import math
import os
import socket
import subprocess
import tempfile
import threading
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

from autopilot.link import mavlink
from autopilot.link.codec import MavCodec
from sim.process import stop_process
from sim.quadrotor_fdm import WindSettings

log = logging.getLogger(__name__)
ROOT = Path(__file__).resolve().parents[1]
JSBSIM_PARAMS = Path(__file__).with_name("arducopter_jsbsim.parm")
FIRMWARE_SPEEDUP_FOR_JSON = 100.0  # the physics sets the pace; the firmware must never wait on its own
SHARED_BINARY = ROOT.parent / "shared" / "ardupilot" / "arducopter"
DEFAULT_HOME = "47.397742,8.545594,488,0"  # lat, lon, alt (m), heading (deg): ArduPilot's CMAC-like default
START_TIMEOUT_S = 30.0  # wall time for the TCP port to listen
BOOT_SPEEDUP = 10.0  # the boot on ArduPilot's own physics (`boot_speedup`): 23 s of it in 2.3 s
BOOT_TIMEOUT_S = 30.0  # wall time for the prearm checks to pass at the boot speedup (2.3 s measured)
RESEND_S = 0.5  # wall time between the requests SpeedupAfterBoot sends until they are answered
PREARM_HEALTHY = mavlink.MAV_SYS_STATUS_PREARM_CHECK
ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
STOP_TIMEOUT_S = 5.0


@dataclass(frozen=True)
class ArduCopterProcess:
    url: str  # tcp:127.0.0.1:PORT
    proc: subprocess.Popen
    workdir: Path  # eeprom.bin, logs/, terrain/
    physics: subprocess.Popen | None = None  # sim.json_backend, with physics="jsbsim"
    boot: SpeedupAfterBoot | None = None  # with boot_speedup: sets the flight's speedup after the boot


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
    physics: str = "builtin",
    lockstep: bool = False,
    wind: WindSettings = WindSettings(),
    seed: int = 0,
    boot_speedup: float | None = None,
) -> Iterator[ArduCopterProcess]:
    """ArduCopter SITL instance `instance`, parameters wiped to the defaults plus `params` (set at boot
    through an extra defaults file), its output to `log_path`. `physics`: "builtin" (ArduPilot's
    multicopter model) or "jsbsim" (ours, in `wind`, seeded by `seed`; `lockstep` only with it).
    `boot_speedup` (builtin physics, no signing; ignored unless above `speedup`): the boot at this
    speedup, then `speedup` once the prearm checks pass. RuntimeError if it does not come up."""
    binary, why = find_arducopter()
    if binary is None:
        raise RuntimeError(why)
    if physics not in ("builtin", "jsbsim"):
        raise ValueError(f"physics is 'builtin' or 'jsbsim', not {physics!r}")
    if physics == "builtin" and (lockstep or wind != WindSettings()):
        raise ValueError("lockstep and our wind need physics='jsbsim' (ArduPilot's own: SIM_WIND_* parameters)")
    if boot_speedup is not None and physics != "builtin":
        raise ValueError("boot_speedup is for ArduPilot's own physics (ours boots at the physics' pace)")
    boot_speedup = boot_speedup if boot_speedup is not None and boot_speedup > speedup else None
    port = 5760 + 10 * instance
    if _listening(port):
        raise RuntimeError(f"tcp port {port} is taken (another ArduCopter instance {instance}?): use another instance")
    with tempfile.TemporaryDirectory(prefix="arducopter-") as tmp, contextlib.ExitStack() as stack:
        workdir = Path(tmp)
        defaults = [str(p) for p in (defaults_for(binary),) if p is not None]
        defaults += [str(JSBSIM_PARAMS)] if physics == "jsbsim" else []
        if params:
            extra = workdir / "extra.parm"
            extra.write_text("".join(f"{k} {v}\n" for k, v in params.items()))
            defaults.append(str(extra))
        out = stack.enter_context(open(log_path, "w") if log_path is not None else open(os.devnull, "w"))
        url, physics_proc, model, firmware_speedup = f"tcp:127.0.0.1:{port}", None, "+", boot_speedup or speedup
        if physics == "jsbsim":
            physics_proc, served = _start_json_physics(instance, speedup, lockstep, wind, seed, out)
            stack.callback(stop_process, physics_proc, STOP_TIMEOUT_S)
            url, model, firmware_speedup = f"tcp:127.0.0.1:{served}", "JSON:127.0.0.1", FIRMWARE_SPEEDUP_FOR_JSON
        cmd = [str(binary), "--model", model, "--speedup", str(firmware_speedup), "--home", home]
        cmd += [f"-I{instance}", "--wipe"]
        cmd += ["--defaults", ",".join(defaults)] if defaults else []
        cmd += list(extra_args)
        proc = subprocess.Popen(cmd, cwd=workdir, stdout=out, stderr=subprocess.STDOUT)
        stack.callback(stop_process, proc, STOP_TIMEOUT_S)
        deadline = time.monotonic() + START_TIMEOUT_S
        while not _listening(port):
            if proc.poll() is not None:
                raise RuntimeError(f"ArduCopter SITL exited with code {proc.returncode} before serving")
            if time.monotonic() > deadline:
                raise RuntimeError(f"ArduCopter SITL did not listen on tcp {port} within {START_TIMEOUT_S} s")
            time.sleep(0.05)  # polling a port: there is no event to wait on
        boot = None
        if boot_speedup is not None:
            boot = SpeedupAfterBoot(port + 2, speedup, proc)  # SERIAL1: the companion keeps SERIAL0
            stack.callback(boot.stop)
        yield ArduCopterProcess(url, proc, workdir, physics_proc, boot)


class SpeedupAfterBoot:
    """Sets SIM_SPEEDUP to `speedup` once the firmware's prearm checks pass (SYS_STATUS health bit
    MAV_SYS_STATUS_PREARM_CHECK), over its own TCP link to `port` (SERIAL1, which the firmware opens
    once its first client is on SERIAL0), in a thread. If that is not confirmed (PARAM_VALUE) within
    BOOT_TIMEOUT_S, it stops the firmware: nothing may fly at the boot's speed. `error` says why."""

    def __init__(self, port: int, speedup: float, proc: subprocess.Popen) -> None:
        self.port, self.speedup, self.proc = port, speedup, proc
        self.error: str | None = None
        self.done = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="speedup-after-boot", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)

    def _run(self) -> None:
        deadline = time.monotonic() + BOOT_TIMEOUT_S
        try:
            while not _listening(self.port):
                if self._stop.is_set() or self.proc.poll() is not None:
                    return
                if time.monotonic() > deadline:
                    raise TimeoutError(f"SERIAL1 (tcp {self.port}) did not listen")
                time.sleep(0.05)  # polling a port: there is no event to wait on
            with socket.create_connection(("127.0.0.1", self.port), timeout=5.0) as sock:
                sock.settimeout(0.2)
                if self._set_after_prearm(sock, MavCodec(source=(254, 250)), deadline):
                    self.done.set()
        except (OSError, TimeoutError) as e:
            if not self._stop.is_set():
                self.error = f"could not set SIM_SPEEDUP {self.speedup:g} after the boot: {e}; stopping the firmware"
                log.error("ArduCopter SITL: %s", self.error)
                self.proc.terminate()

    def _set_after_prearm(self, sock: socket.socket, codec: MavCodec, deadline: float) -> bool:
        """True once the firmware confirms the new SIM_SPEEDUP; False when stopped before. The boot is
        over at the prearm bit, or at the latest when a HEARTBEAT says armed. Each request is sent again
        every RESEND_S until answered: one sent while the firmware is still booting is dropped (a
        flight once ran at the boot's 10x when the only SYS_STATUS request came too early)."""
        interval = mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
        ask = codec.encode(
            codec.mav.command_long_encode(1, 1, interval, 0, mavlink.MAVLINK_MSG_ID_SYS_STATUS, 1e5, 0, 0, 0, 0, 0)
        )  # SYS_STATUS at 10 Hz of vehicle time on this link
        real32 = mavlink.MAV_PARAM_TYPE_REAL32
        set_speedup = codec.encode(codec.mav.param_set_encode(1, 1, b"SIM_SPEEDUP", self.speedup, real32))
        booted, heard_status, sent_s = False, False, -math.inf
        while not self._stop.is_set():
            now_s = time.monotonic()
            if now_s > deadline:
                raise TimeoutError("no PARAM_VALUE for SIM_SPEEDUP" if booted else "the prearm checks did not pass")
            if now_s - sent_s > RESEND_S and (booted or not heard_status):
                sock.sendall(set_speedup if booted else ask)
                sent_s = now_s
            try:
                data = sock.recv(4096)
            except TimeoutError:
                continue  # (the loop's own checks: stopped, past the deadline, a resend)
            if not data:
                raise OSError("the firmware closed SERIAL1")
            for msg in codec.decode(data):
                kind = msg.get_type()
                heard_status = heard_status or kind == "SYS_STATUS"
                prearm_ok = kind == "SYS_STATUS" and msg.onboard_control_sensors_health & PREARM_HEALTHY
                autopilot = msg.get_srcSystem() == 1 and msg.get_srcComponent() == 1
                armed = kind == "HEARTBEAT" and autopilot and msg.base_mode & ARMED
                if not booted and (prearm_ok or armed):
                    booted, sent_s = True, -math.inf  # from now on: SIM_SPEEDUP, at once
                elif kind == "PARAM_VALUE" and booted and msg.param_id == "SIM_SPEEDUP":
                    if abs(msg.param_value - self.speedup) < 1e-6:
                        return True
        return False


def _start_json_physics(instance: int, speedup: float, lockstep: bool, wind: WindSettings, seed: int, out):
    """`python -m sim.json_backend` for instance N; returns (process, the TCP port it serves the companion)."""
    import json
    import select
    import sys

    cmd = [sys.executable, "-m", "sim.json_backend", "--instance", str(instance), "--speedup", str(speedup)]
    cmd += ["--serve", "0", "--seed", str(seed), "--wind-north", str(wind.north_mps), "--wind-east", str(wind.east_mps)]
    cmd += ["--gust-std", str(wind.gust_std_mps)] + (["--lockstep"] if lockstep else [])
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=out, text=True)
    readable, _, _ = select.select([proc.stdout], [], [], START_TIMEOUT_S)
    line = proc.stdout.readline() if readable else ""
    try:
        return proc, int(json.loads(line)["serving"])
    except (ValueError, KeyError, TypeError):
        stop_process(proc, STOP_TIMEOUT_S)
        raise RuntimeError(f"the JSON physics did not start (it said {line!r})") from None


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
