"""E7: station keeping as a rigid formation orbit (GuidanceLaw keep_arrived, moving navigation;
off by default, LawParams.keep_orbit_r_m = 0: why is in LawParams).

Once the navigation point has stopped at the target and every active aircraft has arrived (or
keep_orbit_wait_s has passed), the point goes on round a clockwise circle through the target
and the formation flies it. Fixed-wings cannot stop: each one pursuing its own fixed slot
circled it on its own, and their loops drifted out of phase until E4 threw one out of its
circle into a neighbour's (over lossy links: a contact at 0.08 m while a straggler came in).
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from guidance.core.formation_law import GuidanceLaw
from guidance.core.params import LawParams, Limits, Method, NavMode, Plant
from guidance.core.scenario import Formation, Obstacles
from guidance.mission import load_mission
from guidance.simulate import airframe_limits, make_law

A_PAPER = np.array(
    [[0, 1, 1, 1, 1], [0, 0, 0, 0, 1], [0, 1, 0, 0, 1], [0, 0, 0, 0, 1], [0, 0, 0, 0, 0]], float
)
EPS = np.array([[-1.5, 1.5], [-1.5, -1.5], [-3, 1.5], [-3, -1.5], [0, 0]])
TARGET = np.array([15.0, 15.0])
FORMATION = Formation(A_PAPER, EPS, 4, TARGET)
MISSIONS = Path(__file__).resolve().parents[2] / "missions"


ORBIT_R_M = 1.0  # E7 is off by default (LawParams.keep_orbit_r_m = 0): on here


def law_for(keep: bool = True, **kw: object) -> GuidanceLaw:
    params = replace(LawParams(keep_orbit_r_m=ORBIT_R_M), **kw)  # type: ignore[arg-type]
    return GuidanceLaw(
        FORMATION, params, Limits(), Method.LTM_APF, Plant.FW, 0.05, keep_arrived=keep
    )


def at_the_slots(law: GuidanceLaw, psi_leader: float, ticks: int = 3) -> tuple[object, float]:
    """Every aircraft at its slot, the navigation point already at the target at t = 0."""
    q = TARGET[None, :] + EPS
    psi = np.full(5, psi_leader)
    state = law.initial_state(q, 0.0)
    t = 0.0
    for k in range(ticks):
        t = 0.05 * k
        state, _ = law.tick(state, q, psi, np.ones(5), Obstacles.none(), t)
    return state, t


def test_the_orbit_begins_once_all_have_arrived_and_circles_through_the_target() -> None:
    law = law_for()
    prm = law.params
    state, _ = at_the_slots(law, psi_leader=0.3)
    assert state.orbit_t0 == pytest.approx(0.05)  # the tick after all arrived at t = 0
    assert state.orbit_dir == pytest.approx(0.3)  # on the leader's heading
    r, v = prm.keep_orbit_r_m, prm.keep_orbit_v_m_s
    q0, p0, stopped = law.gamma(state, state.orbit_t0)
    assert not stopped
    assert np.allclose(q0, TARGET) and np.allclose(p0, v * np.array([math.cos(0.3), math.sin(0.3)]))
    # the centre: on the right of the heading it began on (clockwise)
    centre = TARGET + r * np.array([math.cos(0.3 - math.pi / 2), math.sin(0.3 - math.pi / 2)])
    period = 2.0 * math.pi * r / v
    for tau in np.linspace(0.0, period, 17):
        qg, pg, stopped = law.gamma(state, state.orbit_t0 + tau)
        rel = qg - centre
        assert not stopped
        assert float(np.hypot(*rel)) == pytest.approx(r)
        assert float(np.hypot(*pg)) == pytest.approx(v)
        assert rel[0] * pg[1] - rel[1] * pg[0] < 0.0  # clockwise
        assert float(np.dot(rel, pg)) == pytest.approx(0.0, abs=1e-9)  # tangent
    assert np.allclose(law.gamma(state, state.orbit_t0 + period)[0], TARGET)


def test_the_orbit_waits_for_a_straggler_no_longer_than_keep_orbit_wait_s() -> None:
    law = law_for()
    wait = law.params.keep_orbit_wait_s
    q = TARGET[None, :] + EPS
    q[2] = q[2] - np.array([20.0, 0.0])  # far from its slot: never arrives here
    psi, v = np.zeros(5), np.ones(5)
    state = law.initial_state(TARGET[None, :] + EPS, 0.0)  # the navigation point stopped
    t = 0.0
    while t < wait - 0.05:
        state, _ = law.tick(state, q, psi, v, Obstacles.none(), t)
        assert math.isnan(state.orbit_t0)
        t = round(t + 0.05, 9)
    for _ in range(3):
        state, _ = law.tick(state, q, psi, v, Obstacles.none(), t)
        t = round(t + 0.05, 9)
    assert not state.arrived[2]
    assert state.orbit_t0 == pytest.approx(wait)
    # a lost aircraft is not waited for
    active = np.ones(5, dtype=bool)
    active[2] = False
    state = law.initial_state(TARGET[None, :] + EPS, 0.0)
    for k in range(3):
        state, _ = law.tick(state, q, psi, v, Obstacles.none(), 0.05 * k, active=active)
    assert state.orbit_t0 == pytest.approx(0.05)


@pytest.mark.parametrize(
    "law",
    [
        law_for(keep=False),  # D22: the offline runner freezes arrived aircraft
        law_for(nav_mode=NavMode.STATIC),  # the target is the reference from the start
        law_for(keep_orbit_r_m=0.0),  # switched off
    ],
    ids=["frozen", "static", "off"],
)
def test_no_orbit_without_station_keeping_in_moving_navigation(law: GuidanceLaw) -> None:
    state, t = at_the_slots(law, 0.3, ticks=8)
    assert math.isnan(state.orbit_t0)
    qg, pg, stopped = law.gamma(state, t + 10.0)
    assert stopped and np.allclose(qg, TARGET) and np.all(pg == 0.0)


def test_a_new_target_ends_the_orbit_where_the_point_is() -> None:
    law = law_for()
    state, t = at_the_slots(law, 0.0, ticks=20)
    here = law.gamma(state, t)[0]
    assert not np.allclose(here, TARGET)  # well round the circle by now
    law2 = law.with_formation(Formation(A_PAPER, EPS, 4, np.array([40.0, 15.0])))
    q, psi = TARGET[None, :] + EPS, np.zeros(5)
    state, out = law2.tick(state, q, psi, np.ones(5), Obstacles.none(), t)
    assert math.isnan(state.orbit_t0)
    assert np.allclose(out.diagnostics.q_gamma, here)
    state, out = law2.tick(state, q, psi, np.ones(5), Obstacles.none(), t + 1.0)
    step = out.diagnostics.q_gamma - here
    assert float(np.hypot(*step)) == pytest.approx(law.params.v_ref_m_s)
    assert step[0] > 0.0  # off to the new target, east


def keeping_separation(
    seed: int, orbit: bool, mission: str = "paper-fig8-obstacles.yaml", flight_s: float = 30.0
) -> tuple[float, float, float]:
    """A mission (S1) flown from its start with station keeping on vehicle_sim's plant, with
    the wire's noise (2 cm, 1 deg) for flight_s: (the least separation once all arrived,
    when all arrived, the farthest any aircraft strays from its slot's circle).
    bench/bench_station_keeping.py flies it over many seeds."""
    from vehicle_sim.world import PlantState, fw_steps

    sc = load_mission(MISSIONS / mission).to_scenario()
    sc = replace(sc, params=replace(sc.params, keep_orbit_r_m=ORBIT_R_M if orbit else 0.0))
    air = airframe_limits(sc)
    law = make_law(sc, air, keep_arrived=True)
    rng = np.random.default_rng(seed)
    dt = sc.physics_dt_s
    steps = round(1.0 / (sc.control_rate_hz * dt))
    plant = PlantState.initial(sc.start.q, sc.start.psi, sc.start.v, t=0.0)
    state = law.initial_state(plant.q, 0.0)
    eye = 9.0 * np.eye(5)
    s_min, t_all, stray = math.inf, math.nan, 0.0
    for _ in range(round(flight_s * sc.control_rate_hz)):
        seen = plant.q + rng.normal(0.0, 0.02, plant.q.shape)
        seen_psi = plant.psi + rng.normal(0.0, math.radians(1.0), 5)
        state, out = law.tick(state, seen, seen_psi, plant.v, sc.obstacles, plant.t)
        sp = out.setpoint
        plant = fw_steps(plant, sp.heading_rad, sp.speed_m_s, np.zeros(5), air, dt, steps, None)
        if math.isnan(t_all) and bool(np.all(state.arrived)):
            t_all = plant.t
        if not math.isnan(t_all):
            d = plant.q[:, None] - plant.q[None]
            s_min = min(s_min, float(np.min(np.hypot(d[..., 0], d[..., 1]) + eye)))
            # each slot's circle lies within 2 R of the slot
            off = np.hypot(*(plant.q - sc.formation.goals).T) - 2.0 * sc.params.keep_orbit_r_m
            stray = max(stray, float(np.max(off)))
    return s_min, t_all, stray


@pytest.mark.parametrize("seed", [0, 3, 14])
def test_station_keepers_on_the_orbit_keep_their_spacing(seed: int) -> None:
    """Three of the seeds where keepers each circling their own slot came within sep_d of
    each other (9 of seeds 0-15, the least 0.49 m, and up to 3.3 m out of their slots'
    circles): on the orbit all 16 kept 1.27 m and more, within 0.51 m of those circles."""
    sep_d = LawParams().sep_d_m
    s_orbit, t_orbit, stray = keeping_separation(seed, orbit=True)
    s_own, t_own, _ = keeping_separation(seed, orbit=False)
    assert s_own < sep_d
    assert s_orbit > 1.0
    assert t_orbit == t_own < 11.0  # the orbit waits for the arrivals: they are not delayed
    assert stray < 1.0
