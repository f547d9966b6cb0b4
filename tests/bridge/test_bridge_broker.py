"""MqttBridge against a real broker: rates, ordering, retention, will, commands, outages."""

from __future__ import annotations

import asyncio
import os
import signal
import statistics
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from guidance.bridge import BrokerAuthError, BrokerUnavailable, MqttBridge, MqttConfig, schema
from guidance.bridge.schema import (
    AckMessage,
    EventMessage,
    MetricsMessage,
    StateMessage,
    StatusMessage,
)
from guidance.events import OperatorCommand

pytestmark = pytest.mark.broker

ALL = ["state", "events", "metrics", "status", "cmd/ack"]


def topics(prefix: str) -> list[str]:
    return [f"{prefix}/{t}" for t in ALL]


async def feed_states(bridge: MqttBridge, producer, hz: float, seconds: float) -> None:  # type: ignore[no-untyped-def]
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        bridge.on_state(producer.snapshot())
        await asyncio.sleep(1.0 / hz)


async def test_state_is_published_at_the_configured_rate(
    broker, prefix, make_config, subscriber, producer
) -> None:
    cfg = make_config(broker, prefix, state_rate_hz=10.0)
    async with subscriber(broker, topics(prefix)) as sub, MqttBridge(cfg) as bridge:
        await feed_states(bridge, producer, hz=50.0, seconds=2.0)
        await asyncio.sleep(0.2)
        stats = bridge.stats()
    states = [r for r in sub.received if r.topic.endswith("/state")]
    # count over the middle window (1.5 s) so start-up and shutdown do not count
    t0 = states[0].t + 0.25
    window = [r for r in states if t0 <= r.t < t0 + 1.5]
    assert 12 <= len(window) <= 18, len(window)  # 10 Hz +- 20 %
    for r in states:
        msg = StateMessage.model_validate(r.body)
        assert len(msg.aircraft) == 3
    last = StateMessage.model_validate(states[-1].body)
    assert last.tick > 80  # the latest snapshot, not a queue of old ones
    assert last.aircraft[0].distance_to_target_m is None  # NaN goes out as null
    assert stats.states_superseded > stats.states_published  # 50 Hz in, 10 Hz out
    # online status first, retained
    status = StatusMessage.model_validate(sub.on("status")[0])
    assert status.status == "online"


async def test_events_arrive_in_order_with_qos1(
    broker, prefix, make_config, subscriber, producer
) -> None:
    cfg = make_config(broker, prefix)
    async with subscriber(broker, topics(prefix)) as sub, MqttBridge(cfg) as bridge:
        for k in range(300):
            bridge.on_event(producer.event(k))
            if k % 50 == 0:
                await asyncio.sleep(0)
        await sub.wait_for(lambda: len(sub.on("events")) >= 300)
    events = [EventMessage.model_validate(b) for b in sub.on("events")]
    assert [e.seq for e in events] == list(range(1, 301))
    assert [e.detail for e in events] == [f"event {k}" for k in range(300)]
    assert all(r.retain is False for r in sub.received if r.topic.endswith("/events"))


async def test_metrics_are_retained_for_a_late_subscriber(
    broker, prefix, make_config, subscriber
) -> None:
    cfg = make_config(broker, prefix, mission_name="fig8")
    metrics = {"arrival_t_s": 41.5, "contacts": 0, "per_aircraft": {"u1": [1.0, float("inf")]}}
    async with MqttBridge(cfg) as bridge:
        bridge.on_metrics(metrics)
    # the bridge is gone: a subscriber arriving now gets the retained metrics and 'offline'
    async with subscriber(broker, topics(prefix)) as sub:
        await sub.wait_for(lambda: len(sub.on("metrics")) == 1 and len(sub.on("status")) == 1)
    got = next(r for r in sub.received if r.topic.endswith("/metrics"))
    assert got.retain
    m = MetricsMessage.model_validate(got.body)
    assert m.mission == "fig8"
    assert m.metrics == {"arrival_t_s": 41.5, "contacts": 0, "per_aircraft": {"u1": [1.0, None]}}
    assert StatusMessage.model_validate(sub.on("status")[0]).status == "offline"


