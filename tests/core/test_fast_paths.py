"""The plain-float fast paths for small fleets give the vectorised results bit for bit.

At N = 5 a numpy call's overhead, not arithmetic, is the cost of a tick, so the LTM, the E1
look-ahead, the E1 candidates and the Situation-3 selection have plain-float versions used
below SMALL_PAIR_LIMIT pairs, and so do the law's FW setpoints (fw_command), obstacle
repulsion, E1 episodes / passage hold / sub-goal steering, _choose's masks, the weights
table and the stall history below their small-fleet limits (formation_law._SMALL_FLEET_N,
light_transmission.SMALL_ELEMENTWISE_N, escape._SMALL_N); the vectorised versions (used
above them) are the reference here: on random inputs (and, for the first four, on every
state along the S1 mission) all outputs must be equal, bit for bit.
vehicle_sim.world's fw_steps (k steps in one call) and contacts are checked against k
fw_step calls and a plain double loop.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from guidance.core import avoidance_strategy as avs
from guidance.core import formation_law as fl
from guidance.core import light_transmission as lt
from guidance.core.kinematics import TurnLead
from vehicle_sim.world import AirframeLimits, ObstacleField, PlantState, contacts, fw_step, fw_steps

CAND_FIELDS = (
    "aircraft", "kind", "direction", "p", "subgoal", "admissible", "width", "bounds", "edge",
)  # fmt: skip
LTM_FIELDS = ("p", "free_angle", "delta_r", "n_detected", "collided")
SECTOR_FIELDS = ("angle", "a", "b", "start", "n_detected")


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    return a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b)


@pytest.fixture
def vectorised(monkeypatch: pytest.MonkeyPatch) -> None:
    """Force the public functions onto their vectorised paths."""
    monkeypatch.setattr(lt, "SMALL_PAIR_LIMIT", -1)
    monkeypatch.setattr(avs, "SMALL_PAIR_LIMIT", -1)


def _field(rng: np.random.Generator, trial: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    n, m = int(rng.integers(1, 7)), int(rng.integers(1, 10))
    span = float(rng.choice([3.0, 5.0, 9.0]))
    q = rng.uniform(-span, span, (n, 2))
    centre = rng.uniform(-span, span, (m, 2))
    if trial % 6 == 0 and m > 1:
        centre[1] = centre[0]  # a duplicated obstacle: a = b cases, zero-width gaps
    if trial % 7 == 0:
        q[0] = centre[0]  # an aircraft at an obstacle centre
    return q, centre, rng.uniform(0.2, 1.6, m)


def _pairs(rng: np.random.Generator, trial: int, q: np.ndarray, centre: np.ndarray) -> lt.Pairs:
    pairs = lt.near_pairs(q, centre, 5.0)
    if trial % 3 == 0 and pairs.k > 1:  # E1's pair lists (frozen aircraft appended) are unsorted
        perm = rng.permutation(pairs.k)
        pairs = lt.Pairs(pairs.i[perm], pairs.o[perm], pairs.d[perm], pairs.z[perm])
    return pairs


def test_small_ltm_equals_vectorised_on_random_fields() -> None:
    rng = np.random.default_rng(7)
    detected = 0
    for trial in range(1500):
        q, centre, d_lim = _field(rng, trial)
        heading = rng.uniform(-4.0, 4.0, q.shape[0])
        pairs = _pairs(rng, trial, q, centre)
        detected += int(pairs.k >= 2)
        for normalize in (True, False):
            ref = lt._ltm_vectorised(q, heading, pairs, centre, d_lim, 0.45, 5.0, normalize)
            got = lt._ltm_small(q, heading, pairs, centre, d_lim, 0.45, 5.0, normalize)
            for f in LTM_FIELDS:
                assert _same(getattr(ref, f), getattr(got, f)), (trial, f)
            for f in SECTOR_FIELDS:
                assert _same(getattr(ref.sector, f), getattr(got.sector, f)), (trial, f)
    assert detected > 500  # the cases exercise the merging, not only n' = 0 or 1


def _assert_rows_are_the_arrays(cand: avs.Candidates, trial: int) -> None:
    """The small path's list rows hold what its arrays hold (the consumers read either)."""
    if cand.rows is None:  # no interval in the FOV: the shared empty instance, read-only
        assert cand is avs._NO_CANDIDATES and not cand.subgoal.flags.writeable
        return
    for f in ("aircraft", "kind", "direction", "p", "subgoal", "admissible", "bounds", "edge"):
        rows = [list(x) if isinstance(x, tuple) else x for x in getattr(cand.rows, f)]
        assert rows == getattr(cand, f).tolist(), (trial, f)
        assert [type(x) for x in rows] == [type(x) for x in getattr(cand, f).tolist()]


