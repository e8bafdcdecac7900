"""Incoming messages fanned out by type to any number of async iterators."""

from __future__ import annotations

import asyncio


class Telemetry:
    """Fan-out of incoming messages by type to any number of async iterators."""

    def __init__(self) -> None:
        self._subs: dict[str, list[asyncio.Queue]] = {}
        self.latest: dict[str, object] = {}

    def publish(self, msg) -> None:
        kind = msg.get_type()
        self.latest[kind] = msg
        for q in self._subs.get(kind, ()):
            if q.full():
                q.get_nowait()  # a slow reader sees the newest messages, not a growing backlog
            q.put_nowait(msg)

    async def subscribe(self, kind: str, queue_size: int = 100):
        q: asyncio.Queue = asyncio.Queue(maxsize=queue_size)
        self._subs.setdefault(kind, []).append(q)
        try:
            while True:
                yield await q.get()
        finally:
            self._subs[kind].remove(q)

    def listen(self, kinds: tuple[str, ...], queue_size: int = 100) -> asyncio.Queue:
        """A queue that receives every message of these types from now on (registered at once, so
        no reply to a request sent next is missed); `unlisten` it when done."""
        q: asyncio.Queue = asyncio.Queue(maxsize=queue_size)
        for kind in kinds:
            self._subs.setdefault(kind, []).append(q)
        return q

    def unlisten(self, q: asyncio.Queue) -> None:
        for subs in self._subs.values():
            if q in subs:
                subs.remove(q)

    async def next(self, kind: str, timeout_s: float = 3.0):
        """The next message of a type (asyncio.TimeoutError after `timeout_s`)."""
        gen = self.subscribe(kind)
        try:
            return await asyncio.wait_for(gen.__anext__(), timeout_s)
        finally:
            await gen.aclose()
