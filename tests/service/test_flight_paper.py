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
# Known defect (issue 4, open): S6 in PX4 misses now and then. Its margin misses were host
# pauses: the tick schedule waited 0.3 s for a projected vehicle clock (c_min 0.06 and 0.09
# m in 2 of 73 runs; fixed in 15c57ff), then the simulator's catch-up after a pause, capped
# in wall time, flew 0.1-0.25 s between two ticks at 3x (c_min 0.21-0.24 m in 4 of 250;
# capped in flight time since b2be414). In 400 runs since: no margin miss; an aircraft in
# late twice (15.2 s; 17.8 and 19.4 s, against 15 s; in those recorded before, uav3 circled
# at 1 m/s west of row 1's left gap as E1's passage choice changed round the circle) and one
# contact (uav1 with uav5 near the target, 0.18 m). On the final code of the next session
# (E6's latched side, 0bb65ac) 249 of 250, one late (uav1, 15.8 s). uav1 touched uav5 near
# the target 3 times in ~1000 runs over the variants of both sessions (0.14-0.18 m); in the
# one recorded both were station keeping, and its replay shows E4's straight-line CPA,
# between two aircraft circling their slots, turning the leader into uav1's circle; since
# 2622916 E4 judges such a pair along their pursuit paths (tests/core/test_separation.py):
# 349 of 350, one late (uav3, 22.7 s, the pocket orbit), no contact. Since E1 keeps a held
# gap whose wall left its view (9f24cab: the longest pocket orbits), 209 of 210, one late
# (uav3, 16.0 s, circling in front of row 1's left gap), no contact. A late
# arrival is reported as an expected failure (XFAIL) after every other assertion has held;
# a contact, or any other miss, fails the test.
KNOWN_MISSES: dict[tuple[str, str], set[str]] = {("S6", "px4"): {"arrive_by"}}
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
    # the known defect's figures are reported below, once everything else has held
    known = {k: misses.pop(k) for k in KNOWN_MISSES.get((sid, flavour), set()) & set(misses)}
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
    if known:  # the known defect, after everything else was asserted (no contact)
        pytest.xfail(f"issue 4: {sid}-{flavour} missed {known} (no contact)")