BRIDGE_PROCESS = textwrap.dedent(
    """
    import asyncio, sys
    from guidance.bridge import MqttBridge, MqttConfig

    async def main():
        cfg = MqttConfig.from_fields(sys.argv[1], topic_prefix=sys.argv[2])
        async with MqttBridge(cfg):
            print("ready", flush=True)
            await asyncio.sleep(60)

    asyncio.run(main())
    """
)


async def test_last_will_marks_offline_when_the_bridge_process_dies(
    broker, prefix, subscriber
) -> None:
    async with subscriber(broker, [f"{prefix}/status"]) as sub:
        proc = subprocess.Popen(
            [sys.executable, "-c", BRIDGE_PROCESS, broker.url, prefix],
            stdout=subprocess.PIPE,
            env={**os.environ, "PYTHONPATH": str(Path(__file__).parents[2])},
        )
        try:
            assert proc.stdout is not None
            line = await asyncio.wait_for(asyncio.to_thread(proc.stdout.readline), 10.0)
            assert line.strip() == b"ready"
            await sub.wait_for(lambda: [b["status"] for b in sub.on("status")] == ["online"])
            proc.send_signal(signal.SIGKILL)  # no DISCONNECT: the broker must send the will
            proc.wait(5.0)
            await sub.wait_for(lambda: len(sub.on("status")) == 2, timeout=5.0)
        finally:
            if proc.poll() is None:
                proc.kill()
            proc.wait()
            if proc.stdout is not None:
                proc.stdout.close()
    last = StatusMessage.model_validate(sub.on("status")[-1])
    assert last.status == "offline"


def _cmd(cid: str, command: str, **args: object) -> bytes:
    import json

    return json.dumps({"schema_version": 1, "command_id": cid, "command": command, **args}).encode()


async def test_malformed_commands_are_refused_with_a_reason(
    broker, prefix, make_config, subscriber
) -> None:
    import aiomqtt

    queue: asyncio.Queue[OperatorCommand] = asyncio.Queue()
    cfg = make_config(broker, prefix, max_payload_bytes=1024)
    bad: list[tuple[bytes, str]] = [
        (b"pause please", "not JSON"),
        (b'{"schema_version": 2, "command_id": "c2", "command": "pause"}', "schema_version"),
        (_cmd("c3", "set_target", x_m="far", y_m=1.0), "x_m"),
        (_cmd("c4", "barrel_roll"), "unknown command 'barrel_roll'"),
        (_cmd("c5", "set_target", x_m=1.0, y_m=2.0, pad="x" * 2000), "payload too large"),
        (_cmd("c6", "add_obstacle", id="o9", x_m=1.0, y_m=2.0, radius_m=-1.0), "radius_m"),
        (b"[1, 2]", "JSON object"),
    ]
    async with aiomqtt.Client("127.0.0.1", broker.port) as op:
        # a retained command would act again on every reconnection of the bridge: one left
        # on the broker before the bridge starts is refused when the broker replays it
        await op.publish(f"{prefix}/cmd", _cmd("ret-1", "pause"), qos=1, retain=True)
        async with (
            subscriber(broker, [f"{prefix}/cmd/ack"]) as sub,
            MqttBridge(cfg, queue) as bridge,
        ):
            await sub.wait_for(lambda: len(sub.on("ack")) >= 1)
            # clear the retained one; the empty payload is no command (no ack)
            await op.publish(f"{prefix}/cmd", b"", qos=1, retain=True)
            for payload, _ in bad:
                await op.publish(f"{prefix}/cmd", payload, qos=1)
            await sub.wait_for(lambda: len(sub.on("ack")) >= len(bad) + 1)
            # a valid command reaches the queue; the service's answer is acked with its id
            await op.publish(f"{prefix}/cmd", _cmd("ok-1", "set_target", x_m=300, y_m=-20.5))
            cmd = await asyncio.wait_for(queue.get(), 5.0)
            assert cmd == OperatorCommand("ok-1", "set_target", {"x_m": 300.0, "y_m": -20.5})
            bridge.on_command_result(cmd, True, "target set")
            # the same id again is refused (an operator's retry must not act twice)
            await op.publish(f"{prefix}/cmd", _cmd("ok-1", "pause"), qos=1)
            await sub.wait_for(lambda: len(sub.on("ack")) >= len(bad) + 3)
            stats = bridge.stats()
    acks = [AckMessage.model_validate(r.body) for r in sub.received if r.topic.endswith("/cmd/ack")]
    assert acks[0].stage == "validation" and "retained" in acks[0].reason
    refused = acks[1 : len(bad) + 1]
    for ack, (_, expect) in zip(refused, bad, strict=True):
        assert not ack.accepted and ack.stage == "validation"
        assert expect in ack.reason, (expect, ack.reason)
    assert [a.command_id for a in refused] == [None, "c2", "c3", "c4", None, "c6", None]
    assert queue.empty()  # none of them reached the service
    service_ack = next(a for a in acks if a.stage == "service")
    assert (service_ack.command_id, service_ack.accepted, service_ack.reason) == (
        "ok-1",
        True,
        "target set",
    )
    reasons = [a.reason for a in acks[len(bad) + 1 :] if a.stage == "validation"]
    assert reasons == ["duplicate command_id: already received"]
    assert stats.commands_forwarded == 1
    assert stats.commands_refused == len(bad) + 2  # + the retained one, + the duplicate


