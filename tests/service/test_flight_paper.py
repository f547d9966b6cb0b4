"""The paper's fixed-wing missions flown over MAVLink (real UDP) against vehicle_sim, in both
autopilot flavours, judged from the simulator's ground truth by the spec's section 6 criteria.

The trajectory judged is the simulator's truth sampled at every control tick, from the start
of formation flight to half a second after the last aircraft reached its slot; the
simulator's own collision log is checked as well (it sees every physics step).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from guidance.events import Phase

MISSIONS_DIR = Path(__file__).resolve().parents[2] / "missions"
M_S = 0.25  # LawParams.m_s_m: safety margin (c_min >= m_s)
D_COLL = 0.2  # LawParams.d_coll_u_m (s_min >= d_coll_u)


# Arrival is the law's decision on measured positions (GLOBAL_POSITION_INT: 1e-7 deg, about
# 1 cm, plus up to one telemetry period of dead reckoning); the truth must confirm it within
# this allowance of r_goal (a tangential pass at 0.50 m can read 0.49 m on the wire).
ARRIVAL_ALLOWANCE_M = 0.05


def truth_arrivals(flight: Any) -> np.ndarray:
    """First time each aircraft's TRUE position came within r_goal + allowance of its slot."""
    tr = flight.result.trajectory
    f = flight.config.scenario.formation
    r = flight.config.scenario.params.r_goal_m + ARRIVAL_ALLOWANCE_M
    d = np.hypot(*(tr.q - f.goals[None, :, :]).transpose(2, 0, 1))  # (T, N)
    inside = d <= r
    first = np.where(inside.any(axis=0), tr.t[np.argmax(inside, axis=0)], np.inf)
    return first


def formation_error_8s(flight: Any, arrivals: np.ndarray) -> float:
    """Eq. (23) at 8 s, each aircraft taken at min(8 s, its arrival): the offline runner
    freezes an arrived aircraft at its slot, a fixed-wing aircraft over MAVLink is handed
    to a loiter away from it, which eq. 23 would read as formation error."""
    tr = flight.result.trajectory
    f = flight.config.scenario.formation
    k = np.searchsorted(tr.t, np.minimum(8.0, arrivals))
    k = np.minimum(k, tr.t.shape[0] - 1)
    q = tr.q[k, np.arange(tr.n)]  # (N, 2)
    lead = f.leader
    d = q - q[lead] - f.eps
    d[lead] = 0.0
    return float(np.max(np.hypot(d[:, 0], d[:, 1])))


# (mission file, acceptance): spec section 6, FW-m lines
CASES = {
    "S0": ("paper-fig7-formation.yaml", {"arrive_by": 10.0, "s_min": 1.0, "e_f": 0.10}),
    "S1": ("paper-fig8-obstacles.yaml", {"arrive_by": 15.0, "c_min": M_S, "s_min": D_COLL}),
    "S3": ("paper-fig10-local-minimum-fw.yaml", {"arrive_by": 15.0, "c_min": M_S, "s_min": D_COLL}),
    "S3a": ("paper-fig10-saddle.yaml", {"arrive_by": 40.0, "c_min": M_S}),
    "S4": (
        "paper-fig11-gap.yaml",
        {"arrive_by": 15.0, "c_min": M_S, "s_min": D_COLL, "e_f_8s": 0.5},
    ),
    "S5": ("paper-fig12-narrow-gap.yaml", {"arrive_by": 15.0, "c_min": M_S}),
    "S6": ("paper-fig13-multi-obstacle.yaml", {"arrive_by": 15.0, "c_min": M_S, "s_min": D_COLL}),
}


