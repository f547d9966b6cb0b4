"""How often the flight tests' flights pass: each flown N times over real loopback UDP.

The flights of tests/service (the bundled simulator in-process at 3x, as `fly_sim` flies
them), judged as their tests judge them: a paper mission `S4-ardupilot` by its spec section
6 figures (test_flight_paper.acceptance_misses); `lossy` is S1 in PX4 with 10 % loss and
50 +- 20 ms latency on every link (test_flight_faults: arrived, no contact, m_s and d_coll
held); `slow-px4` / `slow-ardupilot` the same at 150 +- 20 ms (test_flight_faults: arrived,
every aircraft in by 15 s from the ground truth, no contact, d_coll held); `takeoff-px4` /
`takeoff-ardupilot` the formation mission from the ground (test_flight_takeoff: arrived, no
contact). A test passes or fails once; this gives the
rate that one run cannot, and how each failure failed.

    .venv/bin/python bench/bench_flights.py [--runs 10] [--cases S6-px4 lossy takeoff-px4]
        [--keep DIR] [--link JSON] [--no-write]

--link JSON replaces the link faults of `lossy` and `slow-*` (vehicle_sim's inject_fault
options, e.g. '{"loss": 0.1, "latency_s": 0.3, "jitter_s": 0.05}'): the latency table.

--keep DIR records every run (the service's --out files, a .tlog per aircraft and
trajectories.csv; the run's metrics.json; the simulator's ground truth, truth.jsonl, which
goes on after the hand-back) and keeps those of the failing runs in DIR/CASE-runK: a failure
seen once in a hundred flights can then be read, not only counted.
"""

from __future__ import annotations

import argparse
import asyncio
import datetime as dt
import json
import os
import shlex
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "bench" / "RESULTS.md"
sys.path.insert(0, str(ROOT))

from tests.service.conftest import MISSIONS, fly_sim  # noqa: E402
from tests.service.test_flight_faults import LOSSY_LINK, SLOW_LINK  # noqa: E402
from tests.service.test_flight_paper import CASES, acceptance_misses  # noqa: E402
from tests.service.test_flight_takeoff import write_takeoff_mission  # noqa: E402

FLAVOURS = ("px4", "ardupilot")
DEFAULT = ["S1-px4", "S4-px4", "S4-ardupilot", "S6-px4", "lossy", "takeoff-px4"]


def _recording(rec: Path | None) -> dict[str, Any]:
    """fly_sim's options that record a run into rec (None: no record)."""
    if rec is None:
        return {}
    rec.mkdir(parents=True, exist_ok=True)
    return {"out_dir": rec, "sim_kwargs": {"truth_log": rec / "truth.jsonl"}}


def _save_metrics(rec: Path | None, f: Any) -> None:
    """The run's metrics (as `guidance fly` writes them) into its record."""
    if rec is not None and f.metrics is not None:
        (rec / "metrics.json").write_text(json.dumps(f.metrics, indent=2, default=str))


async def fly_lossy(
    rec: Path | None = None,
    flavour: str = "px4",
    link: dict[str, float] | None = None,
    in_by_s: float | None = None,
) -> dict[str, str]:
    """S1 with link faults on every link (default the lossy-links flight's); in_by_s: every
    aircraft must be within r_goal of its slot by then, judged from the ground truth."""
    faults = LOSSY_LINK if link is None else link

    async def during(service: Any, sim: Any) -> None:
        for a in sim.ids:
            sim.inject_fault(a, **faults)

    f = await fly_sim(
        "paper-fig8-obstacles.yaml", flavour, during=during, command_retries=5, **_recording(rec)
    )
    _save_metrics(rec, f)
    m, prm = f.metrics, f.config.scenario.params
    out: dict[str, str] = {}
    if f.result.reason != "arrived":
        out["reason"] = f.result.reason
    if m is None:
        return out
    if m["collisions"] or f.sim_collisions:
        out["collision"] = f"{m['contacts']} {f.sim_collisions}"
    if in_by_s is None and m["min_clearance_m"] < prm.m_s_m:
        out["c_min"] = f"{m['min_clearance_m']:.3f}"
    if in_by_s is not None:
        late = {a: t for a, t in m["arrival_s"].items() if t is None or t >= in_by_s}
        if late:
            out["late"] = str(late)
    if m["min_separation_m"] < prm.d_coll_u_m:
        out["s_min"] = f"{m['min_separation_m']:.3f}"
    phases = {p.value for p in f.result.phases.values()}
    if phases != {"handed_back"}:  # the test asserts every aircraft handed back
        out["phases"] = str(sorted(phases))
    return out


