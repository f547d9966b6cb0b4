"""The service's lifecycle without a flight: bounded task ends, where the law's clock starts,
how a sample is predicted, when the fleet is handed back."""

from __future__ import annotations

import asyncio
import contextlib
import math
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from guidance.events import OperatorCommand, Phase
from guidance.mavlink.vehicle import VehicleProxy
from guidance.mission import load_mission
from guidance.service import (
    HANDBACK_WAIT_S,
    FormationService,
    ServiceConfig,
    Slot,
    _end_task,
)

MISSIONS = Path(__file__).resolve().parents[2] / "missions"


class FakeFleet:
    """A FormationService whose aircraft's links are fakes: telemetry is handed to each
    aircraft's VehicleProxy as decoded MAVLink, nothing is sent anywhere."""

    def __init__(self, phase: Phase = Phase.FORMATION, **config: Any) -> None:
        cfg = ServiceConfig.from_mission(load_mission(MISSIONS / "paper-fig7-formation.yaml"))
        self.svc = FormationService(replace(cfg, **config) if config else cfg)
        self.handlers: list[Any] = []
        self.enc = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.dec = mavlink.MAVLink(None)
        handlers = self.handlers

        class Wire:
            def add_handler(self, system_id: int, handler: object) -> None:
                handlers.append(handler)

            def send(self, msg: object, system_id: int | None = None) -> None:
                pass

        for k, a in enumerate(cfg.aircraft):
            proxy = VehicleProxy(Wire(), a.system_id)  # type: ignore[arg-type]
            self.svc.slots.append(Slot(k, a, proxy, phase=phase))

    def heartbeat(self, k: int) -> None:
        """A PX4 fixed-wing heartbeat of aircraft k, in OFFBOARD."""
        msg = mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_FIXED_WING, mavlink.MAV_AUTOPILOT_PX4, 129, 6 << 16, 4, 3
        )
        (m,) = self.dec.parse_buffer(msg.pack(self.enc))
        self.handlers[k](m)

    def position(
        self, k: int, tb: int, x: float, y: float, ve: float = 0.0, vn: float = 2.5
    ) -> None:
        """GLOBAL_POSITION_INT of aircraft k at time_boot_ms tb: ENU x, y (m), ve, vn (m/s)."""
        lat, lon = self.svc.frame.to_geodetic(x, y)
        msg = mavlink.MAVLink_global_position_int_message(
            tb,
            round(float(lat) * 1e7),
            round(float(lon) * 1e7),
            538_000,
            50_000,
            round(vn * 100),
            round(ve * 100),
            0,
            0,
        )
        (m,) = self.dec.parse_buffer(msg.pack(self.enc))
        self.handlers[k](m)


async def test_a_task_that_ignores_its_cancel_does_not_hold_up_the_end() -> None:
    """What the TIMESYNC loop did under Python 3.11's wait_for race (issue 4): it ran on
    after its cancel; the flight's end waits for such a task a bounded time only."""
    ran_on = asyncio.Event()
    release = asyncio.Event()

    async def stubborn() -> None:
        while not release.is_set():
            try:
                await asyncio.sleep(10.0)
            except asyncio.CancelledError:
                ran_on.set()  # swallowed, as the race did

    task = asyncio.create_task(stubborn())
    await asyncio.sleep(0)
    loop = asyncio.get_running_loop()
    t0 = loop.time()
    await _end_task(task, 0.2)
    assert 0.15 <= loop.time() - t0 < 1.0
    assert ran_on.is_set() and not task.done()
    release.set()  # let it end now
    task.cancel()
    with contextlib.suppress(asyncio.CancelledError):
        await task


async def test_a_task_that_ends_on_cancel_is_awaited() -> None:
    async def polite() -> None:
        await asyncio.sleep(10.0)

    task = asyncio.create_task(polite())
    await asyncio.sleep(0)
    await _end_task(task, 5.0)
    assert task.cancelled()


def test_law_clock_starts_at_the_release_of_aircraft_held_at_their_start() -> None:
    """Issue 4: the law's t = 0 is when the aircraft leave their (simulator's frozen) start.
    Here they were released 0.19 s before the law's first tick (the setpoint streamed while
    their OFFBOARD acknowledgement was not yet read, then a stall): t = 0 goes back to the
    release, and the law starts from where they were held, not from where they are now."""
    fleet = FakeFleet()
    svc = fleet.svc
    start = svc.scenario.start.q
    for k in range(len(svc.slots)):
        x, y = float(start[k, 0]), float(start[k, 1])
        for tb in (2000, 2025, 2050):  # held: 2.5 m/s north reported, not moving
            fleet.position(k, tb, x, y)
        for tb in range(2075, 2251, 25):  # released at 2.060 s, flying north at 2.5 m/s
            fleet.position(k, tb, x, y + 2.5 * (tb - 2060) / 1000.0)
    wall = time.monotonic()
    q, _, _, _ = svc._fleet_arrays(wall, count=False)
    svc._start_law(q, wall)
    assert svc.t0_vehicle_s is not None
    assert svc.t0_vehicle_s == pytest.approx(2.060, abs=0.006)
    assert svc.t_s == pytest.approx(0.19, abs=0.01)
    assert svc.law is not None
    # the navigation point starts at the leader's held (start) position
    lead = svc.formation.leader
    anchor = svc.law.state.gamma_anchor
    assert math.dist(anchor, start[lead]) < 0.02, (anchor, start[lead])


