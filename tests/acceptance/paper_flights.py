"""Fly the shipped mission files once per (mission, method, plant, navigation) per session."""

from __future__ import annotations

import dataclasses
import functools
import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from guidance.core import avoidance_strategy as avs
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


# ------------------------------------------------------------ robustness (noisy observations)
# What the MAVLink service hands the law (guidance/simulate.py's observation model): ~1 cm
# position resolution plus dead-reckoning error, course from cm/s velocities, a telemetry
# period of age. These settings are the measuring stick of tests/acceptance/test_robustness.py
# and bench/bench_robustness.py.
NOISE_SETTINGS: dict[str, dict[str, Any]] = {
    "pos2cm": {"position_noise_m": 0.02},
    "wire": {"position_noise_m": 0.02, "heading_noise_rad": math.radians(1.0)},
    # a whole control tick of age, dead-reckoned as the service does: harsher than the wire
    # (the service predicts by the sample's age plus the round trip, mostly well under a tick)
    "aged": {
        "position_noise_m": 0.02,
        "heading_noise_rad": math.radians(1.0),
        "obs_delay_ticks": 1,
    },
    # the wire plus the host's stalls as measured on the build VM (an idle sleep loop saw
    # 1.6 stalls a second of 20-64 ms; the flight tests run at 3x: 0.5 a flight second of up
    # to 0.2 s), during which every aircraft flies its last setpoint
    "stalls": {
        "position_noise_m": 0.02,
        "heading_noise_rad": math.radians(1.0),
        "stall_rate_hz": 0.5,
        "stall_max_s": 0.2,
    },
    # what was left of them once the simulator's clock slipped with a host pause longer than
    # 25 ms of wall time: up to 75 ms of flight at 3x (its cap is now 30 ms of flight,
    # vehicle_sim.server max_catchup_s: this setting is the harsher of the two)
    "slipped": {
        "position_noise_m": 0.02,
        "heading_noise_rad": math.radians(1.0),
        "stall_rate_hz": 0.5,
        "stall_max_s": 0.075,
    },
    # slipped, and station keeping at the slots until all are in (the service's default at
    # the target: arrived aircraft fly on under the law instead of freezing where they are)
    "kept": {
        "position_noise_m": 0.02,
        "heading_noise_rad": math.radians(1.0),
        "stall_rate_hz": 0.5,
        "stall_max_s": 0.075,
        "station_keep": True,
    },
    # the wire with station keeping at the slots (the service's default at the target): the
    # closest offline analogue of a MAVLink flight on a quiet host (bench only)
    "wirek": {
        "position_noise_m": 0.02,
        "heading_noise_rad": math.radians(1.0),
        "station_keep": True,
    },
    # the harshest: a tick of age, stalls up to 0.2 s and station keeping. Far harsher than
    # the wire (S6: about 18 % of seeds miss, against 1 %), it shows a change to the law's
    # contacts in 2000 seeds where the wire's 3 or so in 2000 cannot (bench only)
    "kaged": {
        "position_noise_m": 0.02,
        "heading_noise_rad": math.radians(1.0),
        "obs_delay_ticks": 1,
        "stall_rate_hz": 0.5,
        "stall_max_s": 0.2,
        "station_keep": True,
    },
    # the wire, a tick of age, a tenth of the setpoints lost (each aircraft flies on the last
    # it received) and station keeping: the losses of the lossy-links flight (test_flight_faults,
    # 10 % each way); not its latency, whose round trip the service predicts across and which
    # offline, as two ticks of age, is far harsher than over MAVLink (bench/RESULTS.md,
    # 2026-12-13: S1 late in 64 % of seeds offline, in none of the flights; bench only)
    "lossy": {
        "position_noise_m": 0.02,
        "heading_noise_rad": math.radians(1.0),
        "obs_delay_ticks": 1,
        "cmd_loss": 0.1,
        "station_keep": True,
    },
}

