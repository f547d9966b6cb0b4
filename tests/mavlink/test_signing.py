"""MAVLink 2 signing: keys, a signed link against signed peers (ours and mavutil), rejections."""

from __future__ import annotations

import asyncio
import hashlib
import threading
import time
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav2

from guidance.mavlink import SigningError
from guidance.mavlink.link import MavlinkLink
from guidance.mavlink.signing import SigningConfig, load_key, now_timestamp

KEY = bytes(range(32))
OTHER_KEY = bytes(range(1, 33))


def test_load_key_forms(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    raw = tmp_path / "raw.key"
    raw.write_bytes(KEY)
    hexf = tmp_path / "hex.key"
    hexf.write_text(KEY.hex() + "\n")
    phrase = tmp_path / "phrase.key"
    phrase.write_text("correct horse battery staple\n")
    assert load_key(key_file=raw) == KEY
    assert load_key(key_file=hexf) == KEY
    # MAVProxy: `signing setup PASSPHRASE` -> sha256(passphrase)
    assert load_key(key_file=phrase) == hashlib.sha256(b"correct horse battery staple").digest()
    monkeypatch.setenv("LTM_KEY", KEY.hex().upper())
    assert load_key(key_env="LTM_KEY") == KEY
    monkeypatch.setenv("LTM_KEY", "hunter2")
    assert load_key(key_env="LTM_KEY") == hashlib.sha256(b"hunter2").digest()
    cfg = SigningConfig.load(key_file=str(raw), link_id=3)
    assert cfg.key == KEY and cfg.link_id == 3
    assert KEY.hex() not in repr(cfg)  # the key does not leak into logs


def test_load_key_errors_name_the_source(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("LTM_NO_SUCH_KEY", raising=False)
    with pytest.raises(SigningError, match="environment variable LTM_NO_SUCH_KEY: not set"):
        load_key(key_env="LTM_NO_SUCH_KEY")
    monkeypatch.setenv("LTM_EMPTY", "  ")
    with pytest.raises(SigningError, match="LTM_EMPTY: empty"):
        load_key(key_env="LTM_EMPTY")
    missing = tmp_path / "nope.key"
    with pytest.raises(SigningError, match=r"nope\.key"):
        load_key(key_file=missing)
    binary = tmp_path / "bin.key"
    binary.write_bytes(b"\xff\xfe" * 20)
    with pytest.raises(SigningError, match="neither"):
        load_key(key_file=binary)
    with pytest.raises(SigningError, match="exactly one"):
        load_key()
    with pytest.raises(SigningError, match="32 bytes"):
        SigningConfig(b"short")
    with pytest.raises(SigningError, match="link_id"):
        SigningConfig(KEY, link_id=256)


def test_timestamp_is_10us_since_2015() -> None:
    expected = (time.time() - 1420070400) * 100_000
    assert abs(now_timestamp() - expected) < 100_000  # within a second


async def settle(cond: Any, timeout_s: float = 2.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError("condition not reached")
        await asyncio.sleep(0.005)


async def test_signed_link_talks_to_signed_peer_and_rejects_others(make_peer: Any) -> None:
    cfg = SigningConfig(KEY, link_id=1)
    async with MavlinkLink.open("udpin://127.0.0.1:0", signing=cfg, heartbeat_hz=50) as link:
        got: list[Any] = []
        link.add_handler(1, got.append)
        link.add_handler(66, got.append)
        port = link.local_address[1]
        good = make_peer(1, key=KEY, link_id=0)
        await good.udp_to(port)
        good.heartbeat()
        await settle(lambda: len(got) == 1)
        assert got[0].get_signed()
        # a signed command round trip
        assert await link.command_long(1, 1, 400, [1], timeout_s=0.2, retries=1) == 0
        cmd = good.of_type("COMMAND_LONG")[0]
        assert cmd.get_signed()  # the peer's decoder verified our signature
        hb = await good.wait_for("HEARTBEAT")
        assert hb[0].get_signed() and hb[0]._link_id == 1

        # an unsigned impostor on the same port, and one with the wrong key
        unsigned = make_peer(66)
        await unsigned.udp_to(port)
        wrong = make_peer(66, key=OTHER_KEY)
        await wrong.udp_to(port)
        for _ in range(3):
            unsigned.heartbeat()
            unsigned.send(mav2.MAVLink_command_ack_message(400, 0, 0, 0, 255, 190))
        wrong.heartbeat()
        await settle(lambda: link.stats.unsigned_rejected == 6)
        await settle(lambda: link.stats.signature_failures == 1)
        assert [m.get_srcSystem() for m in got] == [1, 1]  # heartbeat + ack only
        assert 66 not in link.systems()
        # impostors do not become reply addresses: our 50 Hz heartbeats go to the good peer
        n_good = len(good.of_type("HEARTBEAT"))
        await asyncio.sleep(0.1)
        assert len(good.of_type("HEARTBEAT")) > n_good
        assert unsigned.received == [] and wrong.received == []


async def test_a_replayed_signed_frame_is_rejected_from_any_address(make_peer: Any) -> None:
    cfg = SigningConfig(KEY)
    async with MavlinkLink.open("udpin://127.0.0.1:0", signing=cfg, heartbeat_hz=0) as link:
        got: list[Any] = []
        link.add_handler(1, got.append)
        good = make_peer(1, key=KEY)
        await good.udp_to(link.local_address[1])
        captured = good.frame(mav2.MAVLink_system_time_message(1, 2))
        good.send_raw(captured)
        await settle(lambda: len(got) == 1)
        good.send_raw(captured)  # the same frame again, same address
        replayer = make_peer(99)
        await replayer.udp_to(link.local_address[1])
        replayer.send_raw(captured)  # and from another address
        await settle(lambda: link.stats.signature_failures == 2)
        assert len(got) == 1


async def test_unsigned_link_ignores_nothing_and_signs_nothing(make_peer: Any) -> None:
    async with MavlinkLink.open("udpin://127.0.0.1:0", heartbeat_hz=50) as link:
        # the peer signs and accepts unsigned; the link has no key and accepts signed frames
        p = make_peer(1, key=KEY, require_signed=False)
        await p.udp_to(link.local_address[1])
        p.heartbeat()
        await link.wait_for_system(1, timeout_s=2)
        (hb, *_) = await p.wait_for("HEARTBEAT")
        assert not hb.get_signed()
        assert link.stats.signature_failures == 0 and link.stats.unsigned_rejected == 0


async def test_allow_unsigned_ids(make_peer: Any) -> None:
    cfg = SigningConfig(KEY, allow_unsigned_ids=frozenset({mav2.MAVLINK_MSG_ID_RADIO_STATUS}))
    async with MavlinkLink.open("udpin://127.0.0.1:0", signing=cfg, heartbeat_hz=0) as link:
        got: list[str] = []
        link.on_new_system(lambda sid, m: got.append(m.get_type()))
        radio = make_peer(51)
        await radio.udp_to(link.local_address[1])
        radio.heartbeat()
        radio.send(mav2.MAVLink_radio_status_message(200, 190, 80, 50, 40, 0, 0))
        await settle(lambda: got == ["RADIO_STATUS"] and link.stats.unsigned_rejected == 1)


def test_signed_link_against_mavutil_peer(mavutil2: Any) -> None:
    """Interop: pymavlink mavutil with setup_signing as the vehicle."""

    async def scenario() -> tuple[int, bool, int]:
        cfg = SigningConfig(KEY, link_id=2)
        async with MavlinkLink.open("udpin://127.0.0.1:0", signing=cfg, heartbeat_hz=20) as link:
            port = link.local_address[1]
            stop = threading.Event()
            seen_signed: list[bool] = []

            def vehicle() -> None:
                m = mavutil2.mavlink_connection(
                    f"udpout:127.0.0.1:{port}", source_system=8, source_component=1
                )
                m.setup_signing(KEY, sign_outgoing=True, link_id=0)
                next_hb = 0.0
                while not stop.is_set():
                    if time.monotonic() >= next_hb:  # 10 Hz: a flood would fill the socket
                        m.mav.heartbeat_send(1, 3, 0, 0, 4)
                        next_hb = time.monotonic() + 0.1
                    msg = m.recv_match(type=["COMMAND_LONG", "HEARTBEAT"], timeout=0.05)
                    if msg is not None and msg.get_type() == "COMMAND_LONG":
                        seen_signed.append(msg.get_signed())
                        m.mav.command_ack_send(msg.command, 0)
                m.close()

            th = threading.Thread(target=vehicle, daemon=True)
            th.start()
            try:
                await link.wait_for_system(8, timeout_s=3)
                r = await link.command_long(8, 1, 400, [1], timeout_s=0.3, retries=3)
            finally:
                stop.set()
                await asyncio.to_thread(th.join, 2)
            return r, all(seen_signed) and bool(seen_signed), link.stats.signature_failures

    assert asyncio.run(scenario()) == (0, True, 0)
