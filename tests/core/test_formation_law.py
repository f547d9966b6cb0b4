"""Eq 20 and the GuidanceLaw: zero at the slots, reference u, robustness, graph re-forming."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from core_reference import attraction_gradient_ref, bump_ref, phi_ref
from hypothesis import given, settings
from hypothesis import strategies as st

from guidance.core import avoidance_strategy as avs
from guidance.core import formation_law as fl
from guidance.core.formation_law import (
    GuidanceLaw,
    consensus_term,
    navigation_term,
    promote_leader,
    reform_adjacency,
)
from guidance.core.light_transmission import near_pairs
from guidance.core.params import LawParams, Limits, Method, NavMode, Plant
from guidance.core.scenario import Formation, Obstacles

A_PAPER = np.array(
    [[0, 1, 1, 1, 1], [0, 0, 0, 0, 1], [0, 1, 0, 0, 1], [0, 0, 0, 0, 1], [0, 0, 0, 0, 0]], float
)
EPS = np.array([[-1.5, 1.5], [-1.5, -1.5], [-3, 1.5], [-3, -1.5], [0, 0]])
TARGET = np.array([15.0, 15.0])
FORMATION = Formation(A_PAPER, EPS, 4, TARGET)


def make_law(method: Method = Method.LTM_APF, plant: Plant = Plant.FW, **kw) -> GuidanceLaw:
    return GuidanceLaw(FORMATION, replace(LawParams(), **kw), Limits(), method, plant, 0.05)


def reaches_leader(adj: np.ndarray, active: np.ndarray, leader: int) -> bool:
    n = adj.shape[0]
    ok = {leader}
    for _ in range(n):
        for i in range(n):
            if active[i] and any(adj[i, j] and j in ok for j in range(n)):
                ok.add(i)
    return all(i in ok for i in range(n) if active[i])


def test_at_the_slots_with_the_leader_at_the_target_u_alpha_and_u_gamma_vanish() -> None:
    prm = LawParams()
    q = TARGET[None, :] + EPS
    p = np.zeros((5, 2))
    w1 = np.full(5, 1.3)
    assert np.allclose(consensus_term(q, p, EPS, A_PAPER, w1, np.ones(5), prm), 0.0)
    assert np.allclose(navigation_term(q, p, TARGET[None, :] + EPS, p, prm), 0.0)
    # and not elsewhere
    assert (
        np.max(np.abs(consensus_term(q + 0.1 * np.eye(5, 2), p, EPS, A_PAPER, w1, np.ones(5), prm)))
        > 0.0
    )


def _reference_u_apf_di(
    q: np.ndarray, p: np.ndarray, centre: np.ndarray, radius: np.ndarray, prm: LawParams
) -> np.ndarray:
    """Eq 20 for `apf` (w = 1) with a static target, DI plant, written per pair."""
    n = q.shape[0]
    u = np.zeros((n, 2))
    grad = attraction_gradient_ref(q, EPS, A_PAPER, np.ones(n), prm.k_a)
    for i in range(n):
        ua = -prm.c1_alpha * grad[i]
        for j in range(n):
            if A_PAPER[i, j]:
                ua = ua + prm.c2_alpha * (p[j] - p[i])
        ub = np.zeros(2)
        for o in range(centre.shape[0]):
            d = q[i] - centre[o]
            z = math.hypot(*d)
            if z > prm.dr_max_m or z == 0:
                continue
            dl = radius[o] + prm.m_s_m
            s = z - dl
            nh = d / z
            if s <= prm.rho0_m:
                ub += (
                    prm.c1_beta
                    * (phi_ref(s, prm.b0_bar, prm.c0_m) - phi_ref(prm.rho0_m, prm.b0_bar, prm.c0_m))
                    * nh
                )
            ub -= prm.c2_beta * bump_ref(z, dl, prm.rho0_m) * nh * float(nh @ p[i])
        for j in range(n):
            if j == i:
                continue
            d = q[i] - q[j]
            z = math.hypot(*d)
            if z > prm.d_lim_u_m + prm.rho1_m:
                continue
            nh = d / z
            s = z - prm.d_lim_u_m
            ub += (
                prm.c1_beta
                * (phi_ref(s, prm.b1_bar, prm.c1_m) - phi_ref(prm.rho1_m, prm.b1_bar, prm.c1_m))
                * nh
            )
            ub -= (
                prm.c2_beta
                * bump_ref(z, prm.d_lim_u_m, prm.rho1_m)
                * nh
                * float(nh @ (p[i] - p[j]))
            )
        ug = -prm.c1_gamma * (q[i] - (TARGET + EPS[i])) - prm.c2_gamma * p[i]
        u[i] = ua + ub + ug
    return u


def test_tick_equals_the_per_pair_reference_for_apf() -> None:
    rng = np.random.default_rng(11)
    law = make_law(Method.APF, Plant.DI, nav_mode=NavMode.STATIC)
    prm = law.params
    for _ in range(15):
        q = rng.uniform(0, 8, size=(5, 2))
        psi = rng.uniform(-math.pi, math.pi, size=5)
        v = rng.uniform(0.1, 3.0, size=5)
        centre = rng.uniform(0, 8, size=(4, 2))
        radius = rng.uniform(0.3, 1.0, size=4)
        # keep them outside the limit circles and away from their slots
        zc = np.sqrt(((q[:, None] - centre[None]) ** 2).sum(-1)) - radius[None]
        if np.any(zc < prm.m_s_m + 0.05):
            continue
        state = law.initial_state(q, 0.0)
        _, out = law.tick(state, q, psi, v, Obstacles(centre, radius), 0.0)
        p = np.stack((v * np.cos(psi), v * np.sin(psi)), axis=1)
        ref = _reference_u_apf_di(q, p, centre, radius, prm)
        norm = np.sqrt((ref**2).sum(1))
        ref = ref * np.minimum(1.0, Limits().a_di_m_s2 / norm)[:, None]
        assert np.allclose(out.u, ref, rtol=1e-9, atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(
    st.integers(0, 2**32 - 1),
    st.sampled_from(list(Method)),
    st.sampled_from(list(Plant)),
)
def test_never_nan_or_inf(seed, method, plant) -> None:
    rng = np.random.default_rng(seed)
    law = make_law(method, plant)
    centre = rng.uniform(0, 10, size=(6, 2))
    radius = rng.uniform(0.2, 2.0, size=6)
    q = rng.uniform(0, 10, size=(5, 2))
    q[0] = centre[0]  # exactly on an obstacle centre
    q[2] = q[1]  # two aircraft in the same place
    state = law.initial_state(q, 0.0)
    for k in range(4):
        psi = rng.uniform(-math.pi, math.pi, size=5)
        v = rng.uniform(0.0, 7.0, size=5)
        state, out = law.tick(state, q, psi, v, Obstacles(centre, radius), 0.05 * k)
        for arr in (
            out.u,
            out.setpoint.heading_rad,
            out.setpoint.speed_m_s,
            out.diagnostics.p,
            out.diagnostics.weights,
        ):
            assert np.all(np.isfinite(arr))
        assert np.all(out.setpoint.speed_m_s <= Limits().v_max_m_s + 1e-12)


def test_impossible_inputs_raise() -> None:
    law = make_law()
    state = law.initial_state(np.zeros((5, 2)), 0.0)
    obs = Obstacles.none()
    z5 = np.zeros(5)
    with pytest.raises(ValueError, match="shape"):
        law.tick(state, np.zeros((4, 2)), z5[:4], z5[:4], obs, 0.0)
    with pytest.raises(ValueError, match="finite"):
        law.tick(state, np.full((5, 2), np.nan), z5, z5, obs, 0.0)
    with pytest.raises(ValueError, match=">= 0"):
        law.tick(state, np.zeros((5, 2)), z5, -np.ones(5), obs, 0.0)
    state, _ = law.tick(state, np.zeros((5, 2)), z5, np.ones(5), obs, 1.0)
    with pytest.raises(ValueError, match="backwards"):
        law.tick(state, np.zeros((5, 2)), z5, np.ones(5), obs, 0.5)
    with pytest.raises(ValueError, match="control_dt_s"):
        GuidanceLaw(FORMATION, LawParams(), Limits(), Method.APF, Plant.FW, 0.0)
    with pytest.raises(ValueError, match="active"):
        law.tick(state, np.zeros((5, 2)), z5, np.ones(5), obs, 2.0, active=np.ones(3, bool))


def test_reform_adjacency_keeps_every_active_follower_connected() -> None:
    for lost in range(4):
        active = np.ones(5, dtype=bool)
        active[lost] = False
        adj = reform_adjacency(A_PAPER, active, 4)
        assert np.all(adj[lost] == 0) and np.all(adj[:, lost] == 0)
        assert reaches_leader(adj, active, 4)
    # losing uav2 (index 1): uav3 listened to it and inherits its source, the leader
    active = np.array([True, False, True, True, True])
    adj = reform_adjacency(A_PAPER, active, 4)
    assert adj[2, 4] == 1.0
    # an isolated follower gets the leader
    chain = np.zeros((5, 5))
    chain[0, 1] = chain[1, 2] = chain[2, 3] = chain[3, 4] = 1.0
    adj = reform_adjacency(chain, np.array([True, True, False, False, True]), 4)
    assert reaches_leader(adj, np.array([True, True, False, False, True]), 4)


def test_promote_leader_keeps_the_slots() -> None:
    active = np.array([True, True, True, True, False])
    f2 = promote_leader(FORMATION, active)
    assert f2.leader == 0  # the slot nearest the old leader's (ties: lowest index)
    assert np.allclose(f2.goals[active], FORMATION.goals[active])
    assert np.all(f2.adjacency[f2.leader] == 0)
    assert reaches_leader(f2.adjacency, active, f2.leader)
    with pytest.raises(ValueError, match="active"):
        promote_leader(FORMATION, active, new_leader=4)


def test_lost_aircraft_gets_no_command_and_the_rest_fly_on() -> None:
    law = make_law()
    q0 = np.array([[-0.5, 2.5], [-2.5, -0.5], [-2.0, 3.0], [-4.0, -2.5], [0.0, 0.0]])
    state = law.initial_state(q0, 0.0)
    active = np.array([True, False, True, True, True])
    psi, v = np.full(5, math.pi / 4), np.full(5, 2.5)
    state, out = law.tick(state, q0, psi, v, Obstacles.none(), 0.0, active=active)
    assert np.all(out.u[1] == 0.0)
    assert np.all(np.isfinite(out.u))
    assert reaches_leader(state.adjacency, active, 4)


def test_changed_target_re_anchors_the_navigation_point() -> None:
    law = make_law()
    q0 = np.zeros((5, 2)) + EPS
    psi, v = np.full(5, math.pi / 4), np.full(5, 2.5)
    state = law.initial_state(q0, 0.0)
    state, out = law.tick(state, q0, psi, v, Obstacles.none(), 2.0)
    g_before = out.diagnostics.q_gamma.copy()
    assert np.linalg.norm(g_before) == pytest.approx(5.0)  # v_ref * t
    new = Formation(A_PAPER, EPS, 4, np.array([-20.0, 0.0]))
    law2 = law.with_formation(new)
    state, out = law2.tick(state, q0, psi, v, Obstacles.none(), 2.0)
    assert np.allclose(out.diagnostics.q_gamma, g_before)
    state, out = law2.tick(state, q0, psi, v, Obstacles.none(), 3.0)
    step = out.diagnostics.q_gamma - g_before
    assert np.linalg.norm(step) == pytest.approx(2.5)
    assert step[0] < 0  # heading for the new target
    with pytest.raises(ValueError, match="aircraft"):
        law.with_formation(Formation(np.zeros((2, 2)), np.zeros((2, 2)), 0, TARGET))


def test_arrival_freezes_commands_and_reports_once() -> None:
    law = make_law(nav_mode=NavMode.STATIC)
    q = TARGET[None, :] + EPS
    state = law.initial_state(q, 0.0)
    psi, v = np.zeros(5), np.full(5, 2.0)
    state, out = law.tick(state, q, psi, v, Obstacles.none(), 0.0)
    assert out.arrived.all()
    assert sorted(e.aircraft for e in out.events if e.kind == "arrived") == [0, 1, 2, 3, 4]
    assert np.all(out.u == 0.0) and np.allclose(out.setpoint.heading_rad, psi)
    state, out = law.tick(state, q, psi, v, Obstacles.none(), 0.05)
    assert not any(e.kind == "arrived" for e in out.events)


def test_d22_fly_straight_gives_way_to_the_separation_from_another_aircraft() -> None:
    # aircraft 3 circling its slot 0.55 m away tangentially (the slot inside its turn circle:
    # D22 flies it straight, test_slot_orbit_is_broken_by_flying_straight) with aircraft 1
    # 0.6 m dead ahead, head-on: it turns (the inter-UAV push) instead of holding its
    # heading into the other, as two aircraft at neighbouring slots did over MAVLink
    g = FORMATION.goals
    q = g.copy()
    q[3] = g[3] + np.array([0.55, 0.0])
    psi = np.zeros(5)
    psi[3] = math.pi / 2
    q[1] = q[3] + np.array([0.0, 0.6])
    psi[1] = -math.pi / 2
    for r_goal in (0.2, 0.5):
        law = make_law(nav_mode=NavMode.STATIC, r_goal_m=r_goal)
        state = law.initial_state(q, 0.0)
        _, out = law.tick(state, q, psi, np.ones(5), Obstacles.none(), 0.0)
        assert not out.arrived[3] and not out.arrived[1]
        assert abs(float(fl.wrap(out.setpoint.heading_rad[3] - psi[3]))) > math.radians(5.0)
    # alone, the same aircraft flies straight (D22)
    q[1] = g[1]
    law = make_law(nav_mode=NavMode.STATIC, r_goal_m=0.2)
    _, out = law.tick(law.initial_state(q, 0.0), q, psi, np.ones(5), Obstacles.none(), 0.0)
    assert out.setpoint.heading_rad[3] == pytest.approx(psi[3])


def test_keep_arrived_keeps_an_arrived_aircraft_under_the_law() -> None:
    # station keeping (the service at the target): aircraft 3 at its slot, so arrived, flies
    # head-on at aircraft 1, 0.6 m ahead (the takeoff join over MAVLink: frozen on its last
    # heading while the other circled its own slot, they met). Frozen (D22), it holds its
    # heading; kept, it turns away, and its arrival is still reported once
    g = FORMATION.goals
    a = math.radians(30.0)
    ahead = np.array([math.cos(a), math.sin(a)])
    q = g.copy()
    q[1] = g[3] + 0.6 * ahead
    psi = np.zeros(5)
    psi[3], psi[1] = a, a + math.pi
    v = np.ones(5)
    turns = {}
    for keep in (False, True):
        law = GuidanceLaw(
            FORMATION,
            replace(LawParams(), nav_mode=NavMode.STATIC),
            Limits(),
            Method.LTM_APF,
            Plant.FW,
            0.05,
            keep_arrived=keep,
        )
        state = law.initial_state(q, 0.0)
        state, out = law.tick(state, q, psi, v, Obstacles.none(), 0.0)
        assert out.arrived[3]
        assert [e.aircraft for e in out.events if e.kind == "arrived"].count(3) == 1
        turns[keep] = float(fl.wrap(out.setpoint.heading_rad[3] - psi[3]))
        state, out = law.tick(state, q, psi, v, Obstacles.none(), 0.05)
        assert out.arrived[3] and not any(e.kind == "arrived" for e in out.events)
    assert turns[False] == 0.0
    assert abs(turns[True]) > math.radians(5.0)


def test_d22_capture_detects_a_slot_inside_the_turn_circle() -> None:
    from guidance.core.formation_law import unreachable_by_turning

    lim = Limits()
    q = np.zeros((4, 2))
    psi = np.zeros(4)  # heading east; R = v / (v / R_min) = 0.5 m at v = 1
    v = np.ones(4)
    goals = np.array([[0.0, 0.5], [0.1, -0.45], [3.0, 0.0], [0.0, 1.2]])
    got = unreachable_by_turning(q, psi, v, goals, lim)
    assert got.tolist() == [True, True, False, False]


def test_slot_orbit_is_broken_by_flying_straight() -> None:
    # a follower circling its slot at 0.55 m tangentially (the loiter D22 warns about); with
    # r_goal = 0.2 m its full turn (R_min = 0.5 m, centre 0.05 m from the slot) passes 0.45 m
    # from the slot, never within r_goal: out of reach by turning, so it flies straight first
    # (the apf baseline keeps the bare test: the slot inside the turn circle)
    for method, r_goal in ((Method.LTM_APF, 0.2), (Method.APF, 0.5)):
        law = make_law(method, nav_mode=NavMode.STATIC, r_goal_m=r_goal)
        g = FORMATION.goals
        q = g.copy()
        q[0] = g[0] + np.array([0.55, 0.0])
        psi = np.full(5, 0.0)
        psi[0] = math.pi / 2  # tangential
        state = law.initial_state(q, 0.0)
        state, out = law.tick(state, q, psi, np.ones(5), Obstacles.none(), 0.0)
        assert not out.arrived[0]
        assert out.setpoint.heading_rad[0] == pytest.approx(psi[0])  # no turn: fly out first


def test_slot_within_r_goal_of_the_full_turn_is_turned_into() -> None:
    # robustness extension (ltm-apf): with r_goal = R_min = 0.5 m that full turn passes
    # 0.45 m from the slot, inside r_goal: E5 turns in at once, and the follower arrives
    law = make_law(nav_mode=NavMode.STATIC)
    g = FORMATION.goals
    q = g.copy()
    q[0] = g[0] + np.array([0.55, 0.0])
    psi = np.full(5, 0.0)
    psi[0] = math.pi / 2  # tangential: the slot is to the left
    state = law.initial_state(q, 0.0)
    state, out = law.tick(state, q, psi, np.ones(5), Obstacles.none(), 0.0)
    assert out.setpoint.heading_rad[0] > psi[0] + 0.05  # turning left, toward the slot


@pytest.fixture(params=["lists", "arrays"])
def fleet_path(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> str:
    """Run a test on the law's small-fleet list path and on its vectorised path."""
    if request.param == "arrays":
        monkeypatch.setattr(fl, "_SMALL_FLEET_N", -1)
    return str(request.param)


