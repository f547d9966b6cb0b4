"""MavlinkLink: one endpoint (socket or serial line) that may carry many systems.

The link's API:
- `MavlinkLink.open(url, ...)` accepts a `ConnectionUrl` or a string and returns the link,
  which is its own async context manager (`async with MavlinkLink.open(u) as link:`);
  `await link.start()` / `await link.close()` do the same by hand. After a close the link
  can be opened again with `start()` (the reconnect loop is the caller's).
- `command_long(target_system, target_component, command, params, *, timeout_s=1.0,
  retries=3)`: `params` is a sequence of up to 7 floats (missing ones are 0);
  `command_int(target_system, target_component, frame, command, params, *, ...)`: `params` is
  (p1, p2, p3, p4, x: int, y: int, z: float), shorter tuples are zero-filled. `retries` is
  the number of RE-sends: at most 1 + retries copies go out. Both return the MAV_RESULT
  (ACCEPTED, or IN_PROGRESS followed by ACCEPTED).
- `CommandTimeout(command, system_id, url, attempts, timeout_s)` and
  `CommandRejected(command, result, system_id)`: extra trailing fields, same leading ones.
- `send(msg, system_id=None)`: None sends to every peer (for udpin: every address heard);
  with a system id on a many-peer transport (udpin, tcpin) it goes to the address last
  heard from that system, `NotConnected` if never heard. Single-peer transports (udpout,
  tcpout, serial) have one destination, whatever the system id.
- Added: `wait_for_system(system_id=None, timeout_s=3.0) -> int` (a HEARTBEAT heard within
  the last timeout_s, or the next one; raises `LinkTimeout(url, timeout_s)`);
  `wait_message(system_id, msg_type, timeout_s, predicate=None)`; `remove_handler`;
  `measure_timesync(system_id, timeout_s) -> TimesyncSample`; `request_message_interval`
  (awaits the ack); `connected`, `local_address`, `systems()`; `LinkStats.systems[sysid]`
  (last seen / last heartbeat, monotonic s; message count; the peers it came from with
  when, `active_peers(window_s)`: two aircraft with one system id show up as two active
  peers, and a warning is logged).
- The codec is pymavlink's `ardupilotmega` MAVLink 2 dialect (a superset of `common`, so
  ArduPilot's commands and messages decode); messages built from `common` pack the same.
- Messages with our own (system, component) ids (a router echoing us) are dropped.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from types import TracebackType
from typing import Any

from guidance.mavlink.errors import (
    CommandRejected,
    CommandTimeout,
    LinkError,
    LinkTimeout,
    NotConnected,
)
from guidance.mavlink.signing import SigningConfig
from guidance.mavlink.tlog import TlogWriter
from guidance.mavlink.transport import (
    Codec,
    MavTransport,
    Peer,
    RxCounters,
    mavlink2,
    open_transport,
    wall_time_us,
)
from guidance.mavlink.urls import ConnectionUrl

__all__ = ["LinkStats", "MavlinkLink", "SystemStats", "TimesyncSample"]

log = logging.getLogger(__name__)

Message = Any  # pymavlink MAVLink_message (untyped library)
Handler = Callable[[Message], None]
NewSystemCallback = Callable[[int, Message], None]
# (system id or None for any, message type, predicate, future)
_Waiter = tuple[int | None, str, Callable[[Message], bool], "asyncio.Future[Message]"]

MAV_RESULT_ACCEPTED = mavlink2.MAV_RESULT_ACCEPTED
MAV_RESULT_IN_PROGRESS = mavlink2.MAV_RESULT_IN_PROGRESS
_MANY_PEERS = ("udpin", "tcpin")
_DUPLICATE_WINDOW_S = 3.0  # a system id heard from two peers within this: warn
_MAX_PEERS_PER_SYSTEM = 16


@dataclass(slots=True)
class SystemStats:
    """What the link has heard from one system id."""

    last_seen_s: float = 0.0  # time.monotonic() of the last message
    last_heartbeat_s: float = 0.0  # time.monotonic() of the last HEARTBEAT
    messages: int = 0
    heartbeats: int = 0
    # peer -> time.monotonic() when this system was last heard from it
    peers: dict[Peer, float] = field(default_factory=dict)

    def active_peers(self, window_s: float, now_s: float | None = None) -> list[Peer]:
        """Peers this system id was heard from within `window_s`: more than one at once
        means two aircraft share the id (or one is heard over two routes)."""
        now = time.monotonic() if now_s is None else now_s
        return [p for p, t in self.peers.items() if now - t <= window_s]


@dataclass(slots=True)
class LinkStats:
    """Counters of one link. `rx`/`tx` are the transport's, the rest the link's."""

    counters: RxCounters
    handler_errors: int = 0
    echoes_dropped: int = 0
    systems: dict[int, SystemStats] = field(default_factory=dict)

    # flat views of the transport's counters (`link.stats.bad_frames`)
    @property
    def rx_messages(self) -> int:
        return self.counters.rx_messages

    @property
    def tx_messages(self) -> int:
        return self.counters.tx_messages

    @property
    def bad_frames(self) -> int:
        return self.counters.bad_frames

    @property
    def bad_bytes(self) -> int:
        return self.counters.bad_bytes

    @property
    def truncated(self) -> int:
        return self.counters.truncated

    @property
    def unknown_messages(self) -> int:
        return self.counters.unknown_messages

    @property
    def signature_failures(self) -> int:
        return self.counters.signature_failures

    @property
    def unsigned_rejected(self) -> int:
        return self.counters.unsigned_rejected

    @property
    def last_seen(self) -> dict[int, float]:
        """system id -> time.monotonic() when last heard."""
        return {sid: s.last_seen_s for sid, s in self.systems.items()}


@dataclass(frozen=True, slots=True)
class TimesyncSample:
    """One TIMESYNC exchange: remote clock minus ours (ns), and the round trip (ns)."""

    offset_ns: int
    rtt_ns: int


class MavlinkLink:
    """One MAVLink endpoint: demultiplexing by system id, heartbeat, TIMESYNC, commands."""

    def __init__(
        self,
        url: ConnectionUrl | str,
        *,
        source_system: int = 255,
        source_component: int = 190,
        signing: SigningConfig | None = None,
        tlog: TlogWriter | None = None,
        heartbeat_hz: float = 1.0,
    ) -> None:
        self.url = url if isinstance(url, ConnectionUrl) else ConnectionUrl.parse(url)
        if not (heartbeat_hz >= 0.0 and math.isfinite(heartbeat_hz)):
            raise ValueError(f"heartbeat_hz must be >= 0 and finite, got {heartbeat_hz}")
        self.codec = Codec(source_system, source_component, signing)
        self.source_system = source_system
        self.source_component = source_component
        self.signing = signing
        self.tlog = tlog
        self.heartbeat_hz = heartbeat_hz
        self._transport: MavTransport | None = None
        self.stats = LinkStats(RxCounters())
        self._handlers: dict[int, list[Handler]] = {}
        self._new_system_cbs: list[NewSystemCallback] = []
        self._system_peer: dict[int, Peer] = {}
        self._acks: dict[tuple[int, int], asyncio.Queue[Message | None]] = {}
        self._cmd_locks: dict[tuple[int, int], asyncio.Lock] = {}
        self._waiters: list[_Waiter] = []
        self._timesync: dict[int, tuple[int, asyncio.Future[TimesyncSample]]] = {}
        self._heartbeat_task: asyncio.Task[None] | None = None

    # ---- lifetime ---------------------------------------------------------------------
    @classmethod
    def open(
        cls,
        url: ConnectionUrl | str,
        source_system: int = 255,
        source_component: int = 190,
        signing: SigningConfig | None = None,
        tlog: TlogWriter | None = None,
        heartbeat_hz: float = 1.0,
    ) -> MavlinkLink:
        """A link for `url`, to be entered with `async with` (the URL is parsed now)."""
        return cls(
            url,
            source_system=source_system,
            source_component=source_component,
            signing=signing,
            tlog=tlog,
            heartbeat_hz=heartbeat_hz,
        )

    async def start(self) -> None:
        """Open the endpoint and start the heartbeat."""
        if self._transport is not None and not self._transport.closed:
            return
        transport = open_transport(self.url, self.codec, self._on_message)
        transport.counters = self.stats.counters  # counts survive a re-open
        transport.on_peer_lost = self._on_peer_lost
        await transport.start()
        self._transport = transport
        if self._heartbeat_task is not None and not self._heartbeat_task.done():
            return  # still running from before a stream loss: it picks up the new transport
        if self.heartbeat_hz > 0:
            self._heartbeat_task = asyncio.create_task(
                self._heartbeat_loop(), name=f"heartbeat {self.url}"
            )

    async def close(self) -> None:
        """Stop the heartbeat, close the endpoint, fail what is waiting (NotConnected)."""
        if self._heartbeat_task is not None:
            self._heartbeat_task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._heartbeat_task
            self._heartbeat_task = None
        if self._transport is not None:
            await self._transport.close()

        def err() -> NotConnected:
            return NotConnected(self.url.display, "the link was closed")

        for _, _, _, fut in self._waiters:
            if not fut.done():
                fut.set_exception(err())
        self._waiters.clear()
        for _, tfut in self._timesync.values():
            if not tfut.done():
                tfut.set_exception(err())
        self._timesync.clear()
        for q in self._acks.values():
            q.put_nowait(None)  # wakes a command awaiting its ACK: it raises NotConnected

    async def __aenter__(self) -> MavlinkLink:
        await self.start()
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        await self.close()

    @property
    def connected(self) -> bool:
        """Open, and (for tcpout / serial) the stream is still up."""
        return self._transport is not None and not self._transport.closed

    @property
    def local_address(self) -> tuple[str, int] | None:
        """The bound (host, port) of the socket (udpin with port 0 -> the port chosen)."""
        return None if self._transport is None else self._transport.local_address

    # ---- receive and demultiplex ------------------------------------------------------
    def add_handler(self, system_id: int, handler: Handler) -> None:
        """Every decoded message from `system_id` goes to `handler` (in the loop; no blocking)."""
        self._handlers.setdefault(system_id, []).append(handler)

    def remove_handler(self, system_id: int, handler: Handler) -> None:
        hs = self._handlers.get(system_id, [])
        if handler in hs:
            hs.remove(handler)
        if not hs:
            self._handlers.pop(system_id, None)

    def on_new_system(self, cb: NewSystemCallback) -> None:
        """`cb(system_id, msg)` for each message from a system id that has no handler."""
        self._new_system_cbs.append(cb)

    def systems(self) -> list[int]:
        """System ids heard on this link, in the order first heard."""
        return list(self.stats.systems)

    def _on_peer_lost(self, peer: Peer) -> None:
        for sid, p in list(self._system_peer.items()):
            if p == peer:
                del self._system_peer[sid]
        for st in self.stats.systems.values():
            st.peers.pop(peer, None)

    def _on_message(self, msg: Message, peer: Peer) -> None:
        sid: int = msg.get_srcSystem()
        if sid == self.source_system and msg.get_srcComponent() == self.source_component:
            self.stats.echoes_dropped += 1
            return
        if self.tlog is not None:
            self.tlog.write(msg.get_msgbuf(), wall_time_us())
        st = self.stats.systems.get(sid)
        if st is None:
            st = self.stats.systems[sid] = SystemStats()
        now = time.monotonic()
        if peer not in st.peers:
            others = st.active_peers(_DUPLICATE_WINDOW_S, now)
            if others:
                log.warning(
                    "%s: system id %d heard from %s and from %s within %g s: two aircraft "
                    "with one system id?",
                    self.url.display,
                    sid,
                    peer,
                    ", ".join(map(str, others)),
                    _DUPLICATE_WINDOW_S,
                )
        st.peers[peer] = now
        if len(st.peers) > _MAX_PEERS_PER_SYSTEM:  # a vehicle hopping ports: keep the newest
            del st.peers[min(st.peers, key=st.peers.__getitem__)]
        st.last_seen_s = now
        st.messages += 1
        self._system_peer[sid] = peer
        mtype: str = msg.get_type()
        if mtype == "HEARTBEAT":
            st.heartbeats += 1
            st.last_heartbeat_s = st.last_seen_s
        elif mtype == "COMMAND_ACK":
            q = self._acks.get((sid, int(msg.command)))
            if q is not None:
                q.put_nowait(msg)
        elif mtype == "TIMESYNC":
            self._on_timesync(sid, msg)

        if self._waiters:
            self._wake_waiters(sid, mtype, msg)

        handlers = self._handlers.get(sid)
        if handlers:
            for h in tuple(handlers):
                try:
                    h(msg)
                except Exception:
                    self.stats.handler_errors += 1
                    log.exception("%s: handler for system %d raised", self.url, sid)
        else:
            for cb in tuple(self._new_system_cbs):
                try:
                    cb(sid, msg)
                except Exception:
                    self.stats.handler_errors += 1
                    log.exception("%s: on_new_system callback raised", self.url)

    def _wake_waiters(self, sid: int, mtype: str, msg: Message) -> None:
        keep = []
        for entry in self._waiters:
            want_sid, want_type, pred, fut = entry
            if fut.done():
                continue
            if (want_sid is None or want_sid == sid) and want_type == mtype:
                try:
                    ok = pred(msg)
                except Exception as e:
                    fut.set_exception(e)
                    continue
                if ok:
                    fut.set_result(msg)
                    continue
            keep.append(entry)
        self._waiters = keep

    async def wait_message(
        self,
        system_id: int | None,
        msg_type: str,
        timeout_s: float,
        predicate: Callable[[Message], bool] | None = None,
    ) -> Message:
        """The next `msg_type` message from `system_id` (None: any) that satisfies predicate."""
        fut: asyncio.Future[Message] = asyncio.get_running_loop().create_future()
        entry = (system_id, msg_type, predicate or (lambda _m: True), fut)
        self._waiters.append(entry)
        try:
            async with asyncio.timeout(timeout_s):  # not wait_for: see `_next_ack`
                return await fut
        except TimeoutError:
            who = "any system" if system_id is None else f"system {system_id}"
            raise LinkTimeout(self.url.display, timeout_s, f"{msg_type} from {who}") from None
        finally:
            if entry in self._waiters:
                self._waiters.remove(entry)

    async def wait_for_system(self, system_id: int | None = None, timeout_s: float = 3.0) -> int:
        """A system that sent a HEARTBEAT within the last `timeout_s`, else wait for one.

        `system_id` None: any system. Returns its system id; raises LinkTimeout(url, timeout_s).
        """
        if not self.connected:
            raise NotConnected(self.url.display, "the link is not open")
        now = time.monotonic()
        for sid, st in self.stats.systems.items():
            fresh = st.heartbeats > 0 and now - st.last_heartbeat_s <= timeout_s
            if fresh and (system_id is None or sid == system_id):
                return sid
        msg = await self.wait_message(system_id, "HEARTBEAT", timeout_s)
        return int(msg.get_srcSystem())

    # ---- send -------------------------------------------------------------------------
    def send(self, msg: Message, system_id: int | None = None) -> None:
        """Encode (MAVLink 2, signed if configured) and write; tlog it. See module docstring."""
        t = self._transport
        if t is None or t.closed:
            raise NotConnected(self.url.display, "the link is not open")
        peer: Peer | None = None
        if system_id is not None and self.url.scheme in _MANY_PEERS:
            peer = self._system_peer.get(system_id)
            if peer is None:
                raise NotConnected(self.url.display, f"system {system_id} has never been heard")
        if peer is None and not t.peers:
            if self.url.scheme in _MANY_PEERS:
                raise NotConnected(self.url.display, "no peer has been heard yet")
            raise NotConnected(self.url.display, "no connection")
        frame = self.codec.encode(msg)
        t.send_bytes(frame, peer)
        if self.tlog is not None:
            self.tlog.write(frame, wall_time_us())

    async def _heartbeat_loop(self) -> None:
        period = 1.0 / self.heartbeat_hz
        loop = asyncio.get_running_loop()
        next_t = loop.time()
        while True:
            t = self._transport
            if t is not None and not t.closed and t.peers:
                hb = mavlink2.MAVLink_heartbeat_message(
                    mavlink2.MAV_TYPE_GCS,
                    mavlink2.MAV_AUTOPILOT_INVALID,
                    0,
                    0,
                    mavlink2.MAV_STATE_ACTIVE,
                    3,
                )
                try:
                    self.send(hb)
                except LinkError as e:
                    log.debug("%s: heartbeat not sent: %s", self.url, e)
            next_t += period
            now = loop.time()
            if next_t < now:  # fell behind (suspended loop): do not burst
                next_t = now + period
            await asyncio.sleep(next_t - now)

    # ---- TIMESYNC ---------------------------------------------------------------------
    def _on_timesync(self, sid: int, msg: Message) -> None:
        now = time.monotonic_ns()
        if msg.tc1 == 0:
            # a request: answer with our clock (https://mavlink.io/en/messages/common.html#TIMESYNC)
            reply = mavlink2.MAVLink_timesync_message(now, msg.ts1)
            with contextlib.suppress(LinkError):
                self.send(reply, sid)
            return
        pending = self._timesync.get(sid)
        if pending is not None and pending[0] == msg.ts1 and not pending[1].done():
            fut = pending[1]
            rtt = now - msg.ts1
            # remote time at the midpoint of the exchange minus ours
            offset = msg.tc1 - (msg.ts1 + now) // 2
            fut.set_result(TimesyncSample(offset_ns=int(offset), rtt_ns=int(rtt)))

    async def measure_timesync(self, system_id: int, timeout_s: float = 1.0) -> TimesyncSample:
        """Send one TIMESYNC request to `system_id` and await its answer."""
        ts1 = time.monotonic_ns()
        fut: asyncio.Future[TimesyncSample] = asyncio.get_running_loop().create_future()
        entry = (ts1, fut)
        self._timesync[system_id] = entry
        try:
            self.send(mavlink2.MAVLink_timesync_message(0, ts1), system_id)
            async with asyncio.timeout(timeout_s):  # not wait_for: see `_next_ack`
                return await fut
        except TimeoutError:
            raise LinkTimeout(
                self.url.display, timeout_s, f"TIMESYNC answer from system {system_id}"
            ) from None
        finally:
            if self._timesync.get(system_id) is entry:
                del self._timesync[system_id]

    # ---- commands ---------------------------------------------------------------------
    async def command_long(
        self,
        target_system: int,
        target_component: int,
        command: int,
        params: Sequence[float] = (),
        *,
        timeout_s: float = 1.0,
        retries: int = 3,
        first_timeout_s: float | None = None,
    ) -> int:
        """COMMAND_LONG, awaiting COMMAND_ACK; resends with `confirmation` + 1 on a timeout.

        first_timeout_s: a shorter wait before the first resend (an idempotent command whose
        every lost second costs, see VehicleProxy.set_guided); the later ones wait timeout_s."""
        p = _floats(params, 7, "command_long params")

        def build(confirmation: int) -> Message:
            return mavlink2.MAVLink_command_long_message(
                target_system, target_component, command, min(confirmation, 255), *p
            )

        return await self._command(
            target_system, command, build, timeout_s, retries, first_timeout_s
        )

    async def command_int(
        self,
        target_system: int,
        target_component: int,
        frame: int,
        command: int,
        params: Sequence[float] = (),
        *,
        timeout_s: float = 1.0,
        retries: int = 3,
        first_timeout_s: float | None = None,
    ) -> int:
        """COMMAND_INT (p1..p4, x: int, y: int, z), awaiting COMMAND_ACK; resent unchanged
        (first_timeout_s as for command_long)."""
        if len(params) > 7:
            raise ValueError(f"command_int takes at most 7 params, got {len(params)}")
        full = [*params, *([0] * (7 - len(params)))]
        p1, p2, p3, p4 = _floats(full[:4], 4, "command_int p1..p4")
        x, y = full[4], full[5]
        if not isinstance(x, int) or not isinstance(y, int):
            raise ValueError(f"command_int x and y must be ints (degE7 or local), got {x!r}, {y!r}")
        (z,) = _floats(full[6:], 1, "command_int z")

        def build(_confirmation: int) -> Message:
            # current / autocontinue are unused by COMMAND_INT commands (spec: set 0)
            return mavlink2.MAVLink_command_int_message(
                target_system, target_component, frame, command, 0, 0, p1, p2, p3, p4, x, y, z
            )

        return await self._command(
            target_system, command, build, timeout_s, retries, first_timeout_s
        )

    async def _command(
        self,
        target_system: int,
        command: int,
        build: Callable[[int], Message],
        timeout_s: float,
        retries: int,
        first_timeout_s: float | None = None,
    ) -> int:
        if not (timeout_s > 0 and math.isfinite(timeout_s)):
            raise ValueError(f"timeout_s must be > 0, got {timeout_s}")
        if first_timeout_s is not None and not (0 < first_timeout_s <= timeout_s):
            raise ValueError(f"first_timeout_s must be in (0, timeout_s], got {first_timeout_s}")
        if retries < 0:
            raise ValueError(f"retries must be >= 0, got {retries}")
        key = (target_system, command)
        lock = self._cmd_locks.setdefault(key, asyncio.Lock())
        # One command of a kind in flight per system: its ACKs cannot be told apart.
        async with lock:
            q: asyncio.Queue[Message | None] = asyncio.Queue()
            self._acks[key] = q
            try:
                return await self._command_attempts(
                    key, build, timeout_s, retries, q, first_timeout_s or timeout_s
                )
            finally:
                del self._acks[key]

    async def _command_attempts(
        self,
        key: tuple[int, int],
        build: Callable[[int], Message],
        timeout_s: float,
        retries: int,
        q: asyncio.Queue[Message | None],
        first_timeout_s: float,
    ) -> int:
        target_system, command = key
        attempts = 0
        in_progress = False
        while True:
            if not in_progress:
                if attempts > retries:
                    raise CommandTimeout(
                        command,
                        target_system,
                        self.url.display,
                        attempts=attempts,
                        timeout_s=timeout_s,
                    )
                self.send(build(attempts), target_system)
                attempts += 1
            try:
                # (an ACK of the first send arriving after its short wait still counts)
                wait = first_timeout_s if attempts == 1 and not in_progress else timeout_s
                ack = await self._next_ack(q, wait)
            except TimeoutError:
                if in_progress:
                    # the vehicle said it is working on it, then went quiet
                    raise CommandTimeout(
                        command,
                        target_system,
                        self.url.display,
                        attempts=attempts,
                        timeout_s=timeout_s,
                    ) from None
                continue
            result = int(ack.result)
            if result == MAV_RESULT_IN_PROGRESS:
                in_progress = True  # spec: do not resend while in progress; keep waiting
                continue
            if result == MAV_RESULT_ACCEPTED:
                return result
            raise CommandRejected(command, result, target_system)

    async def _next_ack(self, q: asyncio.Queue[Message | None], timeout_s: float) -> Message:
        while True:
            # asyncio.timeout, not wait_for: Python 3.11's wait_for returns the result and
            # swallows a cancellation that arrives in the loop iteration in which the result
            # came (a task cancelled as its answer arrived ran on: `guidance fly` hung after
            # SIGTERM waiting for its TIMESYNC loop to end, issue 4)
            async with asyncio.timeout(timeout_s):
                ack = await q.get()
            if ack is None:
                raise NotConnected(self.url.display, "the link was closed")
            # an ACK addressed to another GCS on a shared endpoint is not ours
            tgt = getattr(ack, "target_system", 0)
            if tgt in (0, self.source_system):
                return ack

    def set_message_interval(
        self, system_id: int, message_id: int, rate_hz: float, target_component: int = 1
    ) -> None:
        """MAV_CMD_SET_MESSAGE_INTERVAL, fire-and-forget. rate_hz 0 disables the stream."""
        self.send(self._interval_msg(system_id, message_id, rate_hz, target_component), system_id)

    async def request_message_interval(
        self,
        system_id: int,
        message_id: int,
        rate_hz: float,
        *,
        target_component: int = 1,
        timeout_s: float = 1.0,
        retries: int = 3,
    ) -> int:
        """MAV_CMD_SET_MESSAGE_INTERVAL awaiting its COMMAND_ACK (CommandRejected if refused)."""
        m = self._interval_msg(system_id, message_id, rate_hz, target_component)
        return await self.command_long(
            system_id,
            target_component,
            mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL,
            (m.param1, m.param2),
            timeout_s=timeout_s,
            retries=retries,
        )

    @staticmethod
    def _interval_msg(
        system_id: int, message_id: int, rate_hz: float, target_component: int
    ) -> Message:
        if not (rate_hz >= 0 and math.isfinite(rate_hz)):
            raise ValueError(f"rate_hz must be >= 0 and finite, got {rate_hz}")
        # param2: interval in us; -1 disables (https://mavlink.io/en/messages/common.html
        # #MAV_CMD_SET_MESSAGE_INTERVAL)
        interval_us = -1.0 if rate_hz == 0 else 1e6 / rate_hz
        return mavlink2.MAVLink_command_long_message(
            system_id,
            target_component,
            mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL,
            0,
            float(message_id),
            interval_us,
            0,
            0,
            0,
            0,
            0,
        )


def _floats(values: Iterable[float], n: int, what: str) -> list[float]:
    vals = [float(v) for v in values]
    if len(vals) > n:
        raise ValueError(f"{what}: at most {n} values, got {len(vals)}")
    if not all(math.isfinite(v) or math.isnan(v) for v in vals):
        # NaN is meaningful in MAVLink commands ("no change"); infinities are not
        raise ValueError(f"{what} must be finite or NaN, got {vals}")
    return vals + [0.0] * (n - len(vals))
