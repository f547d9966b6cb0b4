"""E6, the fixed-wing heading guard (guidance/core/obstacle_guard.py)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from guidance.core.kinematics import turn_rate_limit
from guidance.core.light_transmission import near_pairs
from guidance.core.obstacle_guard import guard_headings
from guidance.core.params import Limits

LIM = Limits()
D_LIM = np.array([1.25])  # r = 1 m plus m_s


def guard_latched(
    q: list[list[float]],
    heading: list[float],
    v: list[float],
    centre: list[list[float]] | None = None,
    d_lim: np.ndarray = D_LIM,
    ctrl: list[bool] | None = None,
    psi: list[float] | None = None,
    latch: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    qa = np.array(q, dtype=np.float64)
    c = np.array(centre if centre is not None else [[4.0, 0.0]], dtype=np.float64)
    pairs = near_pairs(qa, c, 5.0)
    n = qa.shape[0]
    return guard_headings(
        np.array(heading, dtype=np.float64),
        np.array(psi if psi is not None else heading, dtype=np.float64),
        np.array(v, dtype=np.float64),
        pairs,
        d_lim,
        np.array(ctrl if ctrl is not None else [True] * n),
        LIM,
        0.1,
        latch,
    )


def guard(*args: Any, **kwargs: Any) -> tuple[np.ndarray, np.ndarray]:
    """`guard_latched` without the latch it returns."""
    out, turned, _ = guard_latched(*args, **kwargs)
    return out, turned


def reach(v: float) -> float:
    va = np.array([v])
    return float(va[0] / turn_rate_limit(va, LIM)[0] + v * 0.1)


def test_a_heading_into_a_near_limit_circle_is_turned_to_its_tangent() -> None:
    v = 2.0
    x = 4.0 - 1.25 - 0.5 * reach(v)  # within reach of the limit circle
    out, turned = guard([[x, 0.0]], [0.05], [v])  # 3 deg left of the centre's bearing
    half = math.asin(1.25 / (4.0 - x))
    assert turned[0]
    assert out[0] == pytest.approx(half)  # the nearer edge, on the side it leaned to
    out, _ = guard([[x, 0.0]], [-0.05], [v])
    assert out[0] == pytest.approx(-half)


def test_exactly_at_the_centre_the_aircraft_own_heading_picks_the_side_then_left() -> None:
    x = 4.0 - 1.25 - 0.3
    half = math.asin(1.25 / (4.0 - x))
    out, _ = guard([[x, 0.0]], [0.0], [2.0], psi=[-0.2])
    assert out[0] == pytest.approx(-half)
    out, _ = guard([[x, 0.0]], [0.0], [2.0], psi=[0.0])
    assert out[0] == pytest.approx(half)


def test_the_side_is_latched_while_the_guard_turns_tick_after_tick() -> None:
    v = 2.0
    x = 4.0 - 1.25 - 0.5 * reach(v)
    half = math.asin(1.25 / (4.0 - x))
    out, _, latch = guard_latched([[x, 0.0]], [0.05], [v])  # leans left: the left edge
    assert out[0] == pytest.approx(half)
    assert latch is not None and latch.tolist() == [[0, 1]]
    # the next tick the command leans right: with the latch the left edge still, without
    # it the right one (the chatter between the two tangents the latch is for)
    out, _, latch2 = guard_latched([[x, 0.0]], [-0.05], [v], latch=latch)
    assert latch2 is not None and latch2.tolist() == [[0, 1]]
    assert out[0] == pytest.approx(half)
    out, _, _ = guard_latched([[x, 0.0]], [-0.05], [v])
    assert out[0] == pytest.approx(-half)
    # a tick the guard does not turn the aircraft (the command clear of the cone) ends the
    # latch: the next time the side is chosen afresh
    out, turned, latch3 = guard_latched([[x, 0.0]], [1.2], [v], latch=latch)
    assert not turned[0] and out[0] == 1.2 and latch3 is None
    far = 4.0 - 1.25 - 1.5 * reach(v)
    _, turned, latch4 = guard_latched([[far, 0.0]], [-0.05], [v], latch=latch)
    assert not turned[0] and latch4 is None
    # a latch for another obstacle does not bind this one
    out, _, latch5 = guard_latched([[x, 0.0]], [-0.05], [v], latch=np.array([[3, 1]]))
    assert latch5 is not None and latch5.tolist() == [[0, -1]]
    assert out[0] == pytest.approx(-half)


def test_no_turn_when_far_outside_the_cone_or_not_under_control() -> None:
    v = 2.0
    far = 4.0 - 1.25 - 1.5 * reach(v)
    out, turned = guard([[far, 0.0]], [0.0], [v])  # pointed at it, but room to turn
    assert not turned[0] and out[0] == 0.0
    near = 4.0 - 1.25 - 0.3
    out, turned = guard([[near, 0.0]], [1.2], [v])  # pointed clear of the circle
    assert not turned[0] and out[0] == 1.2
    out, turned = guard([[near, 0.0]], [0.0], [v], ctrl=[False])
    assert not turned[0] and out[0] == 0.0


def test_the_nearest_limit_circle_decides() -> None:
    # two obstacles ahead, the nearer one 0.2 m off the limit circle
    centre = [[1.9, 0.0], [3.5, 0.5]]
    d_lim = np.array([1.25, 1.25])
    out, turned = guard([[0.0, 0.0]], [0.01], [2.0], centre=centre, d_lim=d_lim)
    assert turned[0]
    assert out[0] == pytest.approx(math.asin(1.25 / 1.9))


def test_the_turn_needed_grows_with_speed() -> None:
    # at v_max the turn radius is larger than at v_min: the guard looks further ahead
    assert reach(LIM.v_max_m_s) > reach(LIM.v_min_m_s)
    x = 4.0 - 1.25 - 0.5 * (reach(LIM.v_min_m_s) + reach(LIM.v_max_m_s))
    _, slow = guard([[x, 0.0]], [0.0], [LIM.v_min_m_s])
    _, fast = guard([[x, 0.0]], [0.0], [LIM.v_max_m_s])
    assert fast[0] and not slow[0]


def test_s6_under_noise_keeps_the_margin_with_the_guard_and_not_without() -> None:
    # seed 0 of the wire setting: uav1 headed straight for row 1's left obstacle at 1 m/s,
    # 0.4 m from its limit circle (clearance 0.13 m against 0.25 m without the guard)
    import sys
    from dataclasses import replace
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "acceptance"))
    from paper_flights import NOISE_SETTINGS, Run, acceptance_failures

    from guidance.core.params import Method
    from guidance.metrics import compute_metrics
    from guidance.mission import load_mission
    from guidance.simulate import simulate

    mission = Path(__file__).resolve().parents[2] / "missions" / "paper-fig13-multi-obstacle.yaml"
    m = load_mission(mission)
    base = m.to_scenario(method=Method.LTM_APF)

    def fly(react_s: float) -> Run:
        sc = replace(base, params=replace(base.params, guard_react_s=react_s))
        traj = simulate(sc, seed=0, **NOISE_SETTINGS["wire"])
        return Run(sc, traj, compute_metrics(sc, traj, obstacle_ids=m.obstacle_ids()))

    guarded, bare = fly(0.1), fly(0.0)
    assert not acceptance_failures("S6", guarded), acceptance_failures("S6", guarded)
    assert guarded.metrics["min_clearance_m"] >= 0.25
    assert bare.metrics["min_clearance_m"] < 0.25, bare.metrics["min_clearance_m"]


def test_s6_with_a_tick_of_delay_keeps_off_row_1_latched_or_not(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # seed 17 of the aged setting (a whole control tick of observation delay): uav1 5 m out
    # with row 1's head-on obstacle on its nose. With the sample predicted on its arc
    # (kinematics.predict_on_arc, before the prediction through the setpoints sent), the
    # delayed heading zigzagged, the guard's side chosen afresh each tick followed it and
    # the aircraft flew on between the two tangents into o1 (clearance -0.37 m); the latch
    # (test_the_side_is_latched_while_the_guard_turns_tick_after_tick) kept it off. Predicted
    # through the setpoints there is no zigzag to follow: it keeps off either way
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "acceptance"))
    from paper_flights import NOISE_SETTINGS, Run, acceptance_failures

    from guidance.core import obstacle_guard
    from guidance.core.params import Method
    from guidance.metrics import compute_metrics
    from guidance.mission import load_mission
    from guidance.simulate import simulate

    mission = Path(__file__).resolve().parents[2] / "missions" / "paper-fig13-multi-obstacle.yaml"
    m = load_mission(mission)
    sc = m.to_scenario(method=Method.LTM_APF)

    def fly() -> Run:
        traj = simulate(sc, seed=17, **NOISE_SETTINGS["aged"])
        return Run(sc, traj, compute_metrics(sc, traj, obstacle_ids=m.obstacle_ids()))

    latched = fly()
    assert not acceptance_failures("S6", latched), acceptance_failures("S6", latched)
    original = obstacle_guard.guard_headings

    def unlatched(*args: object, **kwargs: object) -> object:
        return original(*args[:8], None)  # type: ignore[arg-type]

    monkeypatch.setattr(obstacle_guard, "guard_headings", unlatched)
    bare = fly()
    assert not acceptance_failures("S6", bare), acceptance_failures("S6", bare)