# (case, mission, plant, navigation) of every ltm-apf line of spec section 6
LTM_CASES: tuple[tuple[str, str, Plant, NavMode], ...] = (
    ("S0-fw", "paper-fig7-formation.yaml", Plant.FW, NavMode.MOVING),
    ("S0-di", "paper-fig7-formation.yaml", Plant.DI, NavMode.MOVING),
    ("S1", "paper-fig8-obstacles.yaml", Plant.FW, NavMode.MOVING),
    ("S2", "paper-fig9-non-reachable.yaml", Plant.DI, NavMode.STATIC),
    ("S3-di", "paper-fig10-local-minimum.yaml", Plant.DI, NavMode.STATIC),
    ("S3-fw", "paper-fig10-local-minimum-fw.yaml", Plant.FW, NavMode.MOVING),
    ("S3a-di", "paper-fig10-saddle.yaml", Plant.DI, NavMode.STATIC),
    ("S3a-fw", "paper-fig10-saddle.yaml", Plant.FW, NavMode.MOVING),
    ("S4", "paper-fig11-gap.yaml", Plant.FW, NavMode.MOVING),
    ("S5", "paper-fig12-narrow-gap.yaml", Plant.FW, NavMode.MOVING),
    ("S6", "paper-fig13-multi-obstacle.yaml", Plant.FW, NavMode.MOVING),
)


def fly_noisy(
    mission: str,
    plant: Plant,
    navigation: NavMode,
    seed: int,
    *,
    law: Mapping[str, Any] | None = None,
    **noise: Any,
) -> Run:
    """An ltm-apf flight of a shipped mission with a degraded observation (simulate's model).

    `law` overrides fields of the mission's LawParams (an A/B of a tuning knob, as
    bench/bench_robustness.py's --params); `extra` entries are merged into the mission's.
    """
    m = load_mission(MISSIONS / mission)
    sc = m.to_scenario(method=Method.LTM_APF, plant=plant, navigation=navigation)
    if law:
        fields = dict(law)
        if "extra" in fields:
            fields["extra"] = {**sc.params.extra, **fields["extra"]}
        sc = dataclasses.replace(sc, params=dataclasses.replace(sc.params, **fields))
    traj = simulate(sc, seed=seed, **noise)
    return Run(sc, traj, compute_metrics(sc, traj, obstacle_ids=m.obstacle_ids()))


def _arrive_by(run: Run, t_max: float) -> str | None:
    late = {a: t for a, t in run.metrics["arrival_s"].items() if t is None or t > t_max}
    return f"arrivals after {t_max} s: {late}" if late else None