def _hold(cand, chosen: int, side: int, held: list[int]) -> tuple[int, list[int]]:
    out, pick = fl._hold_passage(
        cand, np.array([chosen], dtype=np.intp), np.zeros(1), np.array([side], dtype=np.intp),
        np.ones(1, dtype=bool), np.array([held], dtype=np.intp), LawParams(),
    )  # fmt: skip
    return int(out[0]), pick[0].tolist()


def test_a_held_open_sector_is_the_same_passage_only_with_the_same_obstacle_at_its_edge(
    fleet_path: str,
) -> None:

    def rows(edge_right: int) -> avs.Candidates:
        # row 0: open on the right (bounded by edge_right), row 1: open on the left, better
        return avs.Candidates(
            np.zeros(2, dtype=np.intp), np.full(2, avs.KIND_OPEN, dtype=np.intp),
            np.array([-0.5, 0.5]), np.array([0.09, 0.10]), np.zeros((2, 2)),
            np.ones(2, dtype=bool), np.radians([30.0, 30.0]), np.full((2, 2), -1, np.intp),
            edge=np.array([edge_right, 0], dtype=np.intp),
        )  # fmt: skip

    held = [avs.KIND_OPEN, -1, 0]  # last tick: the open sector right of obstacle 0
    assert _hold(rows(0), 1, 0, held) == (0, [avs.KIND_OPEN, -1, 0])  # kept (within 0.8)
    # a nearer obstacle (1) now bounds the right side: another passage, the choice stands
    assert _hold(rows(1), 1, 0, held) == (1, [avs.KIND_OPEN, 1, 0])


