"""Our SITL's own DataFlash log (`.BIN`), written as ArduPilot writes its own, so that the tools that
read a real autopilot's logs (`autopilot logs inspect`, `autopilot train FLIGHT.BIN`, pymavlink's
DFReader, MAVExplorer) read ours too.

The format: every record is 0xA3 0x95, a type id, then its fields packed little-endian; an FMT record
(type 128, known to every reader) describes each type before its first record. We write the types a
model needs, with ArduPilot's names, fields and units (degrees, deg/s, m, m/s; TimeUS in us since
boot): PARM at the start, MODE and ARM when they change, ANG (attitude and the attitude target) and
RATE (body rates) every flight-controller period, XKF1 (the position estimate) at 25 Hz.
"""

from __future__ import annotations

import struct
from pathlib import Path

HEADER = b"\xa3\x95"
FMT_ID = 128
PACK = {"Q": "Q", "f": "f", "B": "B", "I": "I", "M": "B", "N": "16s", "n": "4s", "Z": "64s"}
TYPES = {  # name: (id, format, columns), as ArduPilot's (a subset of their fields)
    "PARM": (64, "QNf", "TimeUS,Name,Value"),
    "MODE": (65, "QMBB", "TimeUS,Mode,ModeNum,Rsn"),
    "ARM": (66, "QBIBB", "TimeUS,ArmState,ArmChecks,Forced,Method"),
    "ANG": (67, "Qffffff", "TimeUS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw"),
    "RATE": (68, "Qffffff", "TimeUS,RDes,R,PDes,P,YDes,Y"),
    "XKF1": (69, "QBfffffffff", "TimeUS,C,Roll,Pitch,Yaw,VN,VE,VD,PN,PE,PD"),
}


class DataflashWriter:
    """Appends records to a .BIN; `write(name, t_s, *values)` (values in the columns' order, after TimeUS)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "wb")  # noqa: SIM115  (open for the whole flight, closed by close())
        self._structs: dict[str, struct.Struct] = {}
        for name, (type_id, fmt, columns) in TYPES.items():
            layout = struct.Struct("<" + "".join(PACK[c] for c in fmt))
            self._structs[name] = layout
            fields = (type_id, 3 + layout.size, name.encode(), fmt.encode(), columns.encode())
            self._file.write(HEADER + bytes([FMT_ID]) + struct.pack("<BB4s16s64s", *fields))

    def write(self, name: str, t_s: float, *values) -> None:
        fields = [int(round(t_s * 1e6))]
        for c, v in zip(TYPES[name][1][1:], values, strict=True):
            fields.append(v.encode() if c in "Nn" else v)
        self._file.write(HEADER + bytes([TYPES[name][0]]) + self._structs[name].pack(*fields))

    def params(self, t_s: float, params: dict[str, float]) -> None:
        for name, value in params.items():
            self.write("PARM", t_s, name[:16], float(value))

    def close(self) -> None:
        self._file.close()
