"""Situations 1-3 / Alg. 2 / E1 and Def. 2 / Alg. 1 / E2 / E3."""

from __future__ import annotations

import math

import numpy as np
import pytest

from guidance.core import avoidance_strategy as avs
from guidance.core import escape as esc
from guidance.core.light_transmission import near_pairs

R_MIN = 0.5
M_S = 0.25


def test_kappa_at_l_equal_r_is_negative() -> None:
    for d in (0.5, 1.25, 2.25, 10.0):
        k = avs.kappa(np.array([R_MIN]), np.array([d]), R_MIN)[0]
        assert k < 0
        assert k == pytest.approx(-R_MIN / (2 * (R_MIN + d)))  # the spec's check at g = 2R


def test_situation_1_admits_every_forward_incidence() -> None:
    t1, t2 = avs.incidence_limits(np.array([1.5]), np.array([1.25]), np.array([1.25]), R_MIN)
    assert t1[0] > math.pi / 2 and t2[0] < -math.pi / 2


def _s5() -> tuple[np.ndarray, np.ndarray]:
    centre = np.array([[3.339, 5.036], [7.975, 6.278]])
    return centre, np.array([2.0, 2.0]) + M_S


def test_s5_limit_angle_and_inadmissible_at_first_detection() -> None:
    centre, d_lim = _s5()
    gap = avs.gap_geometry(np.zeros((1, 2)), centre[:1], centre[1:], d_lim[:1], d_lim[1:])
    assert gap.width[0] == pytest.approx(0.3, abs=2e-3)
    t1, _ = avs.incidence_limits(gap.width, d_lim[:1], d_lim[1:], R_MIN)
    assert math.degrees(t1[0]) == pytest.approx(math.degrees(math.acos(0.647)), abs=0.3)
    # the leader on its course, at the first point where an obstacle is detected (z <= 5 m)
    along = np.linspace(0.0, 8.0, 801)
    course = np.stack((along, along), axis=1) / math.sqrt(2)
    z = np.min(np.sqrt(((course[:, None, :] - centre[None]) ** 2).sum(-1)), axis=1)
    q = course[np.argmax(z <= 5.0)][None, :]
    ok, gap = avs.gap_admissible(q, np.array([0]), np.array([1]), centre, d_lim, R_MIN, 2.0)
    assert not ok[0]
    assert abs(math.degrees(gap.theta[0])) == pytest.approx(60.0, abs=5.0)


def test_dead_end_behind_a_gap() -> None:
    centre = np.array([[0.0, 2.0], [0.0, -2.0], [1.5, 0.0]])
    d_lim = np.array([1.0, 1.0, 0.6])
    q = np.array([[-5.0, 0.0]])
    ok, _ = avs.gap_admissible(q, np.array([0]), np.array([1]), centre, d_lim, R_MIN, 2.0)
    assert not ok[0]
    ok, _ = avs.gap_admissible(q, np.array([0]), np.array([1]), centre[:2], d_lim[:2], R_MIN, 2.0)
    assert ok[0]


def _cands(p: list[float], direction: list[float]) -> avs.Candidates:
    k = len(p)
    return avs.Candidates(
        np.zeros(k, dtype=np.intp),
        np.full(k, avs.KIND_OPEN, dtype=np.intp),
        np.array(direction),
        np.array(p),
        np.zeros((k, 2)),
        np.ones(k, dtype=bool),
        np.ones(k),
    )


def test_situation_3_ranking_and_the_theta3_theta4_rule() -> None:
    zero = np.zeros(1)
    unlatched = np.zeros(1, dtype=np.intp)
    # clearly better transmission wins even at a larger turn
    ch, _ = avs.select(_cands([0.30, 0.20], [0.8, -0.1]), 1, zero, zero, unlatched, 0.02)
    assert ch[0] == 0
    # equal within 2%: the smaller angle to the velocity wins (theta_3 vs theta_4)
    ch, side = avs.select(_cands([0.300, 0.297], [0.5, -0.3]), 1, zero, zero, unlatched, 0.02)
    assert ch[0] == 1 and side[0] == -1
    # an exact tie goes counter-clockwise (left)
    ch, side = avs.select(_cands([0.3, 0.3], [-0.4, 0.4]), 1, zero, zero, unlatched, 0.02)
    assert ch[0] == 1 and side[0] == 1
    # a latched side is kept while it has a passage
    ch, _ = avs.select(
        _cands([0.3, 0.3], [-0.4, 0.4]), 1, zero, zero, np.array([-1], dtype=np.intp), 0.02
    )
    assert ch[0] == 0


