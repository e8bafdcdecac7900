"""Progress lines for long work, drawn by tqdm on stderr; quiet when stderr is not a terminal
(a log file or CI gets the one-line summaries the commands print, not a redrawn bar)."""

from __future__ import annotations

import sys

from tqdm import tqdm


def progress_bar(total: float, desc: str, unit: str = "it", force: bool = False, stream=None, **kw) -> tqdm:
    """A tqdm bar over `total` `unit`s; `force` draws it off a terminal too."""
    stream = sys.stderr if stream is None else stream
    return tqdm(total=total, desc=desc, unit=unit, file=stream, disable=not (force or stream.isatty()), **kw)


class Progress:
    """`with Progress(total, "training") as bar: bar.update(label)`: one step per call, with a label."""

    def __init__(self, total: int, title: str, stream=None, force: bool = False) -> None:
        self.bar = progress_bar(total, title, force=force, stream=stream)
        self.enabled = not self.bar.disable

    def update(self, label: str = "", advance: int = 1) -> None:
        self.bar.set_postfix_str(label, refresh=False)
        self.bar.update(advance)

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.bar.close()
