"""Text from the link is data: what a vehicle (or anything on the link) sends as text is shown
escaped, never as terminal control."""

from __future__ import annotations


def printable(raw: bytes | str, limit: int = 200) -> str:
    """`raw` (STATUSTEXT, a parameter id, ...) as printable text: NUL padding dropped, every control
    or non-printable character shown escaped (ESC as \\x1b), at most `limit` characters."""
    text = raw.decode("utf-8", errors="replace") if isinstance(raw, bytes | bytearray) else str(raw)
    text = text.rstrip("\x00")
    out = "".join(c if c.isprintable() else c.encode("unicode_escape").decode("ascii") for c in text)
    return out if len(out) <= limit else out[: limit - 3] + "..."