async def test_command_queue_full_is_refused(broker, prefix, make_config, subscriber) -> None:
    import aiomqtt

    queue: asyncio.Queue[OperatorCommand] = asyncio.Queue(maxsize=1)
    cfg = make_config(broker, prefix)
    async with (
        subscriber(broker, [f"{prefix}/cmd/ack"]) as sub,
        MqttBridge(cfg, queue),
        aiomqtt.Client("127.0.0.1", broker.port) as op,
    ):
        await op.publish(f"{prefix}/cmd", _cmd("a", "pause"), qos=1)
        await op.publish(f"{prefix}/cmd", _cmd("b", "resume"), qos=1)
        await sub.wait_for(lambda: len(sub.on("ack")) >= 1)
    ack = AckMessage.model_validate(sub.on("ack")[0])
    assert (ack.command_id, ack.accepted) == ("b", False)
    assert "queue is full" in ack.reason
    assert queue.get_nowait().command_id == "a"


async def test_events_of_a_broker_outage_arrive_after_restart_in_order(
    own_broker, prefix, make_config, subscriber, producer
) -> None:
    if own_broker.kind != "mosquitto":
        pytest.skip("amqtt keeps no subscriber sessions across a restart; needs mosquitto")
    cfg = make_config(own_broker, prefix)
    durations: list[float] = []
    sent = 0
    async with subscriber(own_broker, [f"{prefix}/events"], persistent=True) as sub:
        await asyncio.sleep(1.2)  # let the broker's autosave record the persistent session
        async with MqttBridge(cfg) as bridge:
            for _ in range(20):
                bridge.on_event(producer.event(sent))
                sent += 1
                await asyncio.sleep(0.01)
            await sub.wait_for(lambda: len(sub.on("events")) >= 20)
            # SIGTERM: mosquitto saves its database, so the subscriber's session and its
            # queue survive (a SIGKILL can lose what it acknowledged but had not saved:
            # a broker property, not the bridge's)
            own_broker.stop(signal.SIGTERM)
            await asyncio.sleep(0.2)
            for _ in range(200):  # raised while the broker is down
                t0 = time.perf_counter()
                bridge.on_event(producer.event(sent))
                bridge.on_state(producer.snapshot())
                durations.append(time.perf_counter() - t0)
                sent += 1
                await asyncio.sleep(0.002)
            assert not bridge.stats().connected
            assert bridge.stats().buffered >= 200
            own_broker.start()
            for _ in range(20):
                bridge.on_event(producer.event(sent))
                sent += 1
                await asyncio.sleep(0.01)
            await sub.wait_for(lambda: len({b["seq"] for b in sub.on("events")}) >= sent, 10.0)
            stats = bridge.stats()
    seqs = [b["seq"] for b in sub.on("events")]
    first_seen = list(dict.fromkeys(seqs))  # QoS 1 is at least once: drop repeats by seq
    assert first_seen == list(range(1, sent + 1))
    assert stats.connects == 2 and stats.disconnects == 1 and stats.dropped == 0
    # the producer never waited for the broker: a call is a buffer append (microseconds), so
    # even the median under a loaded CI machine stays far below one network round trip. The
    # tail is a property of the machine's scheduler, measured by bench/bench_mqtt.py, not here
    # (a 1.3 ms p99 on a loaded 2-core runner failed a 500 us bound here once).
    assert statistics.median(durations) < 200e-6, statistics.median(durations)


