"""Flights over real loopback UDP against the bundled simulator (in-process SimServer).

Every flight here is judged from the simulator's ground truth: the service is given the
simulator's truth as its recorder source (what `guidance fly --sim` records), and
collisions are also read from the simulator's own event log.
"""

from __future__ import annotations

import asyncio
import dataclasses
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any

import pytest

from guidance.fly import config_for_sim, start_sim, truth_source
from guidance.metrics import compute_metrics
from guidance.mission import load_mission
from guidance.service import FlightResult, FormationService, ServiceConfig

ROOT = Path(__file__).resolve().parents[2]
MISSIONS = ROOT / "missions"
SPEED = 3.0  # accelerated time: 3 vehicle seconds per wall second. The simulator shares the
# test's event loop (and a loaded 2-core machine); at 10 the loop was measured to miss ticks
# and the flown paths drift from the offline ones (a latency of 1 ms wall is 10 ms of flight)


@dataclasses.dataclass
class Flight:
    result: FlightResult
    metrics: dict[str, Any] | None
    sim: Any
    service: FormationService
    config: ServiceConfig
    sim_collisions: list[Any]
    truth_modes: dict[str, str]


async def fly_sim(
    mission_file: str | Path,
    flavour: str,
    *,
    speed: float = SPEED,
    during: Callable[[FormationService, Any], Awaitable[None]] | None = None,
    out_dir: Path | None = None,
    sim_kwargs: dict[str, Any] | None = None,
    adopt_sim_flavour: bool = True,
    **overrides: Any,
) -> Flight:
    """Start the simulator, fly the mission with the service, stop; ground truth recorded."""
    path = MISSIONS / mission_file if not Path(mission_file).is_absolute() else Path(mission_file)
    mission = load_mission(path)
    sim = await start_sim(path, speed=speed, flavour=flavour, **(sim_kwargs or {}))
    try:
        overrides.setdefault("connect_timeout_s", 10.0)
        cfg = config_for_sim(
            mission, sim, adopt_sim_flavour=adopt_sim_flavour, out_dir=out_dir, **overrides
        )
        service = FormationService(cfg, truth=truth_source(sim))
        side = None
        if during is not None:
            side = asyncio.create_task(during(service, sim))
        try:
            result = await asyncio.wait_for(service.run(), 120.0)
        finally:
            if side is not None and not side.done():
                side.cancel()
        if side is not None and side.done() and not side.cancelled() and side.exception():
            raise side.exception()  # type: ignore[misc]
        truth = sim.truth()
        modes = dict(zip(truth.ids, truth.modes, strict=True))
        collisions = list(sim.collisions())
    finally:
        await sim.stop()
    metrics = (
        compute_metrics(cfg.scenario, result.trajectory) if result.trajectory is not None else None
    )
    return Flight(result, metrics, sim, service, cfg, collisions, modes)


@pytest.fixture
def missions_dir() -> Path:
    return MISSIONS


FlySim = Callable[..., Awaitable[Flight]]


@pytest.fixture
def fly() -> FlySim:
    """`await fly(mission_file, flavour, **options)` -> Flight (see `fly_sim`)."""
    return fly_sim