def test_a_held_gap_is_kept_when_it_drifts_off_the_latched_side(fleet_path: str) -> None:
    # the gap (0, 1) now 30 deg left of the reference, the latch on the right: it is the
    # passage the aircraft flies (no flip round an obstacle), so it is held
    cand = avs.Candidates(
        np.zeros(2, dtype=np.intp), np.array([avs.KIND_GAP, avs.KIND_OPEN], dtype=np.intp),
        np.array([0.52, -0.8]), np.array([0.015, 0.004]), np.zeros((2, 2)),
        np.ones(2, dtype=bool), np.radians([20.0, 5.0]), np.array([[0, 1], [-1, -1]]),
        edge=np.array([-1, 1], dtype=np.intp),
    )  # fmt: skip
    assert _hold(cand, 1, -1, [avs.KIND_GAP, 0, 1]) == (0, [avs.KIND_GAP, 0, 1])


def test_a_held_gap_is_not_given_up_to_fly_round_one_of_its_own_walls(fleet_path: str) -> None:

    def rows(edge: int) -> avs.Candidates:
        # row 0: the gap (0, 1), row 1: an open sector beyond obstacle `edge`, far better
        return avs.Candidates(
            np.zeros(2, dtype=np.intp), np.array([avs.KIND_GAP, avs.KIND_OPEN], dtype=np.intp),
            np.array([0.1, 1.2]), np.array([0.0114, 0.0187]), np.zeros((2, 2)),
            np.ones(2, dtype=bool), np.radians([16.0, 13.0]), np.array([[0, 1], [-1, -1]]),
            edge=np.array([-1, edge], dtype=np.intp),
        )  # fmt: skip

    held = [avs.KIND_GAP, 0, 1]
    # 0.0114 < 0.8 x 0.0187: by the ratio alone the gap would go; beyond its own wall (0 or 1)
    # the open sector is a turn back across that wall's face, so the gap is kept
    assert _hold(rows(0), 1, -1, held) == (0, held)
    assert _hold(rows(1), 1, -1, held) == (0, held)
    # beyond another obstacle, the clearly better passage takes over
    assert _hold(rows(2), 1, -1, held)[0] == 1


