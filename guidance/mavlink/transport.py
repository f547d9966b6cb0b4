"""Asyncio transports (datagram, stream, serial) around pymavlink's generated MAVLink 2 codec.

No mavutil: each link owns explicit `MAVLink` codec objects, one encoder and one decoder per
remote peer (a UDP address, a TCP connection, the serial line), so partial frames of two
peers never mix. Whole datagrams / read chunks go to `parse_buffer`. Anything that is not a
valid frame (garbage, truncated, bad CRC, unknown message id, bad or missing signature) is
dropped and counted in `RxCounters`; nothing raises out of a protocol callback.

Works on the default asyncio loop and on uvloop (the caller picks the loop).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import socket
import sys
import time
from collections.abc import Callable, Hashable
from dataclasses import dataclass
from typing import Any, cast

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from guidance.mavlink.errors import LinkError, NotConnected
from guidance.mavlink.signing import SigningConfig, refresh_timestamp
from guidance.mavlink.urls import ConnectionUrl

__all__ = [
    "Codec",
    "Decoder",
    "MavTransport",
    "MessageSink",
    "Peer",
    "RxCounters",
    "mavlink2",
    "open_transport",
]

log = logging.getLogger(__name__)

# A remote peer: ("host", port) for UDP, an int per accepted TCP connection, "stream" for
# tcpout / serial. Hashable so it can key dictionaries.
Peer = Hashable
MessageSink = Callable[[Any, Peer], None]

_BAD_DATA = mavlink2.MAVLINK_MSG_ID_BAD_DATA
_UNKNOWN = mavlink2.MAVLINK_MSG_ID_UNKNOWN
_SIGNED_FLAG = mavlink2.MAVLINK_IFLAG_SIGNED
_V2_MARKER = mavlink2.PROTOCOL_MARKER_V2
_READ_CHUNK = 65536
MAX_PEERS = 1024  # decoders (and udpin reply addresses) kept per transport
# udpin broadcasts (heartbeats) go to addresses heard from within this; a vehicle that
# restarted on a new port stops getting the old one's share
PEER_EXPIRY_S = 60.0
RCVBUF_BYTES = 4 * 1024 * 1024


@dataclass(slots=True)
class RxCounters:
    """What arrived and what was dropped, for one transport (all peers)."""

    rx_messages: int = 0
    rx_bytes: int = 0
    bad_frames: int = 0  # bad CRC, bad length, undecodable payload, garbage runs
    bad_bytes: int = 0  # bytes that were not part of a delivered message
    truncated: int = 0  # datagrams ending in an incomplete frame
    unknown_messages: int = 0  # valid frames of a message id the dialect does not know
    signature_failures: int = 0  # signed frames whose signature / timestamp did not verify
    unsigned_rejected: int = 0  # unsigned frames on a link that requires signing
    tx_messages: int = 0
    tx_bytes: int = 0
    tx_errors: int = 0


class Codec:
    """One link's MAVLink 2 codec: the encoder (source ids, sequence, signing) and decoders."""

    def __init__(
        self, source_system: int, source_component: int, signing: SigningConfig | None = None
    ) -> None:
        if not 1 <= source_system <= 255 or not 0 <= source_component <= 255:
            raise ValueError(
                f"source_system must be 1..255 and source_component 0..255, got "
                f"{source_system}, {source_component}"
            )
        self.source_system = source_system
        self.source_component = source_component
        self.signing = signing
        self._encoder = mavlink2.MAVLink(None, source_system, source_component)
        if signing is not None:
            signing.apply(self._encoder, outgoing=True)
        # (link id, system, component) -> last accepted signing timestamp, shared by every
        # peer's decoder: a signed frame replayed from another address is still "old".
        self.stream_timestamps: dict[tuple[int, int, int], int] = {}

    def encode(self, msg: Any) -> bytes:
        """Pack one message as a MAVLink 2 frame (signed if configured); advances the sequence."""
        mav = self._encoder
        if mav.signing.sign_outgoing:
            refresh_timestamp(mav)
        frame: bytes = msg.pack(mav)
        mav.seq = (mav.seq + 1) % 256
        return frame

    def decoder(self, counters: RxCounters) -> Decoder:
        """A fresh decoder for one peer, counting into `counters`."""
        return Decoder(self, counters)


