"""Control-tick compute of the core (LTM + fields + escape + E1 + kinematics), no simulation.

For (N aircraft, M obstacles) = (5, 10), (100, 200), (1000, 1000): aircraft and obstacles
spread over a square sized so that each aircraft has a handful of obstacles within the
detection range (range culling matters at scale), a star graph to the leader, method
ltm-apf on the fixed-wing plant. Prints the median microseconds per tick and appends the
figures, the command and the date to bench/RESULTS.md.

    .venv/bin/python bench/bench_tick.py [--ticks 200] [--no-write]
"""

from __future__ import annotations

import argparse
import datetime as dt
import math
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from guidance.core.formation_law import GuidanceLaw
from guidance.core.params import LawParams, Limits, Method, Plant
from guidance.core.scenario import Formation, Obstacles

CASES = ((5, 10, 200.0), (100, 200, 2000.0), (1000, 1000, 30000.0))  # target us per tick
RESULTS = Path(__file__).resolve().parent / "RESULTS.md"


def field(n: int, m: int, seed: int) -> tuple[Formation, Obstacles, np.ndarray, np.ndarray]:
    """A random field: side grows with sqrt(N + M) so the local density stays alike."""
    rng = np.random.default_rng(seed)
    side = 8.0 * math.sqrt(n + m)
    centre = rng.uniform(0.0, side, size=(m, 2))
    radius = rng.uniform(0.3, 1.0, size=m)
    q = rng.uniform(0.0, side, size=(n, 2))
    # keep aircraft outside the limit circles (the law flies, it is not a crash test)
    for _ in range(50):
        z = np.sqrt(((q[:, None, :] - centre[None]) ** 2).sum(-1)) - radius[None]
        bad = np.any(z < 0.5, axis=1)
        if not np.any(bad):
            break
        q[bad] = rng.uniform(0.0, side, size=(int(bad.sum()), 2))
    adjacency = np.zeros((n, n))
    adjacency[1:, 0] = 1.0  # star: every follower listens to the leader (index 0)
    cols = math.ceil(math.sqrt(n))
    k = np.arange(n)
    eps = np.stack((-1.5 * (k // cols), 1.5 * (k % cols)), axis=1).astype(float)
    eps -= eps[0]
    target = np.array([side, side])
    psi = rng.uniform(-math.pi, math.pi, size=n)
    return Formation(adjacency, eps, 0, target), Obstacles(centre, radius), q, psi


def bench_case(n: int, m: int, ticks: int) -> tuple[float, float]:
    formation, obstacles, q, psi = field(n, m, seed=n + m)
    law = GuidanceLaw(formation, LawParams(), Limits(), Method.LTM_APF, Plant.FW, 0.05)
    state = law.initial_state(q, 0.0)
    v = np.full(n, 2.5)
    p = np.stack((np.cos(psi), np.sin(psi)), axis=1)
    times = []
    for k in range(ticks + 10):
        t = 0.05 * k
        qk = q + 2.5 * t * p  # move the fleet so the pairs change from tick to tick
        t0 = time.perf_counter_ns()
        state, out = law.tick(state, qk, psi, v, obstacles, t)
        t1 = time.perf_counter_ns()
        if k >= 10:
            times.append((t1 - t0) / 1000.0)
    return statistics.median(times), float(np.mean(np.sum(out.diagnostics.episode)))


def breakdown(n: int, m: int, ticks: int) -> tuple[float, float, float, float]:
    """Median us per tick: whole tick, inside the LTM/E1/kinematics modules, inside the other
    core modules (escape, potential fields, separation, the law's helpers), and the tick body.

    Wraps the module functions the law calls (about 0.3 us of timer overhead per call)."""
    from guidance.core import avoidance_strategy as avs
    from guidance.core import escape as esc
    from guidance.core import formation_law as fl

    acc: dict[str, int] = {}
    saved: list[tuple[object, str, object]] = []

    def wrap(mod: object, name: str, group: str) -> None:
        fn = getattr(mod, name)

        def timed(*a: object, **k: object) -> object:
            t0 = time.perf_counter_ns()
            try:
                return fn(*a, **k)
            finally:
                acc[group] = acc.get(group, 0) + time.perf_counter_ns() - t0

        saved.append((mod, name, fn))
        setattr(mod, name, timed)

    # the law's helpers by group, where this version of the law has them (the small-fleet
    # work moved the FW setpoints, E1's bookkeeping and the obstacle repulsion into
    # functions: fw_command, e1_episodes, follow_passages, _hold_passage, obstacle_repulsion)
    mine = ("near_pairs", "light_transmission", "filter_transmission", "ltm_weights",
            "ltm_weight_table", "saturate", "wrap", "fw_command", "e1_episodes",
            "follow_passages", "_hold_passage")  # fmt: skip
    for name in mine:
        if hasattr(fl, name):
            wrap(fl, name, "ltm+e1+kinematics")
    for name in ("look_ahead_blocked", "candidates", "select"):
        wrap(avs, name, "ltm+e1+kinematics")
    for name in ("consensus_term", "navigation_term", "_inter_pairs", "barrier_force", "bump",
                 "unit_normals", "unreachable_by_turning", "obstacle_repulsion"):  # fmt: skip
        if hasattr(fl, name):
            wrap(fl, name, "other")
    for name in ("history_record", "windowed_stuck", "literal_stuck", "history_reset",
                 "classify", "lm_exit_ready", "nr_projection"):  # fmt: skip
        if hasattr(esc, name):
            wrap(esc, name, "other")
    sep = getattr(fl, "sep", None)  # E4 inter-aircraft separation, where the law has it
    if sep is not None and hasattr(sep, "separation_accel"):
        wrap(sep, "separation_accel", "other")
    try:
        formation, obstacles, q, psi = field(n, m, seed=n + m)
        law = GuidanceLaw(formation, LawParams(), Limits(), Method.LTM_APF, Plant.FW, 0.05)
        state = law.initial_state(q, 0.0)
        v = np.full(n, 2.5)
        p = np.stack((np.cos(psi), np.sin(psi)), axis=1)
        rows: list[tuple[float, float, float]] = []
        for k in range(ticks + 10):
            t = 0.05 * k
            qk = q + 2.5 * t * p
            acc.clear()
            t0 = time.perf_counter_ns()
            state, _ = law.tick(state, qk, psi, v, obstacles, t)
            t1 = time.perf_counter_ns()
            if k >= 10:
                a, b = acc.get("ltm+e1+kinematics", 0), acc.get("other", 0)
                rows.append(((t1 - t0) / 1e3, a / 1e3, b / 1e3))
    finally:
        for mod, name, fn in saved:
            setattr(mod, name, fn)
    med = statistics.median
    return (
        med(r[0] for r in rows),
        med(r[1] for r in rows),
        med(r[2] for r in rows),
        med(r[0] - r[1] - r[2] for r in rows),
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=200)
    ap.add_argument("--no-write", action="store_true")
    ap.add_argument(
        "--breakdown", action="store_true", help="(5, 10) only: where the tick's time goes"
    )
    args = ap.parse_args()
    if args.breakdown:
        tick, own, other, body = breakdown(5, 10, args.ticks)
        print(
            f"N=5 M=10, timed wrappers on: tick {tick:.0f} us = LTM/E1/kinematics functions "
            f"{own:.0f} + other core functions (escape, potential fields, separation, law helpers) "
            f"{other:.0f} + formation_law tick body {body:.0f} (medians)"
        )
        return 0
    rows = []
    for n, m, target in CASES:
        ticks = args.ticks if n < 1000 else max(20, args.ticks // 5)
        med, episodes = bench_case(n, m, ticks)
        ok = "met" if med <= target else "MISSED"
        rows.append(f"| {n} | {m} | {med:,.0f} | {target:,.0f} | {ok} | {episodes:.0f} |")
        print(f"N={n:5d} M={m:5d}: median {med:10,.0f} us/tick (target {target:,.0f}) {ok}")
    if not args.no_write:
        load = os.getloadavg()[0]
        cmd = "python " + " ".join(["bench/bench_tick.py", *sys.argv[1:]])
        with RESULTS.open("a") as fh:
            fh.write(
                f"\n## Control tick (core + kinematics), {dt.datetime.now():%Y-%m-%d %H:%M}\n\n"
                f"Command: `{cmd}`; {platform.processor() or platform.machine()}, "
                f"{os.cpu_count()} CPUs, load average {load:.2f} at the start.\n\n"
                "| N | M | median us/tick | target us | | aircraft in an E1 episode (last tick) |\n"
                "| --- | --- | --- | --- | --- | --- |\n" + "\n".join(rows) + "\n"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