HELD_O3 = [avs.KIND_OPEN, -1, 2]  # the open sector on the right bounded by o3


@pytest.mark.parametrize(
    ("why", "heading_deg", "held", "no_turn_back", "kept"),
    [
        ("the held passage, ahead", -7.0, HELD_O3, True, True),
        ("the refinement off", -7.0, HELD_O3, False, False),
        ("nothing held", -7.0, None, True, False),
        ("another passage held (beyond o1)", -7.0, [avs.KIND_OPEN, -1, 0], True, False),
        ("the flip is no turn back (89 deg)", 40.0, HELD_O3, True, False),
    ],
)
def test_a_side_flip_that_turns_back_gives_way_to_the_held_passage(
    fleet_path: str,
    why: str,
    heading_deg: float,
    held: list[int] | None,
    no_turn_back: bool,
    kept: bool,
) -> None:
    # S6 with noise, seed 82: uav3 latched right along o1's west face, its goal bearing 55
    # deg, flying east, holding the open sector beyond o3 (the right side's one passage).
    # That sector is 90 deg off the goal bearing, out of the +-90 deg view, but ahead of the
    # heading. By P_k the o2-o6 gap wins (129 deg, behind the left beam: a turn back)
    centre = np.array([[4.95, 4.95], [2.687, 7.212], [7.212, 2.687], [0.0, 5.657]])
    prm = LawParams(e1_no_turn_back=no_turn_back)
    law = GuidanceLaw(
        Formation(np.zeros((1, 1)), np.zeros((1, 2)), 0, np.zeros(2)), prm, Limits(),
        Method.LTM_APF, Plant.FW, 0.05,
    )  # fmt: skip
    d_lim = np.array([0.7, 0.7, 0.7, 0.6]) + prm.m_s_m
    q = np.array([[3.23, 4.04]])
    chosen, side, cand = law._choose(
        q, np.radians([heading_deg]), np.radians([55.0]), np.ones(1, dtype=bool),
        np.array([-1], dtype=np.intp), near_pairs(q, centre, prm.dr_max_m), centre, d_lim,
        d_lim + prm.m_a_m, None if held is None else np.array([held], dtype=np.intp),
    )  # fmt: skip
    c = int(chosen[0])
    if kept:  # the latched side, found in the +-pi view: on toward o3's edge
        assert int(side[0]) == -1 and cand.kind[c] == avs.KIND_OPEN and cand.edge[c] == 2, why
        assert math.degrees(cand.direction[c]) == pytest.approx(-35.0, abs=1.0)
    else:  # the flip: the gap (o2, o6), as Situation 3 ranks it
        assert int(side[0]) == 1 and cand.kind[c] == avs.KIND_GAP, why
        assert sorted(cand.bounds[c].tolist()) == [1, 3]


