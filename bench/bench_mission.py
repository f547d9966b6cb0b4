"""The whole paper obstacle mission (S1, Fig. 8) in fast time: wall seconds per run.

Five aircraft, the mission's 20 Hz control rate against the 100 Hz fixed-wing model of
vehicle_sim.world, until every aircraft has arrived (or 40 s). Process start, imports and
the mission file parse are excluded; the first run is a warm-up. The paper reports 0.35 s
on an i5 laptop; the target here is <= 0.15 s.

    .venv/bin/python bench/bench_mission.py [--repeat 15] [--no-write]
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import statistics
import sys
import time
from pathlib import Path

from guidance.core.params import Method
from guidance.mission import load_mission
from guidance.simulate import simulate

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "bench" / "RESULTS.md"
MISSION = ROOT / "missions" / "paper-fig8-obstacles.yaml"
TARGET_S = 0.15


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=15)
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    mission = load_mission(MISSION)
    rows = []
    for method in (Method.LTM_APF, Method.APF):
        sc = mission.to_scenario(method=method)
        traj = simulate(sc)  # warm-up
        walls = []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            traj = simulate(sc)
            walls.append(time.perf_counter() - t0)
        med, best = statistics.median(walls), min(walls)
        ticks = traj.t.shape[0]
        ok = "met" if med <= TARGET_S else "MISSED"
        print(
            f"{method:8s} S1: median {med:.3f} s, best {best:.3f} s per run "
            f"({ticks} ticks, {traj.t[-1]:.2f} s simulated; target {TARGET_S} s: {ok})"
        )
        rows.append(
            f"| {method} | {med:.3f} | {best:.3f} | {ticks} | {traj.t[-1]:.2f} | "
            f"{1e6 * med / ticks:.0f} | {ok} |"
        )
    if not args.no_write:
        load = os.getloadavg()[0]
        cmd = "python " + " ".join(["bench/bench_mission.py", *sys.argv[1:]])
        with RESULTS.open("a") as fh:
            fh.write(
                f"\n## Whole S1 mission in fast time, {dt.datetime.now():%Y-%m-%d %H:%M}\n\n"
                f"Command: `{cmd}`; missions/paper-fig8-obstacles.yaml, 5 aircraft, 20 Hz "
                "control, 0.01 s physics, until all arrived; process start and file parsing "
                f"excluded; {args.repeat} runs after a warm-up; {os.cpu_count()} CPUs, load "
                f"average {load:.2f} at the end. "
                f"Target <= {TARGET_S} s (paper: 0.35 s on an i5).\n\n"
                "| method | median s | best s | ticks | simulated s | us per tick "
                "(law + 5 physics steps) | |\n| --- | --- | --- | --- | --- | --- | --- |\n"
                + "\n".join(rows)
                + "\n"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