def test_fleet_clock_runs_on_when_the_reference_aircraft_is_lost() -> None:
    """Real aircraft boot at different times: their time_boot_ms differ by minutes. The
    mission time and the tick schedule run on the fleet clock, which must not jump when the
    aircraft it is read from (the first one heard) is lost and another takes over."""
    fleet = FakeFleet()
    svc = fleet.svc
    boot_ms = [5_000, 185_000, 65_000, 9_000, 400_000]  # booted minutes apart

    def feed(dt_ms: int) -> None:
        for k in range(len(svc.slots)):
            fleet.position(k, boot_ms[k] + dt_ms, 0.0, 0.0)

    feed(0)
    t_a = svc._fleet_time(time.monotonic())
    assert t_a is not None and t_a == pytest.approx(5.0, abs=0.05)  # the first one's clock
    feed(200)
    svc.slots[0].phase = Phase.LOST  # the reference aircraft is lost
    t_b = svc._fleet_time(time.monotonic())
    assert t_b is not None and t_b == pytest.approx(t_a + 0.2, abs=0.05)  # no jump of minutes


def test_law_clock_moves_on_to_a_release_after_the_first_tick() -> None:
    """The other way round: held at the law's first tick and released 0.09 s after it (the
    in-process simulator ran its catch-up physics before it read that tick's setpoint). The
    law's t = 0 moves on to the release; the mission time never steps back (it waits)."""
    fleet = FakeFleet()
    svc = fleet.svc
    start = svc.scenario.start.q

    def feed(k: int, tb: int, y_off: float) -> None:
        fleet.position(k, tb, float(start[k, 0]), float(start[k, 1]) + y_off)

    n = len(svc.slots)
    for k in range(n):
        for tb in (2000, 2025, 2050):
            feed(k, tb, 0.0)
    wall = time.monotonic()
    q, _, _, _ = svc._fleet_arrays(wall, count=False)
    svc._start_law(q, wall)
    t0 = svc.t0_vehicle_s
    assert t0 is not None and t0 == pytest.approx(2.05, abs=0.01)
    svc._late_release()
    assert svc.t0_vehicle_s == t0  # still held: nothing to move yet
    for k in range(n):  # released at t0 + 0.09 s, moving north at 2.5 m/s
        for tb in (2075, 2100, 2125):
            feed(k, tb, 0.0 if tb / 1000.0 <= t0 + 0.09 else 2.5 * (tb / 1000.0 - t0 - 0.09))
        feed(k, 2150, 2.5 * (2.150 - t0 - 0.09))
    svc._late_release()
    assert svc.t0_vehicle_s == pytest.approx(t0 + 0.09, abs=0.006)


def test_fleet_is_handed_back_at_a_moment_no_two_aircraft_are_about_to_meet() -> None:
    """Station keeping ends at a clear moment: two aircraft 0.7 m apart closing at 1.4 m/s
    were once handed back so and flew into each other on the way to their loiter circles
    (S1 over lossy links); the hand-back waits for them to part, HANDBACK_WAIT_S at most."""

    def feed(fleet: FakeFleet, closing: bool, tb: int) -> None:
        # uav1 and uav2 0.7 m apart on an east-west line; the rest 3 m apart, flying north
        east = [0.0, 0.7, 10.0, 13.0, 16.0]
        ve = [0.7, -0.7, 0.0, 0.0, 0.0] if closing else [-0.7, 0.7, 0.0, 0.0, 0.0]
        vn = [0.0, 0.0, 1.0, 1.0, 1.0]
        for k in range(5):
            fleet.position(k, tb, east[k], 0.0, ve[k], vn[k])

    fleet = FakeFleet(Phase.ARRIVED)
    svc = fleet.svc
    assert svc.config.on_arrival == "station_keep"  # the default
    feed(fleet, closing=True, tb=2000)
    svc.t_s = 10.0
    assert not svc._hand_back_now("arrived", end_t=10.0)
    assert svc._hand_back_now("duration", end_t=10.0)  # not an arrival: no waiting
    svc.t_s = 10.0 + HANDBACK_WAIT_S
    assert svc._hand_back_now("arrived", end_t=10.0)  # waited long enough
    svc.t_s = 10.0
    feed(fleet, closing=False, tb=2050)  # parting
    assert svc._hand_back_now("arrived", end_t=10.0)
    # aircraft handed to their loiters one by one on arrival: nothing to wait for
    fleet = FakeFleet(Phase.ARRIVED, on_arrival="loiter")
    feed(fleet, closing=True, tb=2000)
    fleet.svc.t_s = 10.0
    assert fleet.svc._hand_back_now("arrived", end_t=10.0)