def test_symmetric_obstacle_ahead_is_an_exact_tie_resolved_left() -> None:
    centre = np.array([[4.0, 0.0]])
    d_lim = np.array([1.25])
    r_av = d_lim + 0.25
    q = np.zeros((1, 2))
    pairs = near_pairs(q, centre, 5.0)
    cand = avs.candidates(
        q,
        np.zeros(1),
        np.ones(1, bool),
        pairs,
        centre,
        d_lim,
        r_av,
        math.pi / 2,
        0.45,
        5.0,
        R_MIN,
        2.0,
        0.5,
    )
    assert cand.aircraft.size == 2 and np.all(cand.kind == avs.KIND_OPEN)
    assert cand.p[0] == pytest.approx(cand.p[1])
    ch, side = avs.select(cand, 1, np.zeros(1), np.zeros(1), np.zeros(1, np.intp), 0.02)
    assert side[0] == 1 and cand.direction[ch[0]] > 0
    # the sub-goal lies on the tangent at l_e = sqrt(z^2 - r_av^2) + r_av
    sg = cand.subgoal[ch[0]]
    assert math.hypot(*sg) == pytest.approx(math.sqrt(16 - 1.5**2) + 1.5)
    # look-ahead toward a goal behind the obstacle is blocked
    blocked = avs.look_ahead_blocked(q, np.array([[10.0, 0.0]]), pairs, centre, r_av, 5.0)
    assert blocked[0]


def test_windowed_detector_fires_on_a_loiter_not_on_straight_flight() -> None:
    w = esc.window_ticks(2.0, 0.05)
    t = np.arange(200) * 0.05
    loiter = np.stack((0.3 * np.cos(6 * t), 0.3 * np.sin(6 * t)), axis=1)
    straight = np.stack((2.0 * t, 0 * t), axis=1)
    h = esc.history_init(np.stack((loiter[0], straight[0])), w)
    fired_at = None
    for k in range(200):
        h = esc.history_record(h, np.stack((loiter[k], straight[k])), 1e-3)
        stuck = esc.windowed_stuck(h, 0.3)
        assert not stuck[1]
        if stuck[0] and fired_at is None:
            fired_at = k
    assert fired_at == 2 * w - 1  # as soon as 2 T_w of history exist
    h = esc.history_reset(h, np.array([True, False]))
    assert not esc.windowed_stuck(h, 0.3)[0]


def test_literal_eq_11_persists_before_firing() -> None:
    h = esc.history_init(np.zeros((1, 2)), 4)
    lam = esc.lambda_per_tick(5e-4, 0.05)
    assert lam == pytest.approx(2.5e-3)
    persist = esc.persist_ticks(50, 0.05)
    assert persist == 10
    for _ in range(persist):
        h = esc.history_record(h, np.zeros((1, 2)), lam)
        assert not esc.literal_stuck(h, persist)[0]
    h = esc.history_record(h, np.zeros((1, 2)), lam)
    assert esc.literal_stuck(h, persist)[0]
    h = esc.history_record(h, np.array([[0.01, 0.0]]), lam)  # moved 4 lambda: no longer
    assert not esc.literal_stuck(h, persist)[0]


def test_classify_nr_and_lm() -> None:
    # S2: goal 0.15 m outside the limit circle, path to it clear: NR
    centre, d_lim = np.array([[15.99, 15.99]]), np.array([1.25])
    kind = esc.classify(np.array([[13.6, 13.6]]), np.array([[15.0, 15.0]]), centre, d_lim, 2.0)
    assert kind[0] == esc.MODE_NR
    # S3's cup between the UAV and its goal: LM
    cup = np.array([[6.364, 6.364], [4.525, 6.788], [6.788, 4.525]])
    kind = esc.classify(
        np.array([[4.0, 4.0]]), np.array([[15.0, 15.0]]), cup, np.full(3, 1.05), 2.0
    )
    assert kind[0] == esc.MODE_LM


def test_nr_projection_drops_only_the_part_away_from_the_goal() -> None:
    eg = np.array([[1.0, 0.0], [1.0, 0.0]])
    f = np.array([[-3.0, 2.0], [1.0, 2.0]])
    out = esc.nr_projection(f, eg)
    assert out.tolist() == [[0.0, 2.0], [1.0, 2.0]]