@pytest.mark.parametrize("loop_limit", [16, 0])  # 0: every dead end by the culled search
def test_small_e1_equals_vectorised_on_random_fields(
    vectorised: None, loop_limit: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(avs, "_DEAD_END_LOOP_LIMIT", loop_limit)
    rng = np.random.default_rng(11 + loop_limit)
    gap_rows = admitted = chosen = 0
    for trial in range(1000):
        q, centre, d_lim = _field(rng, trial)
        n = q.shape[0]
        r_av = d_lim + 0.25
        psi_ref = rng.uniform(-4.0, 4.0, n)
        if trial % 8 == 0:
            psi_ref = np.round(psi_ref * 4.0) / 4.0
        heading = psi_ref + rng.normal(0.0, 1.0, n)
        goal = rng.uniform(-8.0, 8.0, (n, 2))
        if trial % 4 == 0:
            goal[0] = centre[0]  # a goal inside an avoidance disc
        rows = rng.random(n) < 0.8
        pairs = _pairs(rng, trial, q, centre)
        assert _same(
            avs.look_ahead_blocked(q, goal, pairs, centre, r_av, 5.0),
            avs._look_ahead_blocked_small(q, goal, pairs, centre, r_av, 5.0),
        )
        fov = 0.5 * math.pi if trial % 2 else math.pi
        r_min = float(rng.choice([0.5, 1.0, 2.0]))
        args = (q, psi_ref, rows, pairs, centre, d_lim, r_av, fov, 0.45, 5.0, r_min, 2.0, 0.5)
        ref = avs.candidates(*args)
        got = avs._candidates_small(*args)
        for f in CAND_FIELDS:
            assert _same(getattr(ref, f), getattr(got, f)), (trial, f)
        _assert_rows_are_the_arrays(got, trial)
        side = rng.integers(-1, 2, n).astype(np.intp)
        tie = float(rng.choice([0.0, 0.02, 0.3]))
        sel_ref = avs.select(ref, n, heading, psi_ref, side, tie)
        sel_got = avs._select_small(ref, n, heading, psi_ref, side, tie)
        assert _same(sel_ref[0], sel_got[0]) and _same(sel_ref[1], sel_got[1]), trial
        gap_rows += int(np.sum(ref.kind == avs.KIND_GAP))
        admitted += int(np.sum(ref.admissible & (ref.kind == avs.KIND_GAP)))
        chosen += int(np.sum(sel_ref[0] >= 0))
    assert gap_rows > 400 and admitted > 80 and chosen > 400


def test_fast_paths_equal_vectorised_along_the_s1_mission(monkeypatch: pytest.MonkeyPatch) -> None:
    from guidance.core.params import Method
    from guidance.mission import load_mission
    from guidance.simulate import simulate

    calls = {"ltm": 0, "cand": 0, "look": 0, "select": 0}
    fast_ltm, fast_look = lt.light_transmission, avs.look_ahead_blocked
    fast_cand, fast_select = avs.candidates, avs.select

    def vec(fn, *a, **k):
        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(lt, "SMALL_PAIR_LIMIT", -1)
            mp.setattr(avs, "SMALL_PAIR_LIMIT", -1)
            mp.setattr(avs, "SMALL_AIRCRAFT_LIMIT", -1)
            return fn(*a, **k)

    def ltm(*a):
        got, ref = fast_ltm(*a), vec(fast_ltm, *a)
        assert all(_same(getattr(ref, f), getattr(got, f)) for f in LTM_FIELDS)
        calls["ltm"] += 1
        return got

    def look(*a):
        got, ref = fast_look(*a), vec(fast_look, *a)
        assert _same(ref, got)
        calls["look"] += 1
        return got

    def cand(*a):
        got, ref = fast_cand(*a), vec(fast_cand, *a)
        assert all(_same(getattr(ref, f), getattr(got, f)) for f in CAND_FIELDS)
        calls["cand"] += 1
        return got

    def select(*a):
        got, ref = fast_select(*a), vec(fast_select, *a)
        assert _same(ref[0], got[0]) and _same(ref[1], got[1])
        calls["select"] += 1
        return got

    fast_rows, fast_select_rows = avs.candidate_rows, avs.select_rows

    def rows(*a):  # the law's small E1 path: the rows, against the vectorised candidates
        ql, pr, rl = a[:3]  # lists: q, psi_ref, rows
        arrays = (np.array(ql).reshape(-1, 2), np.array(pr), np.array(rl, dtype=bool))
        got, ref = fast_rows(*a), vec(fast_cand, *arrays, *a[3:])
        assert all(_same(getattr(ref, f), getattr(got.candidates(), f)) for f in CAND_FIELDS)
        calls["cand"] += 1
        return got

    def select_rows(cr, n, hl, pr, sl, tie, gap_ahead=True):
        got = fast_select_rows(cr, n, hl, pr, sl, tie, gap_ahead)
        ref = vec(
            fast_select, cr.candidates(), n, np.array(hl), np.array(pr),
            np.array(sl, dtype=np.intp), tie, gap_ahead,
        )  # fmt: skip
        assert ref[0].tolist() == got[0] and ref[1].tolist() == got[1]
        calls["select"] += 1
        return got

    monkeypatch.setattr(fl, "light_transmission", ltm)
    monkeypatch.setattr(avs, "look_ahead_blocked", look)
    monkeypatch.setattr(avs, "candidates", cand)
    monkeypatch.setattr(avs, "select", select)
    monkeypatch.setattr(avs, "candidate_rows", rows)
    monkeypatch.setattr(avs, "select_rows", select_rows)
    mission = load_mission("missions/paper-fig8-obstacles.yaml")
    traj = simulate(mission.to_scenario(method=Method.LTM_APF))
    assert np.all(np.isfinite(traj.arrival_t))
    assert calls["ltm"] == traj.t.shape[0] and min(calls.values()) > 50


def _fw_ref(state: PlantState, h: np.ndarray, sp: np.ndarray, alt: np.ndarray, lim, dt: float):
    """One fw_step per aircraft in plain floats (the formula of vehicle_sim.world.fw_step)."""
    rows = []
    for i in range(state.n):
        psi, v, a = float(state.psi[i]), float(state.v[i]), float(state.alt[i])
        turn = math.pi - ((math.pi - (h[i] - psi)) % (2.0 * math.pi))
        vs = max(v, 1e-9)
        w = min(min(lim.w_max_rad_s, vs / lim.r_min_m), lim.n_max_m_s2 / vs)
        omega = min(max(turn / max(lim.tau_heading_s, dt), -w), w)
        target = min(max(sp[i], lim.v_min_m_s), lim.v_max_m_s)
        acc = min(max((target - v) / max(lim.tau_speed_s, dt), -lim.a_t_max_m_s2), lim.a_t_max_m_s2)
        v = min(max(v + acc * dt, lim.v_min_m_s), lim.v_max_m_s)
        psi = math.pi - ((math.pi - (psi + omega * dt)) % (2.0 * math.pi))
        climb = (alt[i] - a) / max(lim.tau_alt_s, dt)
        climb = min(max(climb, -lim.climb_max_m_s), lim.climb_max_m_s)
        x = state.q[i, 0] + v * math.cos(psi) * dt
        y = state.q[i, 1] + v * math.sin(psi) * dt
        rows.append((x, y, psi, v, a + climb * dt))
    return np.array(rows)


def test_fw_steps_equal_repeated_fw_step_and_the_plain_formula() -> None:
    rng = np.random.default_rng(1)
    lim = AirframeLimits()
    for trial in range(300):
        n = int(rng.integers(1, 30))
        st = PlantState.initial(
            rng.uniform(-20, 20, (n, 2)), rng.uniform(-4, 4, n), rng.uniform(0, 8, n),
            rng.uniform(0, 60, n), t=float(rng.uniform(0, 10)),
        )  # fmt: skip
        h, sp, al = rng.uniform(-7, 7, n), rng.uniform(-1, 9, n), rng.uniform(0, 80, n)
        active = None if trial % 3 == 0 else rng.random(n) < 0.7
        dt = float(rng.choice([0.01, 0.005, 0.1]))
        steps = int(rng.integers(1, 7))
        ref = st
        for _ in range(steps):
            ref = fw_step(ref, h, sp, al, lim, dt, active=active)
        got = fw_steps(st, h, sp, al, lim, dt, steps, active=active)
        assert got.t == ref.t
        for f in ("q", "psi", "v", "alt", "p"):
            assert _same(getattr(ref, f), getattr(got, f)), (trial, f)
        one = fw_step(st, h, sp, al, lim, dt)
        plain = _fw_ref(st, h, sp, al, lim, dt)
        got1 = np.column_stack((one.q, one.psi, one.v, one.alt))
        assert np.allclose(got1, plain, rtol=0.0, atol=1e-12), trial
    with pytest.raises(ValueError, match="steps"):
        fw_steps(st, h, sp, al, lim, 0.01, 0)


def test_contacts_equal_a_plain_double_loop() -> None:
    rng = np.random.default_rng(2)
    for _ in range(300):
        n, m = int(rng.integers(0, 25)), int(rng.integers(0, 12))
        q = rng.uniform(-10, 10, (n, 2))
        field = ObstacleField(rng.uniform(-10, 10, (m, 2)), rng.uniform(0.3, 5.0, m))
        c = contacts(q, field, 3.0)
        obs = [
            (i, o)
            for i in range(n)
            for o in range(m)
            if math.dist(q[i], field.centre[o]) < field.radius[o]
        ]
        near = [(i, j) for i in range(n) for j in range(i + 1, n) if math.dist(q[i], q[j]) < 3.0]
        assert c.obstacle.dtype == np.intp and c.aircraft.dtype == np.intp
        assert c.obstacle.shape[1] == 2 and c.aircraft.shape[1] == 2
        assert sorted(map(tuple, c.obstacle.tolist())) == obs
        assert c.aircraft.tolist() == [list(x) for x in near]


def test_contact_gate_equals_a_plain_double_loop() -> None:
    from guidance.simulate import _could_touch

    rng = np.random.default_rng(5)
    hits = 0
    for _ in range(400):
        n, m = int(rng.integers(1, 9)), int(rng.integers(0, 6))
        field = ObstacleField(rng.uniform(-5, 5, (m, 2)), rng.uniform(0.2, 2.0, m))
        q = rng.uniform(-5, 5, (n, 2))
        reach = float(rng.uniform(0.0, 1.5))
        plain = any(
            math.dist(q[i], field.centre[o]) < field.radius[o] + 0.5 * reach
            for i in range(n)
            for o in range(m)
        ) or any(math.dist(q[i], q[j]) < 0.2 + reach for i in range(n) for j in range(i + 1, n))
        assert _could_touch(q, field, 0.2, reach) == plain
        hits += plain
    assert 50 < hits < 350


def test_small_inter_pairs_equal_the_dense_search(monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(11)
    for trial in range(300):
        n = int(rng.integers(0, 9))
        q = rng.uniform(-3.0, 3.0, (n, 2))
        if trial % 5 == 0 and n > 1:
            q[1] = q[0]  # coincident aircraft
        present = rng.random(n) < 0.8
        reach = float(rng.choice([0.5, 1.2, 2.0, 4.0]))
        small = fl._inter_pairs(q, present, reach)
        with monkeypatch.context() as mp:
            mp.setattr(fl, "_SMALL_PAIRS_N", -1)
            dense = fl._inter_pairs(q, present, reach)
        assert _same(small[0], dense[0]) and _same(small[1], dense[1]), trial


def test_unreachable_by_turning_with_given_cos_sin_is_the_same() -> None:
    from guidance.core.params import Limits

    rng = np.random.default_rng(3)
    q = rng.uniform(-2.0, 2.0, (200, 2))
    goal = q + rng.uniform(-1.0, 1.0, (200, 2))
    psi = rng.uniform(-math.pi, math.pi, 200)
    v = rng.uniform(1.0, 7.0, 200)
    own = fl.unreachable_by_turning(q, psi, v, goal, Limits())
    given = fl.unreachable_by_turning(q, psi, v, goal, Limits(), (np.cos(psi), np.sin(psi)))
    assert _same(own, given) and own.any() and not own.all()


def test_tick_outputs_carry_every_dataclass_field() -> None:
    """The tick builds its results without __init__ (fl._build): no field may be missing."""
    import dataclasses

    from guidance.core.params import LawParams, Limits, Method, Plant
    from guidance.core.scenario import Formation, Obstacles

    adj = np.zeros((3, 3))
    adj[1:, 0] = 1.0
    eps = np.array([[0.0, 0.0], [-1.5, 1.5], [-1.5, -1.5]])
    law = fl.GuidanceLaw(
        Formation(adj, eps, 0, np.array([20.0, 0.0])),
        LawParams(),
        Limits(),
        Method.LTM_APF,
        Plant.FW,
        0.05,
    )
    q = np.array([[0.0, 0.0], [-1.0, 1.0], [-1.0, -1.0]])
    state = law.initial_state(q, 0.0)
    obstacles = Obstacles(np.array([[4.0, 0.3]]), np.array([0.8]))
    state, out = law.tick(state, q, np.zeros(3), np.full(3, 2.5), obstacles, 0.0)
    for obj in (state, out, out.diagnostics):
        names = {f.name for f in dataclasses.fields(obj)}  # type: ignore[arg-type]
        assert set(vars(obj)) == names, type(obj).__name__
    rebuilt = fl.LawState(**{k: getattr(state, k) for k in vars(state)})
    assert vars(rebuilt).keys() == vars(state).keys()
    with pytest.raises(dataclasses.FrozenInstanceError):
        state.t = 1.0  # type: ignore[misc]


def test_unit_normals_fast_case_equals_the_guarded_formula() -> None:
    from guidance.core.potential_fields import unit_normals

    rng = np.random.default_rng(5)
    d = rng.uniform(-2.0, 2.0, (50, 2))
    z = np.sqrt(d[:, 0] ** 2 + d[:, 1] ** 2)
    guarded = np.where((z > 0.0)[:, None], d / np.where(z > 0.0, z, 1.0)[:, None], 0.0)
    assert _same(unit_normals(d, z), guarded)
    d[3], z[3] = 0.0, 0.0  # an aircraft at a centre: that row is 0, the others unchanged
    got = unit_normals(d, z)
    assert np.array_equal(got[3], [0.0, 0.0]) and _same(
        np.delete(got, 3, 0), np.delete(guarded, 3, 0)
    )


def test_bump_without_pairs_on_the_cosine_equals_the_full_formula() -> None:
    from guidance.core.potential_fields import bump

    def full(z: np.ndarray, d_lim: float, rho: float) -> np.ndarray:
        sr = (z - d_lim) / rho
        mid = 0.5 * (1.0 + np.cos(math.pi * (sr - 0.5) / 0.5))
        return np.where(sr < 0.5, 1.0, np.where(sr <= 1.0, mid, 0.0))

    rng = np.random.default_rng(9)
    for lo, hi in ((0.0, 1.1), (0.0, 1.3), (1.5, 4.0), (0.0, 4.0)):  # below, above, both sides
        z = rng.uniform(lo, hi, 40)
        for arr in (z, z[(z - 0.8) / 0.6 < 0.5], z[(z - 0.8) / 0.6 > 1.0]):
            assert _same(bump(arr, 0.8, 0.6), full(arr, 0.8, 0.6))


def _bits(a: np.ndarray) -> bytes:
    """The exact bytes (so -0.0 != 0.0 and NaN == NaN), with dtype and shape."""
    return a.dtype.str.encode() + str(a.shape).encode() + a.tobytes()


def turn_lead(rng: np.random.Generator) -> TurnLead:
    """A heading loop of random period, time constant and inner step (or a continuous one)."""
    period = float(rng.choice([0.02, 0.05, 0.1]))
    inner = [None, period, period / 5.0, period / 3.0][int(rng.integers(4))]
    return TurnLead.build(period, float(rng.uniform(0.005, 0.2)), inner)


def test_small_fw_command_equals_vectorised_on_random_states(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from guidance.core.params import Limits

    lim = Limits()
    rng = np.random.default_rng(13)
    straight = pursued = held = 0
    for trial in range(1500):
        n = int(rng.integers(1, fl._SMALL_FLEET_N + 1))
        q = rng.uniform(-5.0, 5.0, (n, 2))
        goals = q + rng.uniform(-1.5, 1.5, (n, 2)) * float(rng.choice([0.2, 1.0, 3.0]))
        to_goal = goals - q
        dist_goal = np.sqrt(to_goal[:, 0] ** 2 + to_goal[:, 1] ** 2)
        psi = rng.uniform(-4.0, 4.0, n)
        if trial % 5 == 0:
            psi[0] = float(rng.choice([math.pi, -math.pi, 0.0, 2.0 * math.pi]))
        v = rng.uniform(0.0, 8.0, n)
        if trial % 4 == 0:  # on the clamps: v_min, v_max, 0
            v[rng.random(n) < 0.5] = float(rng.choice([lim.v_min_m_s, lim.v_max_m_s, 0.0]))
        u = rng.normal(0.0, float(rng.choice([0.5, 5.0, 200.0])), (n, 2))
        if trial % 6 == 0:
            u[0] = 0.0
        ctrl = rng.random(n) < 0.85
        flags = [rng.random(n) < x for x in (0.2, 0.2, 0.2)]  # episode, repelled, separating
        args = (
            u, q, psi, v, (np.cos(psi), np.sin(psi)), goals, to_goal, dist_goal, ctrl,
            bool(ctrl.all()), *flags, bool(rng.random() < 0.8),
            float(rng.choice([0.0, 1.5, 4.0])), float(rng.choice([0.0, 0.0, 0.5, 2.0])), lim,
            turn_lead(rng), float(rng.uniform(0.03, 0.2)),
        )  # fmt: skip
        got = fl.fw_command(*args)
        with monkeypatch.context() as mp:
            mp.setattr(fl, "_SMALL_FLEET_N", -1)
            ref = fl.fw_command(*args)
        for a, b in zip(ref, got, strict=True):
            assert _bits(a) == _bits(b), trial
        # which branches ran (the capture's straight flight, E5's pursuit, held aircraft)
        v_eff = np.clip(v, lim.v_min_m_s, lim.v_max_m_s)
        unreach = fl.unreachable_by_turning(q, psi, v_eff, goals, lim)
        free = ctrl & ~flags[0] & ~flags[1]
        straight += int(args[13] and np.any(free & unreach))
        pursued += int(args[13] and args[14] > 0 and np.any(free & ~unreach & ~flags[2]))
        held += int(not ctrl.all())
    assert straight > 200 and pursued > 300 and held > 300


def _repulsion_case(rng: np.random.Generator, trial: int) -> tuple[Any, ...]:
    """obstacle_repulsion's arguments on a random field (NR modes, gap rows, goals in domains)."""
    from guidance.core.params import LawParams

    prm = LawParams()
    q, centre, d_lim = _field(rng, trial)
    n, m = q.shape[0], centre.shape[0]
    pairs = _pairs(rng, trial, q, centre)
    goals = rng.uniform(-6.0, 6.0, (n, 2))
    if trial % 2 == 0:  # goals inside an obstacle's repulsion domain (E3's NR condition)
        ang = rng.uniform(-math.pi, math.pi, n)
        o = rng.integers(0, m, n)
        r = d_lim[o] + rng.uniform(0.0, 1.2 * prm.rho0_m, n)
        goals = centre[o] + r[:, None] * np.column_stack((np.cos(ang), np.sin(ang)))
    to_goal = goals - q
    dist_goal = np.sqrt(to_goal[:, 0] ** 2 + to_goal[:, 1] ** 2)
    mode = rng.integers(0, 3, n).astype(np.intp) if trial % 3 else None
    gap_bounds = rng.integers(-1, m, (n, 2)).astype(np.intp) if trial % 4 else None
    subgoal = q + rng.uniform(-3.0, 3.0, (n, 2))
    p = rng.normal(0.0, 2.0, (n, 2))
    p_nav = rng.normal(0.0, 2.0, (n, 2)) if trial % 5 else np.zeros((n, 2))
    w2 = rng.uniform(1.0, 5.0, n)
    return (pairs, centre, d_lim, w2, p, p_nav, mode, goals, to_goal, dist_goal, gap_bounds,
            subgoal, q, prm)  # fmt: skip


def test_small_obstacle_repulsion_equals_vectorised_on_random_fields(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    rng = np.random.default_rng(17)
    domain = cosine = projected = 0
    for trial in range(2000):
        args = _repulsion_case(rng, trial)
        got = fl.obstacle_repulsion(*args)
        with monkeypatch.context() as mp:
            mp.setattr(fl, "_SMALL_FLEET_N", -1)
            ref = fl.obstacle_repulsion(*args)
        assert _bits(ref[0]) == _bits(got[0]) and _bits(ref[1]) == _bits(got[1]), trial
        pairs, d_lim, prm, mode = args[0], args[2], args[13], args[6]
        s_r = (pairs.z - d_lim[pairs.o]) / prm.rho0_m
        domain += int(np.any(s_r <= 1.0))
        cosine += int(np.any((s_r >= 0.5) & (s_r <= 1.0)))
        projected += int(mode is not None and np.any(mode[pairs.i] == 2))
    assert domain > 800 and cosine > 400 and projected > 300


def _random_choice(rng: np.random.Generator, cand: avs.Candidates, n: int) -> np.ndarray:
    """Per aircraft a random candidate row of its own (or -1)."""
    out = np.full(n, -1, dtype=np.intp)
    for i in range(n):
        rows = np.flatnonzero(cand.aircraft == i)
        if rows.size and rng.random() < 0.85:
            out[i] = rng.choice(rows)
    return out


def test_small_hold_passage_equals_vectorised_on_random_candidates(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from guidance.core.params import LawParams

    prm = LawParams()
    rng = np.random.default_rng(23)
    kept = switched = 0
    for trial in range(1500):
        q, centre, d_lim = _field(rng, trial)
        n = q.shape[0]
        psi_ref = rng.uniform(-4.0, 4.0, n)
        pairs = _pairs(rng, trial, q, centre)
        fov = 0.5 * math.pi if trial % 2 else math.pi
        cand = avs.candidates(
            q, psi_ref, rng.random(n) < 0.9, pairs, centre, d_lim, d_lim + 0.25, fov,
            0.45, 5.0, 0.5, 2.0, 0.5,
        )  # fmt: skip
        side = rng.integers(-1, 2, n).astype(np.intp)
        none = np.full((n, 3), -1, dtype=np.intp)
        with monkeypatch.context() as mp:  # last tick's passages: the vectorised identities
            mp.setattr(fl, "_SMALL_FLEET_N", -1)
            _, held = fl._hold_passage(
                cand, _random_choice(rng, cand, n), psi_ref, side, np.zeros(n, bool), none, prm
            )
        held[rng.random(n) < 0.15] = -1
        chosen = _random_choice(rng, cand, n)
        going_on = rng.random(n) < 0.8
        args = (cand, chosen, psi_ref, side, going_on, held, prm)
        got = fl._hold_passage(*args)
        with monkeypatch.context() as mp:
            mp.setattr(fl, "_SMALL_FLEET_N", -1)
            ref = fl._hold_passage(*args)
        assert _bits(ref[0]) == _bits(got[0]) and _bits(ref[1]) == _bits(got[1]), trial
        kept += int(np.any(ref[0] != chosen))
        switched += int(np.any((ref[0] == chosen) & going_on & (held[:, 0] >= 0)))
    assert kept > 150 and switched > 300


def test_small_follow_passages_equals_vectorised_on_random_choices(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    rng = np.random.default_rng(29)
    steered = 0
    for trial in range(1000):
        q, centre, d_lim = _field(rng, trial)
        n = q.shape[0]
        psi_ref = rng.uniform(-4.0, 4.0, n)
        cand = avs.candidates(
            q, psi_ref, rng.random(n) < 0.9, _pairs(rng, trial, q, centre), centre, d_lim,
            d_lim + 0.25, math.pi, 0.45, 5.0, 0.5, 2.0, 0.5,
        )  # fmt: skip
        chosen = _random_choice(rng, cand, n)
        chosen_side = rng.choice([-1, 1], n).astype(np.intp)
        v = rng.uniform(0.0, 8.0, n)
        v[rng.random(n) < 0.2] = float(rng.choice([1.0, 2.0]))  # on the clamps
        into = (
            rng.integers(-1, 2, n).astype(np.intp), np.full((n, 2), np.nan),
            np.full((n, 2), -1, dtype=np.intp), rng.normal(0.0, 3.0, (n, 2)),
            rng.normal(0.0, 3.0, (n, 2)),
        )  # fmt: skip
        fixed_wing = bool(trial % 4)
        mine, ref_into = tuple(a.copy() for a in into), tuple(a.copy() for a in into)
        got = fl.follow_passages(chosen, chosen_side, cand, q, v, fixed_wing, 1.0, 2.0, mine)
        with monkeypatch.context() as mp:
            mp.setattr(fl, "_SMALL_FLEET_N", -1)
            ref = fl.follow_passages(
                chosen, chosen_side, cand, q, v, fixed_wing, 1.0, 2.0, ref_into
            )
        assert got == ref == bool(np.any(chosen >= 0)), trial
        for a, b in zip(ref_into, mine, strict=True):
            assert _bits(a) == _bits(b), trial
        steered += int(got)
    assert steered > 700


def test_small_weight_table_equals_the_vectorised_form(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    rng = np.random.default_rng(31)
    capped = 0
    for trial in range(1500):
        n = int(rng.integers(0, lt.SMALL_ELEMENTWISE_N + 1))
        p_f = rng.uniform(0.0, 1.0, n)
        p_f[rng.random(n) < 0.2] = float(rng.choice([0.0, 0.05, 1e-4]))  # at / under the floor
        k_p = rng.choice([0.0, 0.5, 2.0, 8.0], (n, 3))
        floor, cap = float(rng.choice([0.05, 0.2])), float(rng.choice([3.0, 20.0]))
        got_w = lt.ltm_weight_table(p_f, k_p, floor, cap)
        with monkeypatch.context() as mp:
            mp.setattr(lt, "SMALL_ELEMENTWISE_N", -1)
            ref_w = lt.ltm_weight_table(p_f, k_p, floor, cap)
        cols = np.column_stack(lt.ltm_weights(p_f, k_p, floor, cap)) if n else np.zeros((0, 3))
        assert _bits(ref_w) == _bits(got_w) == _bits(cols), trial
        capped += int(np.any(ref_w[:, 1:] == cap))
    assert capped > 300


def test_cone_lists_equal_the_cone_arrays() -> None:
    rng = np.random.default_rng(41)
    for trial in range(400):
        q, centre, d_lim = _field(rng, trial)  # trial % 7 == 0: an aircraft at a centre
        pairs = _pairs(rng, trial, q, centre)
        beta, alpha = lt.cone(pairs, d_lim)
        beta_l, alpha_l = lt.cone_lists(pairs, d_lim)
        assert _bits(beta) == _bits(np.array(beta_l)) and _bits(alpha) == _bits(np.array(alpha_l))
        # the bearings are a memo of the pair list: another radius, the same beta (one call)
        beta_2, alpha_2 = lt.cone_lists(pairs, d_lim + 0.25)
        assert beta_2 is beta_l and lt.bearings(pairs) is beta_l
        assert _bits(lt.cone(pairs, d_lim + 0.25)[1]) == _bits(np.array(alpha_2))
        fresh = lt.Pairs(pairs.i, pairs.o, pairs.d, pairs.z)
        assert fresh == pairs and lt.bearings(fresh) == beta_l  # (not compared, not shared)
        lists = lt.pair_lists(pairs)
        assert lists == (pairs.i.tolist(), pairs.o.tolist(), pairs.z.tolist(), pairs.d.tolist())
        assert lt.pair_lists(pairs) is lists and lt.pair_lists(fresh) is not lists


def test_choose_small_masks_equal_the_vectorised_masks(monkeypatch: pytest.MonkeyPatch) -> None:
    from guidance.core.params import LawParams, Limits, Method, Plant
    from guidance.core.scenario import Formation

    rng = np.random.default_rng(43)
    retried = 0
    for trial in range(800):
        q, centre, d_lim = _field(rng, trial)
        n = q.shape[0]
        law = fl.GuidanceLaw(
            Formation(np.zeros((n, n)), np.zeros((n, 2)), 0, np.zeros(2)),
            LawParams(e1_keep_side=bool(trial % 5), e1_no_turn_back=bool(trial % 3)), Limits(),
            Method.LTM_APF, Plant.FW, 0.05,
        )  # fmt: skip
        psi_ref = rng.uniform(-4.0, 4.0, n)
        psi = psi_ref + rng.normal(0.0, 1.5, n)
        rows = rng.random(n) < 0.8
        side = rng.integers(-1, 2, n).astype(np.intp)
        pairs = _pairs(rng, trial, q, centre)
        args = (q, psi, psi_ref, rows, side, pairs, centre, d_lim, d_lim + 0.25)
        got = law._choose(*args)
        with monkeypatch.context() as mp:
            mp.setattr(fl, "_SMALL_FLEET_N", -1)
            ref = law._choose(*args)
        assert _bits(ref[0]) == _bits(got[0]) and _bits(ref[1]) == _bits(got[1]), trial
        for f in CAND_FIELDS:
            assert _same(getattr(ref[2], f), getattr(got[2], f)), (trial, f)
        first = avs.select(
            avs.candidates(q, psi_ref, rows, pairs, centre, d_lim, d_lim + 0.25, 0.5 * math.pi,
                           0.45, 5.0, 0.5, 2.0, 0.5),
            n, psi, psi_ref, side, law.params.tie_tolerance,
        )[0]  # fmt: skip
        retried += int(np.any(ref[0] != first))
    assert retried > 100


def test_small_stall_history_equals_vectorised_along_random_walks(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from guidance.core import escape as esc

    assert esc.MODE_NONE == 0  # the tick counts the aircraft in an escape as nonzero modes
    rng = np.random.default_rng(19)
    stuck_seen = still_seen = 0
    fields = ("buf", "count", "q_prev", "lit_count", "sum_all", "sum_recent")
    for trial in range(60):
        n = int(rng.integers(1, esc._SMALL_N + 1))
        window = int(rng.integers(1, 6))
        q = rng.uniform(-5.0, 5.0, (n, 2))
        small = vec = esc.history_init(q, window)
        speed = rng.choice([0.0, 0.01, 0.3], n)  # some aircraft (almost) still
        for step in range(40):
            q = q + speed[:, None] * rng.normal(0.0, 1.0, (n, 2))
            lam, lam_w = float(rng.choice([0.005, 0.05])), float(rng.choice([0.02, 0.5]))
            small = esc.history_record(small, q, lam)
            got = esc.windowed_stuck(small, lam_w)
            with monkeypatch.context() as mp:
                mp.setattr(esc, "_SMALL_N", -1)
                vec = esc.history_record(vec, q, lam)
                ref = esc.windowed_stuck(vec, lam_w)
            assert small.pos == vec.pos and _bits(got) == _bits(ref), (trial, step)
            for f in fields:
                assert _bits(getattr(small, f)) == _bits(getattr(vec, f)), (trial, step, f)
            if step % 9 == 8:  # an escape's reset, as the law does it
                mask = rng.random(n) < 0.5
                small, vec = esc.history_reset(small, mask), esc.history_reset(vec, mask)
            stuck_seen += int(got.any())
            still_seen += int(np.any(small.lit_count > 2))
    assert stuck_seen > 300 and still_seen > 300


def test_small_e1_episodes_equal_vectorised(monkeypatch: pytest.MonkeyPatch) -> None:
    from types import SimpleNamespace

    rng = np.random.default_rng(47)
    held = slowed = 0
    for trial in range(1500):
        n = int(rng.integers(1, fl._SMALL_FLEET_N + 1))
        t = float(rng.uniform(0.0, 20.0))
        blocked_t = t - rng.choice([0.0, 0.5, 1.0, 1.5, 3.0], n)
        blocked_t[rng.random(n) < 0.3] = np.nan  # never blocked
        state = SimpleNamespace(
            blocked_t=blocked_t,
            episode=rng.random(n) < 0.5,
            side=rng.integers(-1, 2, n).astype(np.intp),
        )
        blocked = rng.random(n) < 0.3
        mode = rng.choice([0, 0, 0, 1, 2], n).astype(np.intp)
        ctrl = None if trial % 3 == 0 else rng.random(n) < 0.8
        hold = float(rng.choice([0.5, 1.0]))
        got = fl.e1_episodes(blocked, ctrl, t, hold, mode, state, 0.4)  # type: ignore[arg-type]
        with monkeypatch.context() as mp:
            mp.setattr(fl, "_SMALL_FLEET_N", -1)
            ref = fl.e1_episodes(blocked, ctrl, t, hold, mode, state, 0.4)  # type: ignore[arg-type]
        for a, b in zip(ref[:4], got[:4], strict=True):
            assert _bits(a) == _bits(b), trial
        assert ref[4] == got[4], trial
        assert (ref[5] is None and got[5] is None) or _bits(ref[5]) == _bits(got[5]), trial
        held += int(np.any(ref[1] & ~blocked))
        slowed += int(ref[5] is not None)
    assert held > 500 and 500 < slowed < 1500


def test_e1_rows_equal_the_vectorised_e1(monkeypatch: pytest.MonkeyPatch) -> None:
    """The law's list-only E1 (choice, hold, steering) writes and returns the same bits as
    the array steps on their vectorised paths, latched sides and held passages included."""
    from guidance.core.params import LawParams, Limits, Method, Plant
    from guidance.core.scenario import Formation

    rng = np.random.default_rng(47)
    steered = held_kept = 0
    found: list[int] = []  # turn-back flips that gave way to the held passage (both paths)
    held_ahead = fl._held_ahead

    def counted(*a: Any) -> int:
        r = held_ahead(*a)
        found.append(r)
        return r

    monkeypatch.setattr(fl, "_held_ahead", counted)
    for trial in range(800):
        q, centre, d_lim = _field(rng, trial)
        n = q.shape[0]
        law = fl.GuidanceLaw(
            Formation(np.zeros((n, n)), np.zeros((n, 2)), 0, np.zeros(2)),
            LawParams(e1_keep_side=bool(trial % 5), e1_no_turn_back=bool(trial % 3)), Limits(),
            Method.LTM_APF,
            Plant.FW if trial % 4 else Plant.DI, 0.05,
        )  # fmt: skip
        psi_ref = rng.uniform(-4.0, 4.0, n)
        psi = psi_ref + rng.normal(0.0, 1.5, n)
        v = rng.uniform(0.0, 4.0, n)
        episode = rng.random(n) < 0.8
        side = rng.integers(-1, 2, n).astype(np.intp)
        going_on = episode & (rng.random(n) < 0.8)
        pairs = _pairs(rng, trial, q, centre)
        # last tick's passages: the identities the vectorised E1 holds for a random choice
        with monkeypatch.context() as mp:
            mp.setattr(fl, "_SMALL_FLEET_N", -1)
            mp.setattr(avs, "SMALL_PAIR_LIMIT", -1)
            scratch = (side.copy(), np.full((n, 2), np.nan), np.full((n, 2), -1, np.intp),
                       np.zeros((n, 2)), np.zeros((n, 2)))  # fmt: skip
            held, _ = law._e1_arrays(
                q, psi + rng.normal(0.0, 0.3, n), psi_ref, v, episode, side.copy(), going_on,
                np.full((n, 3), -1, np.intp), pairs, centre, d_lim, d_lim + 0.25, scratch,
            )  # fmt: skip
        held = held.copy()
        held[rng.random(n) < 0.15] = -1
        into = (side, np.full((n, 2), np.nan), np.full((n, 2), -1, dtype=np.intp),
                rng.normal(0.0, 3.0, (n, 2)), rng.normal(0.0, 3.0, (n, 2)))  # fmt: skip
        mine, ref_into = tuple(a.copy() for a in into), tuple(a.copy() for a in into)
        args = (q, psi, psi_ref, v, episode, side, going_on, held, pairs, centre, d_lim,
                d_lim + 0.25)  # fmt: skip
        got = law._e1_rows(*args, mine)
        with monkeypatch.context() as mp:
            mp.setattr(fl, "_SMALL_FLEET_N", -1)
            mp.setattr(avs, "SMALL_PAIR_LIMIT", -1)
            ref = law._e1_arrays(*args, ref_into)
        assert _bits(ref[0]) == _bits(got[0]) and ref[1] == got[1], trial
        for a, b in zip(ref_into, mine, strict=True):
            assert a.dtype == b.dtype and _bits(a) == _bits(b), trial
        steered += int(got[1] or np.any(np.isfinite(mine[1])))
        held_kept += int(np.any((held[:, 0] >= 0) & (ref[0][:, 0] >= 0)))
    assert steered > 300 and held_kept > 100
    assert sum(r >= 0 for r in found) >= 4 and sum(r < 0 for r in found) > 20  # 8 and 44
