"""Flight recorder cost and throughput; prints one JSON object.

- record_us_per_cycle: wall time on the control loop's thread to hand the recorder everything of
  one 25 Hz cycle as the companion does: the MAVLink messages of 0.04 s at the companion's stream
  rates (2 ATTITUDE, 2 LOCAL_POSITION_NED, 1 SIM_STATE, 0.2 EXTENDED_SYS_STATE, 0.04 HEARTBEAT in;
  1 SET_ATTITUDE_TARGET out), /state, /command and a /planner/cycle with the full horizon
  (101 x 8 states, 100 x 2 actions, 100 x 8 std). Median and p99 over cycles (target <= 200 us),
  cycles fed at 10 times real time.
- bytes_per_flight_second: the log's size per second of flight (target <= 100 000; zstd chunks,
  the plan's trajectories every 5th cycle, `service.planner_cycle_record`). The bench's plans are
  random numbers, which compress worse than a flight's.
- max_sustained_msgs_per_s: messages per second the writer thread turns into MCAP records when
  fed /mavlink/in messages as fast as possible (the queue never empties), over `--seconds`.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from autopilot.companion.controllers import CycleReport  # noqa: E402
from autopilot.companion.journal import planner_cycle_record  # noqa: E402
from autopilot.link import mavlink
from autopilot.outcomes import PlanStatus
from logs import topics
from logs.recorder import Recorder


def messages():
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    out = []
    for m in (
        mavlink.MAVLink_attitude_message(1000, 0.01, -0.02, 0.1, 0.3, -0.2, 0.0),
        mavlink.MAVLink_local_position_ned_message(1000, 1.0, 2.0, -2.0, 0.5, -0.4, 0.0),
        mavlink.MAVLink_sim_state_message(
            1,
            0,
            0,
            0,
            0.01,
            -0.02,
            0.1,
            0,
            0,
            -9.8,
            0.3,
            -0.2,
            0,
            47.0,
            8.0,
            490,
            0,
            0,
            0.5,
            -0.4,
            0,
            470000000,
            80000000,
        ),
    ):
        m.pack(mav)
        out.append(m)
    target = mavlink.MAVLink_set_attitude_target_message(1000, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.5)
    target.pack(mav)
    return out, target


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cycles", type=int, default=1000, help="cycles timed per run (default 1000: 40 s of flight)")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--seconds", type=float, default=3.0, help="throughput measurement length")
    args = ap.parse_args()
    (att, pos, sim), target = messages()
    rng = np.random.default_rng(0)
    states, actions, std = rng.normal(size=(101, 8)), rng.normal(size=(100, 2)), rng.random((100, 8))
    per_cycle, drops, sizes = [], 0, []
    with tempfile.TemporaryDirectory() as tmp:
        for run in range(args.runs):
            with Recorder(Path(tmp) / f"cycle{run}.mcap") as rec:
                for k in range(args.cycles):
                    t = k * 0.04
                    time.sleep(0.004)  # cycles at 10x real time; the writer runs while the loop waits
                    t0 = time.perf_counter()
                    for m in (att, pos, att, pos, sim):
                        rec.record_mavlink("in", m, t)
                    rec.record_mavlink("out", target, t)
                    rec.record(
                        topics.STATE,
                        {
                            "t_vehicle_s": t,
                            "cycle": k,
                            "names": ["x"] * 8,
                            "values": states[0],
                            "mode": "GUIDED",
                            "armed": True,
                            "in_air": True,
                        },
                        t,
                    )
                    rec.record(
                        topics.COMMAND,
                        {
                            "t_vehicle_s": t,
                            "cycle": k,
                            "kind": "attitude_target",
                            "fields": {"roll_target_rad": 0.1, "pitch_target_rad": 0.0},
                        },
                        t,
                    )
                    report = CycleReport(
                        PlanStatus.OPTIMAL, states=states.copy(), actions=actions.copy(), std=std.copy()
                    )
                    rec.record(topics.PLANNER_CYCLE, planner_cycle_record(t, k, 10.0, report), t)
                    per_cycle.append(time.perf_counter() - t0)
                drops += rec.dropped
            sizes.append((Path(tmp) / f"cycle{run}.mcap").stat().st_size / (args.cycles * 0.04))
        us = np.asarray(per_cycle) * 1e6
        # throughput: keep the queue full for `seconds`
        with Recorder(Path(tmp) / "throughput.mcap", queue_size=50_000) as rec:
            t_end = time.perf_counter() + args.seconds
            w0, t0 = rec.written, time.perf_counter()
            while time.perf_counter() < t_end:
                for _ in range(100):
                    rec.record_mavlink("in", att, 1.0)
                time.sleep(0.0001)
            elapsed = time.perf_counter() - t0
            written = rec.written - w0
    print(
        json.dumps(
            {
                "record_us_per_cycle": float(np.median(us)),
                "bytes_per_flight_second": float(np.median(sizes)),
                "record_us_per_cycle_p99": float(np.percentile(us, 99)),
                "cycles": len(us),
                "messages_per_cycle": 9,
                "drops_at_10x_real_time": drops,
                "max_sustained_msgs_per_s": written / elapsed,
            }
        )
    )


if __name__ == "__main__":
    main()
