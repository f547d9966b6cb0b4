"""A small autopilot-side MAVLink peer on real loopback sockets, with its own pymavlink codec.

It is a second, independent MAVLink endpoint (not a mock of the link): it binds or dials real
UDP/TCP sockets or a pty, decodes with its own `MAVLink` object, and answers commands by a
policy the test sets. Interop tests also use pymavlink's mavutil as the peer.
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections.abc import Callable
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav2

CommandPolicy = Callable[[Any, int], "int | None"]  # (msg, copy index) -> MAV_RESULT or drop


class VehiclePeer:
    """An autopilot stand-in: heartbeats, COMMAND_ACK by policy, records what it hears."""

    def __init__(
        self,
        system_id: int,
        component_id: int = 1,
        *,
        key: bytes | None = None,
        link_id: int = 0,
        sign: bool = True,
        require_signed: bool = True,
    ) -> None:
        self.system_id = system_id
        self.enc = mav2.MAVLink(None, system_id, component_id)
        self.dec = mav2.MAVLink(None, system_id, component_id)
        self.dec.robust_parsing = True
        if key is not None:
            for m in (self.enc, self.dec):
                m.signing.secret_key = key
                m.signing.link_id = link_id
                m.signing.timestamp = int((time.time() - 1420070400) * 100_000)
            self.enc.signing.sign_outgoing = sign
            if not require_signed:
                self.dec.signing.allow_unsigned_callback = lambda _mav, _id: True
        self.received: list[Any] = []
        self.bad: list[Any] = []
        self.policy: CommandPolicy = lambda _m, _i: 0
        self.copies: dict[int, int] = {}  # command id -> copies received
        self._writer: Callable[[bytes], None] | None = None
        self.answer_timesync: Callable[[Any], int] | None = None
        self.arrived = asyncio.Event()

    # ---- codec ------------------------------------------------------------------------
    def frame(self, msg: Any) -> bytes:
        buf: bytes = msg.pack(self.enc)
        self.enc.seq = (self.enc.seq + 1) % 256
        return buf

    def send(self, msg: Any) -> None:
        assert self._writer is not None
        self._writer(self.frame(msg))

    def send_raw(self, data: bytes) -> None:
        assert self._writer is not None
        self._writer(data)

    def heartbeat(self) -> None:
        self.send(
            mav2.MAVLink_heartbeat_message(
                mav2.MAV_TYPE_FIXED_WING, mav2.MAV_AUTOPILOT_PX4, 0, 0, mav2.MAV_STATE_ACTIVE, 3
            )
        )

    def feed(self, data: bytes) -> None:
        for m in self.dec.parse_buffer(data) or ():
            if m.get_type() == "BAD_DATA":
                self.bad.append(m)
                continue
            self.received.append(m)
            self.arrived.set()
            t = m.get_type()
            if t in ("COMMAND_LONG", "COMMAND_INT") and m.target_system == self.system_id:
                i = self.copies.get(m.command, 0)
                self.copies[m.command] = i + 1
                result = self.policy(m, i)
                if result is not None:
                    self.send(
                        mav2.MAVLink_command_ack_message(
                            m.command, result, 0, 0, m.get_srcSystem(), m.get_srcComponent()
                        )
                    )
            elif t == "TIMESYNC" and m.tc1 == 0 and self.answer_timesync is not None:
                self.send(mav2.MAVLink_timesync_message(self.answer_timesync(m), m.ts1))

    def of_type(self, t: str) -> list[Any]:
        return [m for m in self.received if m.get_type() == t]

    async def wait_for(self, t: str, n: int = 1, timeout_s: float = 2.0) -> list[Any]:
        deadline = time.monotonic() + timeout_s
        while len(self.of_type(t)) < n:
            if time.monotonic() > deadline:
                raise AssertionError(f"peer {self.system_id}: {n} x {t} not received")
            self.arrived.clear()
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self.arrived.wait(), max(0.0, deadline - time.monotonic()))
        return self.of_type(t)

    # ---- sockets ------------------------------------------------------------------------
    async def udp_to(self, port: int, host: str = "127.0.0.1") -> None:
        """Send to (host, port) from an ephemeral socket, as PX4 SITL does to a GCS."""
        loop = asyncio.get_running_loop()
        peer = self

        class P(asyncio.DatagramProtocol):
            def datagram_received(self, data: bytes, addr: Any) -> None:
                peer.feed(data)

        t, _ = await loop.create_datagram_endpoint(P, remote_addr=(host, port))
        self._transport: asyncio.BaseTransport = t
        self._writer = lambda b: t.sendto(b)

    async def udp_listen(self) -> int:
        """Bind a port and answer whoever wrote last (the sim side of a udpout link)."""
        loop = asyncio.get_running_loop()
        peer = self
        last: list[Any] = []

        class P(asyncio.DatagramProtocol):
            def datagram_received(self, data: bytes, addr: Any) -> None:
                if not last:
                    last.append(addr)
                last[0] = addr
                peer.feed(data)

        t, _ = await loop.create_datagram_endpoint(P, local_addr=("127.0.0.1", 0))
        self._transport = t
        self._writer = lambda b: t.sendto(b, last[0])
        return int(t.get_extra_info("sockname")[1])

    async def tcp_connect(self, port: int) -> None:
        reader, writer = await asyncio.open_connection("127.0.0.1", port)
        self._stream_writer = writer
        self._writer = writer.write
        self._reader_task = asyncio.create_task(self._read(reader))

    async def tcp_serve(self) -> int:
        got = asyncio.Event()

        async def on_conn(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
            self._stream_writer = writer
            self._writer = writer.write
            got.set()
            await self._read(reader)

        self._server = await asyncio.start_server(on_conn, "127.0.0.1", 0)
        self.connected = got
        return int(self._server.sockets[0].getsockname()[1])

    async def _read(self, reader: asyncio.StreamReader) -> None:
        while True:
            data = await reader.read(4096)
            if not data:
                return
            self.feed(data)

    def close(self) -> None:
        t = getattr(self, "_transport", None)
        if t is not None:
            t.close()
        w = getattr(self, "_stream_writer", None)
        if w is not None:
            w.close()
        task = getattr(self, "_reader_task", None)
        if task is not None:
            task.cancel()
        s = getattr(self, "_server", None)
        if s is not None:
            s.close()


@pytest.fixture
def mavutil2(monkeypatch: pytest.MonkeyPatch) -> Any:
    """pymavlink's mavutil speaking MAVLink 2 (it picks v1 unless MAVLINK20 is set: global
    state chosen by an environment variable, set here and restored after the test)."""
    from pymavlink import mavutil

    monkeypatch.setenv("MAVLINK20", "1")
    mavutil.set_dialect("ardupilotmega")
    yield mavutil
    monkeypatch.delenv("MAVLINK20")
    mavutil.set_dialect("ardupilotmega")


@pytest.fixture
def peer_class() -> type[VehiclePeer]:
    return VehiclePeer


@pytest.fixture
async def make_peer() -> Any:
    peers: list[VehiclePeer] = []

    def make(system_id: int, **kw: Any) -> VehiclePeer:
        p = VehiclePeer(system_id, **kw)
        peers.append(p)
        return p

    yield make
    for p in peers:
        p.close()
    await asyncio.sleep(0)
