"""Fly the shipped mission files once per (mission, method, plant, navigation) per session."""

from __future__ import annotations

import functools
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from guidance.core.params import Method, NavMode, Plant
from guidance.core.scenario import Scenario
from guidance.metrics import compute_metrics
from guidance.mission import load_mission
from guidance.simulate import simulate
from guidance.trajectory import Trajectory

MISSIONS = Path(__file__).resolve().parents[2] / "missions"
LOG = logging.getLogger("acceptance")


@dataclass(frozen=True)
class Run:
    scenario: Scenario
    trajectory: Trajectory
    metrics: dict[str, Any]

    def summary(self) -> str:
        m = self.metrics
        return (
            f"{m['method']} {m['plant']}-{m['navigation']}: reached={m['reached']} "
            f"arrived={m['arrived_count']}/{len(m['ids'])} t={m['time_to_target_s']} "
            f"collisions={m['collisions']} c_min={m['min_clearance_m']} "
            f"s_min={m['min_separation_m']} stalls={sum(m['stalls'].values())} "
            f"escapes={sum(m['escapes'].values())}"
        )


@functools.cache
def fly(
    mission: str,
    method: Method | None = None,
    plant: Plant | None = None,
    navigation: NavMode | None = None,
) -> Run:
    """Simulate a shipped mission (overrides as in `guidance simulate`) and compute metrics."""
    m = load_mission(MISSIONS / mission)
    sc = m.to_scenario(method=method, plant=plant, navigation=navigation)
    traj = simulate(sc, seed=m.sim.seed)
    run = Run(sc, traj, compute_metrics(sc, traj, obstacle_ids=m.obstacle_ids()))
    LOG.info("%s %s", mission, run.summary())
    return run
