"""Read flight logs, including files cut short by a crash."""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader

DERIVED_PREFIX = "/foxglove/"


@dataclass
class LogMessage:
    topic: str
    wall_ns: int
    vehicle_ns: int
    data: dict


def read_log(path: str | Path, topics: list[str] | None = None, derived: bool = False) -> Iterator[LogMessage]:
    """Every JSON message of an MCAP flight log in file order; a truncated file yields what it holds.
    The Foxglove channels (/foxglove/*, derived from the others for Foxglove itself: protobuf since
    2026-12-16, JSON in older logs) are left out, or with `derived` yielded with empty data (so that
    counting them agrees with the recorder); decode them with their schemas, as Foxglove does.

    Raises ValueError if the file is not an MCAP file at all.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: no such log file")
    with open(path, "rb") as f:
        head = f.read(8)
        if head[:5] != b"\x89MCAP":
            raise ValueError(f"{path}: not an MCAP file")
        f.seek(0)
        reader = NonSeekingReader(f, validate_crcs=False)
        try:
            for _schema, channel, message in reader.iter_messages(topics=topics, log_time_order=False):
                if channel.topic.startswith(DERIVED_PREFIX) or channel.message_encoding != "json":
                    if derived:
                        yield LogMessage(channel.topic, message.log_time, message.publish_time, {})
                    continue
                try:
                    data = json.loads(message.data)
                except (ValueError, UnicodeDecodeError):
                    continue
                yield LogMessage(channel.topic, message.log_time, message.publish_time, data)
        except (McapError, EOFError, ValueError):
            return  # the file ends mid-record: a crash; everything before it was yielded
