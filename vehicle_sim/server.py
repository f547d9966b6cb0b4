"""Many simulated aircraft in one process: the world stepped vectorised, one endpoint each.

In-process API (tests, `guidance fly --sim`):

    async with SimServer.from_mission("missions/x.yaml", speed=10.0, ports={"uav1": 40001}) as sim:
        sim.endpoints           # {aircraft id: URL the service should dial}
        sim.truth()             # Truth: arrays of the current state + modes
        sim.inject_fault("uav1", loss=0.1, latency_s=0.05, jitter_s=0.02)
        sim.cut_link("uav2"); sim.restore_link("uav2")
        sim.events              # list[SimEvent] (collisions, mode changes, failsafes)

or from a thread: `handle = SimServer.from_mission(...).run_in_thread(); ...; handle.stop()`.

Time: simulated seconds advance at `speed` x wall clock; every timestamp (time_boot_ms,
time_usec), every stream rate, every timeout and link latency is in simulated seconds, so a
client timing itself off time_boot_ms sees a consistent world at any speed. The physics is
deterministic for a seed given the same command arrival times.
"""

from __future__ import annotations

import asyncio
import contextlib
import heapq
import itertools
import logging
import math
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vehicle_sim.autopilot import (
    AircraftGeo,
    ArduPlaneAutopilot,
    Autopilot,
    GuidanceTable,
    Px4Autopilot,
    compass_to_enu,
    enu_to_compass_deg,
    guidance_commands,
)
from vehicle_sim.collisions import ContactChecker
from vehicle_sim.endpoint import STREAM_IDS, AircraftLink, build_stream, default_rates
from vehicle_sim.faults import FaultInjector, LinkFaults
from vehicle_sim.mission_file import (
    AircraftSpec,
    Flavour,
    LimitsSpec,
    SimConfigError,
    SimMission,
    SimSection,
    SimUrl,
    load_signing_key,
    load_sim_mission,
)
from vehicle_sim.sensors import encode_cm, ray_distances
from vehicle_sim.truth import CollisionMonitor, SimEvent, TruthLog
from vehicle_sim.world import (
    G0,
    AirframeLimits,
    FloatArray,
    ObstacleField,
    PlantState,
    fw_step,
    wrap,
)

log = logging.getLogger(__name__)

AIRCRAFT_CONTACT_M = 0.2  # two aircraft closer than this: a collision (spec section 2 d_coll)
MAV_SEVERITY_CRITICAL = 2
MAV_SEVERITY_WARNING = 4
MAV_SEVERITY_INFO = 6


# wall seconds of lateness a wake-up always catches up (see SimServer._run)
JITTER_WALL_S = 0.01


@dataclass(frozen=True, slots=True)
class Truth:
    """Ground truth of every aircraft at simulated time t (copies; ENU, SI)."""

    t: float
    ids: tuple[str, ...]
    q: FloatArray  # (N, 2) m, x east y north
    psi: FloatArray  # (N,) rad, ENU CCW from east
    heading_deg: FloatArray  # (N,) compass degrees
    v: FloatArray  # (N,) m/s
    alt: FloatArray  # (N,) m above home
    modes: tuple[str, ...]
    armed: tuple[bool, ...]

    def index(self, aircraft_id: str) -> int:
        return self.ids.index(aircraft_id)


def airframe_limits(lim: LimitsSpec) -> AirframeLimits:
    """Mission limits -> the world's AirframeLimits (eqs 18-19)."""
    n_max = lim.n_max_g * G0
    w_max = lim.w_max_rad_s if lim.w_max_rad_s is not None else lim.v_max_m_s / lim.r_min_m
    return AirframeLimits(
        v_min_m_s=lim.v_min_m_s,
        v_max_m_s=lim.v_max_m_s,
        w_max_rad_s=w_max,
        r_min_m=lim.r_min_m,
        n_max_m_s2=n_max,
        a_t_max_m_s2=lim.a_t_max_m_s2,
        tau_heading_s=lim.heading_tau_s,
        tau_speed_s=lim.speed_tau_s,
    )