def acceptance_misses(sid: str, flight: Any) -> dict[str, str]:
    """What of its spec section 6 figures (CASES, no allowance for the offline run) a flight
    of case `sid` missed, judged from the simulator's truth: criterion -> detail (empty: met).
    Also bench/bench_flights.py's judge."""
    _, acc = CASES[sid]
    m = flight.metrics
    out: dict[str, str] = {}
    if flight.result.reason != "arrived":
        out["reason"] = flight.result.reason
    arrivals = truth_arrivals(flight)
    if not np.all(arrivals <= acc["arrive_by"]):
        out["arrive_by"] = f"{arrivals} > {acc['arrive_by']} s"
    if m["collisions"] or flight.sim_collisions:
        out["collision"] = f"{m['contacts']} {flight.sim_collisions}"
    if "c_min" in acc and m["min_clearance_m"] < acc["c_min"]:
        out["c_min"] = f"{m['min_clearance_per_aircraft_m']} < {acc['c_min']} m"
    if "s_min" in acc and m["min_separation_m"] < acc["s_min"]:
        out["s_min"] = f"{m['min_separation_m']:.3f} < {acc['s_min']} m"
    if "e_f" in acc:
        e_f = m["formation_error_m"]["max_from_5s_to_first_arrival"]
        e_t = m["tracking_error_m"]["max_over_aircraft_at_8s"]
        if e_f > acc["e_f"]:
            out["e_f"] = f"{e_f:.3f} > {acc['e_f']} m"
        if e_t > acc["e_f"]:
            out["e_t"] = f"{e_t:.3f} > {acc['e_f']} m"
    if "e_f_8s" in acc:
        e8 = formation_error_8s(flight, arrivals)
        if e8 > acc["e_f_8s"]:
            out["e_f_8s"] = f"{e8:.3f} > {acc['e_f_8s']} m"
    return out


# Four of these cases were marked flaky (non-strict xfail) until 2026-12-12. Causes found:
# host pauses of 20-100 ms, flown through by the simulator on stale setpoints (its clock now
# slips with the host, d52e2ba), E1's passage choices (the day's E1 rules), headings into
# obstacles too near to turn from (the E6 guard), and, at the target, aircraft frozen on
# their last heading while station keeping (core keep_arrived). Measured since d52e2ba, in
# loops of the same flights: S1-px4 50 of 50, S4-px4 61 of 61, S4-ardupilot 124 of 126 (the
# last 80 all), S6-px4 see below.
# S6 in PX4 was a known defect (issue 4) until 2026-12-13: an aircraft in late about once in
# 60 to 400 flights (15.2 to 22.7 s against 15 s: uav3 circling the pocket west of row 1's
# left gap, or a station keeper pushed off its slot), reported here as an expected failure.
# Mended rule by rule (E1's passage hold and refinements, E4 judged along the pursuit paths,
# E4 in trail, E5 pursuing at the full turn rate; docs/robustness.md): none of the last 910
# S6-px4 flights, over the last three versions of the law, was late; S6-ardupilot 250 of 250
# since its one orbit just outside r_goal was mended (bench/RESULTS.md).
# A late arrival now fails the test like any other miss; offline, with the wire's noise,
# 8 seeds of 2000 still have one (README, Figures).
PARAMS = [
    pytest.param(
        sid,
        flavour,
        id=f"{sid}-{flavour}",
    )
    for sid in CASES
    for flavour in ("px4", "ardupilot")  # every scenario in both (14 flights, about 50 s)
]


@pytest.mark.slow
@pytest.mark.parametrize(("sid", "flavour"), PARAMS)
async def test_paper_mission_meets_offline_acceptance(sid: str, flavour: str, fly: Any) -> None:
    mission, _ = CASES[sid]
    flight = await fly(mission, flavour)
    m = flight.metrics
    assert m is not None
    misses = acceptance_misses(sid, flight)
    assert not misses, misses
    # handed back: the service let go of every aircraft, and the simulator shows each one
    # flying by itself (loiter / hold; ArduPlane's DO_REPOSITION loiter is in GUIDED)
    assert set(flight.result.phases.values()) == {Phase.HANDED_BACK}
    allowed = {"LOITER", "GUIDED"} if flavour == "ardupilot" else {"LOITER"}
    assert set(flight.truth_modes.values()) <= allowed, flight.truth_modes
    assert flight.result.stats.ticks > 0
    # each truth sample is paired with the navigation point of its own time (D5: q_gamma
    # moves at v_ref until it stops), not the tick's, which runs ahead of the truth by a stall
    tr = flight.result.trajectory
    v_ref = flight.config.scenario.params.v_ref_m_s
    step = np.hypot(*np.diff(tr.gamma, axis=0).T)
    target = flight.config.scenario.formation.target
    reached = np.all(tr.gamma[1:] == target, axis=1)  # the step that stops it is shorter
    moving = (step > 0.0) & np.isfinite(step) & ~reached & (tr.t[:-1] >= 0.0)  # from t = 0
    assert moving.sum() > 10
    dt = np.diff(tr.t)[moving]
    assert np.allclose(step[moving], v_ref * dt, rtol=1e-9, atol=1e-9), np.max(
        np.abs(step[moving] - v_ref * dt)
    )
