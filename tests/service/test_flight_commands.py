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