async def test_outbox_overflow_is_counted_and_reported(
    own_broker, prefix, make_config, subscriber, producer
) -> None:
    if own_broker.kind != "mosquitto":
        pytest.skip("amqtt keeps no subscriber sessions across a restart; needs mosquitto")
    cfg = make_config(own_broker, prefix, event_buffer=50)
    async with subscriber(own_broker, [f"{prefix}/events"], persistent=True) as sub:
        await asyncio.sleep(1.2)
        async with MqttBridge(cfg) as bridge:
            own_broker.stop(signal.SIGTERM)
            await asyncio.sleep(0.2)
            for k in range(80):
                bridge.on_event(producer.event(k))
            assert bridge.stats().dropped == 30
            own_broker.start()
            await sub.wait_for(lambda: len(sub.on("events")) >= 51, 10.0)
            stats = bridge.stats()
    events = [EventMessage.model_validate(b) for b in sub.on("events")]
    assert events[0].kind == "events_dropped" and events[0].dropped == 30
    assert "seq 1..30" in events[0].detail
    assert [e.seq for e in events[1:]] == list(range(31, 81))
    assert stats.dropped == 30


async def test_unreachable_broker_is_a_clear_error_at_start(prefix, free_port) -> None:
    url = f"mqtt://127.0.0.1:{free_port()}"
    cfg = MqttConfig.from_fields(url, topic_prefix=prefix, connect_timeout_s=0.5)
    bridge = MqttBridge(cfg)
    t0 = time.monotonic()
    with pytest.raises(BrokerUnavailable) as err:
        await bridge.start()
    assert time.monotonic() - t0 < 3.0
    assert url in str(err.value)
    await bridge.stop()  # nothing left running


async def test_password_auth_and_wrong_password(tmp_path, prefix, broker_class, subscriber) -> None:
    if broker_class.kind_available() != "mosquitto":
        pytest.skip("password files are mosquitto's (mosquitto_passwd)")
    b = broker_class(tmp_path / "auth", passwords={"gcs": "s3cret", "viewer": "v1ew"})
    b.start()
    try:
        env = {"MQTT_PW": "s3cret", "BAD_PW": "guess"}
        good = MqttConfig.from_fields(
            b.url, topic_prefix=prefix, username="gcs", password_env="MQTT_PW", environ=env
        )
        async with (
            subscriber(b, [f"{prefix}/status"], username="viewer", password="v1ew") as sub,
            MqttBridge(good) as bridge,
        ):
            assert bridge.stats().connected
            await sub.wait_for(lambda: len(sub.on("status")) >= 1)
        assert sub.on("status")[0]["status"] == "online"
        bad = MqttConfig.from_fields(
            b.url, topic_prefix=prefix, username="gcs", password_env="BAD_PW", environ=env
        )
        bridge = MqttBridge(bad)
        t0 = time.monotonic()
        with pytest.raises(BrokerAuthError) as err:
            await bridge.start()
        assert time.monotonic() - t0 < 2.0  # one attempt, not a retry loop
        assert b.url in str(err.value)
        assert "password" in str(err.value)
        await bridge.stop()
        # also when the caller tolerates a missing broker (`guidance fly` does): refused
        # credentials are a configuration error, never retried in the background
        with pytest.raises(BrokerAuthError):
            await MqttBridge(bad).start(require_broker=False)
        anonymous = MqttConfig.from_fields(b.url, topic_prefix=prefix)
        with pytest.raises(BrokerAuthError):
            await MqttBridge(anonymous).start()
    finally:
        b.stop()


