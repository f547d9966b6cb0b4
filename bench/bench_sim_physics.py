"""Fast-time physics step of vehicle_sim (guidance_commands + fw_step + contacts), steps/s."""

from __future__ import annotations

import datetime
import os
import sys
import time

import numpy as np

from vehicle_sim.autopilot import GuidanceTable, Kind, guidance_commands
from vehicle_sim.collisions import ContactChecker
from vehicle_sim.world import AirframeLimits, ObstacleField, PlantState, fw_step


def bench(n: int, seconds: float = 1.0) -> float:
    rng = np.random.default_rng(0)
    lim = AirframeLimits()
    state = PlantState.initial(
        rng.uniform(-50, 50, (n, 2)), rng.uniform(-3, 3, n), np.full(n, 2.5), np.full(n, 50.0)
    )
    table = GuidanceTable.create(n)
    table.kind[:] = rng.choice([Kind.HEADING, Kind.POINT, Kind.PATH, Kind.LOITER], n)
    table.point[:] = rng.uniform(-50, 50, (n, 2))
    table.speed[:] = 3.0
    table.alt[:] = 50.0
    obs = ObstacleField(rng.uniform(-50, 50, (10, 2)), np.full(10, 1.0))
    check = ContactChecker(n, obs, 0.2)
    steps = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        h, s, a, act = guidance_commands(table, state, lim)
        state = fw_step(state, h, s, a, lim, 0.01, act)
        check(state.q)
        steps += 1
    return steps / (time.perf_counter() - t0)


def main() -> None:
    rows = []
    for n in (5, 100, 1000):
        med = sorted(bench(n) for _ in range(5))[2]
        rows.append((n, med))
        print(f"N={n:5d}: {med:10.0f} steps/s")
    stamp = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    load = os.getloadavg()[0]
    with open("bench/RESULTS.md", "a", encoding="utf-8") as f:
        f.write(f"\n## vehicle_sim fast-time physics step ({stamp})\n\n")
        f.write(
            "`.venv/bin/python bench/bench_sim_physics.py`: guidance_commands + fw_step +"
            " ContactChecker (10 obstacles), all N aircraft per step, median of 5 x 1 s."
            f" Load average {load:.1f}.\n\n"
            "| N | steps/s |\n| --- | --- |\n"
        )
        for n, med in rows:
            f.write(f"| {n} | {med:,.0f} |\n")


if __name__ == "__main__":
    sys.exit(main())