def _turning_fleet() -> tuple[FormationService, float, tuple[float, float]]:
    """Five aircraft with samples of the same left turn at 2 rad/s, 3 m/s (the last at
    course 0.2 rad), a 0.2 s round trip as over the lossy links: the service, the wall time
    of its tick and where the last sample was (x, y)."""
    fleet = FakeFleet()
    svc = fleet.svc
    for s in svc.slots:
        s.rtt_s = 0.2  # vehicle seconds
    x = y = 0.0
    for j in range(5):
        c = 0.05 * j
        for k in range(5):
            fleet.position(k, 2000 + 25 * j, x, y, 3.0 * math.cos(c), 3.0 * math.sin(c))
        last = (x, y)
        x, y = x + 0.075 * math.cos(c), y + 0.075 * math.sin(c)
    svc.tick_no = 7
    return svc, time.monotonic(), last


def test_a_sample_is_predicted_along_its_turn_but_not_past_the_heading_last_sent() -> None:
    """The sample's age plus the round trip is predicted along its arc (constant course
    rate), up to the heading the aircraft was sent the tick before, where its inner loop
    stops turning: across 0.1-0.2 s of latency an aircraft reversing its turn was predicted
    40-70 deg off, and the law's answer flew it into a limit cycle (S1, lossy links)."""
    svc, wall, _ = _turning_fleet()
    _, psi_free, _, ok = svc._fleet_arrays(wall, count=False)
    assert ok.all()
    last = 0.05 * 4
    # predicted on along the turn: 2 rad/s for ~0.2 s
    assert all(0.25 < float(p) - last < 0.6 for p in psi_free), psi_free
    # the tick before sent aircraft 0 a heading 0.1 rad further left: predicted up to it,
    # not past; aircraft 1 one to its right: its turn reverses, so not predicted on to the
    # left; aircraft 2 none
    svc._sent = (6, np.array([last + 0.1, last - 0.3, np.nan, np.nan, np.nan]))
    _, psi, _, _ = svc._fleet_arrays(wall, count=False)
    assert float(psi[0]) == pytest.approx(last + 0.1, abs=0.01)
    assert float(psi[1]) == pytest.approx(last, abs=0.01)
    assert float(psi[2]) == pytest.approx(float(psi_free[2]), abs=1e-9)
    # setpoints older than the tick before say nothing about now
    svc._sent = (5, np.full(5, last - 0.3))
    _, psi, _, _ = svc._fleet_arrays(wall, count=False)
    assert float(psi[1]) == pytest.approx(float(psi_free[1]), abs=1e-9)


def test_a_sample_is_predicted_through_the_setpoints_sent_since_it() -> None:
    """Where the setpoints sent over the sample's age are known, the sample is flown through
    them under the inner loop the law assumes (kinematics.predict_through_setpoints), not on
    along its turn: aircraft turning left at 2 rad/s, sent a heading 0.5 rad to the right
    of their course for the last 0.4 s, are predicted on that heading. The arc takes over
    for an aircraft with a tick not sent to it, and for all once the log no longer reaches
    back to the sample (S1 over MAVLink: in by 11 s at 150 ms each way, where on the arc
    most flights ran to their duration from 100 ms)."""
    svc, wall, (last_x, last_y) = _turning_fleet()
    q_arc, psi_arc, _, _ = svc._fleet_arrays(wall, count=False)  # nothing logged: the arc
    heading = np.full(5, 0.2 - 0.5)
    heading[3] = 0.2  # aircraft 3: its course held
    speed = np.full(5, 3.0)
    for back in (0.4, 0.3, 0.2, 0.1, 0.05):
        svc._log_sent(wall - back, heading, speed)
    gap = heading.copy()
    gap[4] = np.nan  # aircraft 4: one tick not sent to it
    svc._log_sent(wall - 0.02, gap, speed)
    q, psi, v, ok = svc._fleet_arrays(wall, count=False)
    assert ok.all()
    for k in range(3):
        assert float(psi[k]) == pytest.approx(0.2 - 0.5, abs=0.02), psi
        assert float(psi_arc[k]) > 0.2 + 0.25  # on the arc: on to the left
    assert float(psi[3]) == pytest.approx(0.2, abs=0.01)
    # aircraft 3 straight on at 3 m/s over the age (the 0.2 s round trip and the time since
    # receipt), from its last sample
    dx, dy = float(q[3, 0]) - last_x, float(q[3, 1]) - last_y
    assert 0.6 <= math.hypot(dx, dy) < 0.7 and math.atan2(dy, dx) == pytest.approx(0.2, abs=0.02)
    assert float(psi[4]) == pytest.approx(float(psi_arc[4]), abs=1e-9)
    assert q[4] == pytest.approx(q_arc[4], abs=1e-9)
    assert v == pytest.approx(3.0, abs=0.01)
    # a log that does not reach back to the sample: the arc for all
    svc._sent_log.clear()
    svc._log_sent(wall - 0.05, heading, speed)
    _, psi, _, _ = svc._fleet_arrays(wall, count=False)
    assert psi == pytest.approx(psi_arc, abs=1e-9)


