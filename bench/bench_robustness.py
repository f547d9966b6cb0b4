"""Robustness of the paper missions to what the wire does to the law's observations.

Every ltm-apf line of spec section 6 (tests/acceptance/paper_flights.py: LTM_CASES) is flown
offline over several seeds with a degraded observation (guidance/simulate.py's model):
`pos2cm` = 2 cm Gaussian position noise; `wire` = that plus 1 deg heading noise; `aged` =
the wire plus a one-control-tick observation delay; `stalls` = the wire plus host stalls
(no tick for up to 0.2 s, 0.5 a flight second, every aircraft on its last setpoint);
`slipped` = the same with stalls up to 75 ms (what the simulator's slipping clock left
with a 25 ms wall-time cap at 3x; its cap is now 30 ms of flight).
Each run is judged by the full acceptance of its case (acceptance_failures); the table
gives the pass count per case and setting and the first failure reasons.

    .venv/bin/python bench/bench_robustness.py [--seeds 8] [--settings pos2cm wire stalls]
        [--cases S4 S6] [--no-write]
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "bench" / "RESULTS.md"
sys.path.insert(0, str(ROOT / "tests" / "acceptance"))

from paper_flights import (  # noqa: E402
    LTM_CASES,
    NOISE_SETTINGS,
    acceptance_failures,
    fly_noisy,
)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--settings", nargs="+", default=list(NOISE_SETTINGS))
    ap.add_argument("--cases", nargs="+", default=None, help="case names (default: all)")
    ap.add_argument("--no-write", action="store_true")
    ap.add_argument("--note", default="", help="a line for RESULTS.md (what changed)")
    args = ap.parse_args()
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    cases = [c for c in LTM_CASES if args.cases is None or c[0] in args.cases]
    t0 = time.perf_counter()
    rows = []
    total = {s: 0 for s in args.settings}
    for case, mission, plant, nav in cases:
        cells = []
        for setting in args.settings:
            ok = 0
            why: list[str] = []
            for seed in seeds:
                run = fly_noisy(mission, plant, nav, seed, **NOISE_SETTINGS[setting])
                fails = acceptance_failures(case, run)
                if fails:
                    why.append(f"seed {seed}: {'; '.join(fails)}")
                else:
                    ok += 1
            total[setting] += ok
            cells.append((ok, why))
            print(f"{case:7s} {setting:7s} {ok}/{len(seeds)}", *why[:3], sep="\n    ")
        rows.append((case, cells))
    wall = time.perf_counter() - t0
    n_all = len(cases) * len(seeds)
    print(
        f"{len(cases)} cases x {len(seeds)} seeds x {len(args.settings)} settings in {wall:.1f} s; "
        + ", ".join(f"{s}: {total[s]}/{n_all}" for s in args.settings)
    )
    if not args.no_write:
        cmd = "python " + " ".join(["bench/bench_robustness.py", *sys.argv[1:]])
        head = "| case | " + " | ".join(args.settings) + " | first failures |\n"
        head += "| --- | " + " | ".join("---" for _ in args.settings) + " | --- |\n"
        lines = []
        for case, cells in rows:
            why = [w for _, ws in cells for w in ws[:2]]
            lines.append(
                f"| {case} | "
                + " | ".join(f"{ok}/{len(seeds)}" for ok, _ in cells)
                + f" | {'; '.join(why[:2]) or '-'} |"
            )
        with RESULTS.open("a") as fh:
            fh.write(
                f"\n## Paper missions under observation noise, {dt.datetime.now():%Y-%m-%d %H:%M}"
                f"\n\nCommand: `{cmd}`; seeds {seeds.start}..{seeds.stop - 1}; settings "
                + "; ".join(f"{k} = {NOISE_SETTINGS[k]}" for k in args.settings)
                + f". Full ltm-apf acceptance of spec section 6 per run. {wall:.0f} s wall on "
                f"{os.cpu_count()} CPUs, load {os.getloadavg()[0]:.2f}."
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