class Decoder:
    """Decodes one peer's byte stream; drops and counts whatever is not a valid message."""

    def __init__(self, codec: Codec, counters: RxCounters) -> None:
        self._mav = mavlink2.MAVLink(None, codec.source_system, codec.source_component)
        self._mav.robust_parsing = True  # bad data comes back as BAD_DATA, never raises
        self._signing = codec.signing
        if codec.signing is not None:
            codec.signing.apply(self._mav, outgoing=False)
            self._mav.signing.stream_timestamps = codec.stream_timestamps
        self._counters = counters

    def feed(self, data: bytes, *, datagram: bool) -> list[Any]:
        """Parse a whole datagram or read chunk; return the valid messages in it."""
        c = self._counters
        c.rx_bytes += len(data)
        mav = self._mav
        if self._signing is not None:
            # lets pymavlink judge a new stream's timestamp against the present
            refresh_timestamp(mav)
        try:
            parsed = mav.parse_buffer(data)
        except Exception as e:  # robust parsing should not raise; never let a peer kill us
            log.debug("parser raised %r; resetting", e)
            c.bad_frames += 1
            c.bad_bytes += len(data)
            self._reset()
            return []
        out: list[Any] = []
        for m in parsed or ():
            mid = m.get_msgId()
            if mid == _BAD_DATA:
                self._count_bad(m)
            elif mid == _UNKNOWN:
                c.unknown_messages += 1
                c.bad_bytes += len(m.get_msgbuf())
            else:
                out.append(m)
        if datagram and mav.buf_len() > 0:
            # A datagram carries whole frames; a tail is a truncated frame, not the start of
            # the next datagram's. Drop it so it cannot corrupt the next one.
            c.truncated += 1
            c.bad_bytes += mav.buf_len()
            self._reset()
        c.rx_messages += len(out)
        return out

    def _count_bad(self, m: Any) -> None:
        c = self._counters
        data = bytes(m.data)
        c.bad_bytes += len(data)
        if "signature" in str(m.reason):
            if len(data) > 2 and data[0] == _V2_MARKER and data[2] & _SIGNED_FLAG:
                c.signature_failures += 1
            else:
                c.unsigned_rejected += 1
        else:
            c.bad_frames += 1

    def _reset(self) -> None:
        mav = self._mav
        mav.buf = bytearray()
        mav.buf_index = 0
        mav.expected_length = mavlink2.HEADER_LEN_V1 + 2
        mav.have_prefix_error = False


class MavTransport:
    """Base of the transports: peers, decoders per peer, send to one peer or all."""

    datagram = False

    def __init__(self, url: ConnectionUrl, codec: Codec, sink: MessageSink) -> None:
        self.url = url
        self.codec = codec
        self.counters = RxCounters()
        self._sink = sink
        self._decoders: dict[Peer, Decoder] = {}
        self._closed = False
        self.on_peer_lost: Callable[[Peer], None] | None = None

    # -- receive ------------------------------------------------------------------------
    def _receive(self, data: bytes, peer: Peer) -> int:
        """Decode a chunk from `peer`, hand each message to the sink; return how many."""
        dec = self._decoders.get(peer)
        if dec is None:
            if len(self._decoders) >= MAX_PEERS:
                # a flood of source addresses must not grow memory without bound
                self._decoders.pop(next(iter(self._decoders)))
            dec = self._decoders[peer] = self.codec.decoder(self.counters)
        msgs = dec.feed(data, datagram=self.datagram)
        for m in msgs:
            try:
                self._sink(m, peer)
            except Exception:  # a consumer's bug must not stop the receive path
                log.exception("%s: message sink raised", self.url)
        return len(msgs)

    def _forget(self, peer: Peer) -> None:
        self._decoders.pop(peer, None)
        if self.on_peer_lost is not None:
            self.on_peer_lost(peer)

    # -- send ---------------------------------------------------------------------------
    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def peers(self) -> list[Peer]:
        """The peers a broadcast goes to."""
        raise NotImplementedError

    def send_bytes(self, frame: bytes, peer: Peer | None = None) -> None:
        """Write one frame to `peer`, or to every peer when None; raise NotConnected."""
        if self._closed:
            raise NotConnected(self.url.display, "the link is closed")
        targets = self.peers if peer is None else [peer]
        for p in targets:
            try:
                self._write(frame, p)
            except NotConnected:
                raise
            except OSError as e:
                self.counters.tx_errors += 1
                raise NotConnected(self.url.display, f"write failed: {e}") from None
            self.counters.tx_messages += 1
            self.counters.tx_bytes += len(frame)

    def _write(self, frame: bytes, peer: Peer) -> None:
        raise NotImplementedError

    async def start(self) -> None:
        raise NotImplementedError

    async def close(self) -> None:
        self._closed = True

    @property
    def local_address(self) -> tuple[str, int] | None:
        """The bound (host, port) of a socket transport, None for serial."""
        return None


