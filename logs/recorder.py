"""A flight recorder that the control loop feeds and never waits for.

`record(topic, message)` puts the message on a bounded queue and returns at once; a background
thread writes it to the MCAP file. If the disk cannot keep up and the queue is full, the message
is dropped and counted (`dropped`), never silently. `close()` (or leaving the `with` block, Ctrl-C
included) drains the queue and finishes the file. The MCAP file is written in zstd-compressed
chunks, each closed and flushed at the latest every `flush_s` seconds, so a SIGKILL loses at most
about that much data; `logs.reader` reads such a truncated file.
"""

from __future__ import annotations

import json
import queue
import threading
import time
from pathlib import Path

from mcap.writer import CompressionType, Writer

from logs import topics
from logs.foxglove import SCHEMAS, FoxgloveDerivation
from logs.mavlink_log import mavlink_record
from logs.topics import TOPICS

CHUNK_BYTES = 256 * 1024  # uncompressed bytes per MCAP chunk (a chunk also closes at every flush)


class Recorder:
    def __init__(
        self, path: str | Path, queue_size: int = 20_000, flush_s: float = 0.5, sinks=(), foxglove: bool = True
    ) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "wb")
        # zstd chunks, each closed at the latest on the next flush (every `flush_s`): a SIGKILL loses
        # the open chunk only; uncompressed JSON was 1 MB per second of flight
        self._writer = Writer(self._file, chunk_size=CHUNK_BYTES, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="rlrco-autopilot")
        self._channels: dict[str, int] = {}
        for topic, schema in TOPICS.items():
            sid = self._writer.register_schema(
                name=topic.strip("/").replace("/", "."), encoding="jsonschema", data=json.dumps(schema).encode()
            )
            self._channels[topic] = self._writer.register_channel(topic=topic, message_encoding="json", schema_id=sid)
        self._fox = FoxgloveDerivation() if foxglove else None
        for topic, kind in SCHEMAS.items() if foxglove else ():  # the SDK's protobuf schemas
            schema = kind.get_schema()
            sid = self._writer.register_schema(name=schema.name, encoding=schema.encoding, data=bytes(schema.data))
            self._channels[topic] = self._writer.register_channel(
                topic=topic, message_encoding=schema.encoding, schema_id=sid
            )
        self.sinks = list(sinks)  # e.g. a live Rerun sink: write(topic, message) on the writer thread
        self.sink_errors = 0
        self._file.flush()
        self._queue: queue.Queue = queue.Queue(maxsize=queue_size)
        self.flush_s = flush_s
        self.dropped = 0
        self.written = 0
        self.error: Exception | None = None
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="flight-recorder", daemon=True)
        self._thread.start()

    def record(self, topic: str, message: dict, t_vehicle_s: float | None = None) -> bool:
        """Queue one message; returns False (and counts a drop) when the queue is full or closed."""
        if topic not in self._channels:
            raise ValueError(f"unknown log topic {topic!r}; topics: {sorted(self._channels)}")
        if self._closed:
            self.dropped += 1
            return False
        wall_ns = time.time_ns()
        vehicle_ns = wall_ns if t_vehicle_s is None else int(t_vehicle_s * 1e9)
        try:
            self._queue.put_nowait((topic, message, wall_ns, vehicle_ns))
            return True
        except queue.Full:
            self.dropped += 1
            return False

    def record_mavlink(self, direction: str, msg, t_vehicle_s: float | None = None) -> bool:
        """Queue a pymavlink message for /mavlink/in or /mavlink/out; it is decoded to fields and
        base64 frame bytes on the writer thread, not on the caller's."""
        return self.record(topics.MAVLINK_IN if direction == "in" else topics.MAVLINK_OUT, msg, t_vehicle_s)

    def _run(self) -> None:
        try:
            self._write_loop()
        except BaseException as e:  # noqa: BLE001  (never silent: close() reports it and does not wait)
            self.error = e

    def _write_loop(self) -> None:
        last_flush = time.monotonic()
        while True:
            try:
                item = self._queue.get(timeout=self.flush_s)
            except queue.Empty:
                item = None
            if item is _STOP:
                break
            if item is not None:
                topic, message, wall_ns, vehicle_ns = item
                try:
                    if not isinstance(message, dict):
                        message = mavlink_record(message)  # a pymavlink message (record_mavlink)
                    data = json.dumps(message, allow_nan=True, default=_to_json).encode()
                    self._writer.add_message(
                        self._channels[topic], log_time=wall_ns, data=data, publish_time=vehicle_ns
                    )
                    self.written += 1
                    for derived, body in self._fox.derive(topic, message) if self._fox else ():
                        self._writer.add_message(
                            self._channels[derived],
                            log_time=wall_ns,
                            data=bytes(body.encode()),
                            publish_time=vehicle_ns,
                        )
                        self.written += 1  # every message in the file counts (as `logs inspect` counts them)
                except Exception as e:  # noqa: BLE001  (any bad message is dropped and counted; the thread lives)
                    self.error = e
                    self.dropped += 1
                for sink in self.sinks:
                    try:
                        sink.write(topic, message)
                    except Exception as e:  # a viewer that went away must not stop the flight log
                        self.sink_errors += 1
                        self.error = e
            if time.monotonic() - last_flush >= self.flush_s:
                self._flush()
                last_flush = time.monotonic()

    def _flush(self) -> None:
        try:
            # the open chunk closed and written now (mcap >= 1.5: Writer.flush), so what a crash loses
            # is bounded in time, not in bytes
            self._writer.flush()
        except OSError as e:
            self.error = e

    def close(self, timeout_s: float = 30.0) -> None:
        """Drain the queue, record the counters and finish the file (idempotent). Never blocks for
        longer than about `timeout_s`: if the writer thread has died (or hangs), what it wrote stays
        readable as a truncated file and `error` says why."""
        if self._closed:
            return
        self._closed = True
        counters = {"t_vehicle_s": None, "dropped": self.dropped, "written": self.written}
        now = time.time_ns()
        # the counters are dropped only if the thread is gone
        if not finish_thread(self._queue, self._thread, ((topics.RECORDER, counters, now, now), _STOP), timeout_s):
            self.error = self.error or TimeoutError(f"the recorder's writer did not finish within {timeout_s} s")
            return  # the file stays as the last flush left it (readable, truncated)
        try:
            self._writer.finish()
        finally:
            self._file.close()
        for sink in self.sinks:
            try:
                sink.close()
            except Exception as e:
                self.error = e

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


_STOP = object()


def finish_thread(q: queue.Queue, thread: threading.Thread, items, timeout_s: float) -> bool:
    """Queue `items` (the last one tells the thread to stop) while the thread lives, then join it;
    gives up after `timeout_s` (a full queue nobody drains, a thread that hangs). True if it ended."""
    deadline = time.monotonic() + timeout_s
    for item in items:
        while thread.is_alive():
            try:
                q.put(item, timeout=0.1)
                break
            except queue.Full:
                if time.monotonic() > deadline:
                    break
    thread.join(timeout=max(0.0, deadline - time.monotonic()))
    return not thread.is_alive()


def _to_json(value):
    """numpy scalars and arrays as plain JSON."""
    if hasattr(value, "tolist"):
        return value.tolist()
    raise TypeError(f"cannot log {type(value).__name__}")
