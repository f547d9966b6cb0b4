"""Monte Carlo: seeded random obstacle fields between start and target, ltm-apf against apf.

Each field has 5-15 disc obstacles (radius 0.4-1.0 m) in the corridor between the paper's
start formation and its target (along 3-17 m of the 21.2 m course, lateral within 5 m of it).
Feasible by construction: every pair of limit circles is at least 2 R_min + 0.3 m apart
(Situation 1 everywhere: each gap can be flown at any incidence), no start position and no
goal slot lies inside any obstacle's repulsion domain (so no goal is non-reachable), and
the start positions are clear of it too. The paper's five aircraft, FW plant, moving
reference, 40 s, the spec's default gains. Success = every aircraft arrives, no collision.

    .venv/bin/python bench/bench_montecarlo.py [--fields 200] [--seed 0] [--no-write]
        [--noise 0.02] [--heading-noise-deg 1.0]

--noise / --heading-noise-deg fly every field with that observation noise (simulate()'s
model of what MAVLink hands the law: Gaussian on each observed position / heading, seeded
by the field index), to measure robustness rather than the noiseless law.
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from guidance.core.params import Method
from guidance.core.scenario import Obstacles, Scenario
from guidance.metrics import compute_metrics, succeeded
from guidance.mission import load_mission
from guidance.simulate import simulate

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "bench" / "RESULTS.md"
BASE = ROOT / "missions" / "paper-fig8-obstacles.yaml"


def random_field(base: Scenario, rng: np.random.Generator) -> Obstacles:
    """5-15 obstacles between start and target, feasible by construction (module doc)."""
    prm, lim = base.params, base.limits
    e = base.formation.target / np.linalg.norm(base.formation.target)
    lat = np.array([-e[1], e[0]])
    goals = base.formation.goals
    starts = base.start.q
    want = int(rng.integers(5, 16))
    centres: list[np.ndarray] = []
    radii: list[float] = []
    for _ in range(2000):
        if len(centres) == want:
            break
        r = float(rng.uniform(0.4, 1.0))
        c = float(rng.uniform(3.0, 17.0)) * e + float(rng.uniform(-5.0, 5.0)) * lat
        d_lim = r + prm.m_s_m
        reach = d_lim + prm.rho0_m
        if np.min(np.linalg.norm(goals - c, axis=1)) <= reach + 0.1:
            continue
        if np.min(np.linalg.norm(starts - c, axis=1)) <= reach + 0.1:
            continue
        ok = all(
            np.linalg.norm(c - c2) - d_lim - (r2 + prm.m_s_m) >= 2 * lim.r_min_m + 0.3
            for c2, r2 in zip(centres, radii, strict=True)
        )
        if ok:
            centres.append(c)
            radii.append(r)
    return Obstacles(np.array(centres).reshape(-1, 2), np.array(radii))


def _failed(fields: list[int], causes: list[str], limit: int = 8) -> str:
    """The first failed fields with what went wrong in each (the rest counted)."""
    shown = [f"{k} ({c})" for k, c in zip(fields[:limit], causes[:limit], strict=True)]
    more = len(fields) - limit
    return "; ".join(shown) + (f"; +{more} more" if more > 0 else "") if shown else "none"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fields", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-write", action="store_true")
    ap.add_argument("--noise", type=float, default=0.0, help="position noise, m (1 sigma)")
    ap.add_argument("--heading-noise-deg", type=float, default=0.0, help="heading noise, deg")
    args = ap.parse_args()
    noise = {
        "position_noise_m": args.noise,
        "heading_noise_rad": float(np.radians(args.heading_noise_deg)),
    }
    base = load_mission(BASE).to_scenario()
    methods = (Method.LTM_APF, Method.APF)
    stats: dict[Method, dict[str, list[float]]] = {
        m: {"ok": [], "coll": [], "path": [], "arrived": [], "clear": []} for m in methods
    }
    failures: dict[Method, list[int]] = {m: [] for m in methods}
    causes: dict[Method, list[str]] = {m: [] for m in methods}
    t0 = time.perf_counter()
    for k in tqdm(range(args.fields), desc="fields", unit="field"):
        rng = np.random.default_rng([args.seed, k])
        obstacles = random_field(base, rng)
        for method in methods:
            sc = replace(base, obstacles=obstacles, method=method)
            traj = simulate(sc, seed=k, **noise)
            met = compute_metrics(sc, traj)
            s = stats[method]
            s["ok"].append(float(succeeded(met)))
            s["coll"].append(float(met["collisions"]))
            s["arrived"].append(float(met["arrived_count"]))
            s["clear"].append(float(met["min_clearance_m"]))
            s["path"].append(float(np.median(list(met["path_length_m"].values()))))
            if not succeeded(met):
                failures[method].append(k)
                why = []
                if met["collisions_aircraft"]:
                    why.append("aircraft contact")
                if met["collisions_obstacle"]:
                    why.append("obstacle contact")
                if not met["reached"]:
                    why.append(f"{5 - int(met['arrived_count'])} not arrived")
                causes[method].append(", ".join(why))
    wall = time.perf_counter() - t0
    rows = []
    for method in methods:
        s = stats[method]
        rate = 100.0 * float(np.mean(s["ok"]))
        coll_runs = int(np.sum(np.array(s["coll"]) > 0))
        line = (
            f"| {method} | {rate:.1f} % | {int(np.sum(s['coll']))} in {coll_runs} fields | "
            f"{np.median(s['path']):.2f} m | {np.mean(s['arrived']):.2f} / 5 | "
            f"{np.min(s['clear']):.3f} m | {_failed(failures[method], causes[method])} |"
        )
        rows.append(line)
        print(
            f"{method:12s} success {rate:5.1f} %  collisions {int(np.sum(s['coll']))} "
            f"(in {coll_runs} fields)  median path {np.median(s['path']):.2f} m  "
            f"worst clearance {np.min(s['clear']):.3f} m  failed fields {failures[method][:20]}"
        )
    print(f"{args.fields} fields x {len(methods)} methods in {wall:.1f} s")
    if not args.no_write:
        load = os.getloadavg()[0]
        cmd = "python " + " ".join(["bench/bench_montecarlo.py", *sys.argv[1:]])
        with RESULTS.open("a") as fh:
            fh.write(
                f"\n## Monte Carlo, random obstacle fields, {dt.datetime.now():%Y-%m-%d %H:%M}\n\n"
                f"Command: `{cmd}`; {args.fields} seeded fields (5-15 obstacles between start "
                "and target, feasible by construction: see the script's docstring), 5 aircraft, "
                f"FW plant, moving reference; observation noise {args.noise} m position, "
                f"{args.heading_noise_deg} deg heading; {wall:.0f} s wall on "
                f"{os.cpu_count()} CPUs, load "
                f"average {load:.2f} at the end.\n\n"
                "| method | success | collisions | median path length (per-field median "
                "over aircraft) | mean arrived | worst clearance | failed fields |\n"
                "| --- | --- | --- | --- | --- | --- | --- |\n" + "\n".join(rows) + "\n"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
