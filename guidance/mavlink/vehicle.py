"""One aircraft as the ground station sees it: decoded telemetry, link health, commands.

`VehicleProxy` registers itself with a `MavlinkLink` for one system id. Inbound messages go
through an explicit type -> handler table (`_HANDLERS`; the types deliberately ignored are in
`IGNORED`); each decodes MAVLink's scaled integers once into SI values. The state carries the
vehicle's own `time_boot_ms`, so the service can tell a new sample from one it has already
used, and judge lateness in vehicle time (an accelerated simulator runs its clock faster
than the wall: `VehicleClock` maps one onto the other).
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from collections.abc import AsyncIterator, Callable, Coroutine
from dataclasses import dataclass, replace
from typing import Any, Protocol

from pymavlink.dialects.v20 import common as mavlink

from guidance.mavlink.autopilots import (
    Adapter,
    AutopilotKind,
    CommandSpec,
    IntCommandSpec,
    Where,
    detect_autopilot,
    make_adapter,
    reposition_command,
)
from guidance.mavlink.errors import LinkError, LinkTimeout

log = logging.getLogger(__name__)

UINT16_MAX = 65535
EARTH_RADIUS_M = 6_378_137.0  # WGS-84 equatorial (metre-scale offsets between samples)
MAX_TURN_RATE_RAD_S = 3.0  # a bound on a fixed-wing's course rate (noise never exceeds it)


class LinkLike(Protocol):
    """What the proxy needs of `guidance.mavlink.link.MavlinkLink`."""

    def add_handler(self, system_id: int, handler: Callable[[Any], None]) -> None: ...

    def send(self, msg: Any, system_id: int | None = None) -> None: ...

    def set_message_interval(self, system_id: int, message_id: int, rate_hz: float) -> None: ...

    async def command_long(
        self,
        target_system: int,
        target_component: int,
        command: int,
        params: tuple[float, float, float, float, float, float, float],
        *,
        timeout_s: float,
        retries: int,
        first_timeout_s: float | None = None,
    ) -> int: ...

    async def command_int(
        self,
        target_system: int,
        target_component: int,
        frame: int,
        command: int,
        params: tuple[float, float, float, float, int, int, float],
        *,
        timeout_s: float,
        retries: int,
        first_timeout_s: float | None = None,
    ) -> int: ...


class VehicleStateError(LinkError):
    """The aircraft is not in a state that allows what was asked (names what was missing)."""

    def __init__(self, system_id: int, what: str) -> None:
        self.system_id = system_id
        self.what = what
        super().__init__(f"system {system_id}: {what}")


@dataclass(frozen=True, slots=True)
class VehicleState:
    """One decoded position sample (GLOBAL_POSITION_INT), SI units, ENU angles."""

    system_id: int
    seq: int  # counts samples from this vehicle: a new sample has a larger seq
    time_boot_ms: int  # the vehicle's own timestamp of this sample
    rx_wall_s: float  # time.monotonic() at receipt
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    alt_rel_m: float  # above home
    v_north_m_s: float
    v_east_m_s: float
    v_up_m_s: float
    ground_speed_m_s: float
    course_rad: float  # ENU, CCW from east: direction of motion (yaw while near-still)
    yaw_rad: float  # ENU, CCW from east (NaN when unknown)
    # rate of change of the course over ground (CCW positive), rad/s of vehicle time, from
    # successive samples (lightly smoothed); 0 while unknown or (nearly) still
    turn_rate_rad_s: float = 0.0
    # the position is exactly the previous sample's while a ground speed is reported: the
    # aircraft is held where it is (the bundled simulator's frozen start, until released),
    # so it is not dead-reckoned along that velocity (a flying aircraft at metres per second
    # moves hundreds of 1e-7 deg between samples)
    held: bool = False

    @property
    def t_s(self) -> float:
        return self.time_boot_ms / 1000.0

    def where(self) -> Where:
        return Where(self.lat_deg, self.lon_deg, self.alt_rel_m, self.time_boot_ms, self.alt_amsl_m)


@dataclass(frozen=True, slots=True)
class Heartbeat:
    """The vehicle's latest HEARTBEAT, decoded."""

    autopilot: int
    mav_type: int
    base_mode: int
    custom_mode: int
    system_status: int
    rx_wall_s: float

    @property
    def armed(self) -> bool:
        return bool(self.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)


