"""Operator commands on the service's queue during a flight over MAVLink (what the MQTT
bridge feeds): each is answered through on_command_result and takes effect (ground truth)."""

from __future__ import annotations

import asyncio
from typing import Any

import pytest

from guidance.events import FleetSnapshot, OperatorCommand, Phase, ServiceEvent

pytestmark = pytest.mark.slow


class Recorder:
    """A FleetObserver keeping what it is told."""

    def __init__(self) -> None:
        self.results: dict[str, tuple[bool, str]] = {}
        self.snapshots = 0
        self.events: list[ServiceEvent] = []

    def on_state(self, snapshot: FleetSnapshot) -> None:
        self.snapshots += 1

    def on_event(self, event: ServiceEvent) -> None:
        self.events.append(event)

    def on_metrics(self, metrics: dict[str, object]) -> None:
        pass

    def on_command_result(self, command: OperatorCommand, accepted: bool, reason: str) -> None:
        self.results[command.command_id] = (accepted, reason)


async def until(cond: Any, timeout_s: float = 30.0) -> None:
    loop = asyncio.get_running_loop()
    end = loop.time() + timeout_s
    while not cond():
        assert loop.time() < end, "timed out"
        await asyncio.sleep(0.02)


async def test_pause_resume_obstacles_target_and_refusals(fly: Any) -> None:
    rec = Recorder()
    q: asyncio.Queue[OperatorCommand] = asyncio.Queue()
    seen: dict[str, Any] = {}

    async def during(service: Any, sim: Any) -> None:
        service.observers.append(rec)
        service.commands = q
        await until(lambda: service.law is not None and service.t_s > 1.5)
        q.put_nowait(OperatorCommand("c1", "pause"))
        await until(lambda: "c1" in rec.results)
        await until(lambda: set(sim.truth().modes) == {"LOITER"}, 10.0)
        seen["paused_phases"] = {s.phase for s in service.slots}
        q.put_nowait(OperatorCommand("c2", "pause"))  # refused: already paused
        q.put_nowait(OperatorCommand("c3", "resume"))
        await until(lambda: "c3" in rec.results)
        await until(lambda: set(sim.truth().modes) == {"OFFBOARD"}, 10.0)
        q.put_nowait(
            OperatorCommand(
                "c4", "add_obstacle", {"id": "x1", "x_m": 30.0, "y_m": 30.0, "radius_m": 1.0}
            )
        )
        q.put_nowait(OperatorCommand("c5", "remove_obstacle", {"id": "nope"}))
        q.put_nowait(
            OperatorCommand(
                "c6", "add_obstacle", {"id": "x2", "x_m": 1.0, "y_m": 1.0, "radius_m": -1.0}
            )
        )
        q.put_nowait(OperatorCommand("c7", "remove_obstacle", {"id": "x1"}))
        q.put_nowait(OperatorCommand("c8", "fly_to_the_moon"))
        q.put_nowait(OperatorCommand("c9", "set_target", {"x_m": 12.0, "y_m": 18.0}))
        await until(lambda: "c9" in rec.results)
        seen["target"] = tuple(service.formation.target)

    flight = await fly("paper-fig7-formation.yaml", "px4", during=during)
    r = rec.results
    assert r["c1"][0] and seen["paused_phases"] == {Phase.PAUSED}
    assert r["c2"] == (False, "already paused")
    assert r["c3"][0]
    assert r["c4"][0] and not r["c5"][0] and not r["c6"][0] and r["c7"][0]
    assert r["c8"][0] is False and "unknown command" in r["c8"][1]
    assert r["c9"][0] and seen["target"] == (12.0, 18.0)
    assert rec.snapshots > 50
    # flown to the new target: every aircraft reached target + its offset (ground truth)
    tr = flight.result.trajectory
    goals = flight.service.formation.goals
    import numpy as np

    d = np.hypot(*(tr.q - goals[None]).transpose(2, 0, 1)).min(axis=0)
    assert flight.result.reason == "arrived" and np.all(d <= 0.55), d
    assert flight.metrics is not None and flight.metrics["collisions"] == 0


async def test_abort_hands_back_at_once(fly: Any) -> None:
    rec = Recorder()
    q: asyncio.Queue[OperatorCommand] = asyncio.Queue()

    async def during(service: Any, sim: Any) -> None:
        service.observers.append(rec)
        service.commands = q
        await until(lambda: service.law is not None and service.t_s > 2.0)
        q.put_nowait(OperatorCommand("a1", "abort"))

    flight = await fly("paper-fig8-obstacles.yaml", "ardupilot", during=during)
    assert rec.results["a1"][0]
    assert flight.result.reason == "aborted" and flight.result.t_s < 4.0
    assert set(flight.result.phases.values()) == {Phase.HANDED_BACK}
    assert set(flight.truth_modes.values()) <= {"LOITER", "GUIDED"}


