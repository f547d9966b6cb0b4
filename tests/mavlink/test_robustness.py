"""Bad bytes on the wire: dropped, counted, and the link stays up."""

from __future__ import annotations

import asyncio
import time
from typing import Any

from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mav2

from guidance.mavlink.link import MavlinkLink
from guidance.mavlink.transport import Codec, RxCounters


def frame(msg: Any, sysid: int = 1) -> bytes:
    return bytes(msg.pack(mav2.MAVLink(None, sysid, 1)))


def heartbeat(sysid: int = 1) -> bytes:
    return frame(mav2.MAVLink_heartbeat_message(1, 12, 0, 0, 4, 3), sysid)


def bad_crc(data: bytes) -> bytes:
    b = bytearray(data)
    b[-1] ^= 0xFF
    return bytes(b)


def unknown_id(data: bytes, msg_id: int = 0xABCDE) -> bytes:
    """A well-formed MAVLink 2 frame of a message id no dialect knows."""
    b = bytearray(data)
    b[7], b[8], b[9] = msg_id & 0xFF, (msg_id >> 8) & 0xFF, msg_id >> 16
    return bytes(b)


async def settle(cond: Any, timeout_s: float = 2.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError("condition not reached")
        await asyncio.sleep(0.005)


async def test_bad_datagrams_are_counted_and_the_link_stays_up(make_peer: Any) -> None:
    async with MavlinkLink.open("udpin://127.0.0.1:0", heartbeat_hz=0) as link:
        got: list[str] = []
        link.add_handler(1, lambda m: got.append(m.get_type()))
        p = make_peer(1)
        await p.udp_to(link.local_address[1])
        hb = heartbeat()
        p.send_raw(b"\x00garbage, not mavlink at all\xff" * 3)  # no frame start
        p.send_raw(hb[:-4])  # truncated
        p.send_raw(bad_crc(hb))  # bad CRC
        p.send_raw(unknown_id(hb))  # unknown message id
        p.send_raw(b"\xfd")  # a lone start byte
        p.send_raw(b"junk" + hb + b"\xfd\x09")  # garbage around one good frame
        p.send_raw(hb)
        await settle(lambda: len(got) == 2)
        c = link.stats.counters
        await settle(lambda: c.truncated == 3)  # hb[:-4], the lone \xfd, the \xfd\x09 tail
        assert c.unknown_messages == 1
        assert c.bad_frames == 3  # the garbage run, the bad CRC, the "junk" prefix
        assert c.rx_messages == 2
        # every byte is accounted for: delivered in a message or counted bad
        assert c.bad_bytes == c.rx_bytes - 2 * len(hb)
        # still fully working
        assert await link.command_long(1, 1, 400, [1], timeout_s=0.2, retries=1) == 0


def test_a_truncated_datagram_does_not_eat_the_next_one() -> None:
    counters = RxCounters()
    dec = Codec(255, 190).decoder(counters)
    hb = heartbeat()
    assert dec.feed(hb[:5], datagram=True) == []
    out = dec.feed(hb, datagram=True)
    assert [m.get_type() for m in out] == ["HEARTBEAT"]
    assert counters.truncated == 1 and counters.bad_bytes == 5


def test_a_stream_frame_split_across_reads_is_reassembled() -> None:
    dec = Codec(255, 190).decoder(RxCounters())
    data = heartbeat() + frame(mav2.MAVLink_system_time_message(5, 6))
    out: list[Any] = []
    for i in range(0, len(data), 3):
        out += dec.feed(data[i : i + 3], datagram=False)
    assert [m.get_type() for m in out] == ["HEARTBEAT", "SYSTEM_TIME"]
    assert out[1].time_unix_usec == 5


@settings(max_examples=150, deadline=None)
@given(junk=st.binary(max_size=300), datagram=st.booleans())
def test_fuzz_never_raises_and_a_good_frame_after_junk_survives(
    junk: bytes, datagram: bool
) -> None:
    counters = RxCounters()
    dec = Codec(255, 190).decoder(counters)
    dec.feed(junk, datagram=datagram)
    # after a datagram boundary the parser starts clean; on a stream, a junk start byte may
    # claim up to 280 following bytes as one (bad) frame, so later copies are recovered
    out = dec.feed(heartbeat(3), datagram=datagram)
    if not datagram:
        out += dec.feed(heartbeat(3) * 15, datagram=False)
    assert any(m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 3 for m in out)
    assert counters.rx_bytes == len(junk) + len(heartbeat(3)) * (1 if datagram else 16)
