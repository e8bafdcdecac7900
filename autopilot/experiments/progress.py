"""Progress lines for long work, drawn by tqdm on stderr; quiet when stderr is not a terminal
(a log file or CI gets the one-line summaries the commands print, not a redrawn bar)."""

from __future__ import annotations

import logging
import sys

from tqdm import tqdm

VEHICLE_TIME_BAR = "{desc}: {n:.0f}/{total:.0f} s of vehicle time |{bar}| {postfix} [{elapsed} wall]"


def progress_bar(
    total: float, desc: str, unit: str = "it", force: bool = False, stream=None, enabled: bool = True, **kw
) -> tqdm:
    """A tqdm bar over `total` `unit`s; `force` draws it off a terminal too, `enabled` False never."""
    stream = sys.stderr if stream is None else stream
    shown = enabled and (force or stream.isatty())
    return tqdm(total=total, desc=desc, unit=unit, file=stream, disable=not shown, **kw)


class Progress:
    """`with Progress(total, "training") as bar: bar.update(label)`: one step per call, with a label."""

    def __init__(self, total: int, title: str, stream=None, force: bool = False, enabled: bool = True) -> None:
        self.bar = progress_bar(total, title, force=force, stream=stream, enabled=enabled)
        self.enabled = not self.bar.disable

    def update(self, label: str = "", advance: int = 1) -> None:
        self.bar.set_postfix_str(label, refresh=False)
        self.bar.update(advance)

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.bar.close()


def log_lines(stream=None, flights: bool = True) -> logging.Handler:
    """The log lines of the companion and the experiments (logger "autopilot") on `stream` (default
    stderr), one per line as they happen; `flights` False: of the flights only their warnings.
    Returns the handler (remove it from the logger to stop)."""
    handler = logging.StreamHandler(sys.stderr if stream is None else stream)
    handler.setFormatter(logging.Formatter("%(message)s"))
    logger = logging.getLogger("autopilot")
    logger.addHandler(handler)
    logger.setLevel(logging.INFO)
    if not flights:
        for name in ("autopilot.companion", "autopilot.vehicle"):
            logging.getLogger(name).setLevel(logging.WARNING)
        logging.getLogger("autopilot.companion.training").setLevel(logging.INFO)  # training is not flying
    return handler


def collection_progress(bar: tqdm, duration_s: float):
    """The `progress(flown_s, samples)` callback of a collection, moving `bar` once per second of
    vehicle time (25 samples) and at the end."""

    def progress(flown_s: float, samples: int) -> None:
        if samples % 25 == 0 or flown_s >= duration_s:  # and the last step: the bar ends at its total
            bar.n = min(flown_s, duration_s)
            bar.set_postfix_str(f"{samples} samples", refresh=True)

    return progress
