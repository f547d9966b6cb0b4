"""The guidance service: flies a mission's formation over MAVLink with the LTM-APF law.

One asyncio process. Per aircraft: wait for heartbeat and a valid position -> (arm and take
off, if the mission says so) -> enter the autopilot's guided interface -> formation flight
-> at the target the mission's final action -> hand back. One control loop for the fleet
runs at the mission's rate on the vehicles' own clock (`time_boot_ms`, so an accelerated
simulator works): each tick takes the freshest state of every aircraft, converts it to the
mission's local ENU frame, runs the core, and sends each aircraft its setpoint through its
autopilot adapter. Observers (terminal view, MQTT bridge, recorder) receive snapshots and
events; operator commands arrive on an asyncio.Queue drained between ticks.

Faults: an aircraft silent for `link.heartbeat_timeout_s` (vehicle time) is LOST, taken
out of the formation graph, and re-entered when it is heard again; a lost leader triggers
the mission's `on_leader_lost` rule. `request_stop()` (SIGINT / SIGTERM) or an internal
error: every aircraft is commanded to its final action (loiter or return) before `run`
returns or raises, and the records are flushed.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
from collections import deque
from collections.abc import Callable, Sequence
from contextlib import AsyncExitStack
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

# The core is imported with the service, never lazily during a flight: importing it (scipy)
# takes about 0.5 s wall, and done on the event loop at the first OFFBOARD acknowledgement
# it stalled the setpoint stream for seconds of an accelerated vehicle's time, past PX4's
# COM_OF_LOSS_T (the simulator in another process kept flying and fell back to Hold).
from guidance.core import separation as sep
from guidance.core.formation_law import GuidanceLaw, promote_leader
from guidance.core.kinematics import (
    predict_sample,
    turn_rate_limit,
    velocity,
)
from guidance.core.scenario import Formation, Obstacles, Scenario
from guidance.errors import GuidanceError
from guidance.events import (
    AircraftStatus,
    EventKind,
    FleetObserver,
    FleetSnapshot,
    OperatorCommand,
    Phase,
    ServiceEvent,
)
from guidance.geo import LocalFrame
from guidance.mavlink.autopilots import (
    PX4_PRE_OFFBOARD_STREAM_S,
    AutopilotKind,
)
from guidance.mavlink.errors import CommandRejected, LinkError
from guidance.mavlink.urls import ConnectionUrl
from guidance.mavlink.vehicle import VehicleProxy, VehicleStateError

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]

MSG_GLOBAL_POSITION_INT = 33
MSG_ATTITUDE = 30
MSG_OBSTACLE_DISTANCE = 330


class ServiceError(GuidanceError):
    """The service cannot fly the mission as configured (names the aircraft and the reason)."""


# ---- configuration ------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class AircraftConfig:
    id: str
    system_id: int
    url: ConnectionUrl
    autopilot: AutopilotKind | None  # None: detect from the heartbeat ("auto")


@dataclass(frozen=True)
class ServiceConfig:
    """Everything the service needs, converted once from the mission (see `from_mission`)."""

    scenario: Scenario
    aircraft: tuple[AircraftConfig, ...]
    origin_lat_deg: float
    origin_lon_deg: float
    origin_alt_m: float = 0.0
    heartbeat_timeout_s: float = 3.0
    command_timeout_s: float = 1.0
    command_retries: int = 3
    connect_timeout_s: float = 10.0  # wall seconds to hear every aircraft at start
    signing_key: bytes | None = None
    on_leader_lost: str = "new_leader"  # or "loiter_all"
    final_action: str = "loiter"  # or "return"
    takeoff: bool = False
    takeoff_alt_m: float = 50.0
    sense_obstacles: bool = False
    time_scale: float | None = None  # vehicle seconds per wall second, if known (sim --speed)
    stale_after_s: float = 0.25  # a state older than this (vehicle time) counts as stale
    max_duration_s: float | None = None  # default: the scenario's duration_s
    out_dir: Path | None = None
    record_after_s: float = 0.5  # vehicle seconds recorded after the last arrival
    # an aircraft at its slot: "station_keep" (kept under the law until every aircraft has
    # arrived, then the fleet is handed back together) or "loiter" (its final action at
    # once, around a spread-out centre). Measured on S1 over MAVLink (4 flights each):
    # loiter had aircraft-aircraft contacts in 2, station_keep in none.
    on_arrival: str = "station_keep"
    # radius the aircraft loiter at when handed back (PARAM_SET at start-up; None: leave it)
    loiter_radius_m: float | None = None
    # NEAR_MISS when an aircraft's clearance to an obstacle (or its separation from another,
    # beyond d_coll) is under this margin; COLLISION under 0 / under d_coll (mission's
    # bridge.mqtt.near_miss_margin_m when it has one)
    near_miss_margin_m: float = 0.25
    # the step of the autopilot's inner loop as the law's setpoint lead and the sample
    # prediction model it (its time constants: the scenario's limits); default physics_dt_s
    inner_dt_s: float | None = None

    def __post_init__(self) -> None:
        seen: dict[tuple[ConnectionUrl, int], str] = {}
        for a in self.aircraft:
            # by the endpoint, not its spelling (ConnectionUrl equality ignores `text`)
            key = (a.url, a.system_id)
            if key in seen:
                raise ServiceError(
                    f"aircraft {seen[key]} and {a.id} both use system id {a.system_id} on "
                    f"{a.url.text}: each aircraft needs its own MAVLink system id"
                )
            seen[key] = a.id
        if self.on_leader_lost not in ("new_leader", "loiter_all"):
            raise ServiceError(
                f"on_leader_lost must be new_leader or loiter_all, got {self.on_leader_lost!r}"
            )
        if self.on_arrival not in ("loiter", "station_keep"):
            raise ServiceError(
                f"on_arrival must be loiter or station_keep, got {self.on_arrival!r}"
            )
        if self.final_action not in ("loiter", "return"):
            raise ServiceError(f"final_action must be loiter or return, got {self.final_action!r}")

    @staticmethod
    def from_mission(mission: Any, **overrides: Any) -> ServiceConfig:
        """Build from a `guidance.mission.Mission` (typed sections), with field overrides."""
        from guidance.mavlink.signing import load_key

        key = None
        if mission.link.signing is not None:
            key = load_key(mission.link.signing.key_env, mission.link.signing.key_file)
        aircraft = tuple(
            AircraftConfig(
                a.id,
                a.system_id,
                ConnectionUrl.parse(a.url),
                None if a.autopilot == "auto" else AutopilotKind(a.autopilot),
            )
            for a in mission.aircraft
        )
        cfg = ServiceConfig(
            scenario=mission.to_scenario(),
            aircraft=aircraft,
            origin_lat_deg=mission.origin.lat_deg,
            origin_lon_deg=mission.origin.lon_deg,
            origin_alt_m=mission.origin.alt_m,
            heartbeat_timeout_s=mission.link.heartbeat_timeout_s,
            command_timeout_s=mission.link.command_timeout_s,
            command_retries=mission.link.command_retries,
            signing_key=key,
            on_leader_lost=mission.on_leader_lost,
            final_action=mission.final_action,
            takeoff=mission.takeoff.enabled,
            takeoff_alt_m=mission.takeoff.altitude_m,
            sense_obstacles=mission.sensing.obstacle_distance,
        )
        mqtt = getattr(getattr(mission, "bridge", None), "mqtt", None)
        if mqtt is not None:
            cfg = replace(cfg, near_miss_margin_m=float(mqtt.near_miss_margin_m))
        return replace(cfg, **overrides) if overrides else cfg


# ---- per-aircraft bookkeeping -----------------------------------------------------------


@dataclass
class Slot:
    """One aircraft in the service."""

    index: int
    cfg: AircraftConfig
    proxy: VehicleProxy
    phase: Phase = Phase.CONNECTING
    last_seq: int = -1  # the sample used on the previous tick
    stale_ticks: int = 0
    lost_count: int = 0
    heading_cmd: float = math.nan
    speed_cmd: float = math.nan
    task: asyncio.Task[None] | None = None  # its start-up step (`_all`)
    rejoin: asyncio.Task[None] | None = None  # a re-entry (link back, resume): one at a time
    error: BaseException | None = None
    guided_since_wall: float | None = None
    guided_confirmed: bool = False  # a heartbeat since the switch showed the guided mode
    arrived_t: float = math.nan  # mission time of its first arrival (D22)
    rtt_s: float = 0.0  # TIMESYNC round trip, vehicle seconds (smoothed)
    loiter_radius_m: float = math.nan  # as the autopilot confirmed it
    final_task: asyncio.Task[bool] | None = None


# a tick this late (wall s) first lets the loop read what arrived during the stall
LATE_YIELD_S = 0.02
# a sample is predicted across its age and the round trip up to this long (vehicle s). S1 over
# MAVLink with 10 % loss: at 0.5 s, 300 ms each way had a contact in 1 of 3 PX4 runs; at 1 s,
# 100-400 ms each way flew in in 39 of 40 runs (bench/RESULTS.md, 2026-12-13)
PREDICT_MAX_S = 1.0
# the fleet is handed back at a moment no two aircraft are about to meet (over this look-ahead,
# vehicle s; `_clear_to_hand_back`), station keeping until then, at most HANDBACK_WAIT_S longer
HANDBACK_CLEAR_S = 1.0
HANDBACK_WAIT_S = 3.0
# ... and none would meet on its way onto its loiter circle, flown over this long (vehicle s;
# at the station keepers' 1 m/s a spread circle 2-3 m away is reached in about that time)
HANDBACK_ENTRY_S = 3.0


@dataclass
class TickStats:
    """Timing of the control loop, for the benchmarks (wall seconds)."""

    ticks: int = 0
    missed: int = 0
    lateness_s: list[float] = field(default_factory=list)  # wake-up vs scheduled
    tick_to_wire_s: list[float] = field(default_factory=list)  # wake-up -> last setpoint sent
    stale_samples: int = 0
    clock_fallbacks: int = 0  # the vehicles' clock fell back behind the schedule (re-anchored)
    keep: int = 100_000

    def add(self, lateness: float, to_wire: float) -> None:
        self.ticks += 1
        if len(self.lateness_s) < self.keep:
            self.lateness_s.append(lateness)
            self.tick_to_wire_s.append(to_wire)


@dataclass(frozen=True)
class FlightResult:
    """How a flight ended."""

    reason: str  # "arrived", "duration", "stopped", "leader_lost", "aborted", "error", "external"
    t_s: float
    phases: dict[str, Phase]
    stats: TickStats
    trajectory: Any  # guidance.trajectory.Trajectory or None (no formation tick ran)


class Law:
    """Holder of the core law and its state; formation changes keep the state (core API)."""

    def __init__(
        self, config: ServiceConfig, formation: Formation, q0: FloatArray, t0: float
    ) -> None:
        sc = config.scenario
        self.impl = GuidanceLaw(
            formation,
            sc.params,
            sc.limits,
            sc.method,
            sc.plant,
            1.0 / sc.control_rate_hz,
            tau_heading_s=sc.limits.tau_heading_s,
            tau_speed_s=sc.limits.tau_speed_s,
            inner_dt_s=config.inner_dt_s if config.inner_dt_s is not None else sc.physics_dt_s,
            altitude_m=sc.altitude_m,
            # station keeping: an aircraft at its slot stays under the law (core docstring)
            keep_arrived=config.on_arrival == "station_keep",
        )
        self.state: Any = self.impl.initial_state(q0, t0)
        self.q_gamma = np.asarray(self.state.gamma_anchor, dtype=np.float64)

    def tick(
        self,
        q: FloatArray,
        psi: FloatArray,
        v: FloatArray,
        obstacles: Obstacles,
        t: float,
        active: NDArray[np.bool_],
    ) -> Any:
        if math.isfinite(self.state.t) and t <= self.state.t:
            t = self.state.t + 1e-6  # the projected vehicle clock may step back a little
        self.state, out = self.impl.tick(self.state, q, psi, v, obstacles, t, active=active)
        self.q_gamma = np.asarray(out.diagnostics.q_gamma, dtype=np.float64)
        return out

    def restart(self, q: FloatArray, t: float) -> None:
        """A fresh law state from positions q at time t (after a pause)."""
        self.state = self.impl.initial_state(q, t)

    def set_formation(self, formation: Formation, reset_arrival: bool) -> None:
        self.impl = self.impl.with_formation(formation)
        if reset_arrival:
            n = formation.n
            self.state = replace(
                self.state, arrived=np.zeros(n, dtype=bool), arrival_t=np.full(n, np.nan)
            )

    def gamma(self) -> FloatArray:
        return self.q_gamma

    def gamma_at(self, t: float) -> FloatArray:
        """q_gamma at mission time t (D5): a sample of the truth is compared with the
        navigation point of its own time, not of the tick's (ahead of it by a stall)."""
        return np.asarray(self.impl.gamma(self.state, t)[0], dtype=np.float64)

    @property
    def arrival_t(self) -> FloatArray:
        return np.asarray(self.state.arrival_t, dtype=np.float64)


