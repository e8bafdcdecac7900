"""Rerun recordings of a flight: built from an MCAP log (`autopilot logs rerun FILE.mcap`), or
live while flying (`RerunSink`, a recorder sink: `autopilot fly --rerun spawn|connect ADDR|FILE.rrd`).

On the `vehicle_time` timeline, in the 3D view `world` (ENU: x east, y north, z up, metres from
home, as the Foxglove channels): the vehicle's pose, its flown path, each planner cycle's planned
path, the waypoints and the geofence; time series of position, velocity with the constraint
lines, attitude with its targets, and the control cycle's compute time. Offline and headless by
default (saved to a file). A crashed flight's .rrd may lack its footer; the MCAP log is the
crash-safe record and `autopilot logs rerun` rebuilds the .rrd from it, truncated or not.
"""

from __future__ import annotations

import queue
import threading
from pathlib import Path

import numpy as np

from autopilot.geometry import from_heading_frame
from autopilot.vocabulary import X, Y
from logs import topics
from logs.foxglove import quaternion_enu
from logs.reader import read_log
from logs.recorder import finish_thread
from logs.topics import plan_ms


class RerunFlightLogger:
    """Logs flight-topic messages, one at a time, to a Rerun RecordingStream."""

    def __init__(self, rec, speed_limit_mps: float = 1.0) -> None:
        import rerun as rr

        self.rr, self.rec = rr, rec
        self.heading, self.altitude = 0.0, 0.0
        self.path: list = []
        self.speed_limit_mps = speed_limit_mps
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)

    def _enu(self, x: float, y: float, up: float | None = None) -> list[float]:
        north, east = from_heading_frame(x, y, self.heading)
        return [east, north, self.altitude if up is None else up]

    def log(self, topic: str, d: dict) -> None:
        rr, rec = self.rr, self.rec
        t = d.get("t_vehicle_s")
        if t is None or topic.startswith(("/mavlink", "/foxglove")):
            return
        rec.set_time("vehicle_time", duration=float(t))
        if topic == topics.STATE:
            v = dict(zip(d.get("names", []), d.get("values", [])))
            self.heading = float(d.get("heading_rad", self.heading))
            self.altitude = float(d.get("altitude_m", self.altitude))
            for name, value in v.items():
                group = (
                    "attitude" if name.endswith(("_rad", "_radps")) else "velocity" if "v" in name[:2] else "position"
                )
                rec.log(f"series/{group}/{name}", rr.Scalars(float(value)))
            if "vx_mps" in v:
                rec.log("series/velocity/limit_upper", rr.Scalars(self.speed_limit_mps))
                rec.log("series/velocity/limit_lower", rr.Scalars(-self.speed_limit_mps))
            if "x_m" in v and "y_m" in v:
                p = self._enu(v["x_m"], v["y_m"])
                self.path.append(p)
                q = quaternion_enu(v.get("roll_rad", 0.0), v.get("pitch_rad", 0.0), d.get("yaw_rad", self.heading))
                xyzw = [q["x"], q["y"], q["z"], q["w"]]
                rec.log("world/vehicle", rr.Transform3D(translation=p, quaternion=rr.Quaternion(xyzw=xyzw)))
                rec.log("world/vehicle/body", rr.Boxes3D(half_sizes=[[0.25, 0.25, 0.05]]))
                if len(self.path) % 10 == 0:
                    rec.log("world/flown_path", rr.LineStrips3D([np.array(self.path)]))
        elif topic == topics.COMMAND:
            f = d.get("fields", {})
            for name in ("roll_target_rad", "pitch_target_rad"):
                if name in f:
                    rec.log(f"series/attitude/{name}", rr.Scalars(float(f[name])))
        elif topic == topics.PLANNER_CYCLE:
            rec.log("series/cycle/compute_ms", rr.Scalars(float(d.get("compute_ms", plan_ms(d)))))
            states = np.asarray(d.get("states", []), dtype=float)
            if states.ndim == 2 and states.shape[1] >= 8:
                rec.log("world/plan", rr.LineStrips3D([np.array([self._enu(s[X], s[Y]) for s in states])]))
        elif topic == topics.MISSION:
            if d.get("event") == "mission" and d.get("waypoints"):
                pts = [[w[1], w[0], self.altitude if len(w) < 3 or w[2] is None else -w[2]] for w in d["waypoints"]]
                rec.log("world/waypoints", rr.Points3D(pts, radii=0.12, colors=[[255, 60, 60]]))
            elif d.get("event") == "fence" and d.get("vertices_ne"):
                ring = [[e, n, 0.0] for n, e in d["vertices_ne"]]
                rec.log("world/fence", rr.LineStrips3D([ring + ring[:1]], colors=[[255, 200, 0]]), static=True)
        elif topic == topics.LOG:
            rec.log("log", rr.TextLog(str(d.get("text", "")), level=str(d.get("level", "INFO")).upper()))

    def finish(self) -> None:
        if self.path:
            self.rec.log("world/flown_path", self.rr.LineStrips3D([np.array(self.path)]))