async def test_start_twice_is_an_error(broker, prefix, make_config) -> None:
    async with MqttBridge(make_config(broker, prefix)) as bridge:
        with pytest.raises(RuntimeError):
            await bridge.start()


async def test_without_require_broker_the_bridge_waits_for_a_late_broker(
    tmp_path, prefix, broker_class, subscriber, producer
) -> None:
    b = broker_class(tmp_path / "late")  # not started yet
    cfg = MqttConfig.from_fields(
        b.url, topic_prefix=prefix, backoff_initial_s=0.05, backoff_max_s=0.2
    )
    bridge = MqttBridge(cfg)
    t0 = time.monotonic()
    await bridge.start(require_broker=False)  # one failed attempt, then background retries
    assert time.monotonic() - t0 < 2.0 and not bridge.stats().connected
    for k in range(5):
        bridge.on_event(producer.event(k))
    b.start()
    try:
        async with subscriber(b, [f"{prefix}/events"]) as sub:
            # the subscriber may arrive after the flush: only the count of retries is asserted
            deadline = time.monotonic() + 5.0
            while not bridge.stats().connected and time.monotonic() < deadline:
                await asyncio.sleep(0.05)
            assert bridge.stats().connected
            bridge.on_event(producer.event(5))
            await sub.wait_for(lambda: any(e["seq"] == 6 for e in sub.on("events")))
        await bridge.stop()
        assert bridge.stats().events_published == 6
    finally:
        b.stop()


# paho-mqtt 2.2 leaves the SSLSocket of a failed TLS handshake for the garbage collector
# (its _create_socket does not close it); that warning is paho's, not ours
@pytest.mark.filterwarnings("ignore::ResourceWarning")
@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
async def test_mqtts_with_a_ca_file(tmp_path, prefix, broker_class, tls_files, subscriber) -> None:
    if broker_class.kind_available() != "mosquitto":
        pytest.skip("the TLS listener is mosquitto's")
    ca = tls_files[0]
    b = broker_class(tmp_path / "tls", tls=tls_files)
    b.start()
    try:
        assert b.url.startswith("mqtts://localhost:")
        cfg = MqttConfig.from_fields(b.url, topic_prefix=prefix, ca_file=ca)
        async with subscriber(b, [f"{prefix}/status"]) as sub, MqttBridge(cfg) as bridge:
            assert bridge.stats().connected
            await sub.wait_for(lambda: len(sub.on("status")) >= 1)
        assert sub.on("status")[0]["status"] == "online"
        # without the CA the broker's certificate is not trusted: a clear error at start
        untrusted = MqttConfig.from_fields(b.url, topic_prefix=prefix, connect_timeout_s=0.5)
        with pytest.raises(BrokerUnavailable) as err:
            await MqttBridge(untrusted).start()
        assert "certificate" in str(err.value).lower() and b.url in str(err.value)
    finally:
        b.stop()


async def test_stop_while_away_makes_a_last_attempt_to_deliver(
    own_broker, prefix, make_config, subscriber, producer
) -> None:
    if own_broker.kind != "mosquitto":
        pytest.skip("amqtt keeps no subscriber sessions across a restart; needs mosquitto")
    cfg = make_config(own_broker, prefix, backoff_initial_s=2.0, backoff_max_s=2.0)
    async with subscriber(own_broker, [f"{prefix}/events"], persistent=True) as sub:
        await asyncio.sleep(1.2)
        bridge = MqttBridge(cfg)
        await bridge.start()
        await asyncio.to_thread(own_broker.stop, signal.SIGTERM)
        await asyncio.sleep(0.3)
        for k in range(3):
            bridge.on_event(producer.event(k))
        await asyncio.to_thread(own_broker.start)
        # the back-off (2 s) has not run out: only stop()'s last attempt can deliver them
        await bridge.stop(timeout_s=3.0)
        await sub.wait_for(lambda: len(sub.on("events")) >= 3, 5.0)
    assert [b["seq"] for b in sub.on("events")] == [1, 2, 3]
    assert bridge.stats().connects == 2