@dataclass(frozen=True, slots=True)
class RangeScan:
    """OBSTACLE_DISTANCE decoded: ranges in m (inf: nothing seen), bearings ENU rad."""

    time_boot_ms: int
    bearing_rad: tuple[float, ...]
    range_m: tuple[float, ...]
    max_range_m: float


class VehicleClock:
    """Maps wall time onto the vehicle's clock: t_vehicle = tb_last + K (wall - wall_last).

    K (vehicle seconds per wall second) is given (a simulator's --speed) or estimated from
    the samples over a baseline of at least `min_baseline_s` wall seconds.
    """

    def __init__(self, time_scale: float | None = None, min_baseline_s: float = 0.3) -> None:
        self.fixed_scale = time_scale
        self.min_baseline_s = min_baseline_s
        self._first: tuple[float, float] | None = None
        self._last: tuple[float, float] | None = None
        self._estimate = 1.0
        self.resets = 0  # times the vehicle's clock restarted (a reboot)

    def observe(self, wall_s: float, vehicle_s: float) -> None:
        if self._last is not None and vehicle_s < self._last[1] - 1.0:
            self._first = None  # the vehicle rebooted: its clock restarted
            self.resets += 1
        if self._first is None:
            self._first = (wall_s, vehicle_s)
        self._last = (wall_s, vehicle_s)
        dw = wall_s - self._first[0]
        if dw >= self.min_baseline_s:
            self._estimate = max(1e-3, (vehicle_s - self._first[1]) / dw)

    @property
    def scale(self) -> float:
        return self.fixed_scale if self.fixed_scale is not None else self._estimate

    @property
    def known(self) -> bool:
        return self._last is not None

    def now_s(self, wall_s: float | None = None) -> float:
        """The vehicle's clock now (projected from the last sample), s."""
        if self._last is None:
            raise VehicleStateError(0, "no timestamped telemetry yet")
        wall = time.monotonic() if wall_s is None else wall_s
        return self._last[1] + self.scale * (wall - self._last[0])

    def vehicle_span(self, wall_seconds: float) -> float:
        return self.scale * wall_seconds


def _enu_from_compass_rad(compass_rad: float) -> float:
    return math.atan2(math.cos(compass_rad), math.sin(compass_rad))


