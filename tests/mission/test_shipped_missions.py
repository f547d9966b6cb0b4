"""Every shipped mission loads and matches the spec's scenario table (sections 4 and 5)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from guidance.core.params import G0, NavMode, Plant
from guidance.core.scaling import scale_params
from guidance.metrics import compute_metrics
from guidance.mission import load_mission
from guidance.simulate import simulate

MISSIONS = Path(__file__).resolve().parents[2] / "missions"

# spec section 5: scenario id, figure, obstacles (x, y, r), plant, navigation of the file
SPEC: dict[str, tuple[str, int, list[tuple[float, float, float]], Plant, NavMode]] = {
    "paper-fig7-formation": ("S0", 7, [], Plant.FW, NavMode.MOVING),
    "paper-fig8-obstacles": (
        "S1",
        8,
        [(4.5, 5.2, 1.0), (8.0, 7.2, 1.0), (10.5, 10.0, 1.2)],
        Plant.FW,
        NavMode.MOVING,
    ),
    "paper-fig9-non-reachable": ("S2", 9, [(15.990, 15.990, 1.0)], Plant.DI, NavMode.STATIC),
    "paper-fig10-local-minimum": (
        "S3",
        10,
        [(6.364, 6.364, 0.8), (4.525, 6.788, 0.8), (6.788, 4.525, 0.8)],
        Plant.DI,
        NavMode.STATIC,
    ),
    "paper-fig10-local-minimum-fw": (
        "S3",
        10,
        [(6.364, 6.364, 0.8), (4.525, 6.788, 0.8), (6.788, 4.525, 0.8)],
        Plant.FW,
        NavMode.MOVING,
    ),
    "paper-fig10-saddle": ("S3a", 10, [(6.364, 6.364, 1.0)], Plant.FW, NavMode.MOVING),
    "paper-fig11-gap": (
        "S4",
        11,
        [(4.243, 7.071, 1.0), (7.071, 4.243, 1.0)],
        Plant.FW,
        NavMode.MOVING,
    ),
    "paper-fig12-narrow-gap": (
        "S5",
        12,
        [(3.339, 5.036, 2.0), (7.975, 6.278, 2.0)],
        Plant.FW,
        NavMode.MOVING,
    ),
    "paper-fig13-multi-obstacle": (
        "S6",
        13,
        [
            (4.950, 4.950, 0.7),
            (2.687, 7.212, 0.7),
            (7.212, 2.687, 0.7),
            (6.647, 8.910, 0.6),
            (8.910, 6.647, 0.6),
            (0.0, 5.657, 0.6),
            (5.303, 0.354, 0.6),
        ],
        Plant.FW,
        NavMode.MOVING,
    ),
}

# spec section 4
ADJACENCY = [[0, 1, 1, 1, 1], [0, 0, 0, 0, 1], [0, 1, 0, 0, 1], [0, 0, 0, 0, 1], [0, 0, 0, 0, 0]]
SLOTS = [(13.5, 16.5), (13.5, 13.5), (12.0, 16.5), (12.0, 13.5), (15.0, 15.0)]
STARTS = [(-0.5, 2.5), (-2.5, -0.5), (-2.0, 3.0), (-4.0, -2.5), (0.0, 0.0)]


# real-scale missions: (the paper mission they scale, length scale, time scale)
REAL_SCALE = {"sitl-fig8-obstacles": ("paper-fig8-obstacles", 120.0, 20.0)}


def test_one_file_per_scenario_the_real_scale_ones_and_nothing_else() -> None:
    assert sorted(p.stem for p in MISSIONS.glob("paper-*.yaml")) == sorted(SPEC)
    assert sorted(p.stem for p in MISSIONS.glob("*.yaml")) == sorted([*SPEC, *REAL_SCALE])


@pytest.mark.parametrize("name", sorted(SPEC))
def test_mission_matches_the_spec(name: str) -> None:
    sid, figure, obstacles, plant, nav = SPEC[name]
    path = MISSIONS / f"{name}.yaml"
    m = load_mission(path)
    assert m.name == name
    header = path.read_text(encoding="utf-8").split("version:")[0]
    assert f"Scenario {sid} " in header and f"Figure {figure}" in header
    assert m.description.startswith(f"{sid} / Fig. {figure}")

    sc = m.to_scenario()
    assert sc.plant is plant and sc.params.nav_mode is nav
    assert sc.obstacles.centre.tolist() == [[x, y] for x, y, _ in obstacles]
    assert sc.obstacles.radius.tolist() == [r for _, _, r in obstacles]
    # the paper's formation: five aircraft, leader uav5, graph A and offsets of spec 4
    assert sc.ids == ("uav1", "uav2", "uav3", "uav4", "uav5")
    assert sc.formation.leader == 4
    assert sc.formation.adjacency.tolist() == ADJACENCY
    assert sc.formation.target.tolist() == [15.0, 15.0]
    assert np.allclose(sc.formation.goals, SLOTS)
    assert np.allclose(sc.start.q, STARTS)
    assert np.allclose(sc.start.psi, math.pi / 4) and np.allclose(sc.start.v, 2.5)
    # the paper's parameters
    assert sc.params.delta == 0.45 and sc.params.k_p == (0.3, 0.5, 0.1)
    assert sc.limits.r_min_m == 0.5 and sc.limits.n_max_m_s2 == pytest.approx(10 * G0)
    assert sc.limits.v_max_m_s == pytest.approx(math.sqrt(0.5 * 10 * G0), abs=0.01)
    assert sc.limits.v_min_m_s == 1.0 and sc.limits.a_t_max_m_s2 == 5.0
    assert sc.control_rate_hz == 20 and sc.physics_dt_s == 0.01 and sc.duration_s == 40.0
    # distinct system ids; PX4 SITL's port convention udpin 14540 + i
    assert [a.system_id for a in m.aircraft] == [1, 2, 3, 4, 5]
    assert [a.connection.port for a in m.aircraft] == [14540, 14541, 14542, 14543, 14544]
    assert all(a.connection.scheme == "udpin" for a in m.aircraft)
    # every slot lies outside every obstacle's limit circle (else the scenario is infeasible)
    d_lim = sc.obstacles.radius + sc.params.m_s_m
    for g in sc.formation.goals:
        assert np.all(np.hypot(*(g - sc.obstacles.centre).T) > d_lim)


def _limit_gap(a: tuple[float, float, float], b: tuple[float, float, float], m_s: float) -> float:
    return math.dist(a[:2], b[:2]) - (a[2] + m_s) - (b[2] + m_s)


def test_geometry_claims_of_the_spec_hold_for_the_files() -> None:
    """The coordinates in the files give the gaps and distances the spec's table states."""
    m_s = 0.25
    s2 = SPEC["paper-fig9-non-reachable"][2][0]
    # S2: the leader's slot is 0.15 m outside the limit circle and inside the repulsion domain
    assert math.dist((15.0, 15.0), s2[:2]) - (s2[2] + m_s) == pytest.approx(0.15, abs=2e-3)
    s3 = SPEC["paper-fig10-local-minimum"][2]
    assert _limit_gap(s3[0], s3[1], m_s) < 0 and _limit_gap(s3[0], s3[2], m_s) < 0  # no gap
    s4 = SPEC["paper-fig11-gap"][2]
    assert _limit_gap(s4[0], s4[1], m_s) == pytest.approx(1.5, abs=2e-3)  # > 2 R_min
    s5 = SPEC["paper-fig12-narrow-gap"][2]
    assert _limit_gap(s5[0], s5[1], m_s) == pytest.approx(0.3, abs=2e-3)
    mid = np.mean([s5[0][:2], s5[1][:2]], axis=0)  # equal radii: the gap midpoint
    assert abs(mid[0] - mid[1]) < 2e-3 and math.hypot(*mid) == pytest.approx(8.0, abs=2e-3)
    s6 = SPEC["paper-fig13-multi-obstacle"][2]
    assert _limit_gap(s6[0], s6[1], m_s) == pytest.approx(1.3, abs=2e-3)
    assert _limit_gap(s6[0], s6[2], m_s) == pytest.approx(1.3, abs=2e-3)
    saddle = SPEC["paper-fig10-saddle"][2][0]
    assert saddle[0] == saddle[1]  # exactly on the leader's 45-degree course