async def _publisher_waiting(bridge: MqttBridge) -> None:
    # the publisher is parked on its event, waiting for a snapshot (private, but what makes
    # the order below deterministic: the writer task starts after start() has returned)
    while not bridge._want_state:
        await asyncio.sleep(0.01)


async def test_a_due_state_is_encoded_after_the_tick_in_slices(
    broker, prefix, make_config, subscriber, monkeypatch
) -> None:
    """A state falls due in on_state (inside the service's tick); its encoding starts once
    the tick has returned, and a callback that became ready meanwhile (a tick falling due)
    runs between its slices."""
    from tests.bridge.conftest import Producer

    order: list[str] = []
    encode = schema.encode_aircraft

    def spy(aircraft):  # type: ignore[no-untyped-def]
        order.append(f"slice of {len(aircraft)}")
        return encode(aircraft)

    monkeypatch.setattr(schema, "encode_aircraft", spy)
    snap = Producer(60).snapshot()
    loop = asyncio.get_running_loop()
    cfg = make_config(broker, prefix, state_rate_hz=5.0)
    async with subscriber(broker, [f"{prefix}/state"]) as sub, MqttBridge(cfg) as bridge:
        await _publisher_waiting(bridge)
        order.append("tick start")
        bridge.on_state(snap)
        loop.call_soon(order.append, "next callback")
        order.append("tick end")
        await sub.wait_for(lambda: len(sub.on("state")) == 1)
    assert order == [
        "tick start",
        "tick end",
        "slice of 25",
        "next callback",
        "slice of 25",
        "slice of 10",
    ]
    msg = StateMessage.model_validate(sub.on("state")[0])
    assert msg.tick == snap.tick
    assert [a.id for a in msg.aircraft] == [a.id for a in snap.aircraft]


async def test_an_early_snapshot_goes_out_when_no_later_one_comes(
    broker, prefix, make_config, subscriber, producer
) -> None:
    """States go out from on_state when due; a snapshot that came before its due time and
    was not superseded is published by the bridge's timer (the service stopped ticking)."""
    # 2 Hz: the second snapshot must come before the next state is due, half a period
    # (0.25 s) after the first went out, to be early; at 10 Hz (50 ms) the broker's round
    # trip of the first under a loaded full-suite run took longer (the second went out at
    # once, 0.133 s after the first, as on time)
    period = 0.5
    cfg = make_config(broker, prefix, state_rate_hz=1.0 / period)
    async with subscriber(broker, [f"{prefix}/state"]) as sub, MqttBridge(cfg) as bridge:
        await _publisher_waiting(bridge)
        first = producer.snapshot()
        handed = time.time()  # the publisher, waiting, decides to send the first after this
        bridge.on_state(first)  # due at once
        await sub.wait_for(lambda: len(sub.on("state")) == 1)
        last = producer.snapshot()
        early = time.time() - handed
        bridge.on_state(last)  # early: the next state is due half a period after the first
        await sub.wait_for(lambda: len(sub.on("state")) == 2)
        stats = bridge.stats()
    a, b = (StateMessage.model_validate(m) for m in sub.on("state"))
    assert (a.tick, b.tick) == (first.tick, last.tick)
    assert early < 0.5 * period, early  # the premise: it came before its due time
    # held for a period after its due time (in case a tick brought a fresher one): due half
    # a period after the first send was decided, which was after `handed`, so out 1.5
    # periods after `handed` at the earliest. Timers never fire early, so a slow machine
    # cannot break this bound (time.time against the bridge's monotonic timers: 1 ms)
    assert b.wall_time_s - handed >= 1.5 * period - 1e-3
    assert (stats.states_published, stats.states_superseded) == (2, 0)