# ---- the service --------------------------------------------------------------------------


# ground truth for the records (a simulator's): (q, psi, v) now, or (q, psi, v, t) with t its
# own clock, vehicle seconds (the simulator's time_boot_ms / 1000)
TruthSource = Callable[
    [],
    tuple[FloatArray, FloatArray, FloatArray]
    | tuple[FloatArray, FloatArray, FloatArray, float]
    | None,
]


class FormationService:
    """Flies one mission. `await service.run()`; `service.request_stop()` from a signal."""

    def __init__(
        self,
        config: ServiceConfig,
        *,
        observers: Sequence[FleetObserver] = (),
        commands: asyncio.Queue[OperatorCommand] | None = None,
        truth: TruthSource | None = None,
        link_factory: Callable[..., Any] | None = None,
    ) -> None:
        self.config = config
        self.scenario = config.scenario
        self.observers = list(observers)
        self.commands = commands
        self.truth = truth
        self._link_factory = link_factory
        self.frame = LocalFrame(config.origin_lat_deg, config.origin_lon_deg, config.origin_alt_m)
        self.n = len(config.aircraft)
        self.slots: list[Slot] = []
        self.stats = TickStats()
        self.formation = self.scenario.formation
        self.known_obstacles: dict[str, tuple[float, float, float]] = {}
        ids = self._obstacle_ids()
        for k in range(self.scenario.obstacles.m):
            c = self.scenario.obstacles.centre[k]
            self.known_obstacles[ids[k]] = (
                float(c[0]),
                float(c[1]),
                float(self.scenario.obstacles.radius[k]),
            )
        self.law: Law | None = None
        # the fleet clock (see `_fleet_time`) at the law's t = 0: its first controlled tick
        self.t0_vehicle_s: float | None = None
        # per aircraft: (offset of its time_boot_ms clock from the fleet clock, its clock's
        # reset count when the offset was taken)
        self._clock_offsets: dict[int, tuple[float, int]] = {}
        self._fleet_last: tuple[float, float, float] | None = None  # (wall, fleet t, scale)
        self.t_s = 0.0
        self.tick_no = 0
        self._wire_t: float | None = None  # when the last tick's last setpoint went out
        # (tick, heading per aircraft, NaN where none) of the last setpoints sent, if any
        self._sent: tuple[int, FloatArray] | None = None
        # (wall, heading, speed per aircraft, NaN where none) of the setpoints of the ticks
        # over the last PREDICT_MAX_S and more: what each sample is predicted through
        self._sent_log: deque[tuple[float, FloatArray, FloatArray]] = deque()
        self._stop = asyncio.Event()
        self._stop_reason = "stopped"
        self._paused = False
        self._restart_due = False  # a resume: the law restarts at its first controlled tick
        self._held_at_start: set[int] = set()  # see `_late_release`
        self._arrived = np.zeros(self.n, dtype=bool)
        self._samples: list[
            tuple[float, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]
        ] = []
        self._events: list[ServiceEvent] = []
        self._stalls = np.zeros(self.n, dtype=np.int64)
        self._escapes = np.zeros(self.n, dtype=np.int64)
        self._recorder: Any = None
        self.links: dict[ConnectionUrl, Any] = {}
        self._unexpected: dict[ConnectionUrl, set[int]] = {}
        # open contact episodes: (kind, i, j) -> "near_miss" | "collision" (hysteresis)
        self._contacts: dict[tuple[str, int, int], str] = {}

    def _obstacle_ids(self) -> list[str]:
        return [f"o{k + 1}" for k in range(self.scenario.obstacles.m)]

    # ---- observers --------------------------------------------------------------------

    def add_observer(self, obs: FleetObserver) -> None:
        self.observers.append(obs)

    def _emit(self, kind: EventKind, aircraft: str | None, detail: str = "") -> None:
        ev = ServiceEvent(self.t_s, kind, aircraft, detail)
        self._events.append(ev)
        log.info("t=%.2f %s %s %s", ev.t_s, kind.value, aircraft or "fleet", detail)
        for o in self.observers:
            try:
                o.on_event(ev)
            except Exception:  # an observer's bug must never stall or kill the flight
                log.exception("observer %r failed on_event", o)

    def _set_phase(self, slot: Slot, phase: Phase) -> None:
        if slot.phase is not phase:
            old = slot.phase
            slot.phase = phase
            self._emit(EventKind.PHASE, slot.cfg.id, f"{old.value}->{phase.value}")

    # ---- lifecycle ----------------------------------------------------------------------

    @property
    def stop_requested(self) -> bool:
        return self._stop.is_set()

    def request_stop(self, reason: str = "stopped") -> None:
        """Ask the flight to end: every aircraft gets its final action, records are flushed."""
        if not self._stop.is_set():
            self._stop_reason = reason
            self._stop.set()

    async def run(self) -> FlightResult:
        """Connect, fly, hand back. Raises ServiceError / LinkError on a start-up failure
        (after handing back whatever was already flying)."""
        from guidance.mavlink.link import MavlinkLink

        factory = self._link_factory or MavlinkLink.open
        cfg = self.config
        async with AsyncExitStack() as stack:
            signing = None
            if cfg.signing_key is not None:
                from guidance.mavlink.signing import SigningConfig

                signing = SigningConfig(key=cfg.signing_key, link_id=0)
            # one link per endpoint: `udp:127.0.0.1:14540` and `udpin://127.0.0.1:14540` are
            # one socket (ConnectionUrl equality and hash ignore how the URL was spelled)
            by_url: dict[ConnectionUrl, list[AircraftConfig]] = {}
            for a in cfg.aircraft:
                by_url.setdefault(a.url, []).append(a)
            scale = cfg.time_scale or 1.0
            for url_key, group in by_url.items():
                tlog = None
                if cfg.out_dir is not None:
                    from guidance.mavlink.tlog import TlogWriter

                    name = "_".join(a.id for a in group)
                    tlog = stack.enter_context(TlogWriter(cfg.out_dir / f"{name}.tlog"))
                link = await stack.enter_async_context(
                    factory(
                        group[0].url,
                        source_system=255,
                        source_component=190,
                        signing=signing,
                        tlog=tlog,
                        # 1 Hz of the vehicles' clock: ArduPlane's GCS failsafe listens for it
                        heartbeat_hz=1.0 * scale,
                    )
                )
                self.links[url_key] = link
                known = {a.system_id for a in group}
                seen = self._unexpected.setdefault(url_key, set())

                def _new(
                    sysid: int, _msg: Any, known: set[int] = known, seen: set[int] = seen
                ) -> None:
                    if sysid not in known and sysid != 255:
                        seen.add(sysid)

                link.on_new_system(_new)
            for k, a in enumerate(cfg.aircraft):
                proxy = VehicleProxy(
                    self.links[a.url],
                    a.system_id,
                    name=a.id,
                    url=a.url.text,
                    expected=a.autopilot,
                    time_scale=cfg.time_scale,
                    # the mission's timeouts are in the vehicles' time (an accelerated
                    # simulator answers K times sooner on the wall clock)
                    command_timeout_s=cfg.command_timeout_s / scale,
                    command_retries=cfg.command_retries,
                )
                self.slots.append(Slot(k, a, proxy))
            if cfg.out_dir is not None:
                self._recorder = _StreamingCsv(cfg.out_dir / "trajectories.csv", self.scenario.ids)
                stack.callback(self._recorder.close)
            return await self._fly()

    async def _timesync_loop(self) -> None:
        """Round trip to every aircraft (TIMESYNC), smoothed: the state used by the law is
        predicted over it (the telemetry's way in plus the setpoint's way out)."""
        while True:
            for sl in self.slots:
                link = sl.proxy.link
                if sl.phase in (Phase.LOST, Phase.CONNECTING) or not hasattr(
                    link, "measure_timesync"
                ):
                    continue
                try:
                    sample = await link.measure_timesync(sl.cfg.system_id, timeout_s=0.5)
                except asyncio.CancelledError:
                    raise
                except Exception as exc:  # lost in transit (or refused): no sample this time
                    log.debug("%s: no TIMESYNC sample: %s", sl.cfg.id, exc)
                    continue
                rtt = sl.proxy.clock.vehicle_span(sample.rtt_ns * 1e-9)
                sl.rtt_s = rtt if sl.rtt_s == 0.0 else 0.8 * sl.rtt_s + 0.2 * rtt
            await asyncio.sleep(0.25)

    # A helper task told to end gets this long (wall) to do so; the flight's end never waits
    # on one longer (the exit after SIGTERM is bounded even if a task misbehaves).
    TASK_END_WAIT_S = 1.0

    async def _fly(self) -> FlightResult:
        loop_task = asyncio.create_task(self._control_loop(), name="control-loop")
        sync_task = asyncio.create_task(self._timesync_loop(), name="timesync")
        try:
            return await self._fly_inner(loop_task)
        finally:
            await _end_task(sync_task, self.TASK_END_WAIT_S)

    async def _fly_inner(self, loop_task: asyncio.Task[str]) -> FlightResult:
        reason = "stopped"
        try:
            try:
                await self._bring_up_all()
            except BaseException:
                loop_task.cancel()
                raise
            stop_wait = asyncio.create_task(self._stop.wait())
            done, _ = await asyncio.wait(
                {loop_task, stop_wait}, return_when=asyncio.FIRST_COMPLETED
            )
            stop_wait.cancel()
            if loop_task in done:
                exc = loop_task.exception()
                if exc is not None:
                    raise exc
                reason = loop_task.result()
            else:
                reason = self._stop_reason
                await _end_task(loop_task, self.TASK_END_WAIT_S)
        except BaseException as exc:
            if not isinstance(
                exc, (asyncio.CancelledError, KeyboardInterrupt, LinkError, ServiceError)
            ):
                log.exception("internal error: handing back every aircraft")
            reason = "error"
            await self._hand_back_all(shielded=True)
            self._finish(reason)
            raise
        await self._hand_back_all(shielded=True)
        return self._finish(reason)

    async def _all(self, make: Callable[[Slot], Any], what: str) -> None:
        """Run one start-up step for every aircraft at once; the first failure is raised."""
        for s in self.slots:
            s.task = asyncio.create_task(make(s), name=f"{what}-{s.cfg.id}")
        results = await asyncio.gather(
            *(s.task for s in self.slots if s.task), return_exceptions=True
        )
        errors = [r for r in results if isinstance(r, BaseException)]
        for e in errors:
            if isinstance(e, asyncio.CancelledError):
                raise e
        if errors:
            if len(errors) > 1:
                log.error(
                    "%s failed for %d aircraft: %s", what, len(errors), "; ".join(map(str, errors))
                )
            raise errors[0]

    async def _bring_up_all(self) -> None:
        """Start-up in steps taken by the whole fleet together, so the formation starts from
        where the aircraft are at one instant: connect -> (take off) -> stream setpoints
        where the autopilot wants them first (PX4) -> switch everyone to the guided interface
        together -> the law starts."""
        await self._all(self._bring_up, "connect")
        for s in self.slots:
            self._set_phase(s, Phase.ENTERING)
        if any(
            s.proxy.adapter is not None and s.proxy.adapter.stream_before_mode for s in self.slots
        ):
            # PX4 wants the stream for more than a second (its clock) before the switch
            scale = self.config.time_scale or self._ref_slot().proxy.clock.scale
            await asyncio.sleep(PX4_PRE_OFFBOARD_STREAM_S / scale)
        await self._all(lambda s: self._enter_guided(s, stream_first=False), "enter")

    async def _bring_up(self, slot: Slot) -> None:
        cfg, p = self.config, slot.proxy
        try:
            await p.wait_heartbeat(cfg.connect_timeout_s)
        except LinkError as exc:
            heard = self._unexpected.get(slot.cfg.url, set())
            if heard:
                raise ServiceError(
                    f"{slot.cfg.id}: {exc}; on that endpoint system id(s) "
                    f"{', '.join(map(str, sorted(heard)))} answered instead: check the mission's "
                    "system_id for this aircraft"
                ) from None
            raise
        assert p.kind is not None
        if slot.cfg.autopilot is not None and slot.cfg.autopilot is not p.kind:
            # adapt: the heartbeat is the truth about what is on the other end
            self._emit(
                EventKind.PHASE,
                slot.cfg.id,
                f"autopilot mismatch: mission says {slot.cfg.autopilot.value}, heartbeat says "
                f"{p.kind.value}; using the {p.kind.value} adapter",
            )
            log.warning(
                "%s: mission says autopilot %s, its HEARTBEAT says %s: using the %s adapter",
                slot.cfg.id,
                slot.cfg.autopilot.value,
                p.kind.value,
                p.kind.value,
            )
        await p.wait_position(cfg.connect_timeout_s)
        rate = self.scenario.control_rate_hz
        link = p.link
        for msg_id, hz in ((MSG_GLOBAL_POSITION_INT, max(2.0 * rate, 10.0)), (MSG_ATTITUDE, rate)):
            with contextlib.suppress(Exception):  # a stream the vehicle already sends faster
                link.set_message_interval(slot.cfg.system_id, msg_id, hz)
        if cfg.sense_obstacles:
            with contextlib.suppress(Exception):
                link.set_message_interval(slot.cfg.system_id, MSG_OBSTACLE_DISTANCE, 10.0)
        if cfg.loiter_radius_m is not None and p.adapter is not None:
            # a slot spacing of metres wants tight circles once an aircraft is handed back;
            # the spread of the loiter centres assumes this radius, so it is confirmed
            got = await p.set_param(p.adapter.loiter_radius(cfg.loiter_radius_m))
            slot.loiter_radius_m = got
        elif p.adapter is not None:
            # not ours to change: read the radius the autopilot will circle at, so the
            # hand-back spreads the loiter centres by it (circles around the aircraft's own
            # positions, metres apart, would cross)
            try:
                slot.loiter_radius_m = await p.get_param(p.adapter.loiter_radius_param)
            except LinkError as exc:
                log.warning("%s: loiter radius not read (%s): loitering in place", slot.cfg.id, exc)
        assert p.heartbeat is not None
        if cfg.takeoff and not p.heartbeat.armed:
            self._set_phase(slot, Phase.TAKEOFF)
            assert p.adapter is not None and p.state is not None
            for spec in p.adapter.takeoff(p.state.where(), cfg.takeoff_alt_m):
                await p.command(spec)
            await self._wait_altitude(slot, 0.9 * cfg.takeoff_alt_m)

    async def _wait_altitude(self, slot: Slot, alt_m: float) -> None:
        p = slot.proxy
        deadline = time.monotonic() + max(
            self.config.connect_timeout_s, 120.0 / (self.config.time_scale or 1.0)
        )
        while p.state is None or p.state.alt_rel_m < alt_m:
            if time.monotonic() > deadline:
                raise VehicleStateError(slot.cfg.system_id, f"did not climb to {alt_m:g} m")
            await asyncio.sleep(0.02)

    async def _enter_guided(self, slot: Slot, stream_first: bool = True) -> None:
        """Into GUIDED / OFFBOARD. PX4: the loop streams setpoints first (phase ENTERING).

        The accepted COMMAND_ACK is taken as the switch (the heartbeat confirming it comes up
        to a second later; `_update_links` watches the mode from then on).
        """
        p = slot.proxy
        assert p.adapter is not None
        if slot.phase in (Phase.EXTERNAL, Phase.HANDED_BACK):
            return  # let go: never commanded back into the guided interface
        self._set_phase(slot, Phase.ENTERING)
        scale = self.config.time_scale or p.clock.scale
        if stream_first and p.adapter.stream_before_mode:
            await asyncio.sleep(PX4_PRE_OFFBOARD_STREAM_S / scale)
        last: BaseException | None = None
        for _ in range(5):
            if slot.phase is not Phase.ENTERING:
                return  # decided otherwise meanwhile (lost, paused, let go): no switch
            try:
                await p.set_guided()
                slot.guided_since_wall = time.monotonic()
                slot.guided_confirmed = False
                # under the law from the next tick (`_tick` starts the law, t = 0, at the
                # first tick with an aircraft in the guided interface; the rest join its
                # graph as they come in), never left flying uncommanded meanwhile
                if slot.phase is Phase.ENTERING and not self._paused:
                    self._set_phase(slot, Phase.FORMATION)
                return
            except CommandRejected as exc:
                # PX4 answers TEMPORARILY_REJECTED while its offboard signal is not yet valid
                last = exc
                await asyncio.sleep(0.3 / scale)
        assert last is not None
        raise last

    def _start_law(self, q: FloatArray, wall: float) -> None:
        """The law's t = 0 is this tick: the first one whose setpoints reach an aircraft in
        the guided interface, i.e. when the aircraft are released to the law (the bundled
        simulator's frozen start is released by the first setpoint in OFFBOARD / the first
        GUIDED_CHANGE_HEADING), as the offline run starts its law at t = 0 with the aircraft
        at their start states. (Started at the first COMMAND_ACK instead, the law's clock ran
        ahead of the aircraft by the time to the next tick plus any stall before it: a common
        offset of 0.2-0.4 s between online and offline paths, issue 4.)"""
        now = self._fleet_time(wall)
        t0 = now if now is not None else 0.0
        q0 = q.copy()
        # Aircraft held at their start that were released before this tick (by the setpoint
        # streamed while their OFFBOARD switch was not yet acknowledged, and a loop stall
        # before the acknowledgement was read: measured 0.22 s once): the law's t = 0 goes
        # back to the earliest such release, from where they were held
        for s in self.slots:
            rel, off = s.proxy.release, self._clock_offsets.get(s.index)
            if rel is None or off is None or now is None:
                continue
            t_rel = rel[0] - off[0]  # on the fleet clock
            if now - 1.0 < t_rel < t0:
                t0 = t_rel
            if now - 1.0 < t_rel <= now:
                x, y = self.frame.to_enu(rel[1].lat_deg, rel[1].lon_deg)
                q0[s.index] = (float(x), float(y))
        self.t0_vehicle_s = t0
        self.law = Law(self.config, self.formation, q0, 0.0)
        self.t_s = 0.0 if now is None else now - t0
        # aircraft still held now: released by this tick's setpoints (see `_late_release`)
        self._held_at_start = {
            s.index
            for s in self.slots
            if s.proxy.state is not None and s.proxy.state.held and s.phase is Phase.FORMATION
        }

    def _late_release(self) -> None:
        """Aircraft held at the law's start that all left their start later than t = 0: t = 0
        moves on to the earliest of those releases (the mission time then waits, `t_s` never
        steps back, until the vehicles' clock has caught up), so the navigation point does
        not run ahead of aircraft still held. (The simulator shares the service's event
        loop: after a stall it ran its catch-up physics before it read the first setpoint,
        and released the aircraft 0.09 s after the law's first tick.)"""
        if not self._held_at_start or self.t0_vehicle_s is None:
            return
        times = []
        for i in self._held_at_start:
            s = self.slots[i]
            rel, off = s.proxy.release, self._clock_offsets.get(i)
            if rel is None or off is None or rel[0] - off[0] < self.t0_vehicle_s - 1e-3:
                if self.t_s < 1.0 and s.phase is Phase.FORMATION:
                    return  # not yet moved off its start: wait for it (up to 1 s)
                continue
            times.append(rel[0] - off[0])
        self._held_at_start = set()
        if times and min(times) > self.t0_vehicle_s:
            log.info(
                "aircraft released %.3f s after the law's t = 0: t = 0 moved on to it",
                min(times) - self.t0_vehicle_s,
            )
            self.t0_vehicle_s = min(times)

    def _ref_slot(self) -> Slot:
        for s in self.slots:
            if s.proxy.clock.known and s.phase is not Phase.LOST:
                return s
        return self.slots[0]

    # ---- the fleet's clock --------------------------------------------------------------

    def _fleet_time(self, wall: float) -> float | None:
        """The fleet's clock at wall time `wall`, vehicle seconds (None before any aircraft's
        clock is known).

        The reference aircraft's time_boot_ms projected to `wall`, minus that aircraft's
        offset from the fleet clock. Each aircraft's offset is fixed when its clock is first
        known (again after a reboot restarts it), from the fleet clock then: real aircraft
        boot at different times, so their time_boot_ms differ by minutes, and the mission
        time and the tick schedule must not jump when the reference aircraft changes (it is
        lost, say)."""
        base: float | None = None
        for s in sorted(self.slots, key=lambda s: s.phase is Phase.LOST):
            c, o = s.proxy.clock, self._clock_offsets.get(s.index)
            if c.known and o is not None and o[1] == c.resets:
                base = c.now_s(wall) - o[0]
                break
        if base is None and self._fleet_last is not None:
            w0, t0, k = self._fleet_last  # every aligned clock restarted: run on by the wall
            base = t0 + k * (wall - w0)
        for s in self.slots:
            c, o = s.proxy.clock, self._clock_offsets.get(s.index)
            if not c.known or (o is not None and o[1] == c.resets):
                continue
            if base is None:
                base = c.now_s(wall)  # the first clock known defines the fleet clock
            self._clock_offsets[s.index] = (c.now_s(wall) - base, c.resets)
        if base is not None:
            self._fleet_last = (wall, base, self._ref_slot().proxy.clock.scale)
        return base

    # ---- the control loop ---------------------------------------------------------------

    def _mission_time(self, wall: float | None = None) -> float:
        now = self._fleet_time(time.monotonic() if wall is None else wall)
        if self.t0_vehicle_s is None or now is None:
            return 0.0
        return now - self.t0_vehicle_s

    async def _control_loop(self) -> str:
        """The fleet's tick, on the vehicles' clock. Returns the reason the flight ended."""
        period = 1.0 / self.scenario.control_rate_hz
        duration = self.config.max_duration_s or self.scenario.duration_s
        next_vehicle_t: float | None = None
        ended: str | None = None
        end_t = math.inf
        while True:
            ref = self._ref_slot()
            scale = self.config.time_scale or (
                ref.proxy.clock.scale if ref.proxy.clock.known else 1.0
            )
            fleet_now = self._fleet_time(time.monotonic())
            if fleet_now is not None:
                if next_vehicle_t is None:
                    next_vehicle_t = fleet_now
                if next_vehicle_t - fleet_now > period:
                    # the vehicles' clock fell back: the schedule had run on a projection
                    # across a pause their telemetry then showed they did not fly (a
                    # simulator that slipped with the host). Waiting for the projected time
                    # left them 0.3 s without a tick at 4 m/s in S6's second row, and uav3
                    # turned into the o4-o5 gap too late. The schedule follows the clock.
                    self.stats.clock_fallbacks += 1
                    next_vehicle_t = fleet_now + period
                wait_wall = (next_vehicle_t - fleet_now) / scale
                scheduled_wall = time.monotonic() + max(wait_wall, 0.0)
            else:
                wait_wall = period
                scheduled_wall = time.monotonic() + wait_wall
            if wait_wall > 0:
                await asyncio.sleep(wait_wall)
            wake = time.monotonic()
            lateness = wake - scheduled_wall
            if lateness > LATE_YIELD_S:
                # the host stalled (a loaded or virtualised machine pauses every process at
                # once): let the telemetry that queued meanwhile in, so the tick uses it and
                # the vehicles' clocks are re-anchored, rather than projecting across the stall
                await asyncio.sleep(0.001)
                wake = time.monotonic()
            if next_vehicle_t is not None:
                next_vehicle_t += period
                now_v = self._fleet_time(wake)
                if now_v is None:
                    now_v = next_vehicle_t
                if now_v > next_vehicle_t + period:  # fell behind by more than a period
                    behind = int((now_v - next_vehicle_t) / period)
                    self.stats.missed += behind
                    next_vehicle_t += behind * period
            self._drain_commands()
            end = self._tick(wake)
            wire_t = self._wire_t
            self.stats.add(lateness, (wire_t if wire_t is not None else time.monotonic()) - wake)
            if end is None:
                ended = None  # flying on (a new target or formation while station keeping)
            elif ended is None:
                # keep recording a moment after the last arrival: telemetry lags the truth
                ended, end_t = end, self.t_s + self.config.record_after_s
            if ended is not None and self.t_s >= end_t and self._hand_back_now(ended, end_t):
                return ended
            if self.law is not None and self.t_s >= duration:
                return ended or "duration"

    def _hand_back_now(self, ended: str, end_t: float) -> bool:
        """Station keeping ends at a clear moment (or HANDBACK_WAIT_S after the record's end)."""
        if ended != "arrived" or self.config.on_arrival != "station_keep":
            return True
        return self.t_s >= end_t + HANDBACK_WAIT_S or self._clear_to_hand_back()

    def _clear_to_hand_back(self) -> bool:
        """Whether the aircraft still flying keep the loiter spread's margin (2 d_coll + 0.2 m)
        from each other over the next HANDBACK_CLEAR_S on their present velocities, and on
        their ways onto the loiter circles they are about to be sent to (HANDBACK_ENTRY_S,
        `separation.loiter_entry_miss`). Once handed back nobody separates them: two
        station-keeping aircraft converging at 0.7 m were handed back and flew into each
        other on the way to their circles (S1, lossy links); so did two that were apart, each
        turning round onto its circle (the same flight, once in 100 runs under host load)."""
        q, psi, v, ok = self._fleet_arrays(time.monotonic(), count=False)
        on = (Phase.FORMATION, Phase.ARRIVED)
        present = np.array([s.phase in on for s in self.slots]) & ok
        idx = np.flatnonzero(present)
        d = 2.0 * self.scenario.params.d_coll_u_m + 0.2
        if not sep.pairs_clear(q[idx], velocity(psi[idx], v[idx]), HANDBACK_CLEAR_S, d):
            return False
        r = self._loiter_radius()
        if self.config.final_action != "loiter" or r is None or idx.size < 2:
            return True
        centres = self.loiter_centres(q, psi, present)
        if centres is None:  # (loitering in place: no way to fly)
            return True
        lim = self.scenario.limits
        v_fly = np.clip(v[idx], lim.v_min_m_s, lim.v_max_m_s)
        dt = 1.0 / self.scenario.control_rate_hz
        miss = sep.loiter_entry_miss(
            q[idx], psi[idx], v_fly, centres[idx], r, turn_rate_limit(v_fly, lim), dt,
            HANDBACK_ENTRY_S, dt,
        )  # fmt: skip
        return miss >= d

    def _fleet_arrays(
        self, wall: float, count: bool = True
    ) -> tuple[FloatArray, FloatArray, FloatArray, NDArray[np.bool_]]:
        """q (N,2), psi, v from the freshest samples; ok[i] False where no usable sample.

        A sample not newer than the one used last tick, or older than `stale_after_s`, is
        stale: it is counted, and like every sample predicted to when this tick's setpoint
        takes effect (never passed as a new measurement); one older than the heartbeat
        timeout is not used at all.
        """
        n = self.n
        lat = np.zeros(n)
        lon = np.zeros(n)
        psi = np.zeros(n)
        v = np.zeros(n)
        w = np.zeros(n)
        age = np.zeros(n)
        ok = np.zeros(n, dtype=bool)
        rtts = [s.rtt_s for s in self.slots if s.rtt_s > 0.0]
        fleet_rtt = float(np.median(rtts)) if rtts else 0.0
        for s in self.slots:
            st = s.proxy.state
            if st is None:
                continue
            a = s.proxy.state_age_s(wall)
            if a > self.config.heartbeat_timeout_s:
                continue
            i = s.index
            lat[i], lon[i] = st.lat_deg, st.lon_deg
            psi[i], v[i] = st.course_rad, st.ground_speed_m_s
            w[i] = st.turn_rate_rad_s
            # predicted to when this tick's setpoint takes effect: time since receipt plus
            # the round trip (telemetry in, setpoint out; the fleet's median until this
            # aircraft has its own sample), at most PREDICT_MAX_S
            rtt = s.rtt_s if s.rtt_s > 0.0 else fleet_rtt
            # (a held aircraft, see VehicleState.held, is where it reports until released:
            # the law's start state, t = 0, is its held state, as offline)
            age[i] = 0.0 if st.held else min(a + rtt, PREDICT_MAX_S)
            ok[i] = True
            if count and (st.seq <= s.last_seq or a > self.config.stale_after_s):
                s.stale_ticks += 1
                self.stats.stale_samples += 1
            s.last_seq = st.seq
        x, y = self.frame.to_enu(lat, lon)
        q0 = np.stack((np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)), axis=1)
        # flown through the setpoints sent since the sample, under the inner loop the law's
        # setpoint lead assumes (kinematics.predict_through_setpoints): on the arc of its
        # course rate (below) the slot capture went into a limit cycle from about 100 ms of
        # round trip (S1: most flights ran to their duration, one aircraft circling its slot)
        scale = self.config.time_scale or self._ref_slot().proxy.clock.scale
        log_ = self._sent_log
        effect = np.array([-scale * (wall - w_j) for w_j, _, _ in log_])
        sc = self.scenario
        # where they are not all known (the first ticks, an aircraft just back under the
        # law): along the arc the aircraft is turning on (constant course rate w over the
        # age; a turning neighbour predicted straight ahead was off by metres and degrees at
        # the gap of S4, enough for the law to send a follower the other way round an
        # obstacle), but not past the heading it was sent the tick before, where its inner
        # loop stops turning (kinematics.predict_on_arc)
        last = self._sent
        sent = last[1] if last is not None and last[0] == self.tick_no - 1 else None
        q, psi, v = predict_sample(
            q0, psi, v, w, age, effect,
            np.array([h for _, h, _ in log_]).reshape(-1, n),
            np.array([sp for _, _, sp in log_]).reshape(-1, n),
            sc.limits,
            self.config.inner_dt_s if self.config.inner_dt_s is not None else sc.physics_dt_s,
            sent,
        )  # fmt: skip
        q[~ok] = 0.0
        return q, psi, v, ok

    def _log_sent(self, wall: float, heading: FloatArray, speed: FloatArray) -> None:
        """Keep this tick's setpoints, and those back to the oldest sample still predicted
        (PREDICT_MAX_S of vehicle time, _fleet_arrays; the one in force then included)."""
        log_ = self._sent_log
        log_.append((wall, heading.copy(), speed.copy()))
        scale = self.config.time_scale or self._ref_slot().proxy.clock.scale
        horizon = wall - (PREDICT_MAX_S + 2.0 / self.scenario.control_rate_hz) / max(scale, 1e-3)
        while len(log_) >= 2 and log_[1][0] <= horizon:
            log_.popleft()

    def _obstacles(self) -> Obstacles:
        rows = list(self.known_obstacles.values())
        if self.config.sense_obstacles:
            rows.extend(self._sensed_obstacles())
        if not rows:
            return Obstacles.none()
        arr = np.array(rows, dtype=np.float64)
        return Obstacles(arr[:, :2], arr[:, 2])

    def _sensed_obstacles(self) -> list[tuple[float, float, float]]:
        """Discs fitted to runs of OBSTACLE_DISTANCE hits, minus those already known."""
        out: list[tuple[float, float, float]] = []
        for s in self.slots:
            scan, st = s.proxy.scan, s.proxy.state
            if scan is None or st is None or s.phase is Phase.LOST:
                continue
            x0, y0 = (float(c) for c in self.frame.to_enu(st.lat_deg, st.lon_deg))
            out.extend(fit_discs(x0, y0, scan.bearing_rad, scan.range_m))
        known = list(self.known_obstacles.values())
        return [
            d for d in out if all(math.hypot(d[0] - k[0], d[1] - k[1]) > k[2] + 0.5 for k in known)
        ]

    def _update_links(self, wall: float) -> None:
        timeout = self.config.heartbeat_timeout_s
        for s in self.slots:
            if s.phase in (Phase.CONNECTING, Phase.TAKEOFF, Phase.HANDED_BACK, Phase.EXTERNAL):
                continue  # (an aircraft taken over by someone else is never taken back)
            # the link is judged by anything heard (telemetry streams at tens of Hz), not
            # by the 1 Hz heartbeat alone, so a lossy link is not taken for a lost one
            age = min(s.proxy.heartbeat_age_s(wall), s.proxy.silence_s(wall))
            if s.phase is not Phase.LOST and age > timeout:
                s.lost_count += 1
                self._set_phase(s, Phase.LOST)
                self._cancel_slot_task(s)  # a re-entry under way is moot (redone on its return)
                self._emit(EventKind.LINK_LOST, s.cfg.id, f"nothing heard for {age:.1f} s")
                if s.index == self.formation.leader and self.law is not None:
                    self._leader_lost()
            elif s.phase is Phase.LOST and age < timeout and s.proxy.state_age_s(wall) < timeout:
                self._emit(EventKind.LINK_BACK, s.cfg.id)
                self._set_phase(s, Phase.ENTERING)
                self._start_slot_task(s, self._rejoin(s), f"rejoin-{s.cfg.id}")

    def _cancel_slot_task(self, s: Slot) -> None:
        """Cancel the slot's re-entry, if one is under way (never its start-up step: that
        one's failure is the start-up's, reported by `_all`)."""
        if s.rejoin is not None and not s.rejoin.done():
            s.rejoin.cancel()

    def _start_slot_task(self, s: Slot, coro: Any, name: str) -> None:
        """The slot's one re-entry task: any earlier one is cancelled first, so two
        re-entries never run at once and none outlives the decision that replaced it (a
        stale one failing late set a let-go aircraft LOST, then re-entered it)."""
        self._cancel_slot_task(s)
        s.rejoin = asyncio.create_task(coro, name=name)
        s.rejoin.add_done_callback(_log_task_error)

    # A heartbeat this much vehicle time after the switch's ACK that does not show the guided
    # mode is the autopilot's own decision, even before one confirmed the switch (one sent
    # just before the switch can arrive just after the ACK on a late, jittery link).
    MODE_GRACE_S = 1.0

    def _check_modes(self) -> None:
        """An aircraft under the law whose autopilot left the guided interface by itself
        (a failsafe, a pilot, another GCS) is let go: phase EXTERNAL, out of the formation
        graph, no more setpoints, never commanded back (standard GCS practice: do not fight
        the autopilot or whoever took it)."""
        for s in self.slots:
            keeping = s.phase is Phase.ARRIVED and self.config.on_arrival == "station_keep"
            if not (s.phase is Phase.FORMATION or keeping) or s.guided_since_wall is None:
                continue
            hb = s.proxy.heartbeat
            if hb is None or hb.rx_wall_s <= s.guided_since_wall:
                continue
            if s.proxy.in_guided():
                s.guided_confirmed = True
                continue
            late = s.proxy.clock.vehicle_span(hb.rx_wall_s - s.guided_since_wall)
            if not s.guided_confirmed and late < self.MODE_GRACE_S:
                continue
            old = s.phase
            s.phase = Phase.EXTERNAL
            self._cancel_slot_task(s)  # nothing of ours may command it any more
            self._emit(
                EventKind.PHASE,
                s.cfg.id,
                f"{old.value}->{Phase.EXTERNAL.value}: the autopilot switched to "
                f"{s.proxy.mode_name} by itself; the service lets it go",
            )
            log.warning(
                "%s: left the guided interface by itself (mode %s): no longer commanded",
                s.cfg.id,
                s.proxy.mode_name,
            )
            if s.index == self.formation.leader and self.law is not None:
                self._leader_lost()

    async def _rejoin(self, slot: Slot) -> None:
        try:
            await self._enter_guided(slot)
        except (LinkError, GuidanceError) as exc:
            log.warning("%s: could not re-enter the guided interface: %s", slot.cfg.id, exc)
            if slot.phase is Phase.ENTERING:  # (not if it was decided otherwise meanwhile)
                self._set_phase(slot, Phase.LOST)
            return
        if self._paused and slot.phase in (Phase.ENTERING, Phase.FORMATION):
            self._set_phase(slot, Phase.PAUSED)
            with contextlib.suppress(LinkError):
                await slot.proxy.loiter()

    def _leader_lost(self) -> None:
        old = self.formation.leader
        if self.config.on_leader_lost == "loiter_all":
            self._emit(EventKind.LEADER_CHANGE, self.slots[old].cfg.id, "leader lost: all loiter")
            self.request_stop("leader_lost")
            return
        # candidates: every aircraft still in the flight, also those paused or re-entering
        # the guided interface (a resume is under way): a leader lost while the others are
        # between a pause and the law ended the flight although they were about to fly on
        flying = (Phase.FORMATION, Phase.ARRIVED, Phase.ENTERING, Phase.PAUSED)
        active = np.array([s.phase in flying for s in self.slots])
        active[old] = False
        if not active.any():
            self.request_stop("leader_lost")
            return
        # core rule: the active follower whose slot is nearest the old leader's takes over
        self.formation = promote_leader(self.formation, active)
        if self.law is not None:
            self.law.set_formation(self.formation, reset_arrival=False)
        new = self.formation.leader
        self._emit(
            EventKind.LEADER_CHANGE,
            self.slots[new].cfg.id,
            f"leader {self.slots[old].cfg.id} lost; {self.slots[new].cfg.id} leads",
        )

    def _change_formation(self, formation: Formation) -> None:
        """A new target or new offsets: the law keeps its state, arrivals start over (those
        station keeping fly on to their new slots: still ARRIVED, the whole fleet in, the
        flight would end at once)."""
        self.formation = formation
        self._arrived[:] = False
        if self.config.on_arrival == "station_keep":
            for s in self.slots:
                if s.phase is Phase.ARRIVED:
                    self._set_phase(s, Phase.FORMATION)
        if self.law is not None:
            self.law.set_formation(formation, reset_arrival=True)

    def _tick(self, wall: float) -> str | None:
        self.tick_no += 1
        self._wire_t = None
        self._update_links(wall)
        self._check_modes()
        alt = self.scenario.altitude_m
        q, psi, v, ok = self._fleet_arrays(wall)
        # aircraft not yet under the law: PX4 needs the setpoint stream before and while in
        # OFFBOARD ("keep your course"); ArduPlane loiters in GUIDED until its first heading
        for s in self.slots:
            p = s.proxy
            if (
                s.phase is Phase.ENTERING
                and p.state is not None
                and p.adapter is not None
                and p.adapter.stream_before_mode
            ):
                with contextlib.suppress(LinkError, VehicleStateError):
                    p.hold_course_setpoint(alt)
        if any(s.phase is Phase.FORMATION for s in self.slots):
            if self.law is None:
                self._start_law(q, wall)
            elif self._restart_due and not self._paused:
                self._restart_due = False
                self.law.restart(q, max(self.t_s, self._mission_time(wall)))
        if self.law is None:
            self._publish(q, psi, v)
            return None
        self._late_release()
        self.t_s = max(self.t_s, self._mission_time(wall))
        present = np.array([s.phase in (Phase.FORMATION, Phase.ARRIVED) for s in self.slots])
        active = present & ok
        heading = np.full(self.n, np.nan)
        speed = np.full(self.n, np.nan)
        if active.any() and not self._paused:
            out = self.law.tick(q, psi, v, self._obstacles(), self.t_s, active)
            sp = out.setpoint
            heading = np.asarray(sp.heading_rad, dtype=np.float64).reshape(self.n).copy()
            speed = np.asarray(sp.speed_m_s, dtype=np.float64).reshape(self.n).copy()
            arrived = np.asarray(out.arrived, dtype=bool).reshape(self.n)
            lat_p, lon_p = self.frame.to_geodetic(q[:, 0], q[:, 1])  # the positions the law used
            lat_p, lon_p = np.asarray(lat_p).reshape(self.n), np.asarray(lon_p).reshape(self.n)
            for s in self.slots:
                i = s.index
                keeping = s.phase is Phase.ARRIVED and self.config.on_arrival == "station_keep"
                if not (s.phase is Phase.FORMATION or keeping) or not active[i]:
                    heading[i] = speed[i] = np.nan
                    continue
                s.heading_cmd, s.speed_cmd = float(heading[i]), float(speed[i])
                try:
                    s.proxy.send_setpoint(
                        s.heading_cmd, s.speed_cmd, alt, (float(lat_p[i]), float(lon_p[i]))
                    )
                except (LinkError, VehicleStateError, ValueError) as exc:
                    log.warning("%s: setpoint not sent: %s", s.cfg.id, exc)
                    heading[i] = speed[i] = np.nan
            self._sent = (self.tick_no, heading.copy())  # NaN: no setpoint (predict_on_arc)
            # tick-to-wire ends here: the records and the observers' snapshot come after the
            # setpoints and are not part of it (they were, by a few hundred us at 100 aircraft
            # with an MQTT observer, charged to the bridge in bench_mqtt)
            self._wire_t = time.monotonic()
            self._absorb_events(out)
            for k in np.flatnonzero(arrived & ~self._arrived):
                s = self.slots[int(k)]
                self._arrived[k] = True
                if s.phase is Phase.FORMATION:
                    self._set_phase(s, Phase.ARRIVED)
                    s.arrived_t = self.t_s
                    if self.config.on_arrival == "loiter":
                        # core: an arrived aircraft gets no more commands; it is handed to
                        # the final action now, around its spread-out centre
                        # (`slot_loiter_centres`), and leaves the setpoint stream
                        centres = self.slot_loiter_centres()
                        c = centres[s.index] if centres is not None else None
                        s.final_task = asyncio.create_task(
                            self._final_action_ok(s, c), name=f"arrived-{s.cfg.id}"
                        )
        # a tick that sent nothing (paused: every aircraft loitering) is logged as such, so
        # that after it no sample is flown through the last setpoints sent before it
        self._log_sent(wall, heading, speed)
        self._contact_events(q, ok)
        self._record(q, psi, v, heading, speed)
        self._publish(q, psi, v)
        busy = (Phase.FORMATION, Phase.ENTERING, Phase.PAUSED, Phase.CONNECTING, Phase.TAKEOFF)
        if not any(s.phase in busy for s in self.slots):
            if any(s.phase is Phase.ARRIVED for s in self.slots):
                return "arrived"
            if all(s.phase in (Phase.EXTERNAL, Phase.HANDED_BACK) for s in self.slots):
                return "external"  # nothing left to fly: every aircraft is someone else's
        return None

    CONTACT_HYSTERESIS_M = 0.05  # an episode ends this far beyond its threshold

    def _contact_events(self, q: FloatArray, ok: NDArray[np.bool_]) -> None:
        """NEAR_MISS / COLLISION events from the positions the law used, one per approach:
        an episode opens when the distance falls under its threshold and closes once it is
        CONTACT_HYSTERESIS_M beyond it (a near miss that turns into a collision emits both).
        The details name the aircraft by id (not the runners' "aircraft K" contact records,
        so `guidance.metrics`, which judges contacts from the trajectory, counts no twice)."""
        flying = np.array(
            [s.phase in (Phase.FORMATION, Phase.ARRIVED, Phase.PAUSED) for s in self.slots]
        )
        idx = np.flatnonzero(flying & ok)
        margin = self.config.near_miss_margin_m
        d_coll = self.scenario.params.d_coll_u_m
        h = self.CONTACT_HYSTERESIS_M
        seen: dict[tuple[str, int, int], float] = {}
        obs = self._obstacles()
        names = list(self.known_obstacles)
        if obs.m and idx.size:
            d = np.hypot(*(q[idx][:, None, :] - obs.centre[None, :, :]).transpose(2, 0, 1))
            c = d - obs.radius[None, :]
            for a, k in zip(*np.nonzero(c < margin + h), strict=True):
                seen[("obstacle", int(idx[a]), int(k))] = float(c[a, k])
        if idx.size > 1:
            dq = q[idx][:, None, :] - q[idx][None, :, :]
            sep = np.hypot(dq[..., 0], dq[..., 1])
            iu, ju = np.triu_indices(idx.size, 1)
            near = sep[iu, ju] < d_coll + margin + h
            for a, b in zip(iu[near], ju[near], strict=True):
                seen[("aircraft", int(idx[a]), int(idx[b]))] = float(sep[a, b])
        for key in [k for k in self._contacts if k not in seen]:
            del self._contacts[key]  # well beyond both thresholds: the episode is over
        for key, dist in seen.items():
            kind, i, _j = key
            coll_at, near_at = (0.0, margin) if kind == "obstacle" else (d_coll, d_coll + margin)
            state = self._contacts.get(key)
            if dist < coll_at and state != "collision":
                self._contacts[key] = "collision"
                self._emit(
                    EventKind.COLLISION,
                    self.slots[i].cfg.id,
                    self._contact_detail(key, dist, names),
                )
            elif dist < near_at and state is None:
                self._contacts[key] = "near_miss"
                self._emit(
                    EventKind.NEAR_MISS,
                    self.slots[i].cfg.id,
                    self._contact_detail(key, dist, names),
                )
            elif state == "collision" and dist > coll_at + h:
                self._contacts[key] = "near_miss"  # out of contact, still close: no new event
            elif state == "near_miss" and dist > near_at + h:
                del self._contacts[key]

    def _contact_detail(self, key: tuple[str, int, int], dist: float, names: list[str]) -> str:
        kind, _, j = key
        if kind == "obstacle":
            other = names[j] if j < len(names) else f"sensed obstacle #{j - len(names) + 1}"
            return f"with obstacle {other}: clearance {dist:.2f} m"
        return f"with {self.slots[j].cfg.id}: separation {dist:.2f} m"

    def _loiter_radius(self) -> float | None:
        """The loiter radius asked for, or the largest an autopilot confirmed (it may clamp)."""
        confirmed = [s.loiter_radius_m for s in self.slots if math.isfinite(s.loiter_radius_m)]
        if self.config.loiter_radius_m is None:
            return max(confirmed) if confirmed else None
        return max([self.config.loiter_radius_m, *confirmed])

    def slot_loiter_centres(self) -> FloatArray | None:
        """Where an aircraft that reached its slot loiters (ENU), or None: where it is.

        Circles around the slots themselves would touch when slots are closer than 2 r +
        margins (the paper's are 1.5 m apart, the tightest circle 0.75 m) and would cross
        the slots of those still arriving. The slots are spread about the target by the
        smallest factor k >= 1 that keeps every circle 2 d_coll + 0.2 m clear of every
        other circle and out of the inter-UAV repulsion reach around every other slot.
        """
        r = self._loiter_radius()
        if r is None:
            return None
        f = self.formation
        eps = np.asarray(f.eps)
        goals = f.target[None, :] + eps
        n = goals.shape[0]
        if n < 2:
            return goals
        margin = 2.0 * self.scenario.params.d_coll_u_m + 0.2
        # a circle stays out of the inter-UAV repulsion reach (eq 10) around every other
        # slot, or it would push late aircraft off their slots
        prm = self.scenario.params
        reach = prm.d_lim_u_m + prm.rho1_m + margin
        off = ~np.eye(n, dtype=bool)
        obs = self._obstacles()
        ks = np.arange(1.0, 6.0001, 0.05)
        # (circles apart, clear of obstacles, out of the slots' repulsion reach); the last
        # condition is dropped when no spread meets all three
        for need_reach in (True, False):
            for k in ks:
                c = f.target[None, :] + k * eps
                dcc = np.hypot(*(c[:, None, :] - c[None, :, :]).transpose(2, 0, 1))
                if not np.all(dcc[off] >= 2.0 * r + margin):
                    continue
                if obs.m:
                    dco = np.hypot(*(c[:, None, :] - obs.centre[None, :, :]).transpose(2, 0, 1))
                    if not np.all(dco >= obs.radius[None, :] + r + prm.m_s_m + margin):
                        continue
                if need_reach:
                    dcg = np.hypot(*(c[:, None, :] - goals[None, :, :]).transpose(2, 0, 1))
                    if not np.all(dcg[off] >= r + reach):
                        continue
                return c
        return goals

    async def _final_action_ok(self, s: Slot, centre: FloatArray | None) -> bool:
        try:
            await self._final_action(s, centre)
            return True
        except (LinkError, GuidanceError) as exc:
            log.error("%s: final action not confirmed: %s", s.cfg.id, exc)
            return False

    def loiter_centres(
        self, q: FloatArray, psi: FloatArray, present: NDArray[np.bool_]
    ) -> FloatArray | None:
        """Where aircraft still flying loiter when the fleet is handed back (ENU), or None.

        With a known loiter radius r, circles around the aircraft's own positions would
        touch when they fly closer than 2 r + margins (the paper's slots are 1.5 m apart,
        the tightest circle 0.75 m). The fleet's positions are spread about their centroid
        by the smallest factor k >= 1 that keeps the circles 2 d_coll + 0.2 m apart, and
        moved by D = 2 r + margin along a direction u, so every aircraft flies outward
        (an affine spread: no two straight paths cross, and none crosses another's circle)
        instead of turning back through the others.

        u is the fleet's mean heading when that keeps every circle, and every aircraft's
        straight way to its circle, clear of the known obstacles; else the direction
        nearest it (steps of 22.5 deg, then twice the shift) that does. (Station keeping at
        their slots the fleet's mean heading can point anywhere, back across the obstacles
        just passed: the rear aircraft of S1 then flew through o3 on its way to its circle,
        with the autopilot's 2 m radius, in two of three separate-process runs.) If none
        does, each circle too near an obstacle is moved radially out of it.
        """
        r = self._loiter_radius()
        if r is None or not present.any():
            return None
        idx = np.flatnonzero(present)
        m = np.mean(q[idx], axis=0)
        u0 = np.array([np.mean(np.cos(psi[idx])), np.mean(np.sin(psi[idx]))])
        nu = float(np.hypot(*u0))
        a0 = math.atan2(u0[1], u0[0]) if nu > 1e-6 else 0.0
        rel = q - m[None, :]
        prm = self.scenario.params
        margin = 2.0 * prm.d_coll_u_m + 0.2
        k = 1.0
        if idx.size > 1:
            d = np.hypot(*(q[idx][:, None, :] - q[idx][None, :, :]).transpose(2, 0, 1))
            d_min = float(np.min(d[np.triu_indices(idx.size, 1)]))
            k = max(1.0, (2.0 * r + margin) / max(d_min, 0.05))
        obs = self._obstacles()
        shift = 2.0 * r + margin
        # circle clearance as before; a way there keeps m_s plus a turn's bulge (r_min)
        need_circle = obs.radius + r + prm.m_s_m + margin
        need_path = obs.radius + prm.m_s_m + self.scenario.limits.r_min_m

        def clear(c: FloatArray) -> bool:
            if not obs.m:
                return True
            dc = np.hypot(*(c[idx][:, None, :] - obs.centre[None, :, :]).transpose(2, 0, 1))
            if np.any(dc < need_circle[None, :]):
                return False
            # distance from each obstacle centre to each segment q_i -> c_i
            a, b = q[idx][:, None, :], c[idx][:, None, :]
            ab = b - a
            t = np.sum((obs.centre[None, :, :] - a) * ab, axis=2) / np.maximum(
                np.sum(ab * ab, axis=2), 1e-12
            )
            closest = a + np.clip(t, 0.0, 1.0)[..., None] * ab
            dp = np.hypot(*(closest - obs.centre[None, :, :]).transpose(2, 0, 1))
            return bool(np.all(dp >= need_path[None, :]))

        base = m[None, :] + k * rel
        steps = [0.0]
        for j in range(1, 9):
            steps += [j * math.pi / 8.0, -j * math.pi / 8.0]
        for scale in (1.0, 2.0):
            for da in steps[:-1]:  # (+180 and -180 deg are one direction)
                u = np.array([math.cos(a0 + da), math.sin(a0 + da)])
                centres: FloatArray = base + scale * shift * u[None, :]
                if clear(centres):
                    return centres
        centres = base + shift * np.array([math.cos(a0), math.sin(a0)])[None, :]
        for _ in range(3):  # a move away from one obstacle may bring it near another
            moved = False
            for k_o in range(obs.m):
                need = float(need_circle[k_o])
                d = centres - obs.centre[k_o][None, :]
                dist = np.hypot(d[:, 0], d[:, 1])
                near = dist < need
                if near.any():
                    moved = True
                    unit = d[near] / np.maximum(dist[near], 1e-9)[:, None]
                    centres[near] = obs.centre[k_o][None, :] + need * unit
            if not moved:
                break
        return centres

    async def _final_action(self, s: Slot, centre: FloatArray | None) -> None:
        """The mission's final action for one aircraft: loiter (at `centre`) or return."""
        if self.config.final_action == "return":
            await s.proxy.return_home()
        elif centre is None:
            await s.proxy.loiter()
        else:
            lat, lon = self.frame.to_geodetic(centre[0], centre[1])
            await s.proxy.loiter_at(
                float(lat), float(lon), self.config.origin_alt_m + self.scenario.altitude_m
            )

    def _absorb_events(self, out: Any) -> None:
        for ev in getattr(out, "events", ()) or ():
            kind = str(getattr(ev, "kind", ""))
            i = int(getattr(ev, "aircraft", -1))
            detail = str(getattr(ev, "detail", ""))
            name = self.slots[i].cfg.id if 0 <= i < self.n else None
            if kind == "stall":
                if 0 <= i < self.n:
                    self._stalls[i] += 1
                self._emit(EventKind.STALL, name, detail)
            elif kind == "escape_start":
                if 0 <= i < self.n:
                    self._escapes[i] += 1
                self._emit(EventKind.ESCAPE_START, name, detail)
            elif kind == "escape_end":
                self._emit(EventKind.ESCAPE_END, name, detail)

    # ---- records and observers ----------------------------------------------------------

    def _record(
        self, q: FloatArray, psi: FloatArray, v: FloatArray, heading: FloatArray, speed: FloatArray
    ) -> None:
        t = self.t_s
        if self.truth is not None:
            truth = self.truth()
            if truth is not None:
                q, psi, v = truth[0], truth[1], truth[2]
                if len(truth) == 4 and self.t0_vehicle_s is not None:
                    # the truth at its own time: the tick's t is the vehicles' clock projected
                    # from their last telemetry, ahead of a simulator that shares this event
                    # loop by a stall's length until it has caught up (a truth sample labelled
                    # with it was off by 2.5 m/s x the stall: 0.3-0.7 m after a 40-100 ms
                    # stall at 3x, most of the offline-online spread once measured)
                    t = float(truth[3]) - self.t0_vehicle_s
        gamma = self.law.gamma_at(t) if self.law is not None else np.full(2, np.nan)
        sample = (t, q.copy(), psi.copy(), v.copy(), heading, speed, gamma)
        if self._samples and sample[0] <= self._samples[-1][0]:
            return  # the clock did not advance (no new telemetry): not a new sample
        self._samples.append(sample)
        if self._recorder is not None:
            self._recorder.row(*sample)

    def _status(
        self, s: Slot, q: FloatArray, psi: FloatArray, v: FloatArray, wall: float
    ) -> AircraftStatus:
        st = s.proxy.state
        i = s.index
        goal = self.formation.target + self.formation.eps[i]
        return AircraftStatus(
            id=s.cfg.id,
            system_id=s.cfg.system_id,
            phase=s.phase,
            lat_deg=st.lat_deg if st else math.nan,
            lon_deg=st.lon_deg if st else math.nan,
            alt_m=st.alt_rel_m if st else math.nan,
            x_m=float(q[i, 0]),
            y_m=float(q[i, 1]),
            heading_rad=float(psi[i]),
            speed_m_s=float(v[i]),
            link_ok=s.phase is not Phase.LOST and s.proxy.heartbeat is not None,
            last_seen_s=float(s.proxy.state_age_s(wall)),
            distance_to_target_m=float(np.hypot(*(q[i] - goal))),
        )

    def formation_error(self, q: FloatArray) -> float:
        """Eq. (23): e_F = max over active followers of ||q_i - q_l - eps_i||."""
        lead = self.formation.leader
        eps = np.asarray(self.formation.eps)
        idx = [s.index for s in self.slots if s.index != lead and s.phase is Phase.FORMATION]
        if not idx or self.slots[lead].phase is not Phase.FORMATION:
            return math.nan
        d = q[idx] - q[lead] - eps[idx]
        return float(np.max(np.hypot(d[:, 0], d[:, 1])))

    def _publish(self, q: FloatArray, psi: FloatArray, v: FloatArray) -> None:
        if not self.observers:
            return
        wall = time.monotonic()
        snap = FleetSnapshot(
            t_s=self.t_s,
            tick=self.tick_no,
            aircraft=tuple(self._status(s, q, psi, v, wall) for s in self.slots),
            formation_error_m=self.formation_error(q),
        )
        for o in self.observers:
            try:
                o.on_state(snap)
            except Exception:
                log.exception("observer %r failed on_state", o)

    def trajectory(self) -> Any:
        """The flight so far as a `guidance.trajectory.Trajectory` (None before the law ran)."""
        from guidance.trajectory import FlightEvent, Trajectory

        if not self._samples:
            return None
        t = np.array([s[0] for s in self._samples])
        ids = self.scenario.ids
        index = {a: k for k, a in enumerate(ids)}
        events = tuple(
            FlightEvent(e.t_s, index.get(e.aircraft or "", -1), e.kind.value, e.detail)
            for e in self._events
        )
        return Trajectory(
            ids=ids,
            t=t,
            q=np.stack([s[1] for s in self._samples]),
            psi=np.stack([s[2] for s in self._samples]),
            v=np.stack([s[3] for s in self._samples]),
            heading_cmd=np.stack([s[4] for s in self._samples]),
            speed_cmd=np.stack([s[5] for s in self._samples]),
            gamma=np.stack([s[6] for s in self._samples]),
            arrival_t=np.full(self.n, np.nan),
            stalls=self._stalls.copy(),
            escapes=self._escapes.copy(),
            events=events,
        )

    # ---- operator commands --------------------------------------------------------------

    def _drain_commands(self) -> None:
        if self.commands is None:
            return
        while True:
            try:
                cmd = self.commands.get_nowait()
            except asyncio.QueueEmpty:
                return
            try:
                accepted, reason = self._apply(cmd)
            except (ValueError, KeyError, TypeError, GuidanceError) as exc:
                accepted, reason = False, f"{type(exc).__name__}: {exc}"
            if accepted:
                self._emit(EventKind.COMMAND, None, f"{cmd.kind} {cmd.command_id}")
            for o in self.observers:
                try:
                    o.on_command_result(cmd, accepted, reason)
                except Exception:
                    log.exception("observer %r failed on_command_result", o)

    def _spawn(self, coro: Any, name: str) -> None:
        task = asyncio.create_task(coro, name=name)
        task.add_done_callback(_log_task_error)

    def _apply(self, cmd: OperatorCommand) -> tuple[bool, str]:
        a = cmd.args
        if cmd.kind == "pause":
            if self._paused:
                return False, "already paused"
            self._paused = True
            keeping = self.config.on_arrival == "station_keep"
            for s in self.slots:
                # every aircraft under the law, those station keeping at their slots too:
                # the law does not tick while paused, and one left in OFFBOARD without
                # setpoints was taken to Hold by PX4's offboard-loss failsafe, let go as
                # taken over, and (the leader) ended the flight 'leader_lost' (issue 4)
                if s.phase in (Phase.FORMATION, Phase.ENTERING) or (
                    keeping and s.phase is Phase.ARRIVED
                ):
                    if s.phase is Phase.ARRIVED:
                        self._arrived[s.index] = False  # it arrives again after the resume
                    self._set_phase(s, Phase.PAUSED)
                    self._spawn(self._safe(s.proxy.loiter()), f"pause-{s.cfg.id}")
            return True, "all aircraft loitering"
        if cmd.kind == "resume":
            if not self._paused:
                return False, "not paused"
            self._paused = False
            # the navigation point re-starts from where the fleet is when the law takes the
            # aircraft back, at the first tick with one of them in the guided interface
            # again (`_tick`): restarted here, it ran on toward the target while they were
            # still loitering through the re-entry (1.2 s of PX4's pre-OFFBOARD stream)
            self._restart_due = self.law is not None
            for s in self.slots:
                if s.phase is Phase.PAUSED:
                    self._set_phase(s, Phase.ENTERING)
                    # the slot's task: the hand-back cancels it (a re-entry still under way
                    # must not switch an aircraft back to the guided interface after it)
                    self._start_slot_task(s, self._rejoin(s), f"resume-{s.cfg.id}")
            return True, "resuming formation flight"
        if cmd.kind == "abort":
            self.request_stop("aborted")
            return True, f"final action: {self.config.final_action}"
        if cmd.kind == "set_target":
            x, y = float(a["x_m"]), float(a["y_m"])  # type: ignore[arg-type]
            if not (math.isfinite(x) and math.isfinite(y)):
                raise ValueError("set_target: x_m and y_m must be finite")
            f = self.formation
            self._change_formation(Formation(f.adjacency, f.eps, f.leader, np.array([x, y])))
            return True, f"target ({x:g}, {y:g})"
        if cmd.kind == "set_formation":
            offsets = a["offsets"]
            if not isinstance(offsets, dict):
                raise TypeError("set_formation: offsets must be a mapping id -> (x_m, y_m)")
            eps = np.array(self.formation.eps, dtype=np.float64)
            index = {s.cfg.id: s.index for s in self.slots}
            for key, off in offsets.items():
                if key not in index:
                    raise KeyError(f"set_formation: unknown aircraft {key!r}")
                eps[index[key]] = np.asarray(off, dtype=np.float64).reshape(2)
            lead = self.formation.leader
            eps = eps - eps[lead]
            f = self.formation
            self._change_formation(Formation(f.adjacency, eps, lead, f.target))
            return True, "formation offsets updated"
        if cmd.kind == "add_obstacle":
            oid = str(a["id"])
            x, y, r = float(a["x_m"]), float(a["y_m"]), float(a["radius_m"])  # type: ignore[arg-type]
            if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(r) and r > 0):
                raise ValueError("add_obstacle: x_m, y_m finite and radius_m > 0 expected")
            replaced = oid in self.known_obstacles
            self.known_obstacles[oid] = (x, y, r)
            return True, ("replaced " if replaced else "added ") + oid
        if cmd.kind == "remove_obstacle":
            oid = str(a["id"])
            if oid not in self.known_obstacles:
                return False, f"no obstacle {oid!r}"
            del self.known_obstacles[oid]
            return True, f"removed {oid}"
        return False, f"unknown command {cmd.kind!r}"

    async def _safe(self, coro: Any) -> None:
        try:
            await coro
        except LinkError as exc:
            log.warning("command failed: %s", exc)

    # ---- hand back ----------------------------------------------------------------------

    async def _hand_back_all(self, shielded: bool) -> None:
        """Every aircraft heard from: loiter or return (the mission's final action)."""
        todo = [
            s
            for s in self.slots
            if s.proxy.adapter is not None
            and s.phase not in (Phase.HANDED_BACK, Phase.EXTERNAL)  # never fight a takeover
        ]
        centres = None
        with contextlib.suppress(Exception):  # a spread needs positions; else loiter in place
            q, psi, _, ok = self._fleet_arrays(time.monotonic(), count=False)
            gone: tuple[Phase, ...] = (Phase.LOST, Phase.EXTERNAL, Phase.HANDED_BACK)
            if self.config.on_arrival == "loiter":
                gone += (Phase.ARRIVED,)
            flying = np.array([s.phase not in gone for s in self.slots]) & ok
            centres = self.loiter_centres(q, psi, flying)

        loitering = self.config.on_arrival == "loiter"

        async def one(s: Slot) -> None:
            if s.phase is Phase.ARRIVED and loitering:
                ok = False
                if s.final_task is not None:
                    # asyncio.wait: a cancelled final_task is "not confirmed", while a cancel
                    # of this hand-back itself (its bound ran out) still ends it
                    await asyncio.wait({s.final_task})
                    t = s.final_task
                    ok = not t.cancelled() and t.exception() is None and bool(t.result())
                if not ok:
                    sc = self.slot_loiter_centres()
                    ok = await self._final_action_ok(s, sc[s.index] if sc is not None else None)
                self._set_phase(s, Phase.HANDED_BACK if ok else Phase.LOST)
                return
            c = centres[s.index] if centres is not None and s.phase is not Phase.LOST else None
            try:
                await self._final_action(s, c)
                self._set_phase(s, Phase.HANDED_BACK)
            except (LinkError, GuidanceError) as exc:
                log.error("%s: final action not confirmed: %s", s.cfg.id, exc)
                if s.phase is not Phase.LOST:
                    self._set_phase(s, Phase.LOST)

        for s in self.slots:
            if s.task is not None and not s.task.done():
                s.task.cancel()
            self._cancel_slot_task(s)
        if not todo:
            return
        tasks = {asyncio.create_task(one(s), name=f"hand-back-{s.cfg.id}"): s for s in todo}
        # Bounded: each aircraft's final action is one acknowledged command (retried), after
        # at most one such command already under way; an aircraft that has not confirmed by
        # then is given up on (LOST) rather than holding up the others' records and the exit
        scale = self.config.time_scale or 1.0
        attempt_s = (1 + self.config.command_retries) * self.config.command_timeout_s / scale
        bound = 2.0 * attempt_s + self.TASK_END_WAIT_S
        waiting = asyncio.wait(tasks, timeout=bound)
        _, pending = await (asyncio.shield(waiting) if shielded else waiting)
        for t in pending:
            t.cancel()
            s = tasks[t]
            log.error("%s: final action not confirmed within %.1f s: given up", s.cfg.id, bound)
            if s.phase is not Phase.LOST:
                self._set_phase(s, Phase.LOST)

    def _finish(self, reason: str) -> FlightResult:
        self._emit(EventKind.MISSION_END, None, reason)
        traj = self.trajectory()
        if self._recorder is not None:
            self._recorder.close()
        result = FlightResult(
            reason, self.t_s, {s.cfg.id: s.phase for s in self.slots}, self.stats, traj
        )
        return result