@pytest.mark.parametrize("name", sorted(REAL_SCALE))
def test_real_scale_mission_is_its_paper_mission_scaled(name: str) -> None:
    paper, length, time = REAL_SCALE[name]
    m = load_mission(MISSIONS / f"{name}.yaml")
    sc, toy = m.to_scenario(), load_mission(MISSIONS / f"{paper}.yaml").to_scenario()
    assert (m.scale.length, m.scale.time) == (length, time)
    assert sc.formation.adjacency.tolist() == toy.formation.adjacency.tolist()
    assert np.allclose(sc.formation.goals, toy.formation.goals * length)
    assert np.allclose(sc.obstacles.centre, toy.obstacles.centre * length)
    assert np.allclose(sc.obstacles.radius, toy.obstacles.radius * length)
    assert np.allclose(sc.start.q, toy.start.q * length)
    assert np.allclose(sc.start.v, toy.start.v * length / time)
    assert sc.params == scale_params(toy.params, length, time)
    # the airframe's own limits: a turn no tighter than a real small fixed-wing's
    assert sc.limits.n_max_m_s2 <= 2.0 * G0 and sc.limits.v_min_m_s >= 8.0
    assert sc.limits.r_min_m == pytest.approx(sc.limits.v_max_m_s**2 / sc.limits.n_max_m_s2, 0.01)


@pytest.mark.parametrize("name", sorted(REAL_SCALE))
def test_real_scale_mission_meets_its_scenario_acceptance_offline(name: str) -> None:
    # S1's acceptance (spec section 6) in the mission's units: arrive by 15 s x T, clearance
    # >= m_s and separation >= d_coll (both scaled), no collision
    _, length, time = REAL_SCALE[name]
    sc = load_mission(MISSIONS / f"{name}.yaml").to_scenario()
    metrics = compute_metrics(sc, simulate(sc))
    arrivals = list(metrics["arrival_s"].values())
    assert all(t is not None and t <= 15.0 * time for t in arrivals), arrivals
    assert metrics["collisions"] == 0
    assert metrics["min_clearance_m"] >= sc.params.m_s_m == pytest.approx(0.25 * length)
    assert metrics["min_separation_m"] >= sc.params.d_coll_u_m == pytest.approx(0.2 * length)