async def test_pause_with_an_aircraft_station_keeping_loiters_it_too_and_resume_flies_on(
    fly: Any,
) -> None:
    """A pause while the leader is at its slot (station keeping, still in OFFBOARD) and the
    others are still on their way. The pause must take every aircraft under the law to a
    loiter, the station-keeping one included: left in OFFBOARD without setpoints (the law
    does not tick while paused) PX4's offboard-loss failsafe took it to Hold a second later,
    the service let it go as taken over (phase external), and, the leader being gone with the
    rest paused, the flight ended 'leader_lost' (issue 4). Since the E1 passage fixes of
    2026-12-12 S1's leader arrives last as often as not, so the pause is taken as soon as
    any aircraft is at its slot with another still on its way; a station-keeping aircraft
    taken by the failsafe would still show as 'external' (asserted below)."""
    rec = Recorder()
    q: asyncio.Queue[OperatorCommand] = asyncio.Queue()
    seen: dict[str, Any] = {}

    async def during(service: Any, sim: Any) -> None:
        service.observers.append(rec)
        service.commands = q
        await until(
            lambda: (
                len(service.slots) == service.n
                and any(s.phase is Phase.ARRIVED for s in service.slots)
                and any(s.phase is Phase.FORMATION for s in service.slots)
            )
        )
        seen["at_pause"] = {s.cfg.id: s.phase for s in service.slots}
        q.put_nowait(OperatorCommand("p", "pause"))
        await until(lambda: "p" in rec.results)
        await until(lambda: set(sim.truth().modes) == {"LOITER"}, 10.0)
        t = service.t_s
        await until(lambda: service.t_s > t + 2.0)  # past PX4's COM_OF_LOSS_T (1 s)
        seen["paused"] = {s.cfg.id: s.phase for s in service.slots}
        q.put_nowait(OperatorCommand("r", "resume"))
        await until(lambda: "r" in rec.results)

    # S1: the first aircraft reaches its slot about 2 s before the last (offline 8.1 / 10.35 s)
    flight = await fly("paper-fig8-obstacles.yaml", "px4", during=during)
    assert Phase.ARRIVED in seen["at_pause"].values(), seen
    assert flight.result.reason == "arrived", (flight.result, flight.service._events[-8:])
    assert rec.results["p"][0] and rec.results["r"][0]
    assert set(seen["paused"].values()) == {Phase.PAUSED}, seen["paused"]
    # no failsafe in the simulator: the pause commanded each aircraft's loiter
    assert not [e for e in flight.sim.events if e.kind == "failsafe"], flight.sim.events
    assert not [e for e in flight.service._events if "->external" in e.detail]
    assert set(flight.result.phases.values()) == {Phase.HANDED_BACK}
    assert flight.service.formation.leader == flight.service.scenario.formation.leader
    assert flight.metrics is not None and flight.metrics["collisions"] == 0


class SlowObserver(Recorder):
    """An observer whose on_state takes 5 ms (a careless one: the protocol asks for none)."""

    def on_state(self, snapshot: FleetSnapshot) -> None:
        import time

        time.sleep(0.005)
        super().on_state(snapshot)


async def test_tick_to_wire_ends_at_the_last_setpoint_not_after_the_observers(fly: Any) -> None:
    slow = SlowObserver()

    async def during(service: Any, sim: Any) -> None:
        service.observers.append(slow)

    flight = await fly("paper-fig7-formation.yaml", "px4", during=during, max_duration_s=3.0)
    st = flight.result.stats
    assert slow.snapshots > 20 and st.ticks > 20
    wire = sorted(st.tick_to_wire_s)
    # the setpoints of 5 aircraft go out in about 1-2 ms; the observer's 5 ms comes after
    assert wire[len(wire) // 2] < 0.004, wire[len(wire) // 2]


async def test_a_host_stall_is_not_counted_as_ticks_the_vehicles_flew(fly: Any) -> None:
    """The whole process pauses (as a VM pause does): the simulator's clock slips with it,
    and the service, waking late, reads the telemetry that queued before it ticks, so its
    view of the vehicles' clock is re-anchored instead of projected across the stall."""
    import time

    async def during(service: Any, sim: Any) -> None:
        await until(lambda: service.law is not None and service.t_s > 0.5)
        for _ in range(3):
            time.sleep(0.3)  # 0.9 s of flight at 3x, were it flown through
            await asyncio.sleep(0.3)

    flight = await fly("paper-fig7-formation.yaml", "px4", during=during, max_duration_s=4.0)
    st = flight.result.stats
    assert max(st.lateness_s) > 0.25  # the stalls happened, in the loop's own figures
    # projected across, each would count ~16-18 missed ticks (0.9 s of vehicle time at 20 Hz):
    # 48 without the service's read-before-tick. With it, 0-3 in most runs, but a pause after
    # which no telemetry stream fell due within the slipped 75 ms is still projected across
    # (17 and 22 once each in 8 runs): so all three pauses but that one
    assert st.missed < 30, st.missed
