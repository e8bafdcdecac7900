"""Benchmark the SITL vehicle; prints one JSON object.

The vehicle runs as `autopilot sim` in its own process, as fast as it can (`--speedup 1000`),
while this process is its ground station over loopback UDP (pymavlink), streaming ATTITUDE,
LOCAL_POSITION_NED and SIM_STATE at 50 Hz each in vehicle time:
- realtime_factor: vehicle seconds per wall second while hovering in GUIDED (median, min of runs);
- hover_drift_m_per_min: position hold at 5 m in GUIDED, no wind, no noise: distance between the
  SIM_STATE (truth) positions one vehicle minute apart; hover_max_excursion_m the largest offset;
- telemetry_hz_per_stream: what arrived, per stream, per vehicle second.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

import numpy as np  # noqa: E402
from pymavlink import mavutil  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def ned_from_sim_state(s, lat0, lon0, alt0):
    """NED metres from SIM_STATE's lat_int/lon_int (degE7; its float32 degrees round to 0.3 m)."""
    north = math.radians((s.lat_int - lat0) / 1e7) * 6378137.0
    east = math.radians((s.lon_int - lon0) / 1e7) * 6378137.0 * math.cos(math.radians(s.lat_int / 1e7))
    return np.array([north, east, alt0 - s.alt])


def command(conn, cmd, *params):
    p = list(params) + [0.0] * (7 - len(params))
    conn.mav.command_long_send(1, 1, cmd, 0, *p)
    ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=5)
    return None if ack is None else ack.result


def one_run(seconds: float, controller_hz: float) -> dict:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)
    conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "autopilot.cli",
            "sim",
            "--link",
            f"udpout:127.0.0.1:{port}",
            "--speedup",
            "1000",
            "--position-delay",
            "0",
            "--controller-hz",
            str(controller_hz),
        ],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        conn.wait_heartbeat(timeout=20)
        for mid in (30, 32, 108):
            command(conn, 511, mid, 20000)
        command(conn, 176, 1, 4)
        command(conn, 400, 1)
        command(conn, 22, 0, 0, 0, 0, 0, 0, 5.0)
        counts = {"ATTITUDE": 0, "LOCAL_POSITION_NED": 0, "SIM_STATE": 0}
        first = last = None
        lat0 = lon0 = alt0 = None
        start_pos = pos = None
        excursion = 0.0
        wall0 = None
        while True:
            msg = conn.recv_match(type=list(counts), blocking=True, timeout=10)
            if msg is None:
                raise RuntimeError("telemetry stopped")
            kind = msg.get_type()
            if kind == "ATTITUDE":
                t = msg.time_boot_ms / 1000
                if t < 15.0:  # takeoff and settling
                    continue
                if first is None:
                    first, wall0 = t, time.perf_counter()
                    counts = dict.fromkeys(counts, 0)
                last = t
                if t - first >= seconds:
                    break
            if first is None:
                continue
            counts[kind] += 1
            if kind == "SIM_STATE":
                if lat0 is None:
                    lat0, lon0, alt0 = msg.lat_int, msg.lon_int, msg.alt
                pos = ned_from_sim_state(msg, lat0, lon0, alt0)
                start_pos = pos if start_pos is None else start_pos
                excursion = max(excursion, float(np.linalg.norm(pos - start_pos)))
        wall = time.perf_counter() - wall0
        span = last - first
        return {
            "realtime_factor": span / wall,
            "drift_m_per_min": float(np.linalg.norm(pos - start_pos)) * 60.0 / span,
            "excursion_m": excursion,
            "telemetry_hz": float(np.mean(list(counts.values()))) / span,
        }
    finally:
        proc.terminate()
        proc.wait(timeout=10)
        conn.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=3, help="runs (default 3)")
    ap.add_argument("--seconds", type=float, default=60.0, help="vehicle seconds timed per run (default 60)")
    ap.add_argument("--controller-hz", type=float, default=100.0, help="flight-controller rate (default 100)")
    args = ap.parse_args()
    runs = [one_run(args.seconds, args.controller_hz) for _ in range(args.runs)]
    rtf = [r["realtime_factor"] for r in runs]
    print(
        json.dumps(
            {
                "realtime_factor": float(np.median(rtf)),
                "realtime_factor_min": float(np.min(rtf)),
                "hover_drift_m_per_min": float(np.median([r["drift_m_per_min"] for r in runs])),
                "hover_max_excursion_m": float(np.max([r["excursion_m"] for r in runs])),
                "telemetry_hz_per_stream": float(np.median([r["telemetry_hz"] for r in runs])),
                "controller_rate_hz": args.controller_hz,
                "jsbsim_rate_hz": 400,
                "runs": args.runs,
            }
        )
    )


if __name__ == "__main__":
    main()