def test_the_held_open_sector_is_found_as_the_gap_its_obstacle_bounds_in_the_wider_view() -> None:
    # in the +-pi view o7 lies beyond o3: the open sector on the right bounded by o3 is
    # there the o3-o7 gap. The held passage, still: found as that gap, not as the open
    # sector beyond o7 (better by P_k) nor another passage; behind the heading or too far off
    # the goal's bearing, not found
    wide = avs.CandidateRows(
        [0, 0, 0, 1], [avs.KIND_OPEN, avs.KIND_GAP, avs.KIND_GAP, avs.KIND_GAP],
        [-1.3, -0.7, 0.3, -0.7], [0.097, 0.018, 0.01, 0.02], [(0.0, 0.0)] * 4,
        [True, True, True, True], [(-1, -1), (6, 2), (0, 1), (6, 2)], [0.8, 0.2, 0.2, 0.2],
        [6, -1, -1, -1],
    )  # fmt: skip
    psi, psi_ref = -0.2, 0.96
    assert fl._held_ahead(wide, 0, psi, psi_ref, HELD_O3) == 1
    assert fl._held_ahead(wide, 0, psi, psi_ref, [avs.KIND_GAP, 0, 1]) == 2  # a gap: the same
    assert fl._held_ahead(wide, 0, psi, psi_ref, [avs.KIND_OPEN, 1, 2]) == -1  # other side
    assert fl._held_ahead(wide, 0, 2.5, psi_ref, HELD_O3) == -1  # behind the heading
    # ahead of the heading but 132 deg off the goal's bearing (a detour away from the goal)
    assert math.degrees(fl.HELD_OFF_GOAL_MAX_RAD) == pytest.approx(120.0)
    assert fl._held_ahead(wide, 0, psi, 1.6, HELD_O3) == -1
    assert fl._held_ahead(wide, 0, psi, 1.3, HELD_O3) == 1  # 115 deg off: still found
    assert fl._held_ahead(wide, 1, psi, psi_ref, [avs.KIND_GAP, 2, 6]) == -1  # (a, b) order
    inadmissible = wide._replace(admissible=[True, False, True, True])
    assert fl._held_ahead(inadmissible, 0, psi, psi_ref, HELD_O3) == -1


