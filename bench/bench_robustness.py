"""Robustness of the paper missions to what the wire does to the law's observations.

Every ltm-apf line of spec section 6 (tests/acceptance/paper_flights.py: LTM_CASES) is flown
offline over several seeds with a degraded observation (guidance/simulate.py's model):
`pos2cm` = 2 cm Gaussian position noise; `wire` = that plus 1 deg heading noise; `aged` =
the wire plus a one-control-tick observation delay; `stalls` = the wire plus host stalls
(no tick for up to 0.2 s, 0.5 a flight second, every aircraft on its last setpoint);
`slipped` = the same with stalls up to 75 ms (what the simulator's slipping clock left
with a 25 ms wall-time cap at 3x; its cap is now 30 ms of flight); `kept` = slipped with
station keeping at the slots. Asked for by name only: `wirek` = the wire with station
keeping, `kaged` = a tick of age, stalls up to 0.2 s and station keeping (the harshest;
S6's rare contacts need about 2000 seeds of it to show a change, with --jobs 2 about 2 min),
`lossy` = the wire, a tick of age and a tenth of the setpoints lost, with station keeping
(the losses of the lossy-links flight, not its latency).
Each run is judged by the full acceptance of its case (acceptance_failures); the table
gives the pass count per case and setting and the first failure reasons.

    .venv/bin/python bench/bench_robustness.py [--seeds 8] [--settings pos2cm wire stalls]
        [--cases S4 S6] [--params '{"sep_gain": 3.0}'] [--jobs 2] [--no-write]

--params overrides LawParams fields of every mission (`extra` merged into the mission's):
the A/B of a tuning knob, each row written with the overrides it flew.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime as dt
import json
import multiprocessing
import os
import shlex
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "bench" / "RESULTS.md"
sys.path.insert(0, str(ROOT / "tests" / "acceptance"))

from paper_flights import (  # noqa: E402
    FAILURE_KINDS,
    LTM_CASES,
    NOISE_SETTINGS,
    acceptance_failures,
    failure_kind,
    fly_noisy,
)

from guidance.core.params import LawParams  # noqa: E402

# the settings a plain run flies (wirek and kaged are there to be asked for by name: S6 in
# them takes 2000 seeds to say something, see the module doc)
DEFAULT_SETTINGS = [s for s in NOISE_SETTINGS if s not in ("wirek", "kaged", "lossy")]


def _split(kinds: dict[str, int]) -> str:
    """' (contact 2, late 1)' for a cell's misses by kind, '' when it missed nothing."""
    parts = [f"{k} {v}" for k, v in kinds.items() if v]
    return f" ({', '.join(parts)})" if parts else ""


def fly_one(job: tuple[str, str, Any, Any, str, int, dict[str, Any]]) -> list[str]:
    case, mission, plant, nav, setting, seed, law = job
    run = fly_noisy(mission, plant, nav, seed, law=law, **NOISE_SETTINGS[setting])
    return acceptance_failures(case, run)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--settings", nargs="+", default=DEFAULT_SETTINGS, choices=NOISE_SETTINGS)
    ap.add_argument("--cases", nargs="+", default=None, help="case names (default: all)")
    ap.add_argument(
        "--params",
        type=json.loads,
        default={},
        help="LawParams overrides as JSON, e.g. '{\"sep_gain\": 3.0}' or '{\"extra\": {...}}'",
    )
    ap.add_argument("--jobs", type=int, default=1, help="worker processes (default 1)")
    ap.add_argument("--no-write", action="store_true")
    ap.add_argument("--note", default="", help="a line for RESULTS.md (what changed)")
    args = ap.parse_args()
    if not isinstance(args.params, dict):
        ap.error(f"--params must be a JSON object, got {args.params!r}")
    unknown = sorted(set(args.params) - {f.name for f in dataclasses.fields(LawParams)})
    if unknown:
        ap.error(f"--params: not fields of LawParams: {', '.join(unknown)}")
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    cases = [c for c in LTM_CASES if args.cases is None or c[0] in args.cases]
    t0 = time.perf_counter()
    jobs = [
        (case, mission, plant, nav, setting, seed, args.params)
        for case, mission, plant, nav in cases
        for setting in args.settings
        for seed in seeds
    ]
    if args.jobs > 1:
        with multiprocessing.Pool(args.jobs) as pool:
            results = pool.map(fly_one, jobs, chunksize=4)
    else:
        results = [fly_one(j) for j in jobs]
    by_cell = {(j[0], j[4], j[5]): r for j, r in zip(jobs, results, strict=True)}
    rows = []
    total = {s: 0 for s in args.settings}
    kinds_total = dict.fromkeys(FAILURE_KINDS, 0)
    for case, *_ in cases:
        cells = []
        for setting in args.settings:
            why = [
                f"seed {seed}: {'; '.join(by_cell[case, setting, seed])}"
                for seed in seeds
                if by_cell[case, setting, seed]
            ]
            kinds = dict.fromkeys(FAILURE_KINDS, 0)
            for seed in seeds:  # a run counts once per kind it missed by
                for k in {failure_kind(r) for r in by_cell[case, setting, seed]}:
                    kinds[k] += 1
                    kinds_total[k] += 1
            ok = len(seeds) - len(why)
            total[setting] += ok
            cells.append((ok, why, kinds))
            head_line = f"{case:7s} {setting:7s} {ok}/{len(seeds)}{_split(kinds)}"
            print(head_line, *why[:3], sep="\n    ")
        rows.append((case, cells))
    wall = time.perf_counter() - t0
    n_all = len(cases) * len(seeds)
    print(
        f"{len(cases)} cases x {len(seeds)} seeds x {len(args.settings)} settings in {wall:.1f} s; "
        + ", ".join(f"{s}: {total[s]}/{n_all}" for s in args.settings)
        + "; runs missing by kind: "
        + ", ".join(f"{k} {v}" for k, v in kinds_total.items())
    )
    if not args.no_write:
        cmd = "python " + " ".join(["bench/bench_robustness.py", *map(shlex.quote, sys.argv[1:])])
        head = "| case | " + " | ".join(args.settings) + " | first failures |\n"
        head += "| --- | " + " | ".join("---" for _ in args.settings) + " | --- |\n"
        lines = []
        for case, cells in rows:
            why = [w for _, ws, _ in cells for w in ws[:2]]
            lines.append(
                f"| {case} | "
                + " | ".join(f"{ok}/{len(seeds)}{_split(kinds)}" for ok, _, kinds in cells)
                + f" | {'; '.join(why[:2]) or '-'} |"
            )
        with RESULTS.open("a") as fh:
            fh.write(
                f"\n## Paper missions under observation noise, {dt.datetime.now():%Y-%m-%d %H:%M}"
                f"\n\nCommand: `{cmd}`; seeds {seeds.start}..{seeds.stop - 1}; settings "
                + "; ".join(f"{k} = {NOISE_SETTINGS[k]}" for k in args.settings)
                + (f"; law overrides {args.params}" if args.params else "")
                + f". Full ltm-apf acceptance of spec section 6 per run; a cell's misses by kind "
                f"(a run counted once per kind). {wall:.0f} s wall on {os.cpu_count()} CPUs "
                f"({args.jobs} job{'s' if args.jobs > 1 else ''}), load "
                f"{os.getloadavg()[0]:.2f}."
                + (f" {args.note}" if args.note else "")
                + "\n\n"
                + head
                + "\n".join(lines)
                + "\n"
                + "| total | "
                + " | ".join(f"{total[s]}/{n_all}" for s in args.settings)
                + " | |\n"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
