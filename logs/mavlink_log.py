"""MAVLink traffic in flight logs: record messages with their raw frames, export a .tlog.

A .tlog (MAVProxy's telemetry log, read by pymavlink's mavlogdump.py) is a sequence of
[8-byte big-endian time in microseconds since the epoch][raw MAVLink frame].
"""

from __future__ import annotations

import base64
import math
import struct
from pathlib import Path

from logs import topics
from logs.reader import read_log


def mavlink_record(msg) -> dict:
    """A /mavlink/in or /mavlink/out message: decoded fields plus the raw frame (base64)."""
    fields = {}
    for name, value in msg.to_dict().items():
        if name == "mavpackettype":
            continue
        if isinstance(value, float) and not math.isfinite(value):
            value = str(value)  # JSON has no NaN; keep what came over the wire visible
        elif isinstance(value, bytes | bytearray):
            value = base64.b64encode(bytes(value)).decode()
        fields[name] = value
    return {
        "type": msg.get_type(),
        "src_system": msg.get_srcSystem(),
        "src_component": msg.get_srcComponent(),
        "fields": fields,
        "raw_b64": base64.b64encode(bytes(msg.get_msgbuf())).decode(),
    }


def export_tlog(mcap_path: str | Path, tlog_path: str | Path) -> int:
    """Write the raw frames of /mavlink/in and /mavlink/out, in log order, as a .tlog; returns the count."""
    n = 0
    tlog_path = Path(tlog_path)
    tlog_path.parent.mkdir(parents=True, exist_ok=True)
    with open(tlog_path, "wb") as out:
        for m in read_log(mcap_path, topics=[topics.MAVLINK_IN, topics.MAVLINK_OUT]):
            raw = m.data.get("raw_b64")
            if not raw:
                continue
            out.write(struct.pack(">Q", m.wall_ns // 1000) + base64.b64decode(raw))
            n += 1
    return n