# ---- UDP ------------------------------------------------------------------------------


class _DatagramProtocol(asyncio.DatagramProtocol):
    def __init__(self, owner: DatagramTransport) -> None:
        self.owner = owner
        self.lost: asyncio.Future[None] = asyncio.get_running_loop().create_future()

    def connection_lost(self, exc: Exception | None) -> None:
        if not self.lost.done():
            self.lost.set_result(None)

    def datagram_received(self, data: bytes, addr: tuple[str | Any, int]) -> None:
        self.owner._receive(data, (addr[0], addr[1]))

    def error_received(self, exc: Exception) -> None:
        # ICMP port unreachable etc. (the peer is not up yet): counted, not fatal
        self.owner.counters.tx_errors += 1
        log.debug("%s: %r", self.owner.url, exc)


async def _resolve(
    loop: asyncio.AbstractEventLoop, host: str, port: int
) -> tuple[int, tuple[Any, ...]]:
    """(family, sockaddr); a name resolves to IPv4 where it has an IPv4 address, as mavutil
    does (so `localhost` means 127.0.0.1 whatever the resolver's order)."""
    if ":" not in host:
        with contextlib.suppress(OSError):
            infos = await loop.getaddrinfo(
                host, port, family=socket.AF_INET, type=socket.SOCK_DGRAM
            )
            if infos:
                return infos[0][0], infos[0][4]
    infos = await loop.getaddrinfo(host, port, type=socket.SOCK_DGRAM)
    return infos[0][0], infos[0][4]


