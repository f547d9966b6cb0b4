"""Aircraft on the ground: armed and taken off by the service (mission `takeoff:`), then flown."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
import yaml

from guidance.events import EventKind, Phase

pytestmark = pytest.mark.slow


def write_takeoff_mission(missions_dir: Path, path: Path) -> Path:
    """The formation mission (S0) from the ground: armed, taken off to 20 m, then flown
    (also bench/bench_flights.py's `takeoff-*` flights)."""
    d = yaml.safe_load((missions_dir / "paper-fig7-formation.yaml").read_text())
    d["sim"]["start_on_ground"] = True
    d["takeoff"] = {"enabled": True, "altitude_m": 20.0}
    d["altitude_m"] = 20.0
    path.write_text(yaml.safe_dump(d))
    return path


# A 2-D aircraft contact in the join after the climb, 6 runs in 25 (PX4) until 2026-12-12: at
# their slots aircraft flew on their last heading while the others took them for static
# (D22's freeze); station keeping keeps them under the law (core keep_arrived): 0 in 85 (PX4)
# and 0 in 15 (ArduPlane) since.
@pytest.mark.parametrize("flavour", ["px4", "ardupilot"])
async def test_takeoff_then_formation(
    flavour: str, fly: Any, missions_dir: Path, tmp_path: Path
) -> None:
    path = write_takeoff_mission(missions_dir, tmp_path / "takeoff.yaml")
    flight = await fly(path, flavour)
    phases = [(e.aircraft, e.detail) for e in flight.service._events if e.kind is EventKind.PHASE]
    for k in range(1, 6):
        assert (f"uav{k}", "connecting->takeoff") in phases
        assert (f"uav{k}", "takeoff->entering") in phases
    assert flight.result.reason == "arrived"
    assert set(flight.result.phases.values()) == {Phase.HANDED_BACK}
    assert flight.metrics is not None and flight.metrics["collisions"] == 0
    assert flight.sim_collisions == []
    # airborne at the mission's altitude by the time the formation flew (truth, at the end)
    assert all(a > 15.0 for a in flight.sim.truth().alt), flight.sim.truth().alt
