"""MavlinkLink over real loopback UDP against an independent peer (own pymavlink codec)."""

from __future__ import annotations

import asyncio
import time
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav2

from guidance.mavlink import (
    CommandRejected,
    CommandTimeout,
    LinkTimeout,
    NotConnected,
)
from guidance.mavlink.link import MavlinkLink

ARM = mav2.MAV_CMD_COMPONENT_ARM_DISARM


async def udpin_link(**kw: Any) -> MavlinkLink:
    link = MavlinkLink.open("udpin://127.0.0.1:0", **kw)
    await link.start()
    return link


async def settle(cond: Any, timeout_s: float = 2.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError("condition not reached")
        await asyncio.sleep(0.005)


async def test_demux_two_systems_on_one_udpin_port(make_peer: Any) -> None:
    link = await udpin_link(heartbeat_hz=50.0)
    port = link.local_address[1]
    got: dict[int, list[str]] = {1: [], 2: []}
    link.add_handler(1, lambda m: got[1].append(m.get_type()))
    link.add_handler(2, lambda m: got[2].append(m.get_type()))
    p1, p2 = make_peer(1), make_peer(2)
    await p1.udp_to(port)
    await p2.udp_to(port)
    p1.heartbeat()
    p2.heartbeat()
    p2.send(mav2.MAVLink_system_time_message(1, 2))
    await settle(lambda: len(got[1]) == 1 and len(got[2]) == 2)
    assert got == {1: ["HEARTBEAT"], 2: ["HEARTBEAT", "SYSTEM_TIME"]}
    assert link.systems() == [1, 2]
    # a message for system 2 goes only to system 2's address
    link.send(mav2.MAVLink_system_time_message(42, 0), 2)
    await p2.wait_for("SYSTEM_TIME")
    # GCS heartbeats go to every address heard, as system 255 / MAV_TYPE_GCS
    hb1 = await p1.wait_for("HEARTBEAT", 2)
    await p2.wait_for("HEARTBEAT", 2)
    assert p1.of_type("SYSTEM_TIME") == []
    assert hb1[0].type == mav2.MAV_TYPE_GCS and hb1[0].autopilot == mav2.MAV_AUTOPILOT_INVALID
    assert (hb1[0].get_srcSystem(), hb1[0].get_srcComponent()) == (255, 190)
    assert link.stats.systems[1].heartbeats == 1 and link.stats.systems[2].messages == 2
    assert set(link.stats.last_seen) == {1, 2}
    await link.close()


async def test_two_systems_behind_one_address_like_a_router(make_peer: Any) -> None:
    link = await udpin_link(heartbeat_hz=0)
    seen: list[int] = []
    link.on_new_system(lambda sid, m: seen.append(sid))
    router = make_peer(3)
    await router.udp_to(link.local_address[1])
    router.heartbeat()
    other = mav2.MAVLink(None, 4, 1)  # a second aircraft relayed through the same socket
    router.send_raw(
        mav2.MAVLink_heartbeat_message(1, 12, 0, 0, 4, 3).pack(other)  # fixed wing, PX4
    )
    await settle(lambda: len(seen) == 2)
    assert seen == [3, 4]
    assert list(link.stats.systems[3].peers) == list(link.stats.systems[4].peers)
    link.send(mav2.MAVLink_system_time_message(7, 0), 4)  # to the router's address
    await router.wait_for("SYSTEM_TIME")
    await link.close()


async def test_one_system_id_from_two_addresses_is_visible(
    make_peer: Any, caplog: pytest.LogCaptureFixture
) -> None:
    link = await udpin_link(heartbeat_hz=0)
    a, b = make_peer(6), make_peer(6)  # two aircraft configured with the same id
    await a.udp_to(link.local_address[1])
    await b.udp_to(link.local_address[1])
    a.heartbeat()
    await link.wait_for_system(6, timeout_s=1)
    b.heartbeat()
    await settle(lambda: link.stats.systems[6].heartbeats == 2)
    assert len(link.stats.systems[6].active_peers(1.0)) == 2
    assert link.stats.systems[6].active_peers(1.0, time.monotonic() + 5.0) == []
    assert any("system id 6" in r.getMessage() for r in caplog.records)
    await link.close()


async def test_new_system_callback_until_a_handler_is_added(make_peer: Any) -> None:
    link = await udpin_link(heartbeat_hz=0)
    new: list[tuple[int, str]] = []
    mine: list[str] = []
    link.on_new_system(lambda sid, m: new.append((sid, m.get_type())))
    p = make_peer(9)
    await p.udp_to(link.local_address[1])
    p.heartbeat()
    await settle(lambda: len(new) == 1)
    link.add_handler(9, mine.append)
    p.heartbeat()
    await settle(lambda: len(mine) == 1)
    assert new == [(9, "HEARTBEAT")]
    link.remove_handler(9, mine.append)
    p.heartbeat()
    await settle(lambda: len(new) == 2)
    await link.close()


async def test_a_raising_handler_does_not_stop_the_link(make_peer: Any) -> None:
    link = await udpin_link(heartbeat_hz=0)

    def boom(_m: Any) -> None:
        raise RuntimeError("handler bug")

    ok: list[Any] = []
    link.add_handler(5, boom)
    link.add_handler(5, ok.append)
    p = make_peer(5)
    await p.udp_to(link.local_address[1])
    p.heartbeat()
    p.heartbeat()
    await settle(lambda: len(ok) == 2)
    assert link.stats.handler_errors == 2
    await link.close()


async def heard_peer(make_peer: Any) -> tuple[MavlinkLink, Any]:
    """A udpin link and a peer (system 1) that has sent it a heartbeat."""
    link = await udpin_link(heartbeat_hz=0)
    p = make_peer(1)
    await p.udp_to(link.local_address[1])
    p.heartbeat()
    await link.wait_for_system(1, timeout_s=2)
    return link, p


async def test_command_retried_then_acked(make_peer: Any) -> None:
    link, p = await heard_peer(make_peer)
    p.policy = lambda m, i: None if i < 2 else mav2.MAV_RESULT_ACCEPTED  # lose two copies
    result = await link.command_long(1, 1, ARM, [1.0], timeout_s=0.25, retries=3)
    assert result == mav2.MAV_RESULT_ACCEPTED
    copies = p.of_type("COMMAND_LONG")
    assert [m.confirmation for m in copies] == [0, 1, 2]
    assert copies[0].param1 == 1.0 and copies[0].param7 == 0.0
    await link.close()


async def test_first_resend_after_the_short_wait_then_the_full_timeout(make_peer: Any) -> None:
    link, p = await heard_peer(make_peer)
    p.policy = lambda m, i: None  # never answers
    t0 = time.monotonic()
    with pytest.raises(CommandTimeout):
        await link.command_long(1, 1, ARM, [1.0], timeout_s=0.3, retries=2, first_timeout_s=0.05)
    elapsed = time.monotonic() - t0
    assert p.copies[ARM] == 3
    assert 0.05 + 2 * 0.3 <= elapsed < 3 * 0.3  # the first wait short, the others full
    with pytest.raises(ValueError, match="first_timeout_s"):
        await link.command_long(1, 1, ARM, [1.0], timeout_s=0.3, first_timeout_s=0.5)
    # an ACK of the first send that comes after its short wait is still taken
    loop = asyncio.get_running_loop()

    def late_ack(m: Any, i: int) -> None:
        if i == 0:
            ack = mav2.MAVLink_command_ack_message(
                ARM, mav2.MAV_RESULT_ACCEPTED, 0, 0, m.get_srcSystem(), m.get_srcComponent()
            )
            loop.call_later(0.1, p.send, ack)

    p.copies[ARM] = 0
    p.policy = late_ack
    result = await link.command_long(1, 1, ARM, [1.0], timeout_s=0.3, first_timeout_s=0.05)
    assert result == mav2.MAV_RESULT_ACCEPTED and p.copies[ARM] == 2  # resent once, meanwhile
    await link.close()


async def test_refusal_raises_command_rejected_with_names(make_peer: Any) -> None:
    link, p = await heard_peer(make_peer)
    p.policy = lambda m, i: mav2.MAV_RESULT_DENIED
    with pytest.raises(CommandRejected) as info:
        await link.command_long(1, 1, ARM, [1.0], timeout_s=0.5, retries=3)
    e = info.value
    assert (e.command, e.result, e.system_id) == (ARM, mav2.MAV_RESULT_DENIED, 1)
    assert "MAV_CMD_COMPONENT_ARM_DISARM" in str(e) and "MAV_RESULT_DENIED" in str(e)
    assert p.copies[ARM] == 1  # a refusal is not retried
    await link.close()


@pytest.mark.parametrize("retries", [0, 2])
async def test_timeout_after_exactly_the_configured_retries(make_peer: Any, retries: int) -> None:
    link, p = await heard_peer(make_peer)
    p.policy = lambda m, i: None  # never answers
    t0 = time.monotonic()
    with pytest.raises(CommandTimeout) as info:
        await link.command_long(1, 1, ARM, [1.0], timeout_s=0.08, retries=retries)
    elapsed = time.monotonic() - t0
    await asyncio.sleep(0.15)  # nothing more is sent after the error
    assert p.copies[ARM] == 1 + retries
    assert elapsed >= 0.08 * (1 + retries)
    e = info.value
    assert (e.command, e.system_id, e.attempts) == (ARM, 1, 1 + retries)
    assert "udpin://127.0.0.1:0" in str(e) and "MAV_CMD_COMPONENT_ARM_DISARM" in str(e)
    await link.close()


async def test_in_progress_keeps_waiting_without_resending(make_peer: Any) -> None:
    link, p = await heard_peer(make_peer)

    def policy(m: Any, i: int) -> int:
        async def later() -> None:
            await asyncio.sleep(0.1)
            p.send(mav2.MAVLink_command_ack_message(m.command, 0, 100, 0, 255, 190))

        asyncio.get_running_loop().create_task(later())
        return mav2.MAV_RESULT_IN_PROGRESS

    p.policy = policy
    result = await link.command_long(1, 1, mav2.MAV_CMD_NAV_TAKEOFF, [], timeout_s=0.4, retries=3)
    assert result == mav2.MAV_RESULT_ACCEPTED
    assert p.copies[mav2.MAV_CMD_NAV_TAKEOFF] == 1
    # IN_PROGRESS and then silence: a timeout, still without resending
    p.policy = lambda m, i: mav2.MAV_RESULT_IN_PROGRESS
    with pytest.raises(CommandTimeout):
        await link.command_long(1, 1, mav2.MAV_CMD_NAV_LAND, [], timeout_s=0.05, retries=3)
    assert p.copies[mav2.MAV_CMD_NAV_LAND] == 1
    await link.close()


async def test_ack_for_another_gcs_or_command_is_ignored(make_peer: Any) -> None:
    link, p = await heard_peer(make_peer)

    def policy(m: Any, i: int) -> int | None:
        # an ACK of another command, then one addressed to GCS 254: neither is ours
        p.send(mav2.MAVLink_command_ack_message(mav2.MAV_CMD_NAV_LAND, 0, 0, 0, 255, 190))
        p.send(mav2.MAVLink_command_ack_message(m.command, 0, 0, 0, 254, 190))
        return None if i == 0 else mav2.MAV_RESULT_ACCEPTED

    p.policy = policy
    assert await link.command_long(1, 1, ARM, [1], timeout_s=0.25, retries=2) == 0
    assert p.copies[ARM] == 2
    await link.close()


async def test_command_int_fields(make_peer: Any) -> None:
    link, p = await heard_peer(make_peer)
    cmd = 43000  # MAV_CMD_GUIDED_CHANGE_SPEED (ardupilotmega)
    res = await link.command_int(
        1, 1, mav2.MAV_FRAME_GLOBAL, cmd, (0.0, 7.5, 0.0, 0.0, 473977420, 85455940, 538.0),
        timeout_s=0.5, retries=1,
    )  # fmt: skip
    assert res == 0
    (m,) = p.of_type("COMMAND_INT")
    assert (m.command, m.frame, m.param2, m.x, m.y, m.z) == (
        cmd, mav2.MAV_FRAME_GLOBAL, 7.5, 473977420, 85455940, 538.0
    )  # fmt: skip
    with pytest.raises(ValueError, match="ints"):
        await link.command_int(1, 1, 0, cmd, (0, 0, 0, 0, 1.5, 2, 0))
    with pytest.raises(CommandRejected, match="MAV_CMD_GUIDED_CHANGE_SPEED"):
        p.policy = lambda m, i: mav2.MAV_RESULT_UNSUPPORTED
        await link.command_int(1, 1, 0, cmd, (0, 7.5), timeout_s=0.2, retries=0)
    await link.close()


async def test_command_int_first_resend_after_the_short_wait(make_peer: Any) -> None:
    link, p = await heard_peer(make_peer)
    p.policy = lambda m, i: None  # never answers
    reposition = mav2.MAV_CMD_DO_REPOSITION
    params = (-1.0, 1.0, 0.0, 0.0, 473977420, 85455940, 538.0)
    t0 = time.monotonic()
    with pytest.raises(CommandTimeout):
        await link.command_int(
            1, 1, mav2.MAV_FRAME_GLOBAL, reposition, params, timeout_s=0.3, retries=2,
            first_timeout_s=0.05,
        )  # fmt: skip
    elapsed = time.monotonic() - t0
    assert p.copies[reposition] == 3
    assert 0.05 + 2 * 0.3 <= elapsed < 3 * 0.3  # the first wait short, the others full
    with pytest.raises(ValueError, match="first_timeout_s"):
        await link.command_int(1, 1, 0, reposition, params, timeout_s=0.3, first_timeout_s=0.5)
    await link.close()


async def test_concurrent_commands_to_two_systems(make_peer: Any) -> None:
    link = await udpin_link(heartbeat_hz=0)
    peers = [make_peer(i) for i in (1, 2, 3)]
    for p in peers:
        await p.udp_to(link.local_address[1])
        p.heartbeat()
    await settle(lambda: len(link.systems()) == 3)
    peers[1].policy = lambda m, i: mav2.MAV_RESULT_FAILED
    results = await asyncio.gather(
        *(link.command_long(p.system_id, 1, ARM, [1], timeout_s=0.2, retries=1) for p in peers),
        return_exceptions=True,
    )
    assert results[0] == 0 and results[2] == 0
    assert isinstance(results[1], CommandRejected) and results[1].system_id == 2
    await link.close()


async def test_same_command_twice_at_once_is_serialised(make_peer: Any) -> None:
    link, p = await heard_peer(make_peer)
    # ACKs carry no request id: two ARMs in flight could not be told apart, so the second
    # goes out only once the first is answered
    r = await asyncio.gather(
        link.command_long(1, 1, ARM, [1], timeout_s=0.5, retries=0),
        link.command_long(1, 1, ARM, [0], timeout_s=0.5, retries=0),
    )
    assert r == [0, 0]
    assert [m.param1 for m in p.of_type("COMMAND_LONG")] == [1.0, 0.0]
    await link.close()


async def test_set_message_interval(make_peer: Any) -> None:
    link, p = await heard_peer(make_peer)
    link.set_message_interval(1, mav2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 50.0)
    (m,) = await p.wait_for("COMMAND_LONG")
    assert m.command == mav2.MAV_CMD_SET_MESSAGE_INTERVAL
    assert (m.param1, m.param2) == (mav2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 20000.0)
    assert (m.target_system, m.target_component) == (1, 1)
    p.policy = lambda m, i: 0
    r = await link.request_message_interval(1, mav2.MAVLINK_MSG_ID_ATTITUDE, 0.0, timeout_s=0.2)
    assert r == 0
    assert p.of_type("COMMAND_LONG")[-1].param2 == -1.0  # 0 Hz = disable
    with pytest.raises(ValueError, match="rate_hz"):
        link.set_message_interval(1, 33, -1.0)
    await link.close()


async def test_timesync_answered_and_measured(make_peer: Any) -> None:
    link, p = await heard_peer(make_peer)
    # the vehicle asks (tc1 = 0): the link answers with its clock and echoes ts1
    before = time.monotonic_ns()
    p.send(mav2.MAVLink_timesync_message(0, 123456789))
    (ans,) = await p.wait_for("TIMESYNC")
    assert ans.ts1 == 123456789 and ans.tc1 >= before
    # the link asks: a vehicle whose clock runs 5 s ahead
    p.answer_timesync = lambda m: time.monotonic_ns() + 5_000_000_000
    sample = await link.measure_timesync(1, timeout_s=1.0)
    assert 0 <= sample.rtt_ns < 200_000_000
    assert abs(sample.offset_ns - 5_000_000_000) <= sample.rtt_ns
    p.answer_timesync = None
    with pytest.raises(LinkTimeout, match="TIMESYNC"):
        await link.measure_timesync(1, timeout_s=0.05)
    await link.close()


async def test_not_connected_and_timeouts_name_the_url() -> None:
    link = MavlinkLink.open("udpin://127.0.0.1:0", heartbeat_hz=0)
    msg = mav2.MAVLink_system_time_message(1, 2)
    with pytest.raises(NotConnected, match="not open"):
        link.send(msg)
    async with link:
        with pytest.raises(NotConnected, match="never been heard"):
            link.send(msg, 7)
        with pytest.raises(NotConnected, match="no peer"):
            link.send(msg)
        with pytest.raises(NotConnected):
            await link.command_long(7, 1, ARM, [1], timeout_s=0.05, retries=0)
        with pytest.raises(LinkTimeout) as info:
            await link.wait_for_system(timeout_s=0.05)
        assert info.value.url == "udpin://127.0.0.1:0" and info.value.seconds == 0.05
        assert "udpin://127.0.0.1:0" in str(info.value) and "0.05 s" in str(info.value)
    assert not link.connected
    with pytest.raises(NotConnected):
        link.send(msg)


async def test_udpout_sends_heartbeats_first_and_hears_replies(make_peer: Any) -> None:
    sim = make_peer(1)
    port = await sim.udp_listen()
    async with MavlinkLink.open(f"udpout://127.0.0.1:{port}", heartbeat_hz=50.0) as link:
        # the sim learns of the GCS from its heartbeat, then talks back
        await sim.wait_for("HEARTBEAT", 2)
        sim.heartbeat()
        assert await link.wait_for_system(1, timeout_s=2) == 1
        assert await link.command_long(1, 1, ARM, [1], timeout_s=0.2, retries=1) == 0


async def test_udpout_to_a_closed_port_does_not_break_the_link() -> None:
    import socket

    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()  # nobody listens: ICMP port unreachable comes back
    async with MavlinkLink.open(f"udpout://127.0.0.1:{port}", heartbeat_hz=100.0) as link:
        await asyncio.sleep(0.1)
        assert link.connected
        assert link.stats.tx_messages >= 3


async def test_close_fails_what_is_waiting_at_once(make_peer: Any) -> None:
    link, p = await heard_peer(make_peer)
    p.policy = lambda m, i: None
    cmd = asyncio.create_task(link.command_long(1, 1, ARM, [1], timeout_s=5.0, retries=3))
    msg = asyncio.create_task(link.wait_message(1, "ATTITUDE", timeout_s=5.0))
    await p.wait_for("COMMAND_LONG")
    t0 = time.monotonic()
    await link.close()
    for task in (cmd, msg):
        with pytest.raises(NotConnected, match="closed"):
            await task
    assert time.monotonic() - t0 < 0.5


async def test_ipv6_and_host_names(make_peer: Any) -> None:
    async with MavlinkLink.open("udpin://[::1]:0", heartbeat_hz=50) as link:
        p = make_peer(1)
        await p.udp_to(link.local_address[1], host="::1")
        p.heartbeat()
        assert await link.wait_for_system(1, timeout_s=2) == 1
        await p.wait_for("HEARTBEAT")
    sim = make_peer(2)
    port = await sim.udp_listen()
    async with MavlinkLink.open(f"udpout:localhost:{port}", heartbeat_hz=50):
        await sim.wait_for("HEARTBEAT")


async def test_reopen_after_close(make_peer: Any) -> None:
    link = MavlinkLink.open("udpin://127.0.0.1:0", heartbeat_hz=0)
    async with link:
        port = link.local_address[1]
    link = MavlinkLink.open(f"udpin://127.0.0.1:{port}", heartbeat_hz=0)
    async with link:
        p = make_peer(1)
        await p.udp_to(port)
        p.heartbeat()
        await link.wait_for_system(1, timeout_s=1)
    async with link:  # the same object, entered again
        p.heartbeat()
        await link.wait_message(1, "HEARTBEAT", timeout_s=1)
    assert link.stats.systems[1].heartbeats == 2


async def test_wait_for_system_returns_at_once_for_a_fresh_heartbeat(make_peer: Any) -> None:
    async with MavlinkLink.open("udpin://127.0.0.1:0", heartbeat_hz=0) as link:
        p = make_peer(1)
        await p.udp_to(link.local_address[1])
        p.heartbeat()
        await link.wait_for_system(1, timeout_s=1)
        t0 = time.monotonic()
        assert await link.wait_for_system(None, timeout_s=1) == 1  # no new heartbeat needed
        # far below the 1 s timeout: answered from the heartbeat already seen, not a new one
        assert time.monotonic() - t0 < 0.5
        await asyncio.sleep(0.06)
        with pytest.raises(LinkTimeout):  # the last one is older than timeout_s now
            await link.wait_for_system(1, timeout_s=0.05)


def test_runs_on_uvloop(peer_class: Any) -> None:
    import uvloop

    async def scenario() -> tuple[int, int]:
        link = await udpin_link(heartbeat_hz=20.0)
        p = peer_class(1)
        await p.udp_to(link.local_address[1])
        p.heartbeat()
        await link.wait_for_system(1, timeout_s=2)
        p.policy = lambda m, i: None if i == 0 else 0
        r = await link.command_long(1, 1, ARM, [1], timeout_s=0.25, retries=2)
        await p.wait_for("HEARTBEAT")
        await link.close()
        p.close()
        return r, p.copies[ARM]

    with asyncio.Runner(loop_factory=uvloop.new_event_loop) as runner:
        assert type(runner.get_loop()).__module__.startswith("uvloop")
        assert runner.run(scenario()) == (0, 2)


# ---- cancellation racing an answer (issue 4: `guidance fly` hung after SIGTERM) ----------
# Python 3.11's asyncio.wait_for returns the result, and swallows the cancellation, when the
# awaited future completes in the same loop iteration as the cancel. A task cancelled just as
# its answer arrived then ran on: the service's TIMESYNC loop kept looping after its cancel
# and `guidance fly` waited for it forever. Each test below cancels the waiting task from
# the link's own receive callback, right after the answer was delivered (the exact race).


def cancel_on(link: MavlinkLink, sysid: int, msg_type: str, task: list[asyncio.Task[Any]]) -> None:
    def handler(m: Any) -> None:
        if m.get_type() == msg_type and task and not task[0].done():
            task[0].cancel()

    link.add_handler(sysid, handler)


async def test_timesync_measurement_cancelled_as_its_answer_arrives_is_cancelled(
    make_peer: Any,
) -> None:
    link, p = await heard_peer(make_peer)
    p.answer_timesync = lambda m: time.monotonic_ns()
    task: list[asyncio.Task[Any]] = []
    cancel_on(link, 1, "TIMESYNC", task)
    task.append(asyncio.create_task(link.measure_timesync(1, timeout_s=2.0)))
    with pytest.raises(asyncio.CancelledError):
        await task[0]
    await link.close()


async def test_command_cancelled_as_its_ack_arrives_is_cancelled(make_peer: Any) -> None:
    link, p = await heard_peer(make_peer)
    p.policy = lambda m, i: 0  # ACCEPTED at once
    task: list[asyncio.Task[Any]] = []
    cancel_on(link, 1, "COMMAND_ACK", task)
    task.append(
        asyncio.create_task(
            link.command_long(1, 1, mav2.MAV_CMD_DO_SET_MODE, (1, 4, 3), timeout_s=2.0)
        )
    )
    with pytest.raises(asyncio.CancelledError):
        await task[0]
    await link.close()


async def test_message_wait_cancelled_as_the_message_arrives_is_cancelled(
    make_peer: Any,
) -> None:
    link, p = await heard_peer(make_peer)
    task: list[asyncio.Task[Any]] = []
    cancel_on(link, 1, "PARAM_VALUE", task)
    task.append(asyncio.create_task(link.wait_message(1, "PARAM_VALUE", 2.0)))
    await asyncio.sleep(0.01)
    p.send(mav2.MAVLink_param_value_message(b"NAV_LOITER_RAD", 2.0, 9, 1, 0))
    with pytest.raises(asyncio.CancelledError):
        await task[0]
    await link.close()
