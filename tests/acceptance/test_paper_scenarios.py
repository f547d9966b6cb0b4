"""Spec section 6, scenario by scenario, on the shipped mission files (S0-S6, S3a, S3-FW).

Criteria apply to ltm-apf unless a line says otherwise; where the spec says the baseline
must fail, `apf` is asserted to fail; `ltm-literal` is asserted where the spec says
'expected' and otherwise recorded in the test log (logger "acceptance").
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from paper_flights import Run, fly

from guidance.core import avoidance_strategy as avs
from guidance.core.params import Method, NavMode, Plant
from guidance.simulate import simulate

APF, LIT, LTM = Method.APF, Method.LTM_LITERAL, Method.LTM_APF
FW, DI = Plant.FW, Plant.DI
MOVING, STATIC = NavMode.MOVING, NavMode.STATIC

S0 = "paper-fig7-formation.yaml"
S1 = "paper-fig8-obstacles.yaml"
S2 = "paper-fig9-non-reachable.yaml"
S3 = "paper-fig10-local-minimum.yaml"
S3FW = "paper-fig10-local-minimum-fw.yaml"
S3A = "paper-fig10-saddle.yaml"
S4 = "paper-fig11-gap.yaml"
S5 = "paper-fig12-narrow-gap.yaml"
S6 = "paper-fig13-multi-obstacle.yaml"


def m_s(run: Run) -> float:
    return run.scenario.params.m_s_m


def d_coll(run: Run) -> float:
    return run.scenario.params.d_coll_u_m


def arrivals(run: Run) -> list[float | None]:
    return list(run.metrics["arrival_s"].values())


def all_arrive_by(run: Run, t_max: float) -> bool:
    arr = arrivals(run)
    return all(a is not None and a <= t_max for a in arr)


def leader_id(run: Run) -> str:
    return str(run.metrics["leader"])


# ---------------------------------------------------------------- S0 (Fig. 7)
@pytest.mark.parametrize("method", [APF, LIT, LTM])
@pytest.mark.parametrize("plant", [FW, DI])
def test_s0_formation_without_obstacles(method: Method, plant: Plant) -> None:
    run = fly(S0, method, plant, MOVING)
    m = run.metrics
    assert m["formation_error_m"]["max_from_5s_to_first_arrival"] <= 0.10  # [0.012]
    assert m["tracking_error_m"]["max_over_aircraft_at_8s"] <= 0.10
    assert all_arrive_by(run, 10.0)  # [8.3]
    assert m["min_separation_m"] >= 1.0  # [1.44]
    assert m["collisions"] == 0


# ---------------------------------------------------------------- S1 (Fig. 8)
def test_s1_obstacles_on_the_way(record: Any) -> None:
    run = fly(S1)
    m = run.metrics
    assert all_arrive_by(run, 15.0)  # [10.4]
    assert m["min_clearance_m"] >= m_s(run)  # [0.66]
    assert m["min_separation_m"] >= d_coll(run)  # [0.58]
    apf = fly(S1, APF)
    assert m["min_clearance_m"] > apf.metrics["min_clearance_m"]  # [APF 0.11]
    record("S1 apf", apf)
    record("S1 ltm-literal", fly(S1, LIT))


# ---------------------------------------------------------------- S2 (Fig. 9), DI-s
def test_s2_apf_fails_at_the_non_reachable_goal() -> None:
    run = fly(S2, APF, DI, STATIC)
    leader = leader_id(run)
    m = run.metrics
    assert m["arrival_s"][leader] is None
    assert m["stuck"][leader]
    assert m["final_goal_distance_m"][leader] >= 0.6  # [0.785]


def test_s2_ltm_literal_is_expected_to_fail(record: Any) -> None:
    run = fly(S2, LIT, DI, STATIC)
    record("S2 ltm-literal", run)
    assert run.metrics["arrival_s"][leader_id(run)] is None


def test_s2_ltm_apf_reaches_after_an_nr_escape(record: Any) -> None:
    run = fly(S2, LTM, DI, STATIC)
    leader = leader_id(run)
    k = run.scenario.formation.leader
    t_arr = run.metrics["arrival_s"][leader]
    assert t_arr is not None and t_arr <= 20.0  # [10.1]
    nr = [
        e
        for e in run.trajectory.events
        if e.aircraft == k and e.kind == "escape_start" and e.detail == "nr" and e.t < t_arr
    ]
    assert len(nr) >= 1
    assert run.metrics["min_clearance_m"] >= m_s(run)  # [0.90]
    record("S2 fw-m ltm-apf (reported only, D23)", fly(S2, LTM, FW, MOVING))


# ---------------------------------------------------------------- S3 (Fig. 10), DI-s
def test_s3_apf_is_caught_in_the_local_minimum(record: Any) -> None:
    run = fly(S3, APF, DI, STATIC)
    m = run.metrics
    caught = [a for a in m["ids"] if m["arrival_s"][a] is None and m["stuck"][a]]
    assert len(caught) >= 3  # [5/5]
    record("S3 ltm-literal", fly(S3, LIT, DI, STATIC))


def test_s3_ltm_apf_escapes_the_local_minimum() -> None:
    run = fly(S3, LTM, DI, STATIC)
    m = run.metrics
    assert all_arrive_by(run, 25.0)  # [12.0]
    assert m["min_clearance_m"] >= m_s(run)  # [0.79]
    assert m["min_separation_m"] >= d_coll(run)  # [0.46]


# ---------------------------------------------------------------- S3 (Fig. 10), FW-m
def test_s3_fw_apf_fails(record: Any) -> None:
    run = fly(S3FW, APF)
    m = run.metrics
    assert m["collisions"] >= 1 or not m["reached"]  # [3 collisions, 3 non-arrivals]
    record("S3-FW apf", run)
    record("S3-FW ltm-literal", fly(S3FW, LIT))


def test_s3_fw_ltm_apf() -> None:
    run = fly(S3FW, LTM)
    m = run.metrics
    assert all_arrive_by(run, 15.0)  # [8.8]
    assert m["min_clearance_m"] >= m_s(run)  # [0.54]
    assert m["min_separation_m"] >= d_coll(run)  # [0.64]


# ---------------------------------------------------------------- S3a (saddle, tie)
@pytest.mark.parametrize(("plant", "nav"), [(DI, STATIC), (FW, MOVING)])
def test_s3a_saddle_tie_goes_left(plant: Plant, nav: NavMode, record: Any) -> None:
    apf = fly(S3A, APF, plant, nav)
    assert apf.metrics["min_clearance_m"] < m_s(apf)  # expected [-0.28 / -0.16]
    record(f"S3a {plant} ltm-literal", fly(S3A, LIT, plant, nav))
    run = fly(S3A, LTM, plant, nav)
    m = run.metrics
    assert m["reached"]
    assert m["min_clearance_m"] >= m_s(run)  # [0.70 / 0.64]
    # the leader passes on the left of the obstacle: e_course x (q_5 - q_o) > 0 at closest
    # approach (the spec writes the product the other way round; left is what it means)
    k = run.scenario.formation.leader
    q = run.trajectory.q[:, k]
    c = run.scenario.obstacles.centre[0]
    t_close = int(np.argmin(np.linalg.norm(q - c, axis=1)))
    course = run.scenario.formation.goals[k] - q[0]
    rel = q[t_close] - c
    assert course[0] * rel[1] - course[1] * rel[0] > 0
    assert m["closest_approach"][leader_id(run)]["side"] == "left"
    # reproducible: an identical rerun
    again = simulate(run.scenario)
    assert np.array_equal(again.q, run.trajectory.q)


# ---------------------------------------------------------------- S4 (Fig. 11)
def test_s4_gap_situation_1(record: Any) -> None:
    run = fly(S4)
    m = run.metrics
    assert all_arrive_by(run, 15.0)
    assert m["min_clearance_m"] >= m_s(run)  # [0.74]
    assert m["min_separation_m"] >= d_coll(run)  # [0.63]
    assert m["formation_error_m"]["at_8s"] <= 0.5  # [0.15]
    record("S4 apf", fly(S4, APF))  # report [c_min 0.15]
    record("S4 ltm-literal", fly(S4, LIT))


# ---------------------------------------------------------------- S5 (Fig. 12)
def _segments_cross(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> bool:
    """Does the polyline p (T, 2) cross the segment [a, b]?"""
    p0, p1 = p[:-1], p[1:]

    def orient(u: np.ndarray, v: np.ndarray, w: np.ndarray) -> np.ndarray:
        return (v[..., 0] - u[..., 0]) * (w[..., 1] - u[..., 1]) - (v[..., 1] - u[..., 1]) * (
            w[..., 0] - u[..., 0]
        )

    d1 = orient(a, b, p0)
    d2 = orient(a, b, p1)
    d3 = orient(p0, p1, a)
    d4 = orient(p0, p1, b)
    return bool(np.any((d1 * d2 < 0) & (d3 * d4 < 0)))


def test_s5_narrow_gap_situation_2(record: Any) -> None:
    run = fly(S5)
    sc, traj, m = run.scenario, run.trajectory, run.metrics
    c, r = sc.obstacles.centre, sc.obstacles.radius
    d_lim = r + sc.params.m_s_m
    # at each aircraft's first detection the gap is inadmissible (theta_1 = 49.7 deg < 60)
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
        assert not ok[0]
    # no trajectory crosses the open corridor between the two limit circles
    e = (c[1] - c[0]) / np.linalg.norm(c[1] - c[0])
    a, b = c[0] + d_lim[0] * e, c[1] - d_lim[1] * e
    for i in range(sc.formation.n):
        assert not _segments_cross(traj.q[:, i], a, b)
    assert all_arrive_by(run, 15.0)
    assert m["min_clearance_m"] >= m_s(run)  # [0.69]
    record("S5 apf", fly(S5, APF))  # report [c_min 0.06]
    record("S5 apf di-s", fly(S5, APF, DI, STATIC))
    record("S5 ltm-literal", fly(S5, LIT))


# ---------------------------------------------------------------- S6 (Fig. 13)
def test_s6_multi_obstacle_equal_transmission(record: Any) -> None:
    run = fly(S6)
    m = run.metrics
    assert all_arrive_by(run, 15.0)  # [9.3]
    assert m["min_clearance_m"] >= m_s(run)  # [0.54]
    assert m["min_separation_m"] >= d_coll(run)  # [0.29]
    # the leader takes the left gap of row 1 (between the head-on obstacle and the left one)
    k = run.scenario.formation.leader
    q = run.trajectory.q[:, k]
    along = (q[:, 0] + q[:, 1]) / math.sqrt(2)
    lateral = (q[:, 1] - q[:, 0]) / math.sqrt(2)
    cross = int(np.argmax(along >= 7.0))
    assert along[cross] >= 7.0
    assert 0.7 + m_s(run) < lateral[cross] < 3.2 - 0.7 - m_s(run)
    again = simulate(run.scenario)
    assert np.array_equal(again.q, run.trajectory.q)
    apf = fly(S6, APF)
    assert apf.metrics["collisions"] >= 1  # expected [c_min -0.13]
    record("S6 apf", apf)
    record("S6 ltm-literal", fly(S6, LIT))


# ---------------------------------------------------------------- determinism
def test_same_seed_same_trajectory_bit_for_bit() -> None:
    run = fly(S1)
    a = simulate(run.scenario, seed=5, position_noise_m=0.01)
    b = simulate(run.scenario, seed=5, position_noise_m=0.01)
    c = simulate(run.scenario, seed=6, position_noise_m=0.01)
    for name in ("t", "q", "psi", "v", "heading_cmd", "speed_cmd", "gamma"):
        assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True), name
    assert a.events == b.events
    assert not np.array_equal(a.q, c.q)
    plain = simulate(run.scenario)
    assert np.array_equal(plain.q, run.trajectory.q)


def test_runner_records_collisions_progress_and_refuses_bad_noise() -> None:
    apf = fly(S6, APF)
    hits = [e for e in apf.trajectory.events if e.kind == "collision"]
    assert apf.metrics["collisions"] >= 1 and hits
    assert all(e.detail.startswith(("obstacle", "aircraft")) for e in hits)
    seen: list[float] = []
    traj = simulate(fly(S0).scenario, progress=seen.append)
    assert seen[-1] == 1.0 and bool(np.all(np.diff(seen) >= 0))
    assert traj.t.shape[0] == traj.q.shape[0] and np.all(np.diff(traj.t) > 0)
    with pytest.raises(ValueError, match="position_noise_m"):
        simulate(fly(S0).scenario, position_noise_m=-1.0)