def test_a_tick_that_sends_nothing_ends_what_the_samples_are_flown_through() -> None:
    """The log of setpoints sent has an entry per tick of the law, NaN where an aircraft was
    sent none: paused (every aircraft loitering), no sample is flown on through the last
    setpoints sent before the pause."""
    fleet = FakeFleet()
    svc = fleet.svc
    start = svc.scenario.start.q
    for k in range(len(svc.slots)):
        fleet.heartbeat(k)
        for tb in (2000, 2025, 2050):
            fleet.position(
                k, tb, float(start[k, 0]), float(start[k, 1]) + 0.0625 * (tb - 2000) / 25
            )
    wall = time.monotonic()
    svc._tick(wall)  # the law starts, and sends every aircraft its setpoint
    assert svc.law is not None and len(svc._sent_log) == 1
    sent_at, heading, speed = svc._sent_log[-1]
    assert sent_at == wall and np.isfinite(heading).all() and np.isfinite(speed).all()
    svc._paused = True
    for s in svc.slots:
        svc._set_phase(s, Phase.PAUSED)
    svc._tick(wall + 0.05)
    assert len(svc._sent_log) == 2 and np.isnan(svc._sent_log[-1][1]).all()


def test_a_new_target_while_station_keeping_sends_the_fleet_on() -> None:
    """An operator's set_target (MQTT) after the fleet is in but before its hand-back: the
    aircraft station keeping fly on to the new slots (left ARRIVED, the whole fleet counted
    as in, the flight ended at once). Handed to their loiters one by one, they stay there."""
    fleet = FakeFleet(Phase.ARRIVED)
    ok, why = fleet.svc._apply(OperatorCommand("c1", "set_target", {"x_m": 30.0, "y_m": 5.0}))
    assert ok, why
    assert {s.phase for s in fleet.svc.slots} == {Phase.FORMATION}
    assert tuple(fleet.svc.formation.target) == (30.0, 5.0)
    fleet = FakeFleet(Phase.ARRIVED, on_arrival="loiter")
    ok, _ = fleet.svc._apply(OperatorCommand("c2", "set_target", {"x_m": 30.0, "y_m": 5.0}))
    assert ok and {s.phase for s in fleet.svc.slots} == {Phase.ARRIVED}


async def test_the_tick_schedule_follows_a_vehicle_clock_that_fell_back() -> None:
    """Issue 4 (S6 in PX4): after a pause the loop ticks on a projection of the vehicles'
    clock; when their telemetry then shows less time passed (a simulator that slipped with
    the host), the next tick is due a period after their clock, not at the projected time
    (waiting for it left the aircraft 0.3 s of flight without a setpoint)."""
    fleet = FakeFleet()
    svc = fleet.svc
    ticks: list[float] = []  # the vehicles' time_boot_ms (s) last sent when a tick ran
    clock = {"tb": 0.0}

    def tick(wall: float) -> None:
        ticks.append(clock["tb"])

    svc._tick = tick  # type: ignore[method-assign]  # the schedule only, no law

    async def vehicles() -> None:
        """Five aircraft at 100 Hz of vehicle time (scale 1) whose clock stops for 0.3 s."""
        for step in range(90):
            if step == 40:
                await asyncio.sleep(0.3)  # silent, and their clock does not advance
            clock["tb"] = step / 100.0
            for k in range(5):
                fleet.position(k, step * 10, float(k), 0.01 * step)
            await asyncio.sleep(0.01)

    loop = asyncio.create_task(svc._control_loop())
    try:
        await vehicles()
    finally:
        loop.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await loop
    after = [t for t in ticks if t >= 0.40]  # ticks once the clock ran again (at 0.40 s)
    # a period is 0.05 s: ticks resume within two of the clock's restart, and keep the rate
    assert after and after[0] <= 0.40 + 0.1, after[:3]
    assert len(after) >= 0.8 * (0.89 - 0.40) / 0.05, after
    assert svc.stats.clock_fallbacks >= 1
