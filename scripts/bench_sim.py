"""Benchmark the SITL vehicle; prints one JSON object.

The vehicle runs as `python -m sim` (what `autopilot sim` runs) in its own process, as fast as it
can (`--speedup 1000`), while this process is its ground station over loopback UDP (the companion's
vehicle facade), streaming ATTITUDE, LOCAL_POSITION_NED and SIM_STATE at 50 Hz each in vehicle time:
- realtime_factor: vehicle seconds per wall second while hovering in GUIDED (median, min of runs);
- hover_drift_m_per_min: position hold at 5 m in GUIDED, no wind, no noise: distance between the
  SIM_STATE (truth) positions one vehicle minute apart; hover_max_excursion_m the largest offset;
- telemetry_hz_per_stream: what arrived, per stream, per vehicle second.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import socket
import time

import numpy as np

from autopilot.geometry import local_ne_e7
from autopilot.vehicle import Vehicle
from sim.process import sitl_process

STREAMS = ("ATTITUDE", "LOCAL_POSITION_NED", "SIM_STATE")


def ned_from_sim_state(s, home_e7, alt0_m) -> np.ndarray:
    """NED metres from SIM_STATE's lat_int/lon_int (degE7; its float32 degrees round to 0.3 m)."""
    return np.array([*local_ne_e7(s.lat_int, s.lon_int, home_e7), alt0_m - s.alt])


async def one_run(seconds: float, controller_hz: float) -> dict:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    args = ["--position-delay", "0", "--controller-hz", str(controller_hz)]
    with sitl_process(args, speedup=1000.0, lockstep=False, link=f"udpout:127.0.0.1:{port}") as sitl:
        return await measure(sitl.url, seconds)


async def measure(url: str, seconds: float) -> dict:
    vehicle = await Vehicle.connect(url, source=(255, 190), timeout_s=20)
    try:
        for name in STREAMS:
            await vehicle.set_message_interval(name, 50)
        await vehicle.set_mode("GUIDED")
        await vehicle.arm()
        await vehicle.takeoff(5.0)
        counts = dict.fromkeys(STREAMS, 0)
        first = last = None
        home = alt0 = None
        start_pos = pos = None
        excursion = 0.0
        wall0 = None
        queue: asyncio.Queue = asyncio.Queue()
        vehicle.taps.append(lambda d, m: d == "in" and m.get_type() in counts and queue.put_nowait(m))
        while True:
            msg = await asyncio.wait_for(queue.get(), 10)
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
                if home is None:
                    home, alt0 = (msg.lat_int, msg.lon_int), msg.alt
                pos = ned_from_sim_state(msg, home, alt0)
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
        await vehicle.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=3, help="runs (default 3)")
    ap.add_argument("--seconds", type=float, default=60.0, help="vehicle seconds timed per run (default 60)")
    ap.add_argument("--controller-hz", type=float, default=100.0, help="flight-controller rate (default 100)")
    args = ap.parse_args()
    runs = [asyncio.run(one_run(args.seconds, args.controller_hz)) for _ in range(args.runs)]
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