async def _end_task(task: asyncio.Task[Any], wait_s: float) -> None:
    """Cancel `task` and give it `wait_s` (wall) to end; never waits longer.

    Bounded on purpose: a task that does not end when cancelled (Python 3.11's
    asyncio.wait_for swallows a cancellation that races its result: the TIMESYNC loop once
    ran on after its cancel and `guidance fly` never exited after SIGTERM, issue 4) must not
    keep the flight from handing back and ending."""
    if task.done():
        if not task.cancelled() and task.exception() is not None:
            log.debug("%s ended with %r", task.get_name(), task.exception())
        return
    task.cancel()
    done, _ = await asyncio.wait({task}, timeout=wait_s)
    if not done:
        log.error("%s did not end %.1f s after its cancel: left behind", task.get_name(), wait_s)
        task.cancel()  # once more (asyncio.run cancels it again at exit)


def _log_task_error(task: asyncio.Task[Any]) -> None:
    if not task.cancelled() and task.exception() is not None:
        log.error("%s failed: %s", task.get_name(), task.exception())


def fit_discs(
    x0: float,
    y0: float,
    bearings: Sequence[float],
    ranges: Sequence[float],
    sector_rad: float = math.radians(5.0),
) -> list[tuple[float, float, float]]:
    """Discs (x, y, r) fitted to runs of adjacent finite range hits seen from (x0, y0).

    A run spanning angular width w at nearest range d is a disc of radius
    r = d sin(w/2) / (1 - sin(w/2)) whose centre lies at d + r along the nearest hit's bearing.
    """
    hits = [(b, r) for b, r in zip(bearings, ranges, strict=True) if math.isfinite(r)]
    if not hits:
        return []
    runs: list[list[tuple[float, float]]] = [[hits[0]]]
    for b, r in hits[1:]:
        pb = runs[-1][-1][0]
        if abs(math.remainder(b - pb, 2 * math.pi)) <= 1.5 * sector_rad:
            runs[-1].append((b, r))
        else:
            runs.append([(b, r)])
    out = []
    for run in runs:
        width = abs(math.remainder(run[-1][0] - run[0][0], 2 * math.pi)) + sector_rad
        half = min(width / 2.0, math.radians(80.0))
        b, d = min(run, key=lambda h: h[1])
        s = math.sin(half)
        r = max(0.05, d * s / (1.0 - s))
        out.append((x0 + (d + r) * math.cos(b), y0 + (d + r) * math.sin(b), r))
    return out