def test_lm_exit_ignores_discs_holding_the_goal() -> None:
    centre = np.array([[5.0, 0.0], [10.0, 0.0]])
    r_av = np.array([1.0, 1.0])
    q = np.array([[0.0, 3.0], [0.0, 0.0]])
    goal = np.array([[10.0, 0.5], [10.0, 0.5]])
    assert esc.lm_exit_ready(q, goal, centre, r_av).tolist() == [True, False]


def test_running_window_sums_equal_direct_sums() -> None:
    rng = np.random.default_rng(5)
    w = 7
    h = esc.history_init(np.zeros((3, 2)), w)
    for _ in range(100):
        h = esc.history_record(h, rng.normal(size=(3, 2)) * 10.0, 1e-3)
    recent = (h.pos - np.arange(w)) % (2 * w)
    assert np.allclose(h.sum_all, h.buf.sum(axis=0), atol=1e-9)
    assert np.allclose(h.sum_recent, h.buf[recent].sum(axis=0), atol=1e-9)


def _rows(
    kind: list[int], p: list[float], direction: list[float], width: list[float], edge: list[int]
) -> avs.Candidates:
    """Candidate rows of aircraft 0 (gaps bounded by obstacles 0 and 1)."""
    k = len(p)
    gap = np.array(kind) == avs.KIND_GAP
    return avs.Candidates(
        np.zeros(k, dtype=np.intp),
        np.array(kind, dtype=np.intp),
        np.array(direction),
        np.array(p),
        np.zeros((k, 2)),
        np.ones(k, dtype=bool),
        np.radians(width),
        np.where(gap[:, None], np.array([[0, 1]]), -1).astype(np.intp),
        edge=np.array(edge, dtype=np.intp),
    )


def test_open_sectors_name_the_obstacle_at_their_edge() -> None:
    # S4's pair seen from the start: open left of o0, the gap, open right of o1
    centre = np.array([[4.243, 7.071], [7.071, 4.243]])
    d_lim = np.array([1.25, 1.25])
    q = np.array([[2.0, 2.0]])
    cand = avs.candidates(
        q, np.array([math.pi / 4]), np.ones(1, bool), near_pairs(q, centre, 8.0), centre,
        d_lim, d_lim + 0.25, math.pi / 2, 0.45, 8.0, R_MIN, 2.0, 0.5,
    )  # fmt: skip
    kinds = cand.kind.tolist()
    assert sorted(kinds) == [avs.KIND_GAP, avs.KIND_OPEN, avs.KIND_OPEN]
    by_dir = np.argsort(cand.direction)  # clockwise-most first: right of o1, gap, left of o0
    assert cand.edge[by_dir].tolist() == [1, -1, 0]
    assert cand.bounds[by_dir[1]].tolist() in ([0, 1], [1, 0])


@pytest.mark.parametrize("small", [True, False], ids=["lists", "arrays"])
def test_a_gap_around_the_reference_bearing_counts_on_the_latched_side(
    small: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    if not small:
        monkeypatch.setattr(avs, "SMALL_AIRCRAFT_LIMIT", -1)
    # the gap's midpoint 1 deg left of psi_ref, its sector 20 deg wide: straight ahead
    cand = _rows([avs.KIND_GAP, avs.KIND_OPEN], [0.02, 0.01], [0.017, -0.6], [20.0, 15.0],
                 [-1, 1])  # fmt: skip
    right = np.array([-1], dtype=np.intp)
    ch, side = avs.select(cand, 1, np.zeros(1), np.zeros(1), right, 0.02)
    assert ch[0] == 0 and side[0] == -1  # by the sign alone only the open sector qualified
    # a gap clear of the reference (its sector all on the left) stays off the right side
    off = _rows([avs.KIND_GAP, avs.KIND_OPEN], [0.02, 0.01], [0.3, -0.6], [20.0, 15.0], [-1, 1])
    ch, side = avs.select(off, 1, np.zeros(1), np.zeros(1), right, 0.02)
    assert ch[0] == 1 and side[0] == -1
    # unlatched, the sign decides the side reported
    ch, side = avs.select(cand, 1, np.zeros(1), np.zeros(1), np.zeros(1, np.intp), 0.02)
    assert ch[0] == 0 and side[0] == 1