class DatagramTransport(MavTransport):
    """udpin: bind, reply to whoever talked (per address); udpout: send to a fixed address."""

    datagram = True

    def __init__(self, url: ConnectionUrl, codec: Codec, sink: MessageSink) -> None:
        super().__init__(url, codec, sink)
        self._transport: asyncio.DatagramTransport | None = None
        self._protocol: _DatagramProtocol | None = None
        self._remote: tuple[str, int] | None = None
        self._heard: dict[Peer, float] = {}  # address -> monotonic time of its last valid msg

    async def start(self) -> None:
        loop = asyncio.get_running_loop()
        host, port = self.url.host or "0.0.0.0", self.url.port or 0
        sock: socket.socket | None = None
        try:
            family, sockaddr = await _resolve(loop, host, port)
            sock = socket.socket(family, socket.SOCK_DGRAM)
            # Many aircraft on one port burst together; the default buffer (~200 kB) drops
            # datagrams first. Best effort: the kernel caps it at net.core.rmem_max.
            with contextlib.suppress(OSError):
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF_BYTES)
            if self.url.scheme == "udpin":
                sock.bind(sockaddr[:2] if family == socket.AF_INET else sockaddr)
            else:
                self._remote = (str(sockaddr[0]), int(sockaddr[1]))
                sock.bind(("::", 0) if family == socket.AF_INET6 else ("0.0.0.0", 0))
            sock.setblocking(False)
            transport, proto = await loop.create_datagram_endpoint(
                lambda: _DatagramProtocol(self), sock=sock
            )
        except OSError as e:
            if sock is not None:
                sock.close()
            raise LinkError(f"{self.url.display}: cannot open: {e}") from None
        self._transport = transport
        self._protocol = proto

    def _receive(self, data: bytes, peer: Peer) -> int:
        n = super()._receive(data, peer)
        if n and self._remote is None:
            # only an address that sent a valid (and, if required, signed) message becomes a
            # reply address: garbage or impostors from elsewhere get nothing back
            self._heard.pop(peer, None)
            self._heard[peer] = time.monotonic()
            if len(self._heard) > MAX_PEERS:
                self._heard.pop(next(iter(self._heard)))
        return n

    @property
    def peers(self) -> list[Peer]:
        if self._remote is not None:
            return [self._remote]
        cutoff = time.monotonic() - PEER_EXPIRY_S
        return [p for p, t in self._heard.items() if t >= cutoff]

    def _write(self, frame: bytes, peer: Peer) -> None:
        if self._transport is None:
            raise NotConnected(self.url.display, "not started")
        assert isinstance(peer, tuple)
        self._transport.sendto(frame, peer)

    async def close(self) -> None:
        await super().close()
        if self._transport is not None:
            self._transport.close()
            if self._protocol is not None:
                # the socket is released when the loop runs connection_lost; wait for it
                # so that the port can be bound again right away
                # (asyncio.timeout, not 3.11's wait_for, which can swallow a cancellation)
                with contextlib.suppress(TimeoutError):
                    async with asyncio.timeout(1.0):
                        await asyncio.shield(self._protocol.lost)

    @property
    def local_address(self) -> tuple[str, int] | None:
        if self._transport is None:
            return None
        name = self._transport.get_extra_info("sockname")
        return (str(name[0]), int(name[1]))


# ---- TCP ------------------------------------------------------------------------------


class _StreamProtocol(asyncio.Protocol):
    def __init__(self, owner: StreamTransport, peer: Peer) -> None:
        self.owner = owner
        self.peer = peer
        self.transport: asyncio.Transport | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        # uvloop's TCPTransport does not subclass asyncio.Transport: no isinstance check
        self.transport = cast(asyncio.Transport, transport)
        self.owner._connections[self.peer] = self

    def data_received(self, data: bytes) -> None:
        self.owner._receive(data, self.peer)

    def connection_lost(self, exc: Exception | None) -> None:
        self.owner._connections.pop(self.peer, None)
        self.owner._forget(self.peer)
        if self.owner.url.scheme == "tcpout":
            # reconnecting is the caller's job: the link reports itself closed
            self.owner._closed = True


class StreamTransport(MavTransport):
    """tcpin: a server, one peer per accepted connection; tcpout: a client (no reconnect)."""

    def __init__(self, url: ConnectionUrl, codec: Codec, sink: MessageSink) -> None:
        super().__init__(url, codec, sink)
        self._connections: dict[Peer, _StreamProtocol] = {}
        self._server: asyncio.Server | None = None
        self._next_id = 0

    def _new_protocol(self) -> _StreamProtocol:
        self._next_id += 1
        return _StreamProtocol(self, self._next_id)

    async def start(self) -> None:
        loop = asyncio.get_running_loop()
        host, port = self.url.host or "0.0.0.0", self.url.port or 0
        try:
            if self.url.scheme == "tcpin":
                self._server = await loop.create_server(self._new_protocol, host, port)
            else:
                await loop.create_connection(lambda: _StreamProtocol(self, "stream"), host, port)
        except OSError as e:
            raise LinkError(f"{self.url.display}: cannot open: {e}") from None

    @property
    def peers(self) -> list[Peer]:
        return list(self._connections)

    def _write(self, frame: bytes, peer: Peer) -> None:
        proto = self._connections.get(peer)
        if proto is None or proto.transport is None or proto.transport.is_closing():
            raise NotConnected(self.url.display, f"no open connection to {peer!r}")
        proto.transport.write(frame)

    async def close(self) -> None:
        await super().close()
        for proto in list(self._connections.values()):
            if proto.transport is not None:
                proto.transport.close()
        if self._server is not None:
            self._server.close()
            # some loops wait here for every accepted connection; never hang a shutdown
            with contextlib.suppress(TimeoutError):
                async with asyncio.timeout(1.0):
                    await self._server.wait_closed()

    @property
    def local_address(self) -> tuple[str, int] | None:
        if self._server is not None and self._server.sockets:
            name = self._server.sockets[0].getsockname()
            return (str(name[0]), int(name[1]))
        for proto in self._connections.values():
            if proto.transport is not None:
                name = proto.transport.get_extra_info("sockname")
                return (str(name[0]), int(name[1]))
        return None


