"""MAVLink 2 framing with pymavlink's ardupilotmega dialect, optional signing, and counters.

This module (with the link package) is the only place that imports pymavlink. pymavlink picks
its protocol version from the environment at import time, so MAVLINK20 is set here first.
"""

from __future__ import annotations

import hashlib
import os
import time
from dataclasses import dataclass

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

SIGNING_EPOCH_S = 1420070400  # 2015-01-01, the MAVLink signing time base (10 us units)


@dataclass
class CodecStats:
    frames_in: int = 0
    frames_out: int = 0
    bad_data: int = 0  # bytes that did not frame as MAVLink (garbage, truncated, bad CRC)
    bad_signature: int = 0  # frames dropped for a missing or wrong signature
    unknown: int = 0  # frames of message ids this dialect does not know (their CRC cannot be checked)


def signing_key(passphrase: str) -> bytes:
    """A 32-byte signing key from a passphrase, as MAVProxy's `signing setup` does (SHA-256)."""
    return hashlib.sha256(passphrase.encode()).digest()


def read_signing_key(path) -> bytes:
    """A 32-byte signing key from a key file: 32 raw bytes, or 64 hex digits (a line, as
    `autopilot signing setup` writes it); ValueError saying what is wrong."""
    from pathlib import Path

    try:
        data = Path(path).read_bytes()
    except OSError as e:
        raise ValueError(f"{path}: cannot read the signing key: {e}") from None
    if len(data) == 32:
        return data
    text = data.strip()
    try:
        key = bytes.fromhex(text.decode("ascii"))
    except (UnicodeDecodeError, ValueError):
        key = b""
    if len(key) != 32:
        raise ValueError(f"{path}: a signing key file holds 32 bytes or 64 hex digits, not {len(data)} bytes")
    return key


def key_from_options(key_file, passphrase: str | None) -> bytes | None:
    """The key of --signing-key FILE or --signing-passphrase TEXT (None: unsigned); ValueError for both."""
    if key_file is not None and passphrase is not None:
        raise ValueError("give --signing-key or --signing-passphrase, not both")
    if key_file is not None:
        return read_signing_key(key_file)
    return None if passphrase is None else signing_key(passphrase)


class MavCodec:
    """One parser and packer per peer: `decode(bytes) -> [messages]`, `encode(msg) -> bytes`."""

    def __init__(self, source: tuple[int, int] = (255, 190), key: bytes | None = None, link_id: int = 0) -> None:
        self.mav = mavlink.MAVLink(None, srcSystem=source[0], srcComponent=source[1])
        self.mav.robust_parsing = True
        self.stats = CodecStats()
        self.link_id = link_id
        self.set_key(key)

    def set_key(self, key: bytes | None) -> None:
        """Sign with `key` from now on and refuse unsigned frames (None: unsigned, nothing refused)."""
        s = self.mav.signing
        if key is None:
            s.secret_key, s.sign_outgoing = None, False
            return
        if len(key) != 32:
            raise ValueError(f"a MAVLink signing key has 32 bytes, got {len(key)}")
        s.secret_key = key
        s.sign_outgoing = True
        s.link_id = self.link_id
        s.timestamp = max(s.timestamp, int((time.time() - SIGNING_EPOCH_S) * 1e5))
        s.allow_unsigned_callback = None

    @property
    def signed(self) -> bool:
        return self.mav.signing.secret_key is not None

    def decode(self, data: bytes) -> list:
        """Messages framed from `data` (partial frames wait for the next call); junk is counted."""
        try:
            msgs = self.mav.parse_buffer(data) or []
        except mavlink.MAVError:
            self.stats.bad_data += 1
            return []
        out = []
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                if "signature" in str(getattr(m, "reason", "")).lower():
                    self.stats.bad_signature += 1
                else:
                    self.stats.bad_data += 1
                continue
            if m.get_type().startswith("UNKNOWN_"):
                self.stats.unknown += 1
                continue
            out.append(m)
        self.stats.frames_in += len(out)
        return out

    def drop_partial(self) -> None:
        """Forget a partial frame (a datagram never continues in the next one)."""
        if self.mav.buf_len() > 0:
            self.stats.bad_data += 1
        self.mav.buf = bytearray()
        self.mav.buf_index = 0
        self.mav.expected_length = mavlink.HEADER_LEN_V1 + 2

    def encode(self, msg) -> bytes:
        """The frame bytes of a message (signed when a key is set)."""
        self.stats.frames_out += 1
        return msg.pack(self.mav)