def _out_of_view(
    q: tuple[float, float],
    psi_ref_deg: float,
    pick: list[int],
    prm: LawParams | None = None,
    going_on: bool = True,
    d_lim_m: float = 0.95,
) -> tuple[list[int], np.ndarray, list[int], np.ndarray, np.ndarray, bool]:
    """keep_gap_out_of_view for one aircraft at q, 1 m/s, that held the gap (0, 1): walls
    (0, 0) and (3, 0) of radius 0.7 (d_lim 0.95, r_av 1.2), g = 1.1 m, M = (1.5, 0)."""
    centre = np.array([[0.0, 0.0], [3.0, 0.0]])
    d_lim = np.full(2, d_lim_m)
    into = (
        np.zeros(1, dtype=np.intp), np.full((1, 2), np.nan), np.full((1, 2), -1, np.intp),
        np.full((1, 2), 9.0), np.full((1, 2), 9.0),
    )  # fmt: skip
    out, kept = fl.keep_gap_out_of_view(
        np.array([pick], dtype=np.intp), np.array([[avs.KIND_GAP, 0, 1]], dtype=np.intp),
        np.array([going_on]), np.array([q]), np.ones(1), np.radians([psi_ref_deg]), centre,
        d_lim, d_lim + 0.25, prm or LawParams(), Limits(), True, into,
    )  # fmt: skip
    _, subgoal, bounds, q_nav, p_nav = into
    return out[0].tolist(), subgoal[0], bounds[0].tolist(), q_nav[0], p_nav[0], kept