def mission_for_count(
    n: int, flavour: Flavour, base_port: int, sim: SimSection | None = None
) -> SimMission:
    """A synthetic mission of n aircraft on a line, uav{k} on udpin port base_port + k - 1."""
    if not 1 <= n <= 254:
        raise SimConfigError("--count", "", f"1..254 aircraft, got {n}")
    acs = tuple(
        AircraftSpec(f"uav{k}", k, SimUrl("sim_sends", "127.0.0.1", base_port + k - 1), flavour)
        for k in range(1, n + 1)
    )
    return SimMission(
        source="--count",
        origin_lat_deg=47.397742,
        origin_lon_deg=8.545594,
        origin_alt_m=488.0,
        aircraft=acs,
        obstacles=(),
        limits=LimitsSpec(),
        altitude_m=50.0,
        sim=sim or SimSection(speed=1.0),
    )


class SimServer:
    """The simulator: N aircraft, one world, one UDP endpoint per aircraft."""

    def __init__(
        self,
        mission: SimMission,
        *,
        speed: float | None = None,
        ports: Mapping[str, int] | None = None,
        truth_log: str | Path | None = None,
        seed: int | None = None,
        signing_key: bytes | None = None,
        truth_rate_hz: float = 10.0,
        max_catchup_s: float = 0.03,
    ) -> None:
        self.mission = mission
        sim = mission.sim
        self.speed = float(speed if speed is not None else sim.speed)
        if not (math.isfinite(self.speed) and self.speed > 0):
            raise SimConfigError(mission.source, "speed", f"a factor > 0, got {speed!r}")
        if not (math.isfinite(max_catchup_s) and max_catchup_s > 0):
            raise SimConfigError(
                mission.source, "max_catchup_s", f"seconds > 0, got {max_catchup_s!r}"
            )
        # After a host stall at most this much flight (vehicle seconds) is caught up; the rest
        # of the stall slips the simulated clock, so the aircraft do not fly through it on
        # their last setpoints. A loaded or virtualised host pauses every process at once (the
        # build VM: 20-100 ms a few times a second, on both vCPUs together), the service with
        # the simulator; a lockstep SITL's clock stops with its host, and so does this one's.
        # Caught up, the pause was up to 0.3 s of flight at 3x on a stale setpoint: at the
        # paper's scale more than the 0.25 m safety margin. The cap is in flight time, not
        # wall time: accelerated time must not magnify the test host's pauses (a cap of 25 ms
        # of wall time was 75 ms of flight at 3x, and with the wake-ups that followed S6's
        # aircraft flew 0.1-0.25 s between two ticks at 4 m/s, 4 margin misses in 250 runs).
        self.max_catchup_s = float(max_catchup_s)
        self.dt = sim.physics_dt_s
        self.seed = sim.seed if seed is None else seed
        self.limits = airframe_limits(mission.limits)
        self.ids = tuple(a.id for a in mission.aircraft)
        self.specs = mission.aircraft
        ports = dict(ports or {})
        unknown = set(ports) - set(self.ids)
        if unknown:
            raise SimConfigError(
                mission.source, "ports", f"aircraft ids, unknown: {sorted(unknown)}"
            )
        self._ports = ports
        if signing_key is None and mission.signing is not None:
            signing_key = load_signing_key(mission.signing, mission.source)
        self.signing_key = signing_key
        n = len(self.ids)
        obs = mission.all_obstacles()
        self.obstacle_ids = tuple(o.id for o in obs)
        self.obstacles = ObstacleField(
            np.array([o.centre for o in obs], dtype=np.float64).reshape(-1, 2),
            np.array([o.radius for o in obs], dtype=np.float64),
        )
        self.geo = AircraftGeo(mission.origin_lat_deg, mission.origin_lon_deg, mission.origin_alt_m)
        # start states
        q0 = np.zeros((n, 2))
        psi0 = np.zeros(n)
        v0 = np.zeros(n)
        alt0 = np.zeros(n)
        trim = min(max(2.5, self.limits.v_min_m_s), self.limits.v_max_m_s)
        for i, a in enumerate(self.specs):
            st = sim.start.get(a.id)
            if st is None:
                q0[i] = (0.0, -3.0 * i)
                psi0[i] = compass_to_enu(0.0)
                v0[i] = trim
                alt0[i] = mission.altitude_m
            else:
                q0[i] = (st.x, st.y)
                psi0[i] = compass_to_enu(st.heading_deg)
                v0[i] = min(max(st.speed_m_s, self.limits.v_min_m_s), self.limits.v_max_m_s)
                alt0[i] = st.alt_m if st.alt_m is not None else mission.altitude_m
        if sim.start_on_ground:
            v0[:] = 0.0
            alt0[:] = 0.0
        self.state = PlantState.initial(q0, psi0, v0, alt0)
        self.yaw_rate = np.zeros(n)  # NED rad/s
        self.climb = np.zeros(n)
        self.table = GuidanceTable.create(n)
        self.table.alt[:] = alt0
        self.table.point[:] = q0
        self.events: list[SimEvent] = []
        self._truth_log = TruthLog(truth_log) if truth_log is not None else None
        self._truth_period = 1.0 / truth_rate_hz
        self._next_truth = 0.0
        self.autopilots: list[Autopilot] = []
        for i, a in enumerate(self.specs):
            cls = Px4Autopilot if a.flavour == "px4" else ArduPlaneAutopilot
            ap = cls(
                i,
                a.system_id,
                self.table,
                self.limits,
                self.geo,
                self._sink(i),
                not sim.start_on_ground,
                sim.start_frozen,
                mission.altitude_m,
            )
            ap.observe(q0[i].copy(), float(psi0[i]), float(v0[i]), float(alt0[i]))
            self.autopilots.append(ap)
        self.table.alt[:] = alt0
        # streams: rows = STREAM_IDS, cols = aircraft; periods in simulated seconds
        rates = default_rates(
            sim.telemetry_rate_hz, sim.range_sensor.rate_hz if sim.range_sensor.enabled else None
        )
        self._stream_row = {mid: k for k, mid in enumerate(STREAM_IDS)}
        self._default_period = np.array(
            [1.0 / rates[mid] if rates[mid] > 0 else np.inf for mid in STREAM_IDS]
        )
        self.period = np.tile(self._default_period[:, None], (1, n))
        rng = np.random.default_rng(self.seed)
        # stagger the streams of different aircraft so they do not all fire at once
        self.next_due = rng.uniform(0.0, 1.0, size=self.period.shape) * np.minimum(self.period, 1.0)
        self._noise_rng = np.random.default_rng(self.seed + 1)
        self.position_noise_m = sim.position_noise_m
        self.range_m = sim.range_sensor.range_m
        self._collisions = CollisionMonitor()
        self._contact = ContactChecker(n, self.obstacles, AIRCRAFT_CONTACT_M)
        self.links: list[AircraftLink] = []
        self.endpoints: dict[str, str] = {}
        self._loop: asyncio.AbstractEventLoop | None = None
        self._task: asyncio.Task[None] | None = None
        self._stop = False
        self._wall0 = 0.0
        self._unix0 = time.time()
        self.overruns = 0
        self.slipped_s = 0.0  # simulated seconds the clock slipped in host stalls (`_run`)
        self.steps = 0
        self._steps_since_update = 0
        # messages in transit (link latency), released by the physics loop at their simulated
        # due time (`call_later_sim`): (due, order, fn, args)
        self._in_transit: list[tuple[float, int, Callable[..., Any], tuple[Any, ...]]] = []
        self._transit_order = itertools.count()

    # -- construction helpers
    @classmethod
    def from_mission(
        cls,
        mission: str | Path | SimMission,
        *,
        flavour: Flavour | None = None,
        **kwargs: Any,
    ) -> SimServer:
        """From a mission path or a parsed SimMission; `flavour` decides `autopilot: auto`."""
        if not isinstance(mission, SimMission):
            mission = load_sim_mission(mission, flavour or "px4")
        elif flavour is not None:
            from dataclasses import replace

            mission = replace(
                mission,
                aircraft=tuple(
                    replace(a, flavour=flavour) if a.auto else a for a in mission.aircraft
                ),
            )
        return cls(mission, **kwargs)

    @classmethod
    def from_count(
        cls, n: int, flavour: Flavour = "px4", base_port: int = 14540, **kwargs: Any
    ) -> SimServer:
        return cls(mission_for_count(n, flavour, base_port), **kwargs)

    def _sink(self, i: int) -> Callable[[str, str], None]:
        def emit(kind: str, text: str) -> None:
            self._event(i, kind, text)

        return emit

    def _event(self, i: int, kind: str, text: str) -> None:
        ev = SimEvent(self.state.t, self.ids[i], kind, text)
        self.events.append(ev)
        if self._truth_log is not None:
            self._truth_log.event(ev)
        if i < len(self.links) and kind in ("collision", "failsafe", "refused"):
            sev = MAV_SEVERITY_CRITICAL if kind != "refused" else MAV_SEVERITY_WARNING
            self.links[i].statustext(sev, text)

    # -- clock
    def sim_time(self) -> float:
        return self.state.t

    def unix_time_us(self) -> int:
        return int((self._unix0 + self.state.t) * 1e6)

    def call_later_sim(self, delay_s: float, fn: Callable[..., Any], *args: Any) -> None:
        """Call fn(*args) once delay_s of simulated time has passed (a message in transit).

        On the simulated clock, not the event loop's: in a host stall the clock slips, and a
        wall-time timer then let a message spend less flight time in transit than the latency
        set (test_latency_and_duplication_faults failed so once under a loaded test run; a
        0.5 s latency across a 0.3 s stall at 10x was 0.14 s)."""
        heapq.heappush(
            self._in_transit, (self.state.t + delay_s, next(self._transit_order), fn, args)
        )

    def _release_due(self) -> None:
        """Deliver the messages in transit whose due time has come, in due order."""
        q = self._in_transit
        while q and q[0][0] <= self.state.t + 1e-9:
            _, _, fn, args = heapq.heappop(q)
            try:
                fn(*args)
            except Exception:  # one bad delivery must not stop the world (as a loop callback)
                log.exception("delivering a message in transit")

    # -- lifecycle
    async def start(self) -> SimServer:
        loop = asyncio.get_running_loop()
        self._loop = loop
        for i, a in enumerate(self.specs):
            port = self._ports.get(a.id, a.url.port)
            if a.url.direction == "sim_sends":
                local: tuple[str, int] = ("127.0.0.1", 0)
                remote: tuple[str, int] | None = (a.url.host, port)
            else:
                local, remote = (a.url.host, port), None
            link = AircraftLink(
                self,
                i,
                self.autopilots[i],
                remote,
                self.signing_key,
                FaultInjector(self.seed * 1000 + 2 * i + 1),
                FaultInjector(self.seed * 1000 + 2 * i + 2),
            )
            await loop.create_datagram_endpoint(_factory(link), local_addr=local)
            self.links.append(link)
            if a.url.direction == "sim_sends":
                self.endpoints[a.id] = f"udpin://{a.url.host}:{port}"
            else:
                assert link.transport is not None
                bound = link.transport.get_extra_info("sockname")[1]
                self.endpoints[a.id] = f"udpout://{a.url.host}:{bound}"
        self._stop = False
        self._wall0 = loop.time() - self.state.t / self.speed
        self._task = asyncio.create_task(self._run(), name="vehicle-sim")
        return self

    async def stop(self) -> None:
        self._stop = True
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
            self._task = None
        for link in self.links:
            if link.transport is not None:
                link.transport.close()
        if self._truth_log is not None:
            self._write_truth()
            self._truth_log.close()

    async def __aenter__(self) -> SimServer:
        return await self.start()

    async def __aexit__(self, *exc: object) -> None:
        await self.stop()

    def run_in_thread(self, use_uvloop: bool = True) -> SimThread:
        """Start the server on its own event loop in a daemon thread."""
        h = SimThread(self, use_uvloop)
        h.start()
        return h

    # -- the loop
    async def _run(self) -> None:
        loop = asyncio.get_running_loop()
        min_period = float(np.min(self._default_period))
        tick = max(0.0005, min(self.dt, min_period) / self.speed)
        # at most max_catchup_s of flight per wake-up, then slip; but never less than
        # JITTER_WALL_S of wall time, the host's ordinary scheduling jitter, which is caught
        # up whatever the speed (at 10x a 30 ms cap was 3 ms of wall time, and under a full
        # test run the clock kept only 78 % of its pace)
        cap_s = max(self.max_catchup_s, JITTER_WALL_S * self.speed)
        max_steps = max(1, min(int(0.2 / self.dt), int(cap_s / self.dt + 1e-9)))
        next_wake = loop.time()
        while not self._stop:
            target = (loop.time() - self._wall0) * self.speed
            n = int((target - self.state.t) / self.dt + 1e-9)
            if n > max_steps:
                self.overruns += 1
                self.slipped_s += (n - max_steps) * self.dt
                self._wall0 += (n - max_steps) * self.dt / self.speed
                n = max_steps
            for _ in range(n):
                self._physics_step()
                if self._in_transit:
                    self._release_due()
                # the autopilots' 20 Hz loop (modes, failsafes) at its own simulated times,
                # also inside a batch of catch-up steps after a stall: checked only after the
                # batch, a failsafe fired up to the batch's 0.2 s late
                if self._steps_since_update * self.dt >= 0.05:
                    self._autopilot_update()
            if n:
                self._after_steps()
            # absolute schedule: a late tick is followed by a shorter sleep, so the streams
            # (at most one message per stream per tick) keep their rate under load
            next_wake += tick
            delay = next_wake - loop.time()
            if delay < -0.05:
                next_wake = loop.time()
            await asyncio.sleep(max(delay, 0.0))

    def _physics_step(self) -> None:
        s = self.state
        h, sp, a, active = guidance_commands(self.table, s, self.limits)
        new = fw_step(s, h, sp, a, self.limits, self.dt, active)
        self.yaw_rate = -wrap(new.psi - s.psi) / self.dt
        self.climb = (new.alt - s.alt) / self.dt
        self.state = new
        self.steps += 1
        self._steps_since_update += 1
        c = self._contact(new.q)
        if c.obstacle.size or c.aircraft.size or self._collisions.in_contact:
            new_o, new_a = self._collisions.new_contacts(c)
            for i, o in new_o:
                self._event(i, "collision", f"COLLISION with obstacle {self.obstacle_ids[o]}")
            for i, j in new_a:
                self._event(i, "collision", f"COLLISION with aircraft {self.ids[j]}")
                self._event(j, "collision", f"COLLISION with aircraft {self.ids[i]}")

    def _after_steps(self) -> None:
        s = self.state
        t = s.t
        for i, ap in enumerate(self.autopilots):
            ap.observe(s.q[i].copy(), float(s.psi[i]), float(s.v[i]), float(s.alt[i]))
        if self._truth_log is not None and t >= self._next_truth:
            self._next_truth = t + self._truth_period
            self._write_truth()
        self._streams(t)

    def _autopilot_update(self) -> None:
        """The autopilots' 20 Hz simulated loop, on the state of this step."""
        s = self.state
        self._steps_since_update = 0
        for i, ap in enumerate(self.autopilots):
            ap.observe(s.q[i].copy(), float(s.psi[i]), float(s.v[i]), float(s.alt[i]))
            ap.update(s.t)

    def _write_truth(self) -> None:
        assert self._truth_log is not None
        s = self.state
        self._truth_log.state(
            s.t,
            list(self.ids),
            s.q,
            enu_to_compass_deg(s.psi),
            s.v,
            s.alt,
            [ap.mode for ap in self.autopilots],
            [ap.armed for ap in self.autopilots],
        )

    def _streams(self, t: float) -> None:
        due_rows, due_cols = np.nonzero(self.next_due <= t)
        if due_rows.size == 0:
            return
        per = self.period[due_rows, due_cols]
        nxt = self.next_due[due_rows, due_cols] + per
        behind = nxt < t - 1.0  # keep the phase (catch up over the next ticks) unless far behind
        nxt[behind] = t + per[behind]
        self.next_due[due_rows, due_cols] = nxt
        for k, i in zip(due_rows.tolist(), due_cols.tolist(), strict=True):
            self._send_stream(int(i), STREAM_IDS[k])

    def _send_stream(self, i: int, msg_id: int) -> None:
        link = self.links[i]
        if link.remote is None:
            return
        s = self.state
        q = s.q[i]
        if self.position_noise_m > 0.0 and msg_id in (33, 32):
            q = q + self._noise_rng.normal(0.0, self.position_noise_m, 2)
        lat, lon = self.geo.to_geo_scalar(float(q[0]), float(q[1]))
        rng_cm = None
        max_cm = min(round(self.range_m * 100), 65533)
        if msg_id == 330:
            d = ray_distances(
                q, float(s.psi[i]), self.obstacles.centre, self.obstacles.radius, self.range_m
            )
            rng_cm = encode_cm(d, self.range_m)
        msg = build_stream(
            link,
            msg_id,
            s.t,
            q,
            float(s.psi[i]),
            float(s.v[i]),
            float(s.alt[i]),
            float(self.yaw_rate[i]),
            float(self.climb[i]),
            float(lat),
            float(lon),
            self.geo,
            rng_cm,
            max_cm,
        )
        if msg is not None:
            link.send(msg)

    # -- called by endpoints
    def set_interval(self, i: int, msg_id: int, interval_us: float) -> int:
        """MAV_CMD_SET_MESSAGE_INTERVAL: -1 disables, 0 restores the default, > 0 sets (us)."""
        row = self._stream_row.get(msg_id)
        if row is None:
            return 3  # UNSUPPORTED
        if interval_us == -1:
            self.period[row, i] = np.inf
        elif interval_us == 0:
            self.period[row, i] = self._default_period[row]
        elif interval_us > 0:
            self.period[row, i] = interval_us * 1e-6
        else:
            return 2  # DENIED
        self.next_due[row, i] = self.state.t + min(self.period[row, i], 1e9)
        return 0

    def send_stream_now(self, i: int, msg_id: int) -> None:
        self._send_stream(i, msg_id)

    # -- inspection and control
    def truth(self) -> Truth:
        s = self.state
        return Truth(
            t=s.t,
            ids=self.ids,
            q=s.q.copy(),
            psi=s.psi.copy(),
            heading_deg=enu_to_compass_deg(s.psi),
            v=s.v.copy(),
            alt=s.alt.copy(),
            modes=tuple(ap.mode for ap in self.autopilots),
            armed=tuple(ap.armed for ap in self.autopilots),
        )

    def _index(self, aircraft_id: str) -> int:
        try:
            return self.ids.index(aircraft_id)
        except ValueError:
            raise KeyError(f"unknown aircraft {aircraft_id!r}; known: {list(self.ids)}") from None

    def autopilot(self, aircraft_id: str) -> Autopilot:
        return self.autopilots[self._index(aircraft_id)]

    def link(self, aircraft_id: str) -> AircraftLink:
        return self.links[self._index(aircraft_id)]

    def inject_fault(
        self,
        aircraft_id: str,
        *,
        loss: float = 0.0,
        latency_s: float = 0.0,
        jitter_s: float = 0.0,
        duplicate: float = 0.0,
        reorder: float = 0.0,
        direction: str = "both",
    ) -> None:
        """Set the link faults of one aircraft (both directions by default; 'in' / 'out')."""
        f = LinkFaults(loss, latency_s, jitter_s, duplicate, reorder)
        link = self.link(aircraft_id)
        if direction in ("both", "in"):
            link.fault_in.faults = f
        if direction in ("both", "out"):
            link.fault_out.faults = f
        if direction not in ("both", "in", "out"):
            raise ValueError(f"direction must be both, in or out, got {direction!r}")

    def drop_outbound(self, aircraft_id: str, *msg_types: str) -> None:
        """Lose every message of these types the aircraft sends (e.g. "COMMAND_ACK": each
        command still takes effect, its answer never arrives); none given: stop dropping."""
        self.link(aircraft_id).drop_out_types = frozenset(msg_types)

    def cut_link(self, aircraft_id: str) -> None:
        link = self.link(aircraft_id)
        link.fault_in.is_cut = link.fault_out.is_cut = True

    def restore_link(self, aircraft_id: str) -> None:
        link = self.link(aircraft_id)
        link.fault_in.is_cut = link.fault_out.is_cut = False

    def stats(self, aircraft_id: str) -> dict[str, int]:
        link = self.link(aircraft_id)
        d = dict(vars(link.stats))
        d.update({f"in_{k}": v for k, v in vars(link.fault_in.stats).items()})
        d.update({f"out_{k}": v for k, v in vars(link.fault_out.stats).items()})
        return d

    def collisions(self) -> list[SimEvent]:
        return [e for e in self.events if e.kind == "collision"]