def open_stream(target: str, recording_id: str):
    """A RecordingStream to `spawn` (a local viewer), `connect:URL` (a running viewer, e.g.
    connect:rerun+http://127.0.0.1:9876/proxy) or a .rrd file path (offline, the default)."""
    import rerun as rr  # imported here: it costs about 0.6 s

    rec = rr.RecordingStream("rlrco-autopilot", recording_id=recording_id)
    if target == "spawn":
        rec.spawn()
    elif target.startswith("connect"):
        url = target.partition(":")[2] or None
        rec.connect_grpc(url) if url else rec.connect_grpc()
    else:
        path = Path(target)
        path.parent.mkdir(parents=True, exist_ok=True)
        rec.save(str(path))
    return rec


class RerunSink:
    """A recorder sink that logs the flight to Rerun as it happens, on its own thread with a
    bounded queue: a slow viewer drops Rerun messages (counted in `dropped`), never MCAP ones. A
    message Rerun cannot take is counted in `errors` (the last in `error`) and the thread goes on;
    `close()` returns within about `timeout_s` even if the thread hangs in the viewer."""

    def __init__(self, target: str, recording_id: str, queue_size: int = 5000) -> None:
        self.rec = open_stream(target, recording_id)
        self.path = target if target.endswith(".rrd") else None  # the file it writes, if any
        self.logger = RerunFlightLogger(self.rec)
        self.dropped = 0
        self.errors = 0
        self.error: BaseException | None = None
        self._queue: queue.Queue = queue.Queue(maxsize=queue_size)
        self._thread = threading.Thread(target=self._run, name="rerun-sink", daemon=True)
        self._thread.start()

    def write(self, topic: str, message: dict) -> None:
        if not isinstance(message, dict) or topic.startswith(("/mavlink", "/foxglove")):
            return
        try:
            self._queue.put_nowait((topic, message))
        except queue.Full:
            self.dropped += 1

    def _run(self) -> None:
        while (item := self._queue.get()) is not None:
            try:
                self.logger.log(*item)
            except Exception as e:  # noqa: BLE001  (a bad message or a viewer gone: counted, the thread lives)
                self.errors += 1
                self.error = e

    def close(self, timeout_s: float = 10.0) -> None:
        if not finish_thread(self._queue, self._thread, (None,), timeout_s):
            self.error = TimeoutError(f"the Rerun sink did not finish within {timeout_s} s")
            raise self.error  # the recorder keeps it in its own `error`; the MCAP log is closed already
        self.logger.finish()
        self.rec.flush()
        self.rec.disconnect()


def export_rerun(mcap_path: str | Path, rrd_path: str | Path | None = None, spawn: bool = False) -> int:
    """Build the recording from a log; save it to `rrd_path` (or spawn a viewer). Returns messages converted."""
    target = "spawn" if spawn else str(rrd_path or Path(mcap_path).with_suffix(".rrd"))
    if Path(mcap_path).suffix.lower() == ".bin":  # an ArduPilot DataFlash log, drawn as our own
        from logs.dataflash import flight_records

        records = flight_records(mcap_path)
    else:
        records = ((m.topic, m.data) for m in read_log(mcap_path))
    rec = open_stream(target, str(mcap_path))
    logger = RerunFlightLogger(rec)
    n = 0
    for topic, data in records:
        if data.get("t_vehicle_s") is not None and not topic.startswith(("/mavlink", "/foxglove")):
            logger.log(topic, data)
            n += 1
    logger.finish()
    rec.flush()
    rec.disconnect()
    return n
