"""TCP (in/out), serial over a pty pair, tlogs read back by mavutil, mavutil as a UDP peer."""

from __future__ import annotations

import asyncio
import os
import threading
import time
import tty
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav2

from guidance.mavlink import LinkError, NotConnected
from guidance.mavlink.link import MavlinkLink
from guidance.mavlink.tlog import TlogWriter


async def settle(cond: Any, timeout_s: float = 2.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError("condition not reached")
        await asyncio.sleep(0.005)


async def test_tcpin_serves_two_clients(make_peer: Any) -> None:
    async with MavlinkLink.open("tcpin://127.0.0.1:0", heartbeat_hz=50) as link:
        port = link.local_address[1]
        a, b = make_peer(1), make_peer(2)
        await a.tcp_connect(port)
        await b.tcp_connect(port)
        a.heartbeat()
        b.heartbeat()
        await settle(lambda: set(link.systems()) == {1, 2})
        assert await link.command_long(2, 1, 400, [1], timeout_s=0.3, retries=1) == 0
        assert b.copies[400] >= 1 and a.copies == {}  # only system 2's connection got it
        await a.wait_for("HEARTBEAT", 2)
        # a client leaving does not take the server down; the other still works
        a.close()
        await asyncio.sleep(0.05)
        with pytest.raises(NotConnected):
            link.send(mav2.MAVLink_system_time_message(1, 1), 1)
        assert await link.command_long(2, 1, 400, [1], timeout_s=0.3, retries=1) == 0


async def test_tcpout_client_and_loss_of_the_server(make_peer: Any) -> None:
    sim = make_peer(1)
    port = await sim.tcp_serve()
    async with MavlinkLink.open(f"tcp:127.0.0.1:{port}", heartbeat_hz=50) as link:
        await asyncio.wait_for(sim.connected.wait(), 2)
        await sim.wait_for("HEARTBEAT")
        sim.heartbeat()
        assert await link.wait_for_system(1, timeout_s=2) == 1
        assert await link.command_long(1, 1, 400, [1], timeout_s=0.3, retries=1) == 0
        sim.close()  # the server goes away: the link reports it, the caller reconnects
        await settle(lambda: not link.connected)
        with pytest.raises(NotConnected):
            link.send(mav2.MAVLink_system_time_message(1, 1))
        # the server comes back on the same port; the caller re-enters the same link
        sim2 = make_peer(1)
        writers: list[asyncio.StreamWriter] = []

        async def serve(r: asyncio.StreamReader, w: asyncio.StreamWriter) -> None:
            writers.append(w)
            await sim2._read(r)

        server = await asyncio.start_server(serve, "127.0.0.1", port)
        try:
            await link.start()
            assert link.connected
            link.send(mav2.MAVLink_system_time_message(9, 9))
            await sim2.wait_for("SYSTEM_TIME")
            await sim2.wait_for("HEARTBEAT")  # the heartbeat loop carried on
        finally:
            for w in writers:
                w.close()
            server.close()
            await server.wait_closed()


async def test_tcpout_to_nothing_is_a_link_error_naming_the_url() -> None:
    import socket

    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    with pytest.raises(LinkError, match=f"tcpout://127.0.0.1:{port}: cannot open"):
        async with MavlinkLink.open(f"tcpout://127.0.0.1:{port}"):
            pass
    # named as the user wrote it, with the canonical form
    with pytest.raises(LinkError) as info:
        async with MavlinkLink.open(f"tcp:127.0.0.1:{port}"):
            pass
    assert f"tcp:127.0.0.1:{port} (= tcpout://127.0.0.1:{port}): cannot open" in str(info.value)


async def test_serial_over_a_pty_pair() -> None:
    master, slave = os.openpty()
    tty.setraw(master)
    name = os.ttyname(slave)
    loop = asyncio.get_running_loop()
    # the "autopilot" end: its own codec on the pty master
    enc = mav2.MAVLink(None, 1, 1)
    dec = mav2.MAVLink(None, 1, 1)
    dec.robust_parsing = True
    heard: list[Any] = []

    def on_master() -> None:
        for m in dec.parse_buffer(os.read(master, 4096)) or ():
            heard.append(m)
            if m.get_type() == "COMMAND_LONG":
                os.write(master, mav2.MAVLink_command_ack_message(m.command, 0).pack(enc))

    loop.add_reader(master, on_master)
    try:
        async with MavlinkLink.open(f"{name},57600", heartbeat_hz=50) as link:
            assert link.url.scheme == "serial" and link.url.device == name
            # three frames in one write, then one split in two writes
            hb = mav2.MAVLink_heartbeat_message(1, 12, 0, 0, 4, 3)
            burst = b"".join(hb.pack(enc) for _ in range(3))
            os.write(master, burst)
            st = mav2.MAVLink_system_time_message(11, 22).pack(enc)
            os.write(master, st[:7])
            await asyncio.sleep(0.02)
            os.write(master, st[7:])
            await settle(lambda: link.stats.systems.get(1, None) is not None)
            await settle(lambda: link.stats.systems[1].messages == 4)
            assert link.stats.systems[1].heartbeats == 3
            assert await link.command_long(1, 1, 400, [1], timeout_s=0.3, retries=1) == 0
            await settle(lambda: any(m.get_type() == "HEARTBEAT" for m in heard))
            assert heard[0].get_srcSystem() == 255
    finally:
        loop.remove_reader(master)
        os.close(master)
        os.close(slave)


async def test_serial_device_missing_is_a_link_error() -> None:
    with pytest.raises(LinkError, match="serial:///dev/ttyNOPE9:57600: cannot open"):
        async with MavlinkLink.open("serial:///dev/ttyNOPE9:57600"):
            pass


async def test_tlog_has_every_message_and_mavutil_reads_it(
    tmp_path: Path, make_peer: Any, mavutil2: Any
) -> None:
    path = tmp_path / "logs" / "uav1.tlog"
    with TlogWriter(path) as tlog:
        async with MavlinkLink.open("udpin://127.0.0.1:0", tlog=tlog, heartbeat_hz=50) as link:
            p = make_peer(1)
            await p.udp_to(link.local_address[1])
            for i in range(5):
                p.send(mav2.MAVLink_system_time_message(i, i))
            p.heartbeat()
            await link.wait_for_system(1, timeout_s=2)
            await link.command_long(1, 1, 400, [1], timeout_s=0.3, retries=1)
            await p.wait_for("HEARTBEAT")
            p.send_raw(b"garbage that is not logged")
            await asyncio.sleep(0.02)
        # flushed as it goes: readable before the writer is closed
        expected = link.stats.rx_messages + link.stats.tx_messages
        assert tlog.records == expected and path.stat().st_size == tlog.bytes
    log = mavutil2.mavlink_connection(str(path))
    types: list[str] = []
    stamps: list[float] = []
    while (m := log.recv_msg()) is not None:
        if m.get_type() != "BAD_DATA":
            types.append(m.get_type())
            stamps.append(m._timestamp)
    log.close()
    assert len(types) == expected
    assert types.count("SYSTEM_TIME") == 5 and "COMMAND_LONG" in types and "COMMAND_ACK" in types
    assert types.count("HEARTBEAT") >= 2  # theirs and ours
    assert stamps == sorted(stamps) and abs(stamps[-1] - time.time()) < 30


def test_tlog_after_close_is_quiet(tmp_path: Path) -> None:
    t = TlogWriter(tmp_path / "a.tlog")
    t.write(b"\xfe\x00", 1)
    t.close()
    t.write(b"\xfe\x00", 2)
    assert t.records == 1 and (tmp_path / "a.tlog").read_bytes() == bytes(7) + b"\x01\xfe\x00"


def test_mavutil_vehicle_heartbeat_and_ack_over_udp(mavutil2: Any) -> None:
    """Interop with pymavlink's mavutil as the autopilot side, in a thread."""

    async def scenario() -> dict[str, Any]:
        async with MavlinkLink.open("udpin://127.0.0.1:0", heartbeat_hz=20) as link:
            port = link.local_address[1]
            stop = threading.Event()
            out: dict[str, Any] = {"gcs_heartbeats": [], "confirmations": []}

            def vehicle() -> None:
                m = mavutil2.mavlink_connection(
                    f"udpout:127.0.0.1:{port}", source_system=3, source_component=1
                )
                next_hb = 0.0
                while not stop.is_set():
                    if time.monotonic() >= next_hb:  # 10 Hz: a flood would fill the socket
                        m.mav.heartbeat_send(1, 3, 0, 0, 4)  # fixed wing, ArduPilot
                        next_hb = time.monotonic() + 0.1
                    msg = m.recv_match(type=["COMMAND_LONG", "HEARTBEAT"], timeout=0.05)
                    if msg is None:
                        continue
                    if msg.get_type() == "HEARTBEAT":
                        out["gcs_heartbeats"].append((msg.get_srcSystem(), msg.type))
                    else:
                        out["confirmations"].append(msg.confirmation)
                        if msg.confirmation >= 1:  # drop the first copy
                            m.mav.command_ack_send(msg.command, 4)  # MAV_RESULT_FAILED
                m.close()

            th = threading.Thread(target=vehicle, daemon=True)
            th.start()
            try:
                out["sysid"] = await link.wait_for_system(timeout_s=3)
                try:
                    # generous: the vehicle thread competes for the GIL with this loop
                    await link.command_long(3, 1, 400, [1], timeout_s=1.0, retries=2)
                except Exception as e:
                    out["error"] = e
                await asyncio.sleep(0.2)
            finally:
                stop.set()
                await asyncio.to_thread(th.join, 2)
            return out

    out = asyncio.run(scenario())
    assert out["sysid"] == 3
    assert out["confirmations"] == [0, 1]
    assert "MAV_RESULT_FAILED" in str(out["error"])
    assert (255, mav2.MAV_TYPE_GCS) in out["gcs_heartbeats"]


def test_tcp_and_serial_on_uvloop(peer_class: Any) -> None:
    import uvloop

    async def scenario() -> tuple[int, int]:
        async with MavlinkLink.open("tcpin://127.0.0.1:0", heartbeat_hz=20) as link:
            p = peer_class(1)
            await p.tcp_connect(link.local_address[1])
            p.heartbeat()
            await link.wait_for_system(1, timeout_s=2)
            r_tcp = await link.command_long(1, 1, 400, [1], timeout_s=0.5, retries=1)
            p.close()
        master, slave = os.openpty()
        tty.setraw(master)
        enc = mav2.MAVLink(None, 2, 1)
        try:
            async with MavlinkLink.open(f"serial://{os.ttyname(slave)}:115200") as link:
                os.write(master, mav2.MAVLink_heartbeat_message(1, 3, 0, 0, 4, 3).pack(enc))
                sid = await link.wait_for_system(2, timeout_s=2)
        finally:
            os.close(master)
            os.close(slave)
        return r_tcp, sid

    with asyncio.Runner(loop_factory=uvloop.new_event_loop) as runner:
        assert runner.run(scenario()) == (0, 2)