class _StreamingCsv:
    """trajectories.csv (guidance.record's columns) written row by row and flushed, so a
    killed run keeps what it flew; rewritten atomically by `guidance.record` at the end."""

    def __init__(self, path: Path, ids: Sequence[str]) -> None:
        from guidance.record import CSV_COLUMNS

        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self.ids = tuple(ids)
        self._f: Any = open(path, "w", encoding="utf-8", newline="")  # noqa: SIM115
        self._f.write(",".join(CSV_COLUMNS) + "\n")
        self._f.flush()

    def row(
        self,
        t: float,
        q: FloatArray,
        psi: FloatArray,
        v: FloatArray,
        heading: FloatArray,
        speed: FloatArray,
        gamma: FloatArray,
    ) -> None:
        if self._f is None:
            return

        def c(x: float, fmt: str) -> str:
            return "" if not math.isfinite(x) else format(x, fmt)

        def compass(x: float) -> float:
            d = (90.0 - math.degrees(x)) % 360.0
            return 0.0 if d >= 360.0 else d

        lines = []
        for i, a in enumerate(self.ids):
            lines.append(
                ",".join(
                    (
                        c(t, ".4f"),
                        a,
                        c(q[i, 0], ".4f"),
                        c(q[i, 1], ".4f"),
                        c(psi[i], ".6f"),
                        c(compass(psi[i]), ".3f"),
                        c(v[i], ".4f"),
                        c(heading[i], ".6f"),
                        c(compass(heading[i]), ".3f") if math.isfinite(heading[i]) else "",
                        c(speed[i], ".4f"),
                    )
                )
            )
        self._f.write("\n".join(lines) + "\n")
        self._f.flush()

    def close(self) -> None:
        if self._f is not None:
            self._f.close()
            self._f = None
