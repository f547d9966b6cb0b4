"""Obstacles the service was not told about, sensed through OBSTACLE_DISTANCE (the simulator's
range sensor, 72 sectors) and merged with the mission's: judged from the simulator's
collision log, which knows every obstacle."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
import yaml

pytestmark = pytest.mark.slow


def mission_with_hidden_obstacles(src: Path, dst: Path, sensing: bool) -> Path:
    d = yaml.safe_load(src.read_text())
    d["sim"]["extra_obstacles"] = d["obstacles"][1:]  # o2, o3: only the simulator has them
    d["obstacles"] = d["obstacles"][:1]
    d["sim"]["range_sensor"] = {"enabled": True, "range_m": 5.0, "rate_hz": 20.0}
    d["sensing"] = {"obstacle_distance": sensing}
    dst.write_text(yaml.safe_dump(d))
    return dst


@pytest.mark.parametrize("sensing", [True, False], ids=["sensing-on", "sensing-off"])
async def test_sensed_obstacles_are_avoided(
    sensing: bool, fly: Any, missions_dir: Path, tmp_path: Path
) -> None:
    path = mission_with_hidden_obstacles(
        missions_dir / "paper-fig8-obstacles.yaml", tmp_path / "hidden.yaml", sensing
    )
    flight = await fly(path, "px4")
    assert flight.result.reason == "arrived"
    assert all(s.proxy.scan is not None for s in flight.service.slots)  # scans decoded
    hits = [
        e
        for e in flight.sim_collisions
        if e.text in ("COLLISION with obstacle o2", "COLLISION with obstacle o3")
    ]
    if sensing:
        assert flight.sim_collisions == [], flight.sim_collisions
    else:  # the control: the hidden obstacles are really in the way
        assert hits, flight.sim_collisions
