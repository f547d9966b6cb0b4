"""E4 (predictive inter-aircraft separation) and E5 (pursuit capture): hand-worked cases,
the vectorised form against the plain per-pair reference, closed-loop crossing courses,
and the baseline methods left untouched."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from core_reference import separation_accel_ref
from hypothesis import given, settings
from hypothesis import strategies as st

from guidance.core import separation as sep
from guidance.core.formation_law import GuidanceLaw
from guidance.core.kinematics import TurnLead, turn_rate_limit
from guidance.core.params import LawParams, Limits, Method, NavMode, Plant
from guidance.core.scenario import Formation, Obstacles, Scenario, StartState
from guidance.core.separation import cpa, pairs_clear, pursuit_miss, separation_accel
from guidance.metrics import compute_metrics
from guidance.mission import load_mission
from guidance.simulate import airframe_limits, make_law, simulate

D_SEP, HORIZON, T_FLOOR, GAIN, A_MAX = 0.6, 3.0, 0.25, 1.0, 40.0


def accel(dq: list[list[float]], dv: list[list[float]], share: float = 1.0) -> np.ndarray:
    dq_a, dv_a = np.array(dq, float), np.array(dv, float)
    return separation_accel(
        dq_a, dv_a, np.full(dq_a.shape[0], share), D_SEP, HORIZON, T_FLOOR, GAIN, A_MAX
    )


def test_cpa_of_two_courses_crossing_at_one_point() -> None:
    # i at (0, 0) flying east at 1 m/s, j at (2, -2) flying north at 1 m/s: both reach (2, 0)
    # at t = 2 s. dq = (-2, 2), dv = (1, -1): t* = -(dq.dv)/|dv|^2 = 4/2 = 2, m = 0.
    t, m = cpa(np.array([[-2.0, 2.0]]), np.array([[1.0, -1.0]]), 3.0)
    assert t[0] == pytest.approx(2.0)
    assert np.allclose(m, 0.0)
    # a 1 s horizon clips t* and leaves the relative position after 1 s: (-1, 1)
    t, m = cpa(np.array([[-2.0, 2.0]]), np.array([[1.0, -1.0]]), 1.0)
    assert t[0] == pytest.approx(1.0)
    assert np.allclose(m, [[-1.0, 1.0]])


def test_dead_head_on_both_turn_right() -> None:
    # i 2 m west of j, closing at 2 m/s along x: t* = 1 s, miss 0. The push is the right-hand
    # normal of the relative velocity, 2 (d_sep - 0) / 1^2 = 1.2 m/s^2: south for i (east-
    # bound), north for j (west-bound) -- each to its own right, so they split.
    a_i = accel([[-2.0, 0.0]], [[2.0, 0.0]])
    a_j = accel([[2.0, 0.0]], [[-2.0, 0.0]])
    assert np.allclose(a_i, [[0.0, -1.2]])
    assert np.allclose(a_j, [[0.0, 1.2]])


def test_offset_course_is_pushed_along_the_miss_and_shared() -> None:
    # miss 0.3 m north at t* = 1 s: 2 (0.6 - 0.3) / 1 = 0.6 m/s^2 north; half of it when shared
    assert np.allclose(accel([[-2.0, 0.3]], [[2.0, 0.0]]), [[0.0, 0.6]])
    assert np.allclose(accel([[-2.0, 0.3]], [[2.0, 0.0]], share=0.5), [[0.0, 0.3]])
    # the time floor: CPA in 0.1 s still counts as 0.25 s; the cap bounds it
    near = accel([[-0.2, 0.3]], [[2.0, 0.0]])
    assert near[0, 1] == pytest.approx(2.0 * 0.3 / T_FLOOR**2)
    capped = separation_accel(
        np.array([[-0.2, 0.0]]), np.array([[2.0, 0.0]]), np.ones(1), D_SEP, 3.0, 0.01, 1.0, 5.0
    )
    assert np.linalg.norm(capped) == pytest.approx(5.0)


def test_closing_speed_widens_the_wanted_miss() -> None:
    # miss 0.7 m at t* = 1 s with a 2 m/s closing speed: nothing at tau = 0; at tau = 0.1 s the
    # wanted miss is 0.6 + 0.1 * 2 = 0.8 m, so 2 (0.8 - 0.7) / 1 = 0.2 m/s^2 north
    dq, dv = np.array([[-2.0, 0.7]]), np.array([[2.0, 0.0]])
    args = (dq, dv, np.ones(1), D_SEP, HORIZON, T_FLOOR, GAIN, A_MAX)
    assert np.allclose(separation_accel(*args), 0.0)
    assert np.allclose(separation_accel(*args, 0.1), [[0.0, 0.2]])


def test_no_push_when_separating_or_missing_by_enough() -> None:
    assert np.allclose(accel([[2.0, 0.0]], [[2.0, 0.0]]), 0.0)  # moving apart
    assert np.allclose(accel([[-2.0, 0.7]], [[2.0, 0.0]]), 0.0)  # miss 0.7 >= 0.6
    assert np.allclose(accel([[-2.0, 0.0]], [[0.0, 0.0]]), 0.0)  # no relative motion


def test_bad_parameters_raise() -> None:
    with pytest.raises(ValueError, match="d_sep"):
        separation_accel(np.zeros((1, 2)), np.zeros((1, 2)), np.ones(1), 0.0, 1.0, 0.1, 1.0, 1.0)


finite = st.floats(-6.0, 6.0, allow_nan=False, allow_infinity=False)


@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        st.tuples(finite, finite, finite, finite, st.sampled_from([0.5, 1.0])),
        min_size=1,
        max_size=12,
    )
)
def test_vectorised_equals_the_plain_reference(rows: list[tuple[float, ...]]) -> None:
    a = np.array(rows, float)
    dq, dv, share = a[:, 0:2], a[:, 2:4], a[:, 4]
    tau = np.where(share < 1.0, 0.1, 0.0)  # per pair, as the law passes it
    got = separation_accel(dq, dv, share, 0.6, 1.0, 0.25, 2.0, 40.0, tau)
    want = separation_accel_ref(dq, dv, share, 0.6, 1.0, 0.25, 2.0, 40.0, tau)
    assert np.allclose(got, want, rtol=1e-9, atol=1e-9)
    assert np.isfinite(got).all()


def crossing(method: Method, sep_enabled: bool) -> float:
    """Two fixed-wings on crossing courses (no graph link, static reference): min separation.

    The leader starts at (0, 0) flying east to its slot (10, 0); the other starts at (5, -5)
    flying north to its slot (5, 5); at the start speed of 2.5 m/s both would be at (5, 0) at
    t = 2 s.
    """
    formation = Formation(
        np.zeros((2, 2)), np.array([[-5.0, 5.0], [0.0, 0.0]]), 1, np.array([10.0, 0.0])
    )
    start = StartState(
        np.array([[5.0, -5.0], [0.0, 0.0]]), np.array([math.pi / 2, 0.0]), np.array([2.5, 2.5])
    )
    prm = LawParams(sep_enabled=sep_enabled, nav_mode=NavMode.STATIC)
    sc = Scenario(("a", "b"), formation, Obstacles.none(), start, method, Plant.FW, prm)
    sc = replace(sc, duration_s=10.0)
    tr = simulate(sc)
    assert not np.isnan(tr.arrival_t).any()  # both still reach their slots
    return float(np.min(np.linalg.norm(tr.q[:, 0] - tr.q[:, 1], axis=1)))


def test_two_fixed_wings_on_a_crossing_course_keep_separation() -> None:
    with_e4 = crossing(Method.LTM_APF, True)
    without = crossing(Method.LTM_APF, False)
    assert with_e4 >= 0.5  # close to sep_d = 0.6 (the eq 10 barrier alone starts at 1.2 m)
    assert with_e4 > without + 0.1  # and E4 is what keeps it [0.62 vs 0.39]


@pytest.mark.parametrize("method", [Method.APF, Method.LTM_LITERAL])
def test_e4_stays_out_of_the_baseline_and_the_paper(method: Method) -> None:
    assert crossing(method, True) == crossing(method, False)


def law(
    method: Method, eps_a: tuple[float, float] = (-5.0, 5.0), **kw: float | bool
) -> GuidanceLaw:
    formation = Formation(np.zeros((2, 2)), np.array([eps_a, (0.0, 0.0)]), 1, np.array([10.0, 0.0]))
    prm = replace(LawParams(nav_mode=NavMode.STATIC), **kw)  # type: ignore[arg-type]
    return GuidanceLaw(formation, prm, Limits(), method, Plant.FW, 0.05)


def test_frozen_aircraft_gets_the_whole_correction_from_the_other() -> None:
    # aircraft b has arrived (at its slot (10, 0)); a flies east straight at it from 2 m, on
    # its way to its own slot (14, 0.05) beyond b (so E1 sees b on the line in both laws)
    lw = law(Method.LTM_APF, (4.0, 0.05))
    q = np.array([[8.0, 0.05], [10.0, 0.0]])
    st0 = lw.initial_state(q, 0.0)
    st0 = replace(st0, arrived=np.array([False, True]), arrival_t=np.array([np.nan, 0.0]))
    psi, v = np.array([0.0, 0.0]), np.array([2.0, 1.0])
    _, out = lw.tick(st0, q, psi, v, Obstacles.none(), 0.0)
    _, ref = law(Method.LTM_APF, (4.0, 0.05), sep_enabled=False).tick(
        st0, q, psi, v, Obstacles.none(), 0.0
    )
    push = out.u[0] - ref.u[0]
    # dq = (-2, 0.05), dv = (2, 0): t* = 1 s, miss 0.05 m north; share 1 (b does not move);
    # gain 2: 2 * 1 * 2 (0.6 - 0.05) / 1 = 2.2 m/s^2 north
    assert push == pytest.approx([0.0, 2.2], abs=1e-9)
    assert np.allclose(out.u[1], 0.0)


def test_e5_pursuit_turns_at_the_full_rate_toward_a_slot_outside_the_turn_circle() -> None:
    # reference stopped (static); a is 1.4 m south of its slot (5, 5) flying east at 1 m/s:
    # the slot lies 90 deg to the left, outside the 0.5 m left turn circle (centre (5, 4.1),
    # 0.9 m from the slot, more than R_min + r_goal/2), so pursuit asks for the full turn
    # rate v / R_min = 2 rad/s
    q = np.array([[5.0, 3.6], [0.0, -20.0]])
    psi, v = np.array([0.0, 0.0]), np.array([1.0, 1.0])
    on = law(Method.LTM_APF)
    off = law(Method.LTM_APF, capture_r_m=0.0)
    _, a = on.tick(on.initial_state(q, 0.0), q, psi, v, Obstacles.none(), 0.0)
    _, b = off.tick(off.initial_state(q, 0.0), q, psi, v, Obstacles.none(), 0.0)
    w_lim = 1.0 / Limits().r_min_m  # v / R_min at 1 m/s
    step = on._turn.steps(np.array([w_lim]), np.array([w_lim]))[0]
    assert a.setpoint.heading_rad[0] == pytest.approx(step)
    # the step holds the inner loop at the full rate for the period: beyond n_psi T / gain,
    # which flies 8 % short of it (kinematics.TurnLead)
    assert step > w_lim * on._turn.lead_s
    assert a.setpoint.heading_rad[0] > b.setpoint.heading_rad[0]


def pursuit_closest(turn: TurnLead | None, beyond_m: float, seconds: float = 8.0) -> float:
    """E5 pursuit from the edge of a slot's minimum turn circle, through vehicle_sim's loop.

    The aircraft flies east at v_min = 1 m/s from (0, 0); its left turn circle (R_min = 0.5 m)
    is centred at (0, 0.5), and the slot lies `beyond_m` north of that centre, so it is within
    reach (D22's wide test: the circle passes within r_goal of it) and pursuit turns at the
    full rate. Returns the closest approach to the slot after the first 0.5 s.
    """
    from guidance.core.formation_law import fw_command
    from vehicle_sim.world import AirframeLimits, PlantState, fw_steps

    lim, prm, T, dt = Limits(), LawParams(), 0.05, 0.01
    lead = TurnLead.build(T, lim.tau_heading_s, dt)
    goal = np.array([[0.0, 0.5 + beyond_m]])
    plant = PlantState.initial(np.zeros((1, 2)), np.zeros(1), np.ones(1))
    flags = np.zeros(1, dtype=bool)
    closest = math.inf
    for k in range(round(seconds / T)):
        to_goal = goal - plant.q
        dist = np.hypot(to_goal[:, 0], to_goal[:, 1])
        if k * T >= 0.5:
            closest = min(closest, float(dist[0]))
        c, s = np.cos(plant.psi), np.sin(plant.psi)
        heading, speed = fw_command(
            np.zeros((1, 2)), plant.q, plant.psi, plant.v, (c, s), goal, to_goal, dist,
            ~flags, True, flags, flags, flags, True, prm.capture_r_m, prm.r_goal_m, lim,
            lead if turn is None else turn, lead.lead_s,
        )  # fmt: skip
        plant = fw_steps(plant, heading, speed, plant.alt, AirframeLimits(), dt, 5)
    return closest


def test_e5_pursuit_at_the_full_rate_enters_r_goal_from_its_turn_circle() -> None:
    # the ArduPlane S6 flight that circled its slot at 0.52-0.57 m for 31 s: pursuit at the
    # full rate on the linear heading step flies a 0.544 m circle, not the 0.5 m one the reach
    # test assumes, so a slot at the centre of that circle is never within r_goal
    r_goal = LawParams().r_goal_m
    assert pursuit_closest(None, 0.044) < r_goal - 0.03  # [0.456]
    assert pursuit_closest(None, 0.0) < r_goal  # the circle itself [0.495]
    linear = linear_lead(TurnLead.build(0.05, Limits().tau_heading_s, 0.01))
    assert pursuit_closest(linear, 0.044) > r_goal + 0.03  # the orbit, for 7.5 s [0.537]


# Field 0 of bench/bench_montecarlo.py (seed 0), taken again after the E1 passage fixes of
# 2026-12-12 made field 109 (the earlier case: UAV4's side flipped while it flew round an
# obstacle whose edge had left the +-pi/2 view, asking for a turn back across its face) pass
# with or without the side rule: here, with the passage hold off, the flip is still refused
# only by the side rule (clearance 0.46 m with it, 0.09 m without).
FIELD = (
    [
        [5.9456, -0.8917], [4.4265, 10.5794], [11.638, 7.0511], [7.7123, 9.3441],
        [8.5932, 15.3932], [1.8925, 5.0249], [5.2927, 5.0924], [3.3112, 1.9614],
        [8.5253, 2.9462], [14.587, 8.0888], [6.3883, 13.152], [9.7745, 11.6706],
        [1.848, 8.7882], [-1.0181, 5.9123],
    ],
    [
        0.5619, 0.8377, 0.4202, 0.8024, 0.6302, 0.6334, 0.7152, 0.5384, 0.9653, 0.6657, 0.4038,
        0.4422, 0.4029, 0.4026,
    ],
)  # fmt: skip


def field_clearance(keep_side: bool, hold: bool = False) -> float:
    mission = Path(__file__).resolve().parents[2] / "missions" / "paper-fig8-obstacles.yaml"
    base = load_mission(mission).to_scenario()
    obstacles = Obstacles(np.array(FIELD[0]), np.array(FIELD[1]))
    # the passage hysteresis (formation_law._hold_passage) also avoids this flip, and so does
    # counting the gap straight ahead on the latched side (e1_gap_ahead): both off here (a
    # ratio no passage can meet) unless asked, so the side rule is tested by itself
    extra = {} if hold else {"e1_hold_ratio": math.inf}
    prm = replace(base.params, e1_keep_side=keep_side, e1_gap_ahead=hold, extra=extra)
    sc = replace(base, obstacles=obstacles, params=prm)
    m = compute_metrics(sc, simulate(sc))
    assert m["reached"]
    return float(m["min_clearance_m"])


def test_e1_keeps_its_side_when_the_flip_cannot_be_flown() -> None:
    kept = field_clearance(True)
    assert kept >= LawParams().m_s_m  # the limit safety distance holds [0.46]
    assert field_clearance(False) < kept  # and the side rule is what keeps it [0.09]
    assert field_clearance(True, hold=True) >= LawParams().m_s_m  # the default law [0.30]


def test_pairs_clear_judges_the_next_seconds_of_straight_flight() -> None:
    # the hand-back check: two aircraft 0.7 m apart converging at 1.4 m/s meet within the
    # second (the S1 hand-back that ended in a contact); apart, parallel or diverging, clear
    q = np.array([[0.0, 0.0], [0.7, 0.0]])
    towards = np.array([[0.7, 0.0], [-0.7, 0.0]])
    assert not pairs_clear(q, towards, 1.0, 0.6)
    assert pairs_clear(q, -towards, 1.0, 0.6)  # diverging
    assert pairs_clear(q, towards, 0.05, 0.6)  # not within this horizon (0.63 m at 0.05 s)
    parallel = np.array([[0.0, 1.0], [0.0, 1.0]])
    assert pairs_clear(q, parallel, 1.0, 0.6) and not pairs_clear(q, parallel, 1.0, 0.8)
    # the third aircraft on a collision course with the first decides it for the fleet
    q3 = np.array([[0.0, 0.0], [5.0, 0.0], [0.0, 2.0]])
    p3 = np.array([[0.0, 1.0], [0.0, 1.0], [0.0, -1.0]])
    assert not pairs_clear(q3, p3, 1.0, 0.6) and pairs_clear(q3, p3, 0.5, 0.6)
    assert pairs_clear(q[:1], towards[:1], 1.0, 0.6)


# Two station keepers of S6 over MAVLink (PX4, a recorded run: uav1 and uav5, both arrived,
# circling slots (13.5, 16.5) and (15, 15) at 1 m/s), at the tick E4 first pushed: 2.1 m
# apart and closing, a straight-line miss under sep_d, while each was turning at its full
# rate about its own slot. With E4 judging that straight line the leader was pushed into
# uav1's circle and they touched (0.145 m).
S6_KEEPERS = (
    [[14.1249, 17.0651], [12.7257, 14.9629], [11.7311, 16.3252], [12.751, 13.0886],
     [14.7897, 14.4972]],
    [-0.0987, -2.9656, 0.5732, -2.6184, 2.5577],
    [1.0008, 0.9998, 1.4396, 1.0017, 0.9964],
)  # fmt: skip


def pursue(
    q: list[list[float]], psi: list[float], goal: list[list[float]], horizon: float = 1.0
) -> float:
    qa, pa, ga = np.array(q), np.array(psi), np.array(goal)
    v = np.ones(len(psi))
    w = turn_rate_limit(v, Limits())
    i, j = np.array([0]), np.array([1])
    return float(pursuit_miss(qa, pa, v, ga, w, i, j, 0.05, horizon, 0.01)[0])


def test_pursuit_miss_is_the_straight_cpa_when_both_fly_at_their_slots() -> None:
    # slots dead ahead on crossing courses (no turn): i east from (0, 0), j north from (2, -2),
    # both through (2, 0) at t = 2 s; a slot far beyond keeps them straight. The straight-line
    # CPA over 1 s is |(-1, 1)| = 1.414 m; within 3 s they meet
    q, psi = [[0.0, 0.0], [2.0, -2.0]], [0.0, math.pi / 2]
    goal = [[50.0, 0.0], [2.0, 50.0]]
    assert pursue(q, psi, goal) == pytest.approx(math.sqrt(2.0), abs=0.01)
    assert pursue(q, psi, goal, horizon=3.0) == pytest.approx(0.0, abs=0.01)


def test_pursuit_miss_follows_the_turn_to_the_slot() -> None:
    # both fly north side by side, 1 m apart; their slots lie east and west of them (each
    # outward): the straight CPA keeps 1 m, the pursuit turns them apart
    q, psi = [[0.0, 0.0], [1.0, 0.0]], [math.pi / 2, math.pi / 2]
    apart = pursue(q, psi, [[-3.0, 0.0], [4.0, 0.0]])
    together = pursue(q, psi, [[4.0, 0.0], [-3.0, 0.0]])  # each slot on the other's side
    assert apart == pytest.approx(1.0)  # the start is the closest they come
    assert together < 0.5  # they turn into each other
    # bad steps are refused by name
    with pytest.raises(ValueError, match="pursuit_miss"):
        pursuit_miss(np.zeros((2, 2)), np.zeros(2), np.ones(2), np.zeros((2, 2)), np.ones(2),
                     np.array([0]), np.array([1]), 0.05, 1.0, 0.0)  # fmt: skip


def test_pursuit_miss_clears_the_station_keepers_that_the_straight_cpa_does_not() -> None:
    # the recorded pair half a second on (keepers_s_min, E4 as before), the tick its
    # straight-line miss first fell below sep_d with the two 1.89 m apart
    q = np.array([[14.5311, 16.8045], [14.5519, 14.9171]])
    psi, v = np.array([-1.0183, 1.6383]), np.ones(2)
    goals = np.array([[13.5, 16.5], [15.0, 15.0]])
    vel = np.c_[np.cos(psi), np.sin(psi)] * v[:, None]
    _, m = cpa((q[0] - q[1])[None], (vel[0] - vel[1])[None], 1.0)
    assert float(np.hypot(*m[0])) < LawParams().sep_d_m  # straight: E4 pushes [0.56]
    w = turn_rate_limit(v, Limits())
    i, j = np.array([0, 1]), np.array([1, 0])
    miss = pursuit_miss(q, psi, v, goals, w, i, j, 0.05 / 0.8, 1.0, 0.05)
    assert miss[0] == miss[1]  # one path per aircraft, the same for (i, j) and (j, i)
    assert miss[0] >= LawParams().sep_d_m  # along their circles they clear sep_d


def linear_lead(turn: TurnLead) -> TurnLead:
    """The heading step n_psi T / gain at every rate: the setpoint before TurnLead, whose
    pursuit at the full rate flew 8 % short of it (the recording below was flown so)."""
    inf = math.inf
    return TurnLead(turn.lead_s, turn.period_s, (inf,), (0.0,), (inf,), tuple(
        np.array([x]) for x in (inf, 0.0, inf)
    ))  # type: ignore[arg-type]  # fmt: skip


def keepers_s_min(
    monkeypatch: pytest.MonkeyPatch, judge_arcs: bool, full_rate: bool = True
) -> float:
    """Closed loop of the S6 mission's law at its target (navigation point stopped, station
    keeping as in the service) from the recorded geometry, on vehicle_sim's plant for 3 s."""
    from vehicle_sim.world import PlantState, fw_steps

    if not judge_arcs:  # E4 as before: no pair clears along its arcs
        monkeypatch.setattr(sep, "pursuit_miss", lambda *a, **k: np.zeros(a[5].size))
    mission = Path(__file__).resolve().parents[2] / "missions" / "paper-fig13-multi-obstacle.yaml"
    sc = load_mission(mission).to_scenario(navigation=NavMode.STATIC)
    air = airframe_limits(sc)
    lw = make_law(sc, air, keep_arrived=True)
    if not full_rate:
        lw._turn = linear_lead(lw._turn)
    dt = sc.physics_dt_s
    steps = round(1.0 / (sc.control_rate_hz * dt))
    q, psi, v = (np.array(a) for a in S6_KEEPERS)
    plant = PlantState.initial(q, psi, v, t=0.0)
    state = lw.initial_state(q, 0.0)
    s_min = math.inf
    for _ in range(60):
        state, out = lw.tick(state, plant.q, plant.psi, plant.v, sc.obstacles, plant.t)
        sp = out.setpoint
        plant = fw_steps(plant, sp.heading_rad, sp.speed_m_s, np.zeros(5), air, dt, steps, None)
        d = plant.q[:, None] - plant.q[None]
        s_min = min(s_min, float(np.min(np.hypot(d[..., 0], d[..., 1]) + 9.0 * np.eye(5))))
    assert bool(np.all(state.arrived))  # all five station keeping at their slots
    return s_min


