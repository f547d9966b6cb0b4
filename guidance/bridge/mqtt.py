"""MQTT bridge: a `FleetObserver` that publishes the fleet to a broker and takes commands.

MQTT is never in the control path. The service calls `on_state` / `on_event` / `on_metrics`
/ `on_command_result` from its loop; each only stores or appends (microseconds) and wakes a
background task that owns the broker connection. The connection follows aiomqtt's
reconnection pattern (aiomqtt docs/reconnection.md: `async with client` inside a
`try/except MqttError` retry loop, in the caller), with two changes: a fresh `Client` per
attempt (no paho state carried over a broken connection) and a doubling back-off.

Delivery:
- state: the latest snapshot only, at `state_rate_hz` (wall clock), QoS 0; superseded
  snapshots are counted, never queued. A state is published from the `on_state` that finds
  it due (from half a period early), so its encoding runs right after the service's tick
  returns, when the loop has the most time before the next one (a publication on a timer of
  its own would fall at any phase of the tick period, and run when a tick falls due). It is
  encoded in slices of `_STATE_SLICE` aircraft, one loop callback each, so a tick that falls
  due meanwhile waits for one slice (about 30 us), not for the whole fleet. Only when no
  snapshot comes within a period after the due time does a timer publish the pending one.
- events, acks, metrics: one FIFO outbox, QoS 1, removed only once the broker has
  acknowledged them (PUBACK), so what is raised while the broker is away goes out after
  reconnection, in order. At least once: after a broken connection the unacknowledged
  tail is sent again; subscribers drop repeats by `seq`. The outbox is bounded; on overflow
  the oldest entries go, are counted, and an `events_dropped` event takes their place.

Commands (`{prefix}/cmd`) are validated by `schema.parse_command`; a refusal is acked at
once (stage "validation") and never reaches the service. A valid one goes onto the
service's queue with `put_nowait`; the service answers through `on_command_result`.
The bridge uses a clean session: commands sent while it is offline are not replayed later
(a stale `pause` delivered minutes late would be wrong); `{prefix}/status` says offline.
"""

from __future__ import annotations

import asyncio
import contextlib
import contextvars
import dataclasses
import logging
import math
import ssl
import time
from collections import OrderedDict, deque
from dataclasses import dataclass
from types import TracebackType
from typing import Literal

import aiomqtt
from aiomqtt.exceptions import MqttConnectError

from guidance.bridge import schema
from guidance.bridge.config import MqttConfig
from guidance.bridge.errors import BrokerAuthError, BrokerUnavailable
from guidance.events import FleetSnapshot, OperatorCommand, ServiceEvent

log = logging.getLogger("guidance.bridge")

# CONNACK refusals that retrying cannot fix: MQTT 3.1.1 return codes 4 and 5, and their
# MQTT 5 reason codes 0x86 / 0x87 (paho reports 3.1.1 codes as the v5 ReasonCode).
_AUTH_CODES = {4, 5, 0x86, 0x87}
_PUBLISH_WINDOW = 16  # QoS 1 publishes in flight at once (issued in order on one socket)
_SEEN_IDS = 1024  # command ids remembered to refuse duplicates
_STATE_SLICE = 25  # aircraft per loop callback when encoding a state (~30 us; 100: ~120 us)

# True in the bridge's tasks and in the loop callbacks they register (aiomqtt's socket
# readers and writers): lets a profiler attribute loop time to the bridge (bench_mqtt.py
# times each of them to show what the bridge can add to a tick's latency).
ON_BRIDGE: contextvars.ContextVar[bool] = contextvars.ContextVar("ON_BRIDGE", default=False)


@dataclass(slots=True)
class BridgeStats:
    """Counters of one bridge; `bridge.stats()` returns a copy."""

    connected: bool = False
    connects: int = 0
    disconnects: int = 0
    states_published: int = 0
    states_superseded: int = 0  # snapshots replaced by a newer one before publication
    events_published: int = 0
    acks_published: int = 0
    metrics_published: int = 0
    buffered: int = 0  # QoS 1 messages waiting for the broker
    dropped: int = 0  # QoS 1 messages lost to outbox overflow (reported as events_dropped)
    commands_received: int = 0
    commands_refused: int = 0
    commands_forwarded: int = 0
    encode_errors: int = 0
    last_error: str = ""


