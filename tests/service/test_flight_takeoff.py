"""Aircraft on the ground: armed and taken off by the service (mission `takeoff:`), then flown."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
import yaml

from guidance.events import EventKind, Phase

pytestmark = pytest.mark.slow


# (issue 4: once in five runs an aircraft-aircraft contact after the takeoff; not seen in
# 26 runs of both flavours since the law's start and release fixes of the service)
# Known defect (issue 4): a 2-D aircraft contact during the climb-out and join, once in ~25
# runs (16/16 and 10/10 before; once again in a fresh-clone run at 477e752). It still flies
# and asserts everything; it does not gate until the join is made robust. Since the
# simulator's clock slips with host pauses (d52e2ba): 0 contacts in 14 runs of each flavour.
@pytest.mark.xfail(strict=False, reason="issue 4: a 2-D contact in the join, about 1 run in 25")
@pytest.mark.parametrize("flavour", ["px4", "ardupilot"])
async def test_takeoff_then_formation(
    flavour: str, fly: Any, missions_dir: Path, tmp_path: Path
) -> None:
    d = yaml.safe_load((missions_dir / "paper-fig7-formation.yaml").read_text())
    d["sim"]["start_on_ground"] = True
    d["takeoff"] = {"enabled": True, "altitude_m": 20.0}
    d["altitude_m"] = 20.0
    path = tmp_path / "takeoff.yaml"
    path.write_text(yaml.safe_dump(d))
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
