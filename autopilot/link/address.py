"""pymavlink-style link URLs.

udpin:HOST:PORT    listen for UDP datagrams (replies go to whoever spoke last)
udpout:HOST:PORT   send UDP datagrams to HOST:PORT (and receive the replies)
udp:HOST:PORT      the same as udpin (pymavlink's meaning)
tcp:HOST:PORT      connect to a TCP server (e.g. ArduPilot SITL on 5760)
tcpin:HOST:PORT    be a TCP server; every client is a peer
/dev/ttyUSB0,57600 or serial:/dev/ttyUSB0:57600   a serial port at a baud rate
"""

from __future__ import annotations

from dataclasses import dataclass

KINDS = ("udpin", "udpout", "tcp", "tcpin", "serial")


@dataclass(frozen=True)
class LinkAddress:
    kind: str  # one of KINDS
    host: str = ""  # for network links
    port: int = 0  # for network links
    device: str = ""  # for serial links
    baud: int = 57600  # for serial links

    def __str__(self) -> str:
        if self.kind == "serial":
            return f"{self.device},{self.baud}"
        return f"{self.kind}:{self.host}:{self.port}"


def parse_link_url(url: str) -> LinkAddress:
    """Parse a pymavlink-style URL; raises ValueError saying what is wrong."""
    text = url.strip()
    if not text:
        raise ValueError("empty link URL")
    if text.startswith("/") or text.startswith("COM"):
        device, _, baud = text.partition(",")
        return LinkAddress("serial", device=device, baud=_baud(baud or "57600", url))
    kind, sep, rest = text.partition(":")
    if not sep:
        raise ValueError(f"link URL {url!r} has no scheme: use udpin:, udpout:, tcp:, tcpin: or a /dev/ path")
    kind = {"udp": "udpin"}.get(kind, kind)
    if kind not in KINDS:
        raise ValueError(f"unknown link kind {kind!r} in {url!r}: use udpin, udpout, tcp, tcpin or serial")
    if kind == "serial":
        device, _, baud = rest.rpartition(":") if rest.count(":") else (rest, "", "57600")
        return LinkAddress("serial", device=device, baud=_baud(baud, url))
    host, sep, port = rest.rpartition(":")
    if not sep or not host:
        raise ValueError(f"link URL {url!r} needs HOST:PORT")
    try:
        port_n = int(port)
    except ValueError:
        raise ValueError(f"link URL {url!r}: port {port!r} is not a number") from None
    listening = kind in ("udpin", "tcpin")
    if not (0 if listening else 1) <= port_n < 65536:  # a listener may ask for port 0: any free port
        raise ValueError(f"link URL {url!r}: port {port_n} is out of range")
    return LinkAddress(kind, host=host.strip("[]"), port=port_n)


def _baud(text: str, url: str) -> int:
    try:
        baud = int(text)
    except ValueError:
        raise ValueError(f"link URL {url!r}: baud rate {text!r} is not a number") from None
    if baud <= 0:
        raise ValueError(f"link URL {url!r}: baud rate must be positive")
    return baud
