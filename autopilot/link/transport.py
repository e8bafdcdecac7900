"""asyncio transports for MAVLink links: UDP in/out, TCP client/server and serial.

A `Link` decodes what arrives into messages (one parser per peer, so interleaved streams never
mix), queues them for `recv()`, and sends encoded messages to every current peer. It never
raises on bad input from the wire: garbage, truncated frames and bad signatures are dropped and
counted in `stats`; a full receive queue drops the oldest message and counts it.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import termios
from dataclasses import dataclass

from autopilot.link.address import LinkAddress, parse_link_url
from autopilot.link.codec import MavCodec

BAUD_RATES = {
    b: getattr(termios, f"B{b}")
    for b in (9600, 19200, 38400, 57600, 115200, 230400, 460800, 921600)
    if hasattr(termios, f"B{b}")
}


@dataclass
class LinkStats:
    bytes_in: int = 0
    bytes_out: int = 0
    frames_in: int = 0
    frames_out: int = 0
    bad_data: int = 0
    bad_signature: int = 0
    unknown: int = 0
    rx_dropped: int = 0  # messages dropped because nobody read them fast enough
    send_errors: int = 0  # datagrams or writes that failed (peer gone, buffer full)


class Link:
    """One MAVLink link. Create with `await open_link(url)`; `close()` when done."""

    def __init__(self, address: LinkAddress, source=(255, 190), key: bytes | None = None, queue_size: int = 2000):
        self.address, self.source, self.key = address, source, key
        self.codec = MavCodec(source, key)  # the packer: one sequence number per link
        self.stats = LinkStats()
        self._decoders: dict = {}
        self._rx: asyncio.Queue = asyncio.Queue(maxsize=queue_size)
        self._peers: dict = {}  # peer -> sender callable(bytes)
        self._closers: list = []
        self._tasks: list[asyncio.Task] = []
        self.closed = False
        self.local_address: tuple | None = None  # where a server link listens (the real port if 0 was asked)

    # -- receiving -------------------------------------------------------------------------
    def _feed(self, peer, data: bytes, datagram: bool = False) -> None:
        self.stats.bytes_in += len(data)
        dec = self._decoders.get(peer)
        if dec is None:
            dec = self._decoders[peer] = MavCodec(self.source, self.key)
        before = (dec.stats.bad_data, dec.stats.bad_signature, dec.stats.unknown)
        msgs = dec.decode(data)
        if datagram:
            dec.drop_partial()
        self.stats.bad_data += dec.stats.bad_data - before[0]
        self.stats.bad_signature += dec.stats.bad_signature - before[1]
        self.stats.unknown += dec.stats.unknown - before[2]
        for m in msgs:
            self.stats.frames_in += 1
            if self._rx.full():
                self._rx.get_nowait()
                self.stats.rx_dropped += 1
            self._rx.put_nowait(m)

    async def recv(self, timeout: float | None = None):
        """The next message (raises asyncio.TimeoutError after `timeout` seconds)."""
        if timeout is None:
            return await self._rx.get()
        return await asyncio.wait_for(self._rx.get(), timeout)

    def recv_nowait(self):
        """The next message if one is waiting, else None."""
        try:
            return self._rx.get_nowait()
        except asyncio.QueueEmpty:
            return None

    def __aiter__(self):
        return self

    async def __anext__(self):
        if self.closed and self._rx.empty():
            raise StopAsyncIteration
        return await self.recv()

    # -- sending ---------------------------------------------------------------------------
    @property
    def peers(self) -> list:
        return list(self._peers)

    def send(self, msg) -> bytes:
        """Encode and send `msg` to every peer; returns the frame bytes (also for logging)."""
        data = self.codec.encode(msg)
        self.send_bytes(data)
        self.stats.frames_out += 1
        return data

    def send_bytes(self, data: bytes) -> None:
        for peer, sender in list(self._peers.items()):
            try:
                sender(data)
                self.stats.bytes_out += len(data)
            except (OSError, RuntimeError):
                self.stats.send_errors += 1
                if self.address.kind in ("tcpin", "tcp"):
                    self._peers.pop(peer, None)

    def set_key(self, key: bytes | None) -> None:
        """MAVLink 2 signing with `key` from now on, both ways (None: unsigned)."""
        self.key = key
        self.codec.set_key(key)
        for decoder in self._decoders.values():
            decoder.set_key(key)

    async def close(self) -> None:
        self.closed = True
        for task in self._tasks:
            task.cancel()
        for task in self._tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
        for close in self._closers:
            with contextlib.suppress(Exception):
                res = close()
                if asyncio.iscoroutine(res):
                    await res
        self._peers.clear()

    async def __aenter__(self) -> Link:
        return self

    async def __aexit__(self, *exc) -> None:
        await self.close()


class _Udp(asyncio.DatagramProtocol):
    def __init__(self, link: Link, fixed_peer: tuple | None) -> None:
        self.link, self.fixed_peer, self.transport = link, fixed_peer, None

    def connection_made(self, transport) -> None:
        self.transport = transport
        if self.fixed_peer is not None:
            self.link._peers[self.fixed_peer] = lambda d: transport.sendto(d)

    def datagram_received(self, data: bytes, addr) -> None:
        if self.fixed_peer is None and addr not in self.link._peers:
            self.link._peers[addr] = lambda d, a=addr: self.transport.sendto(d, a)
        self.link._feed(addr if self.fixed_peer is None else self.fixed_peer, data, datagram=True)

    def error_received(self, exc) -> None:  # e.g. ICMP port unreachable: the peer is not up yet
        self.link.stats.send_errors += 1


async def _tcp_reader(link: Link, peer, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
    """Feed what a TCP peer sends; the peer must already be registered as a sender."""
    try:
        while True:
            data = await reader.read(65536)
            if not data:
                break
            link._feed(peer, data)
    except (ConnectionError, OSError):
        pass
    finally:
        link._peers.pop(peer, None)
        link._decoders.pop(peer, None)
        with contextlib.suppress(Exception):
            writer.close()


async def open_link(url: str | LinkAddress, source=(255, 190), key: bytes | None = None) -> Link:
    """Open a link from a pymavlink-style URL (see `autopilot.link.address`).

    `source` is this side's (system id, component id); `key` a 32-byte signing key, with which
    outgoing frames are signed and unsigned or badly signed incoming ones are dropped.
    Raises ValueError for a malformed URL and OSError if the address cannot be used.
    """
    address = parse_link_url(url) if isinstance(url, str) else url
    link = Link(address, source, key)
    loop = asyncio.get_running_loop()
    kind = address.kind
    if kind in ("udpin", "udpout"):
        target = (address.host, address.port)
        if kind == "udpin":
            transport, _ = await loop.create_datagram_endpoint(lambda: _Udp(link, None), local_addr=target)
        else:
            transport, _ = await loop.create_datagram_endpoint(lambda: _Udp(link, target), remote_addr=target)
        link.local_address = transport.get_extra_info("sockname")
        link._closers.append(transport.close)
    elif kind == "tcp":
        reader, writer = await asyncio.open_connection(address.host, address.port)
        link.local_address = writer.get_extra_info("sockname")
        peer = (address.host, address.port)
        link._peers[peer] = writer.write  # sendable at once, before the reader task first runs
        link._tasks.append(asyncio.create_task(_tcp_reader(link, peer, reader, writer)))
    elif kind == "tcpin":

        async def on_client(reader, writer):
            peer = writer.get_extra_info("peername")
            link._peers[peer] = writer.write
            link._tasks.append(asyncio.current_task())
            with contextlib.suppress(asyncio.CancelledError):
                await _tcp_reader(link, peer, reader, writer)

        server = await asyncio.start_server(on_client, address.host, address.port)
        link.local_address = server.sockets[0].getsockname()

        async def close_server():
            server.close()
            await server.wait_closed()

        link._closers.append(close_server)
    elif kind == "serial":
        fd = _open_serial(address)
        link._peers[address.device] = lambda d: os.write(fd, d)

        def on_readable():
            try:
                data = os.read(fd, 65536)
            except BlockingIOError:
                return
            except OSError:
                link.stats.send_errors += 1
                return
            if data:
                link._feed(address.device, data)

        loop.add_reader(fd, on_readable)
        link._closers.append(lambda: (loop.remove_reader(fd), os.close(fd)))
    return link


def _open_serial(address: LinkAddress) -> int:
    """Open a serial device raw, non-blocking, at the URL's baud rate."""
    if address.baud not in BAUD_RATES:
        raise ValueError(f"unsupported baud rate {address.baud}; use one of {sorted(BAUD_RATES)}")
    fd = os.open(address.device, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    try:
        attrs = termios.tcgetattr(fd)
        attrs[0] = 0  # iflag: no input processing
        attrs[1] = 0  # oflag: raw output
        attrs[2] = termios.CS8 | termios.CREAD | termios.CLOCAL  # cflag
        attrs[3] = 0  # lflag: no echo, no canonical mode, no signals
        attrs[4] = attrs[5] = BAUD_RATES[address.baud]
        termios.tcsetattr(fd, termios.TCSANOW, attrs)
    except termios.error:
        os.close(fd)
        raise
    return fd
