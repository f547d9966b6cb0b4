"""Trajectory digests of the shipped missions: a bit-for-bit identity check for refactors.

For every missions/*.yaml x every method (apf, ltm-literal, ltm-apf; the plant and the
navigation as in the mission), flies `guidance.simulate.simulate` with the mission's seed
and no noise, and again with position_noise_m = 0.02 and seed 3 (the noise draws exercise
the law on inputs that are not on the noiseless trajectory). Prints one line per run: the
sha256 of q, psi, v, heading_cmd, speed_cmd (raw bytes, in that order) and of the events.
A change that is meant not to alter any result must leave every line as it was:

    python bench/trajectory_digest.py > /tmp/digest_base.txt   # before
    python bench/trajectory_digest.py | diff /tmp/digest_base.txt -   # after: no output
"""

from __future__ import annotations

import argparse
import hashlib
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from guidance.core.params import Method
from guidance.mission import load_mission
from guidance.simulate import simulate

MISSIONS = Path(__file__).resolve().parents[1] / "missions"
NOISE = ((None, 0.0), (3, 0.02))  # (seed or None for the mission's, position_noise_m)


def digest(job: tuple[str, str, int | None, float]) -> str:
    """One run's line: mission, method, noise, then the two sha256 digests (12 hex each).

    A mission that does not load or fly gives its error instead (the same on both sides of
    a comparison, and the other runs are still compared).
    """
    name, method, seed, noise = job
    try:
        return _digest(name, method, seed, noise)
    except Exception as exc:  # reported in the line and compared like a digest
        why = str(exc).replace(str(MISSIONS), "missions")  # the same text in any checkout
        return f"{name} {method} noise={noise} ERROR {type(exc).__name__}: {why}"


def _digest(name: str, method: str, seed: int | None, noise: float) -> str:
    m = load_mission(MISSIONS / name)
    sc = m.to_scenario(method=Method(method))
    traj = simulate(sc, seed=m.sim.seed if seed is None else seed, position_noise_m=noise)
    arrays = hashlib.sha256()
    for a in (traj.q, traj.psi, traj.v, traj.heading_cmd, traj.speed_cmd):
        arrays.update(a.tobytes())
    events = hashlib.sha256(repr(traj.events).encode())
    return (
        f"{name} {method} noise={noise} ticks={traj.t.size} "
        f"arrays={arrays.hexdigest()[:12]} events={events.hexdigest()[:12]} "
        f"n_events={len(traj.events)}"
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=1, help="processes (default 1)")
    args = ap.parse_args()
    jobs = [
        (path.name, method.value, seed, noise)
        for path in sorted(MISSIONS.glob("*.yaml"))
        for method in Method
        for seed, noise in NOISE
    ]
    if args.jobs > 1:
        with ProcessPoolExecutor(args.jobs) as pool:
            lines = list(pool.map(digest, jobs))
    else:
        lines = [digest(j) for j in jobs]
    for line in lines:
        print(line)
    sys.stdout.flush()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