def test_a_held_gap_whose_wall_left_the_view_stays_the_passage_short_of_its_line() -> None:
    # just short of the gap's line, the goal's bearing 10 deg: wall 0 (west, 159 deg off
    # that bearing, its cone 52 deg wide each side) has left the +-90 deg view, so the gap
    # shows as the open sector beyond wall 1; it stays the gap: its sub-goal M + 0.5 n on
    # the goal's side, its walls as the bounds (their projection), p_nav toward the sub-goal
    open_beyond_1 = [avs.KIND_OPEN, 1, 1]
    pick, subgoal, bounds, q_nav, p_nav, kept = _out_of_view((1.5, -0.3), 10.0, open_beyond_1)
    assert kept and pick == [avs.KIND_GAP, 0, 1] and bounds == [0, 1]
    assert subgoal == pytest.approx([1.5, 0.5]) and q_nav == pytest.approx([1.5, 0.5])
    assert p_nav == pytest.approx([0.0, 1.0])
    # the open sector beyond wall 0 is the same passage too (wall 1 out of view, mirrored)
    assert _out_of_view((1.5, -0.3), 170.0, [avs.KIND_OPEN, -1, 0])[0] == [avs.KIND_GAP, 0, 1]
    # further back and off to the side, at 71 deg of incidence: Situation 1 (g > 2 R_min)
    # admits it, so it is kept (a narrower gap is not, below)
    assert _out_of_view((3.2, -0.6), 10.0, open_beyond_1)[5]


