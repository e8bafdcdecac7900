"""A minimal progress line on stderr for long work (no dependency, silent when not a TTY)."""

from __future__ import annotations

import sys
import time


class Progress:
    """`with Progress(total, "training") as bar: bar.update(label)` draws `[3/10] training label`."""

    def __init__(self, total: int, title: str, stream=sys.stderr, force: bool = False) -> None:
        self.total, self.title, self.stream = total, title, stream
        self.enabled = force or stream.isatty()
        self.done = 0
        self.t0 = time.perf_counter()

    def update(self, label: str = "", advance: int = 1) -> None:
        self.done += advance
        if self.enabled:
            elapsed = time.perf_counter() - self.t0
            eta = elapsed / self.done * (self.total - self.done) if self.done else 0.0
            self.stream.write(f"\r[{self.done}/{self.total}] {self.title} {label}  {elapsed:.0f}s, ~{eta:.0f}s left   ")
            self.stream.flush()

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()