class SimThread:
    """A SimServer running on its own event loop in a daemon thread."""

    def __init__(self, server: SimServer, use_uvloop: bool = True) -> None:
        self.server = server
        self._use_uvloop = use_uvloop
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stopped: asyncio.Event | None = None
        self._thread = threading.Thread(target=self._main, name="vehicle-sim", daemon=True)

    def start(self, timeout_s: float = 10.0) -> None:
        self._thread.start()
        if not self._ready.wait(timeout_s):
            raise TimeoutError("vehicle-sim thread did not start")
        if self._error is not None:
            raise self._error

    def _main(self) -> None:
        loop = new_event_loop(self._use_uvloop)
        self._loop = loop
        try:
            loop.run_until_complete(self._serve())
        except BaseException as exc:
            self._error = exc
            self._ready.set()
        finally:
            loop.close()

    async def _serve(self) -> None:
        self._stopped = asyncio.Event()
        await self.server.start()
        self._ready.set()
        await self._stopped.wait()
        await self.server.stop()

    def call(self, fn: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
        """Run fn(*args) on the simulator's loop and return its result (thread-safe)."""
        assert self._loop is not None

        async def run() -> Any:
            return fn(*args, **kwargs)

        return asyncio.run_coroutine_threadsafe(run(), self._loop).result(10.0)

    def stop(self, timeout_s: float = 10.0) -> None:
        if self._loop is not None and self._stopped is not None and self._loop.is_running():
            self._loop.call_soon_threadsafe(self._stopped.set)
        self._thread.join(timeout_s)


def new_event_loop(use_uvloop: bool = True) -> asyncio.AbstractEventLoop:
    """uvloop where installed (8x the datagram capacity here), the default loop otherwise."""
    if use_uvloop:
        try:
            import uvloop

            return uvloop.new_event_loop()
        except ImportError:
            pass
    return asyncio.new_event_loop()


def _factory(link: AircraftLink) -> Callable[[], AircraftLink]:
    return lambda: link
