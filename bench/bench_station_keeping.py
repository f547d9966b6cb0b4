"""Station keeping at the target: how close the keepers come, with and without E7's orbit.

Each mission is flown from its start with station keeping (GuidanceLaw keep_arrived, the
service's default at the target) on vehicle_sim's plant with the wire's observation noise
(2 cm, 1 deg) for 30 s, once with the formation orbit (E7, LawParams.keep_orbit_r_m = 1 m;
off by default, see LawParams) and once
with each aircraft pursuing its own fixed slot (keep_orbit_r_m = 0), per seed
(tests/core/test_station_keeping.py: keeping_separation). Printed and appended to
bench/RESULTS.md: the least separation once all had arrived (min, median, how many seeds
below sep_d), when all had arrived, and how far an aircraft strayed outside its slot's
circle (2 R round the slot; with no orbit R = 0, the slot itself).

    .venv/bin/python bench/bench_station_keeping.py [--seeds 40] [--missions ...] [--no-write]
"""

from __future__ import annotations

import argparse
import datetime as dt
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "bench" / "RESULTS.md"
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests" / "core"))

from guidance.core.params import LawParams  # noqa: E402
from tests.core.test_station_keeping import ORBIT_R_M, keeping_separation  # noqa: E402

DEFAULT = ["paper-fig8-obstacles.yaml", "paper-fig13-multi-obstacle.yaml"]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=40)
    ap.add_argument("--missions", nargs="+", default=DEFAULT)
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    sep_d = LawParams().sep_d_m
    t0 = time.perf_counter()
    rows = []
    for mission in args.missions:
        for orbit in (True, False):
            runs = np.array([keeping_separation(s, orbit, mission) for s in range(args.seeds)])
            s_min, t_all, stray = runs[:, 0], runs[:, 1], runs[:, 2]
            if not orbit:  # no circle: how far from the slot itself
                stray = stray + 2.0 * ORBIT_R_M
            row = (
                f"| {mission} | {'orbit' if orbit else 'own slot'} | {s_min.min():.3f} | "
                f"{np.median(s_min):.3f} | {int(np.sum(s_min < sep_d))}/{args.seeds} | "
                f"{np.nanmedian(t_all):.2f} / {np.nanmax(t_all):.2f} | {stray.max():.2f} |"
            )
            print(row, flush=True)
            rows.append(row)
    wall = time.perf_counter() - t0
    cmd = "python bench/bench_station_keeping.py " + " ".join(sys.argv[1:])
    head = (
        f"\n## Station keeping at the target, {dt.datetime.now():%Y-%m-%d %H:%M}\n\n"
        f"Command: `{cmd.strip()}`; {args.seeds} seeds per line, 30 s from the start, "
        f"the wire's noise, vehicle_sim's plant; {wall:.0f} s wall.\n\n"
        "| mission | keeping | least separation once all in | median | below sep_d "
        f"({sep_d} m) | all in (median / max, s) | strayed (m) |\n"
        "| --- | --- | --- | --- | --- | --- | --- |\n"
    )
    print(f"{wall:.0f} s")
    if not args.no_write:
        with RESULTS.open("a") as f:
            f.write(head + "\n".join(rows) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