@pytest.mark.parametrize(
    ("why", "q", "psi_ref_deg", "pick", "kw"),
    [
        ("past its line", (1.5, 0.1), 10.0, [avs.KIND_OPEN, 1, 1], {}),
        ("both walls in view (then it would show as the gap)", (1.5, -0.3), 60.0,
         [avs.KIND_OPEN, 1, 1], {}),
        ("an open sector beyond another obstacle", (1.5, -0.3), 10.0, [avs.KIND_OPEN, 1, 2], {}),
        ("another gap", (1.5, -0.3), 10.0, [avs.KIND_GAP, 1, 2], {}),
        ("the episode ended", (1.5, -0.3), 10.0, [avs.KIND_OPEN, 1, 1], {"going_on": False}),
        ("inadmissible from here (Situation 2: a 0.4 m gap, 71 deg against 60)", (3.2, -0.6),
         10.0, [avs.KIND_OPEN, 1, 1], {"d_lim_m": 1.3}),
        ("the refinement off", (1.5, -0.3), 10.0, [avs.KIND_OPEN, 1, 1],
         {"prm": LawParams(e1_gap_out_of_view=False)}),
    ],
)  # fmt: skip
def test_a_held_gap_out_of_view_is_not_kept(
    why: str, q: tuple[float, float], psi_ref_deg: float, pick: list[int], kw: dict
) -> None:
    got, subgoal, bounds, _, p_nav, kept = _out_of_view(q, psi_ref_deg, pick, **kw)
    assert not kept, why
    assert got == pick and bounds == [-1, -1] and np.isnan(subgoal).all()
    assert p_nav.tolist() == [9.0, 9.0]


@pytest.mark.parametrize("small", [True, False], ids=["lists", "arrays"])
@pytest.mark.parametrize("field", ["one obstacle", "gap"])
def test_a_coasting_aircraft_flies_on_through_its_held_gap_only(field: str, small: bool) -> None:

    law = make_law()
    e1 = law._e1_rows if small else law._e1_arrays
    q = np.zeros((1, 2))
    if field == "gap":  # a gap straight ahead, flankers narrowing the open sectors beyond
        centre = np.array([[4.0, 1.6], [4.0, -1.6], [2.0, 3.0], [2.0, -3.0]])
        radius = np.full(4, 0.5)
    else:  # one obstacle a little left of the course
        centre, radius = np.array([[4.0, 0.3]]), np.array([1.0])
    d_lim = radius + LawParams().m_s_m
    r_av = d_lim + LawParams().m_a_m
    pairs = near_pairs(q, centre, LawParams().dr_max_m)

    def run(held: np.ndarray, coasting: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        into = (np.zeros(1, np.intp), np.full((1, 2), np.nan), np.full((1, 2), -1, np.intp),
                np.zeros((1, 2)), np.zeros((1, 2)))  # fmt: skip
        pick, _ = e1(
            q, np.zeros(1), np.zeros(1), np.full(1, 2.5), np.ones(1, bool), np.zeros(1, np.intp),
            np.ones(1, bool), held, pairs, centre, d_lim, r_av, into, coasting,
        )  # fmt: skip
        return pick, into[1]

    pick, sub = run(np.full((1, 3), -1, np.intp), None)  # blocked: a passage is chosen
    kind = avs.KIND_GAP if field == "gap" else avs.KIND_OPEN
    assert pick[0, 0] == kind and np.all(np.isfinite(sub))
    coast_pick, coast_sub = run(pick, np.ones(1, bool))  # the look-ahead clear now
    assert coast_pick.tolist() == pick.tolist()  # the identity is kept for a new block
    if field == "gap":
        assert np.array_equal(coast_sub, sub)  # flies on through the gap it holds
    else:
        assert np.all(np.isnan(coast_sub))  # no way round an obstacle it need not go round
