"""Reading ArduPilot DataFlash logs (`.BIN`, the autopilot's own log on its SD card or in SITL's logs/)
with pymavlink's DFReader: the messages of the types asked for, as plain records, in file order."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path


def read_dataflash(path: str | Path, types: list[str]) -> Iterator[tuple[str, dict]]:
    """(type, fields) of every message of `types` in the log (fields as DFReader decodes them:
    numbers, with TimeUS in microseconds since the autopilot's boot). ValueError when the file is
    not a DataFlash log."""
    from pymavlink import DFReader

    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: no such log file")
    try:
        log = DFReader.DFReader_binary(str(path), zero_time_base=False)
    except Exception as e:  # DFReader raises whatever its parser meets in a broken file
        raise ValueError(f"{path}: not a DataFlash log ({type(e).__name__})") from None
    try:
        while True:
            try:
                msg = log.recv_match(type=types)
            except Exception as e:
                raise ValueError(f"{path}: a broken record after {log.offset} bytes ({type(e).__name__})") from None
            if msg is None:
                return
            yield msg.get_type(), msg.to_dict()
    finally:
        log.close()