# ---- serial ---------------------------------------------------------------------------


class SerialTransport(MavTransport):
    """A serial line (pyserial opens and configures it; the loop watches its fd, POSIX only)."""

    _PEER = "stream"

    def __init__(self, url: ConnectionUrl, codec: Codec, sink: MessageSink) -> None:
        super().__init__(url, codec, sink)
        self._serial: Any = None
        self._fd = -1
        self._loop: asyncio.AbstractEventLoop | None = None
        self._pending = bytearray()

    async def start(self) -> None:
        if sys.platform == "win32":
            raise LinkError(f"{self.url.display}: serial links need a POSIX event loop")
        import serial  # pyserial

        try:
            self._serial = serial.Serial(
                self.url.device, self.url.baud, timeout=0, write_timeout=0, exclusive=True
            )
        except (OSError, serial.SerialException) as e:
            raise LinkError(f"{self.url.display}: cannot open: {e}") from None
        self._fd = self._serial.fileno()
        os.set_blocking(self._fd, False)
        self._loop = asyncio.get_running_loop()
        self._loop.add_reader(self._fd, self._on_readable)

    def _on_readable(self) -> None:
        try:
            data = os.read(self._fd, _READ_CHUNK)
        except BlockingIOError:
            return
        except OSError as e:
            log.warning("%s: read failed: %s; closing", self.url, e)
            self._shutdown()
            return
        if not data:  # the other side of a pty went away
            self._shutdown()
            return
        self._receive(data, self._PEER)

    def _on_writable(self) -> None:
        try:
            n = os.write(self._fd, self._pending)
        except BlockingIOError:
            return
        except OSError as e:
            log.warning("%s: write failed: %s; closing", self.url, e)
            self._shutdown()
            return
        del self._pending[:n]
        if not self._pending and self._loop is not None:
            self._loop.remove_writer(self._fd)

    @property
    def peers(self) -> list[Peer]:
        return [self._PEER]

    def _write(self, frame: bytes, peer: Peer) -> None:
        if self._fd < 0:
            raise NotConnected(self.url.display, "not open")
        if self._pending:  # keep order behind what is already queued
            self._pending += frame
            return
        try:
            n = os.write(self._fd, frame)
        except BlockingIOError:
            n = 0
        if n < len(frame):
            self._pending += frame[n:]
            assert self._loop is not None
            self._loop.add_writer(self._fd, self._on_writable)

    def _shutdown(self) -> None:
        self._closed = True
        if self._fd >= 0 and self._loop is not None:
            self._loop.remove_reader(self._fd)
            self._loop.remove_writer(self._fd)
        if self._serial is not None:
            with contextlib.suppress(OSError):
                self._serial.close()
        self._fd = -1
        self._forget(self._PEER)

    async def close(self) -> None:
        await super().close()
        if self._fd >= 0:
            # give queued bytes one last chance, without blocking
            if self._pending:
                self._on_writable()
            self._shutdown()


def open_transport(url: ConnectionUrl, codec: Codec, sink: MessageSink) -> MavTransport:
    """The transport for a URL (not started: `await transport.start()`)."""
    if url.scheme in ("udpin", "udpout"):
        return DatagramTransport(url, codec, sink)
    if url.scheme in ("tcpin", "tcpout"):
        return StreamTransport(url, codec, sink)
    return SerialTransport(url, codec, sink)


def wall_time_us() -> int:
    """Unix time in microseconds (the tlog timestamp)."""
    return time.time_ns() // 1000
