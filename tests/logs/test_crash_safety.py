"""A recorder killed with SIGKILL mid-flight leaves a file that `inspect` reads, holding at least
99 % of the messages older than 1 s (the recorder flushes every 0.5 s, unchunked)."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from logs.inspect import summarize
from logs.reader import read_log

ROOT = Path(__file__).resolve().parents[2]
WRITER = """
import sys, time
from logs.recorder import Recorder
rec = Recorder(sys.argv[1])
print("ready", flush=True)
i = 0
while True:
    rec.record("/log", {"t_vehicle_s": i * 0.001, "level": "info", "text": f"{i} {time.time()!r}"})
    i += 1
    if i == 2500:  # about 3 s of messages: enough for "older than 1 s" to mean something
        print("written", flush=True)
    time.sleep(0.001)
"""


@pytest.mark.slow
def test_sigkill_loses_at_most_the_last_second(tmp_path):
    path = tmp_path / "killed.mcap"
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(path)], cwd=ROOT, stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "ready"
    assert proc.stdout.readline().strip() == "written"
    t_kill = time.time()
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=10)
    s = summarize(path)
    assert not s["complete"] and s["messages"] > 0
    logged = [m.data["text"].split() for m in read_log(path, topics=["/log"])]
    index = [int(i) for i, _ in logged]
    wall = [float(t) for _, t in logged]
    assert index == list(range(len(index)))  # nothing missing before the cut
    older = sum(1 for t in wall if t < t_kill - 1.0)
    produced_older = max(i for i, t in zip(index, wall) if t < t_kill - 1.0) + 1
    assert older >= 0.99 * produced_older
    assert wall[-1] >= t_kill - 1.0  # the file reaches into the last second
    json.dumps(s)  # the summary of a truncated file is plain data