def _segments_cross(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> bool:
    """Does the polyline p (T, 2) cross the segment [a, b]?"""
    p0, p1 = p[:-1], p[1:]

    def orient(u: np.ndarray, v: np.ndarray, w: np.ndarray) -> np.ndarray:
        return np.asarray(
            (v[..., 0] - u[..., 0]) * (w[..., 1] - u[..., 1])
            - (v[..., 1] - u[..., 1]) * (w[..., 0] - u[..., 0])
        )

    d1, d2 = orient(a, b, p0), orient(a, b, p1)
    d3, d4 = orient(p0, p1, a), orient(p0, p1, b)
    return bool(np.any((d1 * d2 < 0) & (d3 * d4 < 0)))


FAILURE_KINDS = ("contact", "clearance", "late", "other")


def failure_kind(reason: str) -> str:
    """The kind of one `acceptance_failures` line (FAILURE_KINDS), read from how it begins."""
    if reason.startswith(("collisions", "s_min")):
        return "contact"
    if reason.startswith("c_min"):
        return "clearance"
    if reason.startswith(("arrivals after", "leader arrival", "not all arrived")):
        return "late"
    return "other"


def acceptance_failures(case: str, run: Run) -> list[str]:
    """Every ltm-apf criterion of spec section 6 for `case` (LTM_CASES) that `run` misses.

    The same thresholds as test_paper_scenarios.py; the bit-for-bit rerun checks are left
    out (a noisy run is reproducible only with its seed, which simulate() guarantees).
    """
    sc, traj, m = run.scenario, run.trajectory, run.metrics
    m_s, d_coll = sc.params.m_s_m, sc.params.d_coll_u_m
    out: list[str | None] = []
    sid = case.split("-")[0]
    c_min = m["min_clearance_m"]
    s_min = m["min_separation_m"]

    def need_clear() -> None:
        if c_min is not None and c_min < m_s:
            out.append(f"c_min {c_min:.3f} < {m_s}")

    def need_sep(limit: float = d_coll) -> None:
        if s_min is not None and s_min < limit:
            out.append(f"s_min {s_min:.3f} < {limit}")

    if m["collisions"]:
        out.append(f"collisions {m['contacts']}")
    leader = str(m["leader"])
    k = sc.formation.leader
    if sid == "S0":
        e_f = m["formation_error_m"]["max_from_5s_to_first_arrival"]
        if e_f > 0.10:
            out.append(f"e_F(5 s..first arrival) {e_f:.3f} > 0.10")
        e_t = m["tracking_error_m"]["max_over_aircraft_at_8s"]
        if e_t > 0.10:
            out.append(f"e_T(8 s) {e_t:.3f} > 0.10")
        out.append(_arrive_by(run, 10.0))
        need_sep(1.0)
    elif sid in ("S1", "S6"):
        out.append(_arrive_by(run, 15.0))
        need_clear()
        need_sep()
    elif sid == "S2":
        t_arr = m["arrival_s"][leader]
        if t_arr is None or t_arr > 20.0:
            out.append(f"leader arrival {t_arr} > 20 s")
        else:
            nr = [
                e
                for e in traj.events
                if e.aircraft == k and e.kind == "escape_start" and e.detail == "nr" and e.t < t_arr
            ]
            if not nr:
                out.append("leader arrived without an NR escape")
        need_clear()
    elif sid == "S3":
        out.append(_arrive_by(run, 25.0 if sc.plant == Plant.DI else 15.0))
        need_clear()
        need_sep()
    elif sid == "S3a":
        if not m["reached"]:
            out.append(f"not all arrived: {m['arrival_s']}")
        need_clear()
        q = traj.q[:, k]
        c = sc.obstacles.centre[0]
        t_close = int(np.argmin(np.linalg.norm(q - c, axis=1)))
        course = sc.formation.goals[k] - q[0]
        rel = q[t_close] - c
        if not course[0] * rel[1] - course[1] * rel[0] > 0:
            out.append("leader passed the saddle on the right")
    elif sid == "S4":
        out.append(_arrive_by(run, 15.0))
        need_clear()
        need_sep()
        e8 = m["formation_error_m"]["at_8s"]
        if e8 is None or e8 > 0.5:
            out.append(f"e_F(8 s) {e8} > 0.5")
    elif sid == "S5":
        c, r = sc.obstacles.centre, sc.obstacles.radius
        d_lim = r + m_s
        for i in range(sc.formation.n):
            z = np.linalg.norm(traj.q[:, i, None, :] - c[None], axis=2)
            first = int(np.argmax(np.any(z <= sc.params.dr_max_m, axis=1)))
            ok, _ = avs.gap_admissible(
                traj.q[first, i][None, :],
                np.array([0]),
                np.array([1]),
                c,
                d_lim,
                sc.limits.r_min_m,
                sc.params.l_b_m,
            )
            if ok[0]:
                out.append(f"aircraft {i}: the gap admissible at first detection")
        e = (c[1] - c[0]) / np.linalg.norm(c[1] - c[0])
        a, b = c[0] + d_lim[0] * e, c[1] - d_lim[1] * e
        for i in range(sc.formation.n):
            if _segments_cross(traj.q[:, i], a, b):
                out.append(f"aircraft {i} crossed the narrow gap")
        out.append(_arrive_by(run, 15.0))
        need_clear()
    if sid == "S6":
        q = traj.q[:, k]
        along = (q[:, 0] + q[:, 1]) / math.sqrt(2)
        lateral = (q[:, 1] - q[:, 0]) / math.sqrt(2)
        cross = int(np.argmax(along >= 7.0))
        if not (along[cross] >= 7.0 and 0.7 + m_s < lateral[cross] < 3.2 - 0.7 - m_s):
            out.append(f"leader not through row 1's left gap (lateral {lateral[cross]:.2f})")
    return [x for x in out if x]