@dataclass(slots=True)
class _Item:
    """One QoS 1 message in the outbox."""

    topic: str
    kind: Literal["event", "ack", "metrics", "dropped"]
    payload: bytes | None = None  # encoded lazily for events (on_event stays cheap)
    event: ServiceEvent | None = None
    seq: int | None = None
    retain: bool = False


class MqttBridge:
    """Publishes a service's state, events and metrics; forwards validated commands.

    Use `async with MqttBridge(config, commands) as bridge:` (or `await start()` /
    `await stop()`), then pass `bridge` to the service as one of its observers.
    `start()` raises BrokerAuthError when the broker refuses our credentials (always: a
    configuration error, not something to retry) and BrokerUnavailable when it cannot be
    reached within `config.connect_timeout_s`; with `require_broker=False` an unreachable
    broker is only logged after the first attempt, and the bridge keeps trying in the
    background (events are buffered meanwhile).
    """

    def __init__(
        self,
        config: MqttConfig,
        commands: asyncio.Queue[OperatorCommand] | None = None,
    ) -> None:
        self.config = config
        self.topics = config.topics
        self._commands = commands
        self._client_id = config.effective_client_id
        self._stats = BridgeStats()
        self._snapshot: FleetSnapshot | None = None
        self._snapshot_new = False
        self._snapshot_on_time = False  # the pending snapshot arrived when a state was due
        self._want_state = False
        self._state_due = -math.inf  # time.monotonic() from which a new snapshot goes out
        self._outbox: deque[_Item] = deque()
        self._seq = 0
        self._drop_count = 0
        self._drop_first: int | None = None
        self._drop_last: int | None = None
        self._require_broker = True
        self._seen_ids: OrderedDict[str, None] = OrderedDict()
        self._wake = asyncio.Event()
        self._stopping = False
        self._runner: asyncio.Task[None] | None = None
        self._ssl: ssl.SSLContext | None = None
        if config.url.tls:
            # Verifies the broker's certificate and host name against the CA file (or the
            # system store when no CA file is given).
            ca = str(config.ca_file) if config.ca_file is not None else None
            self._ssl = ssl.create_default_context(cafile=ca)

    # ------------------------------------------------------------------ observer API

    def on_state(self, snapshot: FleetSnapshot) -> None:
        """Keep the latest snapshot; wake the publisher if a state is due (see the module)."""
        pending = self._snapshot_new
        if pending:
            self._stats.states_superseded += 1
        self._snapshot = snapshot
        self._snapshot_new = True
        self._snapshot_on_time = time.monotonic() >= self._state_due
        # wake the publisher (it runs once the caller, the tick, has returned) to publish a
        # due state, or to arm its timer for the first early one
        if self._want_state and (self._snapshot_on_time or not pending):
            self._want_state = False
            self._wake.set()

    def on_event(self, event: ServiceEvent) -> None:
        """Queue an event for QoS 1 delivery, in order."""
        self._seq += 1
        self._append(_Item(self.topics.events, "event", event=event, seq=self._seq))

    def on_metrics(self, metrics: dict[str, object]) -> None:
        """Queue the final metrics, published retained."""
        try:
            payload = schema.encode_metrics(metrics, self.config.mission_name)
        except (TypeError, ValueError) as exc:
            self._stats.encode_errors += 1
            self._stats.last_error = f"metrics not encodable: {exc}"
            log.error("MQTT bridge: metrics not encodable: %s", exc)
            return
        self._append(_Item(self.topics.metrics, "metrics", payload=payload, retain=True))

    def on_command_result(self, command: OperatorCommand, accepted: bool, reason: str) -> None:
        """Queue the service's answer to a command on the ack topic."""
        payload = schema.encode_ack(command.command_id, command.kind, accepted, reason, "service")
        self._append(_Item(self.topics.ack, "ack", payload=payload))

    # ------------------------------------------------------------------ lifetime

    async def __aenter__(self) -> MqttBridge:
        await self.start()
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        await self.stop()

    async def start(self, *, require_broker: bool = True) -> None:
        """Start the connection task and wait for the first attempt's outcome (see class)."""
        if self._runner is not None:
            raise RuntimeError("MqttBridge.start() called twice")
        self._require_broker = require_broker
        first: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        ctx = contextvars.copy_context()
        ctx.run(ON_BRIDGE.set, True)  # inherited by every task and callback the bridge makes
        self._runner = asyncio.create_task(self._run(first), name="mqtt-bridge", context=ctx)
        try:
            await asyncio.shield(first)
        except BaseException:
            await self._cancel_runner()
            raise

    async def stop(self, timeout_s: float = 2.0) -> None:
        """Flush the outbox (up to `timeout_s`), publish `offline`, disconnect cleanly."""
        if self._runner is None:
            return
        self._stopping = True
        self._wake.set()
        with contextlib.suppress(asyncio.TimeoutError, asyncio.CancelledError):
            async with asyncio.timeout(timeout_s):  # (see `_publish` on wait_for)
                await asyncio.shield(self._runner)
        await self._cancel_runner()

    def stats(self) -> BridgeStats:
        """A copy of the counters."""
        self._stats.buffered = len(self._outbox)
        return dataclasses.replace(self._stats)

    # ------------------------------------------------------------------ internals

    def _append(self, item: _Item) -> None:
        if len(self._outbox) >= self.config.event_buffer:
            old = self._outbox.popleft()
            self._stats.dropped += 1
            if self._drop_count == 0:
                self._drop_first = self._drop_last = None
            if old.seq is not None:
                self._drop_first = self._drop_first if self._drop_first is not None else old.seq
                self._drop_last = old.seq
            self._drop_count += 1
        self._outbox.append(item)
        self._wake.set()

    async def _cancel_runner(self) -> None:
        task, self._runner = self._runner, None
        if task is not None and not task.done():
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
        self._stats.connected = False

    def _client(self) -> aiomqtt.Client:
        offline = schema.encode_status("offline", self._client_id, self.config.mission_name)
        client = aiomqtt.Client(
            self.config.url.host,
            self.config.url.port,
            username=self.config.username,
            password=self.config.password,
            identifier=self._client_id,
            will=aiomqtt.Will(self.topics.status, offline, qos=1, retain=True),
            clean_session=True,
            keepalive=self.config.keepalive_s,
            timeout=self.config.connect_timeout_s,
            tls_context=self._ssl,
            logger=log,
        )
        client.pending_calls_threshold = _PUBLISH_WINDOW + 8  # our window is by design
        return client

    async def _run(self, first: asyncio.Future[None]) -> None:
        """Connect, serve, and reconnect with back-off until stopped."""
        loop = asyncio.get_running_loop()
        started = loop.time()
        backoff = self.config.backoff_initial_s
        url = str(self.config.url)
        final_try = False
        while True:
            if self._stopping:
                # stopped while away from the broker: one more attempt to deliver the outbox
                if final_try or not (self._outbox or self._drop_count):
                    return
                final_try = True
            try:
                async with self._client() as client:
                    backoff = self.config.backoff_initial_s
                    await self._serve(client, first)
                    return  # stopped cleanly
            except MqttConnectError as exc:
                reason = str(exc)
                if _is_auth_refusal(exc):
                    if not first.done():
                        first.set_exception(BrokerAuthError(url, reason))
                        return
                    log.error("MQTT broker %s refused our credentials: %s", url, reason)
                    backoff = self.config.backoff_max_s
                self._stats.last_error = reason
            except (aiomqtt.MqttError, OSError) as exc:
                self._stats.last_error = str(exc) or type(exc).__name__
            except Exception as exc:  # a bug here must not end the bridge: log, reconnect
                log.exception("MQTT bridge: unexpected error; reconnecting")
                self._stats.last_error = f"{type(exc).__name__}: {exc}"
            if self._stats.connected:
                self._stats.connected = False
                self._stats.disconnects += 1
                log.warning("MQTT broker %s lost: %s; reconnecting", url, self._stats.last_error)
            elapsed = loop.time() - started
            if not first.done() and not self._require_broker:
                log.warning(
                    "MQTT broker %s not reachable (%s); retrying in the background",
                    url,
                    self._stats.last_error,
                )
                first.set_result(None)
            elif not first.done() and elapsed + backoff > self.config.connect_timeout_s:
                first.set_exception(BrokerUnavailable(url, self._stats.last_error))
                return
            if self._stopping:
                continue
            with contextlib.suppress(asyncio.TimeoutError):
                # a stop() wakes us; nothing else shortens the back-off
                async with asyncio.timeout(backoff):
                    await self._sleep_unless_stopping()
            backoff = min(backoff * 2.0, self.config.backoff_max_s)

    async def _sleep_unless_stopping(self) -> None:
        while not self._stopping:
            self._wake.clear()
            await self._wake.wait()

    async def _serve(self, client: aiomqtt.Client, first: asyncio.Future[None]) -> None:
        await client.subscribe(self.topics.cmd, qos=1)
        online = schema.encode_status("online", self._client_id, self.config.mission_name)
        await client.publish(self.topics.status, online, qos=1, retain=True)
        self._stats.connected = True
        self._stats.connects += 1
        log.info("MQTT bridge connected to %s as %s", self.config.url, self._client_id)
        if not first.done():
            first.set_result(None)
        reader = asyncio.create_task(self._read_commands(client))
        writer = asyncio.create_task(self._publish(client))
        try:
            done, _ = await asyncio.wait((reader, writer), return_when=asyncio.FIRST_COMPLETED)
        finally:
            for task in (reader, writer):
                task.cancel()
            for task in (reader, writer):
                with contextlib.suppress(asyncio.CancelledError, aiomqtt.MqttError):
                    await task
        for task in done:
            exc = task.exception()
            if exc is not None:
                raise exc
        # the writer returned: stopping; say goodbye without triggering the will
        offline = schema.encode_status("offline", self._client_id, self.config.mission_name)
        await client.publish(self.topics.status, offline, qos=1, retain=True)

    async def _publish(self, client: aiomqtt.Client) -> None:
        """Send the outbox in order, then the state when due; return when stopping."""
        period = 1.0 / self.config.state_rate_hz
        while True:
            while self._outbox or self._drop_count:
                await self._send_reliable(client)
            if self._stopping:
                return
            now = time.monotonic()
            # _state_due is half a period before the nominal time: a snapshot of a tick
            # slightly early still goes out, rather than waiting a whole tick period
            late = now >= self._state_due + period  # no snapshot came in a whole period
            if self._snapshot_new and (self._snapshot_on_time or late):
                await self._send_state(client)
                # keep the cadence, but never burst to catch up after a stall
                self._state_due = max(self._state_due + period, now + 0.5 * period)
                self._snapshot_on_time = False  # one that came during the send came early
                continue
            self._wake.clear()
            self._want_state = True  # on_state wakes us with a snapshot that is due
            timeout: float | None = None
            if self._snapshot_new:  # one that came early: published late if no other comes
                timeout = self._state_due + period - now
            # asyncio.timeout, not wait_for: Python 3.11's wait_for swallows a cancellation
            # that comes in the loop iteration in which the event was set (on_state sets it
            # at every tick), and a writer that ran on after its cancel hung the bridge
            with contextlib.suppress(asyncio.TimeoutError):
                async with asyncio.timeout(timeout):
                    await self._wake.wait()

    async def _send_state(self, client: aiomqtt.Client) -> None:
        snap = self._snapshot
        self._snapshot_new = False
        if snap is None:
            return
        try:
            slices = []
            fleet = snap.aircraft
            for i in range(0, len(fleet), _STATE_SLICE):
                if i:
                    await asyncio.sleep(0)  # a tick due now runs before the next slice
                slices.append(schema.encode_aircraft(fleet[i : i + _STATE_SLICE]))
            # snapshots are immutable: the slices are of one snapshot even if a tick ran
            payload = schema.encode_state_from(snap, time.time(), b",".join(slices))
        except (TypeError, ValueError) as exc:
            self._stats.encode_errors += 1
            self._stats.last_error = f"state not encodable: {exc}"
            return
        await client.publish(self.topics.state, payload, qos=0)
        self._stats.states_published += 1

    async def _send_reliable(self, client: aiomqtt.Client) -> None:
        """Publish up to a window of outbox items; requeue whatever was not acknowledged."""
        if self._drop_count:
            t_s = self._outbox[0].event.t_s if self._outbox and self._outbox[0].event else None
            payload = schema.encode_dropped(
                self._drop_count, self._drop_first, self._drop_last, t_s
            )
            await client.publish(self.topics.events, payload, qos=1)
            self._drop_count = 0
            self._stats.events_published += 1
            return
        batch = [self._outbox.popleft() for _ in range(min(_PUBLISH_WINDOW, len(self._outbox)))]
        acked = [False] * len(batch)

        async def send(i: int, item: _Item) -> None:
            if item.payload is None and item.event is not None:
                item.payload = schema.encode_event(item.event, item.seq or 0)
            await client.publish(item.topic, item.payload, qos=1, retain=item.retain)
            acked[i] = True

        try:
            # Tasks start in creation order and each hands its message to paho before its
            # first await, so the messages leave on the socket in outbox order.
            await asyncio.gather(*(send(i, it) for i, it in enumerate(batch)))
        finally:
            first_missing = next((i for i, ok in enumerate(acked) if not ok), len(batch))
            self._outbox.extendleft(reversed(batch[first_missing:]))
            for item in batch[:first_missing]:
                if item.kind == "event":
                    self._stats.events_published += 1
                elif item.kind == "ack":
                    self._stats.acks_published += 1
                else:
                    self._stats.metrics_published += 1

    async def _read_commands(self, client: aiomqtt.Client) -> None:
        async for message in client.messages:
            if message.topic.value != self.topics.cmd:
                continue  # a broker may hand us more than we asked for (seen with amqtt)
            payload = message.payload
            raw = payload if isinstance(payload, bytes | bytearray) else str(payload).encode()
            self._handle_command(bytes(raw), retained=message.retain)

    def _handle_command(self, payload: bytes, *, retained: bool) -> None:
        if not payload:
            return  # an empty payload is how MQTT clears a retained message: not a command
        self._stats.commands_received += 1
        try:
            if retained:
                raise schema.CommandRefused(
                    "retained commands are refused: publish commands without the retain flag",
                    None,
                    None,
                )
            command = schema.parse_command(payload, self.config.max_payload_bytes)
            if command.command_id in self._seen_ids:
                raise schema.CommandRefused(
                    "duplicate command_id: already received", command.command_id, command.kind
                )
            if self._commands is None:
                raise schema.CommandRefused(
                    "this service takes no commands", command.command_id, command.kind
                )
            try:
                self._commands.put_nowait(command)
            except asyncio.QueueFull:
                raise schema.CommandRefused(
                    "service command queue is full; try again", command.command_id, command.kind
                ) from None
        except schema.CommandRefused as refusal:
            self._stats.commands_refused += 1
            log.info("MQTT command refused: %s", refusal.reason)
            ack = schema.encode_ack(
                refusal.command_id, refusal.command, False, refusal.reason, "validation"
            )
            self._append(_Item(self.topics.ack, "ack", payload=ack))
            return
        self._seen_ids[command.command_id] = None
        if len(self._seen_ids) > _SEEN_IDS:
            self._seen_ids.popitem(last=False)
        self._stats.commands_forwarded += 1


def _is_auth_refusal(exc: MqttConnectError) -> bool:
    rc = exc.rc
    value = getattr(rc, "value", rc)
    return isinstance(value, int) and value in _AUTH_CODES