async def fly_takeoff(flavour: str, path: Path, rec: Path | None = None) -> dict[str, str]:
    f = await fly_sim(path, flavour, **_recording(rec))
    _save_metrics(rec, f)
    out: dict[str, str] = {}
    if f.result.reason != "arrived":
        out["reason"] = f.result.reason
    if (f.metrics is not None and f.metrics["collisions"]) or f.sim_collisions:
        out["collision"] = f"{f.metrics and f.metrics['contacts']} {f.sim_collisions}"
    return out


async def run(
    case: str,
    runs: int,
    workdir: Path,
    keep: Path | None = None,
    link: dict[str, float] | None = None,
) -> tuple[int, list[str]]:
    passed, why = 0, []
    takeoff = workdir / "takeoff.yaml"
    if case.startswith("takeoff-"):
        write_takeoff_mission(MISSIONS, takeoff)  # the mission of test_flight_takeoff
    for k in range(runs):
        rec = None if keep is None else workdir / f"{case}-run{k}"
        if case == "lossy":
            misses = await fly_lossy(rec, link=link)
        elif case.startswith("slow-"):
            misses = await fly_lossy(rec, case[5:], SLOW_LINK if link is None else link, 15.0)
        elif case.startswith("takeoff-"):
            misses = await fly_takeoff(case.split("-", 1)[1], takeoff, rec)
        else:
            sid, flavour = case.split("-", 1)
            flight = await fly_sim(CASES[sid][0], flavour, **_recording(rec))
            _save_metrics(rec, flight)
            misses = acceptance_misses(sid, flight)
        kept = ""
        if rec is not None and keep is not None:
            if misses:
                dest = keep / rec.name
                shutil.rmtree(dest, ignore_errors=True)
                shutil.move(rec, dest)
                kept = f" (kept in {dest})"
            else:
                shutil.rmtree(rec)
        if misses:
            why.append(f"run {k}: " + "; ".join(f"{a} {b}" for a, b in misses.items()))
        else:
            passed += 1
        print(f"{case:18s} run {k:3d} {'ok' if not misses else 'FAIL ' + str(misses)}{kept}")
    return passed, why


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--cases", nargs="+", default=DEFAULT)
    ap.add_argument("--keep", type=Path, default=None, metavar="DIR", help="keep failing runs")
    ap.add_argument("--link", type=json.loads, default=None, metavar="JSON")
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    known = [f"{s}-{f}" for s in CASES for f in FLAVOURS] + ["lossy"]
    known += [f"slow-{f}" for f in FLAVOURS]
    known += [f"takeoff-{f}" for f in FLAVOURS]
    bad = [c for c in args.cases if c not in known]
    if bad:
        ap.error(f"unknown case(s) {bad}; known: {known}")
    if args.keep is not None:
        args.keep.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for case in args.cases:
            passed, why = asyncio.run(run(case, args.runs, Path(tmp), args.keep, args.link))
            rows.append((case, passed, why))
    wall = time.perf_counter() - t0
    load = os.getloadavg()[0]
    print(f"{len(args.cases)} flights x {args.runs} runs in {wall:.0f} s, load {load:.2f}")
    for case, passed, why in rows:
        print(f"{case:18s} {passed}/{args.runs}" + (f"  ({why[0]})" if why else ""))
    if not args.no_write:
        stamp = dt.datetime.now().strftime("%Y-%m-%d %H:%M")
        cmd = "python bench/bench_flights.py " + shlex.join(sys.argv[1:])
        text = f"\n## Flight-test flights, pass rates, {stamp}\n\n"
        text += f"Command: `{cmd.strip()}`; the bundled simulator in-process at 3x over loopback "
        text += "UDP, each flight judged as its test judges it (see the script's docstring); "
        text += f"{wall:.0f} s wall on 2 CPUs, load {load:.2f}.\n\n"
        text += "| flight | passed | failures |\n| --- | --- | --- |\n"
        for case, passed, why in rows:
            text += f"| {case} | {passed}/{args.runs} | {'; '.join(why) or '-'} |\n"
        with RESULTS.open("a") as fh:
            fh.write(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