class VehicleProxy:
    """One aircraft on a link: decoded state, heartbeat, commands through its adapter."""

    # Types decoded by this proxy; everything else from the vehicle is in IGNORED or logged once.
    IGNORED = frozenset(
        {
            "TIMESYNC",  # answered by the link
            "SYSTEM_TIME",
            "SYS_STATUS",
            "LOCAL_POSITION_NED",  # its origin is the autopilot's; GLOBAL_POSITION_INT is used
            "HOME_POSITION",
            "EXTENDED_SYS_STATE",
            "PARAM_VALUE",
            "AUTOPILOT_VERSION",
            "MISSION_COUNT",
            "MISSION_ACK",
            "MISSION_CURRENT",
            "GPS_RAW_INT",
            "ATTITUDE_QUATERNION",
            "POSITION_TARGET_GLOBAL_INT",
            "POSITION_TARGET_LOCAL_NED",
            "PING",
            "BAD_DATA",
        }
    )

    def __init__(
        self,
        link: LinkLike,
        system_id: int,
        *,
        name: str = "",
        url: str = "",
        expected: AutopilotKind | None = None,
        time_scale: float | None = None,
        command_timeout_s: float = 1.0,
        command_retries: int = 3,
        component_id: int = 1,
    ) -> None:
        self.link = link
        self.system_id = system_id
        self.component_id = component_id
        self.name = name or f"sys{system_id}"
        self.url = url
        self.expected = expected
        self.command_timeout_s = command_timeout_s
        self.command_retries = command_retries
        self.clock = VehicleClock(time_scale)
        self.heartbeat: Heartbeat | None = None
        self.state: VehicleState | None = None
        self.airspeed_m_s = math.nan
        self.scan: RangeScan | None = None
        self.kind: AutopilotKind | None = None
        self.adapter: Adapter | None = None
        self.rejected_setpoints = 0  # COMMAND_ACKs other than ACCEPTED for streamed commands
        self.last_rejection = ""
        self.statustext: list[str] = []
        self.rx_messages = 0
        self.last_rx_wall_s = math.nan
        self._seq = 0
        self._yaw_rad = math.nan
        # the last release from a held state (see VehicleState.held): (the vehicle time it
        # started to move, estimated, s; the last held sample)
        self.release: tuple[float, VehicleState] | None = None
        self._unknown_logged: set[str] = set()
        self._hb_event = asyncio.Event()
        self._state_event = asyncio.Event()
        self._mode_event = asyncio.Event()
        self._handlers: dict[str, Callable[[Any], None]] = {
            "HEARTBEAT": self._on_heartbeat,
            "GLOBAL_POSITION_INT": self._on_global_position_int,
            "ATTITUDE": self._on_attitude,
            "VFR_HUD": self._on_vfr_hud,
            "COMMAND_ACK": self._on_command_ack,
            "STATUSTEXT": self._on_statustext,
            "OBSTACLE_DISTANCE": self._on_obstacle_distance,
        }
        link.add_handler(system_id, self.handle)

    # ---- inbound --------------------------------------------------------------------------

    def handle(self, msg: Any) -> None:
        """Dispatch one decoded message from this system id (called in the event loop)."""
        self.rx_messages += 1
        self.last_rx_wall_s = time.monotonic()
        kind = msg.get_type()
        handler = self._handlers.get(kind)
        if handler is not None:
            try:
                handler(msg)
            except (ValueError, TypeError, AttributeError) as exc:  # malformed field values
                log.warning("%s: dropped malformed %s: %s", self.name, kind, exc)
        elif kind not in self.IGNORED and kind not in self._unknown_logged:
            self._unknown_logged.add(kind)
            log.debug("%s: ignoring %s", self.name, kind)

    def _on_heartbeat(self, msg: Any) -> None:
        if msg.autopilot == mavlink.MAV_AUTOPILOT_INVALID:
            return  # a GCS, camera or other non-autopilot component sharing the system id
        if msg.get_srcComponent() != self.component_id:
            return
        old = self.heartbeat
        self.heartbeat = Heartbeat(
            int(msg.autopilot),
            int(msg.type),
            int(msg.base_mode),
            int(msg.custom_mode),
            int(msg.system_status),
            time.monotonic(),
        )
        if self.kind is None:
            try:
                self.kind = detect_autopilot(self.system_id, msg.autopilot, msg.type)
            except LinkError as exc:
                log.error("%s: %s", self.name, exc)
                return
            self.adapter = make_adapter(self.kind, self.system_id, self.component_id)
        self._hb_event.set()
        if (
            old is None
            or old.custom_mode != self.heartbeat.custom_mode
            or old.armed != (self.heartbeat.armed)
        ):
            self._mode_event.set()

    def _on_global_position_int(self, msg: Any) -> None:
        wall = time.monotonic()
        tb = int(msg.time_boot_ms)
        if (
            self.state is not None
            and tb <= self.state.time_boot_ms
            and (tb > self.state.time_boot_ms - 1000)
        ):
            return  # a duplicate or a reordered older sample: never taken as new
        v_n, v_e, v_d = msg.vx / 100.0, msg.vy / 100.0, msg.vz / 100.0
        gs = math.hypot(v_n, v_e)
        if msg.hdg != UINT16_MAX:
            yaw = _enu_from_compass_rad(math.radians(msg.hdg / 100.0))
        else:
            yaw = self._yaw_rad
        # course over ground while moving; the yaw while (nearly) still
        course = math.atan2(v_n, v_e) if gs > 0.05 or not math.isfinite(yaw) else yaw
        lat, lon = msg.lat / 1e7, msg.lon / 1e7
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
            raise ValueError(f"lat/lon out of range: {lat}, {lon}")
        self._seq += 1
        prev = self.state
        rate = 0.0
        if prev is not None and gs > 0.3 and prev.ground_speed_m_s > 0.3:
            dt = (tb - prev.time_boot_ms) / 1000.0
            if 0.0 < dt <= 0.5:
                raw = math.remainder(course - prev.course_rad, 2.0 * math.pi) / dt
                raw = max(-MAX_TURN_RATE_RAD_S, min(MAX_TURN_RATE_RAD_S, raw))
                rate = 0.5 * prev.turn_rate_rad_s + 0.5 * raw
        held = (
            prev is not None
            and tb > prev.time_boot_ms
            and lat == prev.lat_deg
            and lon == prev.lon_deg
            and gs > 0.5
        )
        if prev is not None and prev.held and not held and gs > 0.5:
            # released: it moved off its held position since the last held sample; it left
            # it about (distance moved) / (speed) before this sample
            north = math.radians(lat - prev.lat_deg) * EARTH_RADIUS_M
            east = math.radians(lon - prev.lon_deg) * EARTH_RADIUS_M * math.cos(math.radians(lat))
            moved_s = math.hypot(north, east) / gs
            t_rel = max(prev.t_s, min(tb / 1000.0, tb / 1000.0 - moved_s))
            self.release = (t_rel, prev)
        self.state = VehicleState(
            self.system_id,
            self._seq,
            tb,
            wall,
            lat,
            lon,
            msg.alt / 1000.0,
            msg.relative_alt / 1000.0,
            v_n,
            v_e,
            -v_d,
            gs,
            course,
            yaw,
            rate,
            held,
        )
        self.clock.observe(wall, tb / 1000.0)
        self._state_event.set()

    def _on_attitude(self, msg: Any) -> None:
        # ATTITUDE.yaw is NED (clockwise from north), rad
        self._yaw_rad = _enu_from_compass_rad(float(msg.yaw))

    def _on_vfr_hud(self, msg: Any) -> None:
        self.airspeed_m_s = float(msg.airspeed)

    def _on_command_ack(self, msg: Any) -> None:
        if msg.result not in (mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_IN_PROGRESS):
            self.rejected_setpoints += 1
            entry = mavlink.enums["MAV_RESULT"].get(msg.result)
            self.last_rejection = f"{msg.command}: {entry.name if entry else msg.result}"

    def _on_statustext(self, msg: Any) -> None:
        text = msg.text if isinstance(msg.text, str) else bytes(msg.text).decode(errors="replace")
        self.statustext.append(text.rstrip("\x00"))
        del self.statustext[:-50]
        log.info("%s: STATUSTEXT %s", self.name, text)

    def _on_obstacle_distance(self, msg: Any) -> None:
        """OBSTACLE_DISTANCE (330): cm ranges; UINT16_MAX unknown, max_distance + 1 nothing."""
        n = len(msg.distances)
        inc_deg = (
            float(msg.increment_f) if getattr(msg, "increment_f", 0.0) else float(msg.increment)
        )
        if inc_deg <= 0.0:
            raise ValueError("OBSTACLE_DISTANCE increment must be > 0")
        offset = float(getattr(msg, "angle_offset", 0.0))
        body = getattr(msg, "frame", mavlink.MAV_FRAME_BODY_FRD) in (
            mavlink.MAV_FRAME_BODY_FRD,
            12,  # MAV_FRAME_BODY_NED (deprecated), as some senders still use
        )
        base = self.state.yaw_rad if self.state is not None else math.nan
        if body and not math.isfinite(base):
            base = self.state.course_rad if self.state is not None else math.nan
        if body and not math.isfinite(base):
            return  # cannot place a body-frame scan without a heading
        bearings: list[float] = []
        ranges: list[float] = []
        max_m = msg.max_distance / 100.0
        for k in range(n):
            d = int(msg.distances[k])
            if d == UINT16_MAX:
                continue  # unknown / no sensor in this sector
            angle = math.radians(offset + k * inc_deg)  # clockwise from forward (or north)
            bearing = base - angle if body else math.pi / 2 - angle
            bearings.append(bearing)
            ranges.append(math.inf if d > msg.max_distance else d / 100.0)
        self.scan = RangeScan(int(msg.time_usec // 1000), tuple(bearings), tuple(ranges), max_m)

    # ---- health and freshness -------------------------------------------------------------

    def heartbeat_age_s(self, wall_s: float | None = None) -> float:
        """Age of the last heartbeat in vehicle seconds (inf if none)."""
        if self.heartbeat is None:
            return math.inf
        wall = time.monotonic() if wall_s is None else wall_s
        return self.clock.vehicle_span(wall - self.heartbeat.rx_wall_s)

    def silence_s(self, wall_s: float | None = None) -> float:
        """Vehicle seconds since anything at all was heard from this system (inf if never)."""
        if not math.isfinite(self.last_rx_wall_s):
            return math.inf
        wall = time.monotonic() if wall_s is None else wall_s
        return self.clock.vehicle_span(wall - self.last_rx_wall_s)

    def state_age_s(self, wall_s: float | None = None) -> float:
        """Age of the freshest position sample in vehicle seconds (inf if none)."""
        if self.state is None:
            return math.inf
        wall = time.monotonic() if wall_s is None else wall_s
        return self.clock.vehicle_span(wall - self.state.rx_wall_s)

    @property
    def custom_mode(self) -> int | None:
        return self.heartbeat.custom_mode if self.heartbeat is not None else None

    @property
    def mode_name(self) -> str:
        if self.heartbeat is None or self.adapter is None:
            return "?"
        return self.adapter.mode_name(self.heartbeat.custom_mode)

    def in_guided(self) -> bool:
        hb, ad = self.heartbeat, self.adapter
        return hb is not None and ad is not None and ad.is_guided(hb.custom_mode)

    def handed_back(self) -> bool:
        hb, ad = self.heartbeat, self.adapter
        return hb is not None and ad is not None and ad.is_handed_back(hb.custom_mode)

    # ---- waiting --------------------------------------------------------------------------

    async def wait_heartbeat(self, timeout_s: float) -> Heartbeat:
        """The first autopilot HEARTBEAT; LinkTimeout naming the URL and system otherwise."""
        try:
            async with asyncio.timeout(timeout_s):  # not wait_for (3.11 cancel race)
                await self._hb_event.wait()
        except TimeoutError:
            raise LinkTimeout(
                self.url, timeout_s, f"autopilot heartbeat from system {self.system_id}"
            ) from None
        assert self.heartbeat is not None
        return self.heartbeat

    async def wait_position(self, timeout_s: float) -> VehicleState:
        """The first valid position sample."""
        try:
            async with asyncio.timeout(timeout_s):  # not wait_for (3.11 cancel race)
                await self._state_event.wait()
        except TimeoutError:
            raise LinkTimeout(
                self.url, timeout_s, f"GLOBAL_POSITION_INT from system {self.system_id}"
            ) from None
        assert self.state is not None
        return self.state

    async def wait_mode(self, predicate: Callable[[], bool], timeout_s: float, what: str) -> None:
        """Until predicate() holds after a heartbeat; VehicleStateError naming `what` if not."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        while not predicate():
            remaining = deadline - loop.time()
            if remaining <= 0:
                raise VehicleStateError(
                    self.system_id, f"not {what} within {timeout_s:g} s (mode {self.mode_name})"
                )
            self._mode_event.clear()
            try:
                async with asyncio.timeout(remaining):  # not wait_for (3.11 cancel race)
                    await self._mode_event.wait()
            except TimeoutError:
                continue

    async def states(self) -> AsyncIterator[VehicleState]:
        """Every new position sample as it arrives (samples arriving together: the newest)."""
        last = -1
        try:
            while True:
                self._state_event.clear()
                if self.state is not None and self.state.seq > last:
                    last = self.state.seq
                    yield self.state
                    continue
                await self._state_event.wait()
        finally:
            log.debug("%s: state stream closed", self.name)

    # ---- commands -------------------------------------------------------------------------

    def _require_adapter(self) -> Adapter:
        if self.adapter is None:
            raise VehicleStateError(self.system_id, "no autopilot heartbeat heard yet")
        return self.adapter

    async def command(self, spec: CommandSpec, first_timeout_s: float | None = None) -> int:
        """Send an acknowledged command; CommandRejected / CommandTimeout from the link."""
        return await self.link.command_long(
            self.system_id,
            self.component_id,
            spec.command,
            spec.params,
            timeout_s=self.command_timeout_s,
            retries=self.command_retries,
            first_timeout_s=first_timeout_s,
        )

    async def command_int(self, spec: IntCommandSpec, first_timeout_s: float | None = None) -> int:
        """Send an acknowledged COMMAND_INT (positions to 1e-7 deg)."""
        p1, p2, p3, p4 = spec.params
        return await self.link.command_int(
            self.system_id,
            self.component_id,
            spec.frame,
            spec.command,
            (p1, p2, p3, p4, spec.x, spec.y, spec.z),
            timeout_s=self.command_timeout_s,
            retries=self.command_retries,
            first_timeout_s=first_timeout_s,
        )

    async def get_param(self, name: bytes) -> float:
        """The value of one parameter (PARAM_REQUEST_READ, awaiting PARAM_VALUE), with retries."""
        return await self.set_param(self._require_adapter().param_read(name), echo_only=True)

    async def set_param(self, msg: Any, echo_only: bool = False) -> float:
        """Send a PARAM_SET and await the PARAM_VALUE echo (PARAM protocol), with retries;
        returns the value the vehicle reports (it may clamp)."""
        name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode()
        name = name.rstrip("\x00")
        wait = getattr(self.link, "wait_message", None)
        for _ in range(1 + self.command_retries):
            waiter = None
            if wait is not None:
                waiter = asyncio.ensure_future(
                    wait(
                        self.system_id,
                        "PARAM_VALUE",
                        self.command_timeout_s,
                        lambda m: str(m.param_id).rstrip("\x00") == name,
                    )
                )
                await asyncio.sleep(0)
            self.link.send(msg, self.system_id)
            if waiter is None:
                if echo_only:
                    raise VehicleStateError(self.system_id, f"cannot read parameter {name}")
                return float(msg.param_value)
            try:
                echo = await waiter
                return float(echo.param_value)
            except LinkTimeout:
                continue
        raise LinkTimeout(self.url, self.command_timeout_s, f"PARAM_VALUE {name}")

    async def loiter_at(self, lat_deg: float, lon_deg: float, alt_amsl_m: float) -> None:
        """Loiter around a point (DO_REPOSITION); the autopilot's default radius.

        Where the autopilot enters a mode of its own for it (PX4: AUTO.LOITER), a heartbeat
        showing that mode confirms it as an ACK would (see `switch_mode`: the final action
        of the lossy-links flight once went unconfirmed after 6 attempts); ArduPlane stays
        in GUIDED, so there only the ACK can."""
        adapter = self._require_adapter()
        send = self.command_int(
            reposition_command(lat_deg, lon_deg, alt_amsl_m), self._first_resend_s()
        )
        if not adapter.reposition_is_loiter_mode:
            await send
            return
        loiter = adapter.loiter_mode()
        await self._ack_or_mode(
            send, lambda mode: adapter.shows_mode(loiter, mode), "DO_REPOSITION"
        )

    async def arm(self) -> None:
        from guidance.mavlink.autopilots import arm_command

        await self.command(arm_command(True))

    async def switch_mode(self, spec: CommandSpec, first_timeout_s: float | None = None) -> None:
        """A mode change (DO_SET_MODE), done at its accepted COMMAND_ACK or at the first
        heartbeat heard after it was sent that shows the new mode, whichever comes first.

        Under loss the ACK can be lost on its way back while the autopilot has switched: the
        command protocol then retries (one timeout each) and, with every ACK lost, fails
        although the vehicle is in the mode. Meanwhile a PX4 aircraft released into OFFBOARD
        flew the pre-switch "keep your course" stream outside the law (the lossy-links flight
        under host load: uav2 entered the formation 3.7 s late, inside o1). Both autopilots
        report their mode in every HEARTBEAT (1 Hz), so the switch is confirmed by it too.
        A refusal still raises CommandRejected; a timeout with no heartbeat showing the
        mode, CommandTimeout.
        """
        adapter = self._require_adapter()
        await self._ack_or_mode(
            self.command(spec, first_timeout_s),
            lambda mode: adapter.shows_mode(spec, mode),
            spec.name,
        )

    async def _ack_or_mode(
        self, send: Coroutine[Any, Any, int], shows: Callable[[int], bool], what: str
    ) -> None:
        """Await the command `send` until its ACK, or until a heartbeat heard after it was
        sent shows the mode it asks for (`shows(custom_mode)`), whichever comes first."""
        sent = time.monotonic()

        def shown() -> bool:
            hb = self.heartbeat
            return hb is not None and hb.rx_wall_s >= sent and shows(hb.custom_mode)

        ack = asyncio.ensure_future(send)
        bound_s = (1 + self.command_retries) * self.command_timeout_s + 1.0  # outlasts the ACK's
        mode = asyncio.ensure_future(self.wait_mode(shown, bound_s, what))
        try:
            await asyncio.wait({ack, mode}, return_when=asyncio.FIRST_COMPLETED)
        finally:
            for f in (ack, mode):
                f.cancel()
            await asyncio.gather(ack, mode, return_exceptions=True)
        if shown():
            return
        ack.result()  # accepted, or the refusal / timeout it raised

    # The mode switches that decide who flies the aircraft (into the guided interface, and
    # the final action: loiter, loiter at a point, return) are first resent after this
    # fraction of the command timeout (0.3 s of a 1 s timeout; the bundled simulator's lossy
    # links have round trips of 0.1-0.14 s). Every lost second costs there: a PX4 aircraft
    # whose OFFBOARD command was lost stays held, or flies outside the law, until the resend
    # (the rear aircraft of the lossy-links flight, in 1 s late, caught up at 4 m/s and passed
    # o1 at 0.14-0.23 m, margin 0.25 m, in 4 of 78 runs); one whose final action was lost
    # flies on to its last offboard setpoint as the others turn onto their loiter circles
    # (uav1's DO_REPOSITION lost: 0.57 s after the others had switched it flew into uav3
    # entering its circle, and PX4's offboard-loss failsafe took it 0.36 s after that, before
    # the resend a full timeout on). A second command to the same mode or point changes nothing.
    FIRST_RESEND = 0.3

    def _first_resend_s(self) -> float:
        return self.FIRST_RESEND * self.command_timeout_s

    async def set_guided(self) -> None:
        await self.switch_mode(self._require_adapter().guided_mode(), self._first_resend_s())

    async def loiter(self) -> None:
        await self.switch_mode(self._require_adapter().loiter_mode(), self._first_resend_s())

    async def return_home(self) -> None:
        await self.switch_mode(self._require_adapter().return_mode(), self._first_resend_s())

    def setpoint_messages(
        self,
        heading_rad: float,
        speed_m_s: float,
        alt_rel_m: float,
        at: tuple[float, float] | None = None,
    ) -> list[Any]:
        """The adapter's messages for this setpoint from the freshest position (pure).

        at: (lat_deg, lon_deg) where the aircraft is predicted to be when the setpoint takes
        effect (the position the law used); default the last reported position."""
        adapter = self._require_adapter()
        if self.state is None:
            raise VehicleStateError(self.system_id, "no position yet")
        if not (
            math.isfinite(heading_rad) and math.isfinite(speed_m_s) and math.isfinite(alt_rel_m)
        ):
            raise ValueError(
                f"setpoint for {self.name} not finite: {heading_rad}, {speed_m_s}, {alt_rel_m}"
            )
        where = self.state.where()
        if at is not None and math.isfinite(at[0]) and math.isfinite(at[1]):
            # PX4 follows the line through this point: through where the aircraft will be,
            # not where it was a telemetry age and a link latency ago
            where = replace(where, lat_deg=at[0], lon_deg=at[1])
        # Stamp with the projected vehicle clock so the adapter's refresh logic runs on it.
        now_ms = int(self.clock.now_s() * 1000.0)
        where = replace(where, time_boot_ms=now_ms)
        return adapter.setpoint(where, heading_rad, speed_m_s, alt_rel_m)

    def send_setpoint(
        self,
        heading_rad: float,
        speed_m_s: float,
        alt_rel_m: float,
        at: tuple[float, float] | None = None,
    ) -> int:
        """Build and send this tick's setpoint; returns the number of messages sent."""
        msgs = self.setpoint_messages(heading_rad, speed_m_s, alt_rel_m, at)
        for m in msgs:
            self.link.send(m, self.system_id)
        return len(msgs)

    def hold_course_setpoint(self, alt_rel_m: float) -> int:
        """Setpoint continuing the present course and speed (streamed before the law starts)."""
        if self.state is None:
            raise VehicleStateError(self.system_id, "no position yet")
        return self.send_setpoint(
            self.state.course_rad, max(self.state.ground_speed_m_s, 0.1), alt_rel_m
        )
