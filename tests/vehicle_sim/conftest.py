"""A minimal asyncio GCS over a real UDP socket and a real pymavlink codec, for the sim tests."""

from __future__ import annotations

import asyncio
import contextlib
import socket
from collections.abc import AsyncIterator, Callable
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav_apm
from pymavlink.dialects.v20 import common as mav_common

from vehicle_sim.server import SimServer


def free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = int(s.getsockname()[1])
    s.close()
    return port


class Gcs(asyncio.DatagramProtocol):
    """Listens on a port (the service's udpin role), answers the aircraft that talks to it."""

    def __init__(self, dialect: Any = mav_apm, sysid: int = 255, key: bytes | None = None) -> None:
        self.mav = dialect.MAVLink(None, srcSystem=sysid, srcComponent=190)
        if key is not None:
            self.mav.signing.secret_key = key
            self.mav.signing.sign_outgoing = True
        self.queue: asyncio.Queue[Any] = asyncio.Queue()
        self.remote: tuple[str, int] | None = None
        self.transport: asyncio.DatagramTransport | None = None
        self.counts: dict[str, int] = {}

    def connection_made(self, transport: Any) -> None:
        self.transport = transport

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self.remote = addr
        for m in self.mav.parse_buffer(data) or []:
            t = m.get_type()
            self.counts[t] = self.counts.get(t, 0) + 1
            self.queue.put_nowait(m)

    def send(self, msg: Any) -> None:
        assert self.transport is not None and self.remote is not None
        self.transport.sendto(msg.pack(self.mav), self.remote)

    def send_raw(self, data: bytes) -> None:
        assert self.transport is not None and self.remote is not None
        self.transport.sendto(data, self.remote)

    async def wait(
        self, mtype: str, timeout: float = 3.0, pred: Callable[[Any], bool] | None = None
    ) -> Any:
        async def loop() -> Any:
            while True:
                m = await self.queue.get()
                if m.get_type() == mtype and (pred is None or pred(m)):
                    return m

        return await asyncio.wait_for(loop(), timeout)

    def drain(self) -> None:
        while not self.queue.empty():
            self.queue.get_nowait()

    async def command_long(self, cmd: int, *params: float, target: int = 1) -> int:
        p = list(params) + [0.0] * (7 - len(params))
        self.drain()
        self.send(mav_common.MAVLink_command_long_message(target, 1, cmd, 0, *p))
        ack = await self.wait("COMMAND_ACK", pred=lambda m: m.command == cmd)
        return int(ack.result)

    async def command_int(
        self, cmd: int, *params: float, frame: int = 0, x: int = 0, y: int = 0, z: float = 0.0
    ) -> int:
        p = list(params) + [0.0] * (4 - len(params))
        self.drain()
        self.send(mav_common.MAVLink_command_int_message(1, 1, frame, cmd, 0, 0, *p, x, y, z))
        ack = await self.wait("COMMAND_ACK", pred=lambda m: m.command == cmd)
        return int(ack.result)


@contextlib.asynccontextmanager
async def sim_and_gcs(
    flavour: str = "px4",
    speed: float = 10.0,
    key: bytes | None = None,
    gcs_key: bytes | None = None,
    **kwargs: Any,
) -> AsyncIterator[tuple[SimServer, Gcs]]:
    port = free_udp_port()
    loop = asyncio.get_running_loop()
    dialect = mav_apm if flavour == "ardupilot" else mav_common
    gcs = Gcs(dialect, key=gcs_key)
    transport, _ = await loop.create_datagram_endpoint(lambda: gcs, local_addr=("127.0.0.1", port))
    sim = SimServer.from_count(1, flavour, port, speed=speed, signing_key=key, **kwargs)  # type: ignore[arg-type]
    await sim.start()
    try:
        await gcs.wait("HEARTBEAT", timeout=5.0)
        yield sim, gcs
    finally:
        await sim.stop()
        transport.close()


@pytest.fixture
def anyio_backend() -> str:
    return "asyncio"