def test_station_keepers_judged_along_their_arcs_keep_apart(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    assert keepers_s_min(monkeypatch, True) >= LawParams().sep_d_m  # [0.82]
    # either mend alone keeps them apart: the arcs judged, or the circles flown at the rate
    # pursuit_miss assumes (once patched in, the straight-line E4 stays for the rest)
    assert keepers_s_min(monkeypatch, True, full_rate=False) >= LawParams().sep_d_m  # [0.82]
    assert keepers_s_min(monkeypatch, False) > 0.2  # [0.67]
    # as recorded (E4 on the straight line, pursuit 8 % short of the full rate): the contact
    assert keepers_s_min(monkeypatch, False, full_rate=False) < 0.2  # d_coll [0.145]


# ---- loiter entries at the hand-back ------------------------------------------------------


def sim_loiter_min_distance(
    q: np.ndarray, psi: np.ndarray, v: np.ndarray, centre: np.ndarray, r: float, horizon_s: float
) -> float:
    """vehicle_sim's own LOITER (its guidance table and plant), every physics step."""
    from vehicle_sim.autopilot import GuidanceTable, Kind, guidance_commands
    from vehicle_sim.world import PlantState, fw_steps

    sc = load_mission(Path(__file__).parents[2] / "missions" / "paper-fig8-obstacles.yaml")
    lim = airframe_limits(sc.to_scenario())
    n = q.shape[0]
    table = GuidanceTable.create(n)
    table.kind[:] = int(Kind.LOITER)
    table.point[:] = centre
    table.radius[:] = r
    table.speed[:] = v
    ps = PlantState.initial(q, psi, v)
    best = math.inf
    for _ in range(round(horizon_s / 0.01)):
        h, spd, alt, active = guidance_commands(table, ps, lim)
        ps = fw_steps(ps, h, spd, alt, lim, 0.01, 1, active)
        d = np.hypot(*(ps.q[:, None, :] - ps.q[None, :, :]).transpose(2, 0, 1)) + 9 * np.eye(n)
        best = min(best, float(d.min()))
    return best


def entry_miss(q: np.ndarray, psi: np.ndarray, v: np.ndarray, centre: np.ndarray) -> float:
    lim = Limits()
    return sep.loiter_entry_miss(q, psi, v, centre, 0.75, turn_rate_limit(v, lim), 0.05, 3.0, 0.05)


def test_loiter_entries_that_cross_are_caught_and_parallel_ones_pass() -> None:
    v = np.array([1.0, 1.0])
    up = np.array([math.pi / 2, math.pi / 2])
    q = np.array([[0.0, 0.0], [1.5, 0.0]])
    # each one's circle lies beyond the other: both turn across the other's way
    crossing = np.array([[3.6, 0.0], [-2.1, 0.0]])
    # circles ahead-right of each (clockwise entry continues the present motion), 2.1 m apart
    parallel = np.array([[0.75, 2.0], [2.25 + 0.6, 2.0]])
    m_cross = entry_miss(q, up, v, crossing)
    m_par = entry_miss(q, up, v, parallel)
    assert m_cross < 0.3 < 0.6 < m_par
    # a lone aircraft meets nobody
    assert entry_miss(q[:1], up[:1], v[:1], crossing[:1]) == math.inf


@settings(max_examples=25, deadline=None)
@given(
    st.lists(st.floats(-math.pi, math.pi), min_size=3, max_size=3),
    st.floats(0.0, 2.0 * math.pi),
    st.floats(1.0, 2.5),
)
def test_loiter_entry_model_flies_what_the_simulator_flies(
    headings: list[float], shift_dir: float, speed: float
) -> None:
    """Station keepers 1.5 m apart at any headings, their circles spread and shifted as the
    service's hand-back does: the model's least distance is the simulator's within 0.05 m."""
    q = np.array([[0.0, 0.0], [1.5, 0.0], [0.75, 1.3]])
    centre = 1.4 * (q - q.mean(axis=0)) + q.mean(axis=0)
    centre = centre + 2.1 * np.array([math.cos(shift_dir), math.sin(shift_dir)])
    psi = np.array(headings)
    v = np.full(3, speed)
    got = entry_miss(q, psi, v, centre)
    want = sim_loiter_min_distance(q, psi, v, centre, 0.75, 3.0)
    assert abs(got - want) < 0.05, (got, want)


def _trail(
    q: list[list[float]],
    psi: list[float],
    v: list[float],
    pick: list[list[int]],
    episode: list[bool],
    d_trail: float = 1.5,
    capped: list[bool] | None = None,
) -> np.ndarray:
    """sep.trail_speed_cap over every ordered pair of the aircraft given (all may be capped)."""
    qa = np.array(q, float)
    n = qa.shape[0]
    ii, jj = (a.ravel() for a in np.meshgrid(np.arange(n), np.arange(n), indexing="ij"))
    keep = ii != jj
    ii, jj = ii[keep], jj[keep]
    return sep.trail_speed_cap(
        qa[ii] - qa[jj], ii, jj, np.array(psi, float), np.array(v, float),
        np.array(pick, dtype=np.intp), np.array(episode, dtype=bool),
        np.ones(n, dtype=bool) if capped is None else np.array(capped, dtype=bool), d_trail, 1.0,
    )  # fmt: skip


def test_in_trail_behind_another_in_a_gap_whose_wall_both_hold_flies_no_faster() -> None:
    # aircraft 0 flies east at 3 m/s, 1 m behind aircraft 1 (1.5 m/s); 0 holds the gap of
    # obstacles 0 and 1, 1 the gap of obstacles 1 and 3 (beyond it, sharing the wall 1)
    q, psi, pick, ep = [[0.0, 0.0], [1.0, 0.1]], [0.0, 0.0], [[0, 0, 1], [0, 3, 1]], [True, True]
    cap = _trail(q, psi, [3.0, 1.5], pick, ep)
    assert cap[0] == 1.5
    assert cap[1] == np.inf  # the one ahead is not held back by the one behind
    # never below v_min (1 m/s): the one ahead at 0.6 m/s caps it at 1.0
    assert _trail(q, psi, [3.0, 0.6], pick, ep)[0] == 1.0
    # of two ahead, the slower
    cap3 = _trail(
        [[0.0, 0.0], [1.0, 0.1], [0.8, -0.3]], [0.0, 0.0, 0.0], [3.0, 1.5, 1.2],
        [[0, 0, 1], [0, 1, 0], [0, 0, 2]], [True, True, True],
    )  # fmt: skip
    assert cap3[0] == 1.2
    # one the caller does not let be held back (the law: its leader) is not
    assert _trail(q, psi, [3.0, 1.5], pick, ep, capped=[False, True])[0] == np.inf


@pytest.mark.parametrize(
    ("q1", "pick1", "episode1", "d_trail", "why"),
    [
        ([1.0, 0.1], [0, 4, 5], True, 1.5, "no wall in common"),
        ([1.0, 0.1], [1, -1, 1], True, 1.5, "an open sector, not a gap"),
        ([1.0, 0.1], [0, 1, 3], False, 1.5, "not in an E1 episode"),
        ([1.6, 0.0], [0, 1, 3], True, 1.5, "beyond d_trail"),
        ([0.5, 1.0], [0, 1, 3], True, 1.5, "abeam: 63 deg off the heading"),
        ([-1.0, 0.0], [0, 1, 3], True, 1.5, "behind"),
        ([1.0, 0.1], [0, 1, 3], True, 0.0, "the rule off"),
    ],
)
def test_in_trail_caps_nothing_outside_its_case(
    q1: list[float], pick1: list[int], episode1: bool, d_trail: float, why: str
) -> None:
    cap = _trail([[0.0, 0.0], q1], [0.0, 0.0], [3.0, 1.5], [[0, 0, 1], pick1], [True, episode1],
                 d_trail)  # fmt: skip
    assert cap[0] == np.inf, why


def test_the_law_holds_a_follower_behind_another_in_a_gap_and_never_the_leader(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # S6 without noise: four aircraft take row 1's left gap. Every cap the law asks for is
    # flown (the commanded speed is at most the cap), some follower is held back below the
    # speed it would have been sent, and the leader never is
    sc = load_mission(Path(__file__).resolve().parents[2] / "missions" /
                      "paper-fig13-multi-obstacle.yaml").to_scenario()  # fmt: skip
    caps: list[np.ndarray] = []
    real_cap = sep.trail_speed_cap
    real_tick = GuidanceLaw.tick
    flown: list[tuple[np.ndarray, np.ndarray]] = []

    def spy_cap(*args: object) -> np.ndarray:
        cap = real_cap(*args)  # type: ignore[arg-type]
        caps.append(cap.copy())
        return cap

    def spy_tick(self: GuidanceLaw, *args: object, **kw: object) -> object:
        before = len(caps)
        state, out = real_tick(self, *args, **kw)  # type: ignore[arg-type]
        if len(caps) > before:
            flown.append((caps[-1], np.array(out.setpoint.speed_m_s)))
        return state, out

    monkeypatch.setattr(sep, "trail_speed_cap", spy_cap)
    monkeypatch.setattr(GuidanceLaw, "tick", spy_tick)
    m = compute_metrics(sc, simulate(sc))
    assert m["reached"] and not m["collisions"], m["collisions"]
    held = [(cap, speed) for cap, speed in flown if np.any(np.isfinite(cap))]
    assert len(held) >= 5, len(held)
    leader = sc.formation.leader
    assert all(cap[leader] == np.inf for cap, _ in flown)
    for cap, speed in held:
        assert np.all(speed <= cap + 1e-12), (cap, speed)
    # and the rule changes the flight: off, the speeds flown are others
    off = replace(sc, params=replace(sc.params, sep_trail_m=0.0))
    monkeypatch.setattr(GuidanceLaw, "tick", real_tick)
    assert not np.array_equal(simulate(off).q, simulate(sc).q)
