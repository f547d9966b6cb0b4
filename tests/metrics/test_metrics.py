"""Metrics of spec section 6 on hand-made trajectories whose values are worked out by hand."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from guidance.core.params import LawParams, Method, Plant
from guidance.core.scenario import Formation, Obstacles, Scenario, StartState
from guidance.metrics import compute_metrics, episodes, succeeded
from guidance.trajectory import Trajectory


def make_scenario(
    *,
    obstacles: list[tuple[float, float, float]] | None = None,
    target: tuple[float, float] = (10.0, 0.0),
    eps_follower: tuple[float, float] = (-1.0, 0.0),
) -> Scenario:
    """Two aircraft: 'f' (follower, index 0) and 'l' (leader, index 1); slots (9, 0), (10, 0)."""
    obs = obstacles or []
    return Scenario(
        ids=("f", "l"),
        formation=Formation(
            adjacency=np.array([[0.0, 1.0], [0.0, 0.0]]),
            eps=np.array([eps_follower, (0.0, 0.0)]),
            leader=1,
            target=np.array(target),
        ),
        obstacles=(
            Obstacles(np.array([o[:2] for o in obs]), np.array([o[2] for o in obs]))
            if obs
            else Obstacles.none()
        ),
        start=StartState(q=np.array([[-1.0, 0.0], [0.0, 0.0]]), psi=np.zeros(2), v=np.ones(2)),
        method=Method.APF,
        plant=Plant.DI,
        params=LawParams(),
    )


def make_traj(
    q_follower: list[tuple[float, float]],
    q_leader: list[tuple[float, float]] | None = None,
    *,
    arrival_t: tuple[float, float] = (math.nan, math.nan),
    gamma: list[tuple[float, float]] | None = None,
    stalls: tuple[int, int] = (0, 0),
    escapes: tuple[int, int] = (0, 0),
) -> Trajectory:
    """Samples at t = 0, 1, 2, ...; the leader flies x = t along y = 0 unless given."""
    n_t = len(q_follower)
    t = np.arange(n_t, dtype=np.float64)
    ql = q_leader if q_leader is not None else [(float(k), 0.0) for k in range(n_t)]
    q = np.stack([np.array(q_follower), np.array(ql)], axis=1)
    g = np.array(gamma) if gamma is not None else q[:, 1, :].copy()
    nan = np.full((n_t, 2), np.nan)
    return Trajectory(
        ids=("f", "l"),
        t=t,
        q=q,
        psi=np.zeros((n_t, 2)),
        v=np.ones((n_t, 2)),
        heading_cmd=nan.copy(),
        speed_cmd=nan.copy(),
        gamma=g,
        arrival_t=np.array(arrival_t),
        stalls=np.array(stalls, dtype=np.int64),
        escapes=np.array(escapes, dtype=np.int64),
    )


IN_STEP = [(float(k) - 1.0, 0.0) for k in range(11)]  # follower exactly at its offset


def test_arrival_from_samples_and_from_runner() -> None:
    # Leader x = t reaches its slot (10, 0) at t = 10 by the samples; the runner says 9.6
    # (it detects at the physics step, so between samples); the follower at (9, 0) at t = 10.
    m = compute_metrics(make_scenario(), make_traj(IN_STEP, arrival_t=(math.nan, 9.6)))
    assert m["arrival_s"] == {"f": 10.0, "l": 9.6}
    assert m["reached"] is True
    assert m["time_to_target_s"] == 10.0
    assert m["arrived_count"] == 2
    assert m["final_goal_distance_m"] == {"f": 0.0, "l": 0.0}
    assert succeeded(m)


def test_arrival_uses_r_goal_of_the_slot() -> None:
    # Follower stops at x = 8.6: 0.4 m short of its slot (9, 0) is inside r_goal = 0.5 at t = 10
    # ... and at x = 8.4 (0.6 m short) it is not.
    inside = [*IN_STEP[:10], (8.6, 0.0)]
    outside = [*IN_STEP[:10], (8.4, 0.0)]
    m_in = compute_metrics(make_scenario(), make_traj(inside))
    m_out = compute_metrics(make_scenario(), make_traj(outside))
    assert m_in["arrival_s"]["f"] == 10.0 and m_in["reached"] is True
    assert m_out["arrival_s"]["f"] is None
    assert m_out["reached"] is False
    assert m_out["time_to_target_s"] is None
    assert m_out["final_goal_distance_m"]["f"] == pytest.approx(0.6)
    assert not succeeded(m_out)
    json.dumps(m_out, allow_nan=False)  # None, never NaN


def test_obstacle_contacts_are_counted_as_episodes_not_samples() -> None:
    # Obstacle (2, 0) r = 1.2: the leader (x = t) is inside at t = 1, 2, 3 (z = 1, 0, 1):
    # one episode of three samples; the follower (x = t - 1) at t = 2, 3, 4: one more.
    sc = make_scenario(obstacles=[(2.0, 0.0, 1.2)])
    m = compute_metrics(sc, make_traj(IN_STEP))
    assert m["collisions_obstacle"] == 2
    assert m["collisions_aircraft"] == 0
    assert m["collisions"] == 2
    assert m["min_clearance_m"] == pytest.approx(-1.2)  # z = 0 at the centre
    assert m["min_clearance_per_aircraft_m"] == {"f": pytest.approx(-1.2), "l": pytest.approx(-1.2)}
    kinds = sorted((c["aircraft"], c["with"], c["episodes"], c["first_t_s"]) for c in m["contacts"])
    assert kinds == [("f", "o1", 1, 2.0), ("l", "o1", 1, 1.0)]
    assert not succeeded(m)  # reached, but collided


def test_aircraft_contacts_two_separate_dips_are_two_episodes() -> None:
    # Separation is 1 m except at t = 7 (0.1 m) and t = 9 (0.15 m): two episodes below 0.2 m.
    qf = list(IN_STEP)
    qf[7] = (6.9, 0.0)
    qf[9] = (8.85, 0.0)
    m = compute_metrics(make_scenario(), make_traj(qf))
    assert m["collisions_aircraft"] == 2
    assert m["contacts"] == [
        {"kind": "aircraft", "aircraft": "f", "with": "l", "episodes": 2, "first_t_s": 7.0}
    ]
    assert m["min_separation_m"] == pytest.approx(0.1)
    # the follower is 0.15 m from its slot (9, 0) at t = 9: it arrived then
    assert m["arrival_s"]["f"] == 9.0


def test_contact_threshold_is_strict_and_clearance_is_edge_distance() -> None:
    # Obstacle (5, 1) r = 0.5; the leader passes (5, 0): z = 1, clearance 0.5, no contact.
    # The follower passes at (5, 0) too, one second later. Clearance 0.5 < 0.25? no: no violation.
    sc = make_scenario(obstacles=[(5.0, 1.0, 0.5)])
    m = compute_metrics(sc, make_traj(IN_STEP))
    assert m["collisions"] == 0
    assert m["min_clearance_m"] == pytest.approx(0.5)
    assert m["safety_violations"] == 0
    # same with the obstacle 0.2 m closer: clearance 0.3 ... and 0.4 m closer: 0.1 < m_s = 0.25
    m2 = compute_metrics(make_scenario(obstacles=[(5.0, 0.6, 0.5)]), make_traj(IN_STEP))
    assert m2["min_clearance_m"] == pytest.approx(0.1)
    assert m2["safety_violations"] == 2  # one episode per aircraft
    assert m2["collisions"] == 0


def test_formation_error_is_eq23_residual() -> None:
    # Follower displaced laterally by 0.3 m at t = 4 and 0.4 m at t = 5, else on its offset.
    qf = list(IN_STEP)
    qf[4] = (3.0, 0.3)
    qf[5] = (4.0, 0.4)
    m = compute_metrics(make_scenario(), make_traj(qf))
    fe = m["formation_error_m"]
    assert fe["max"] == pytest.approx(0.4)
    assert fe["final"] == pytest.approx(0.0)
    assert fe["mean"] == pytest.approx(0.7 / 11)
    assert fe["rms"] == pytest.approx(math.sqrt(0.25 / 11))
    # window [5 s, first arrival = 10 s] contains t = 5 only of the bumps
    assert fe["max_from_5s_to_first_arrival"] == pytest.approx(0.4)
    assert fe["at_8s"] == pytest.approx(0.0)


def test_formation_error_window_ends_at_first_arrival() -> None:
    # Leader arrives at t = 6 (runner's arrival_t); a bump at t = 7 is outside [5, 6].
    qf = list(IN_STEP)
    qf[7] = (6.0, 0.5)
    m = compute_metrics(make_scenario(), make_traj(qf, arrival_t=(math.nan, 6.0)))
    assert m["formation_error_m"]["max"] == pytest.approx(0.5)
    assert m["formation_error_m"]["max_from_5s_to_first_arrival"] == pytest.approx(0.0)


def test_tracking_error_uses_gamma_and_offsets() -> None:
    # gamma runs 0.5 m ahead of the leader in x: e_T = 0.5 for both (follower on its offset).
    gamma = [(k + 0.5, 0.0) for k in range(11)]
    m = compute_metrics(make_scenario(), make_traj(IN_STEP, gamma=gamma))
    tr = m["tracking_error_m"]
    assert tr["max"] == {"f": pytest.approx(0.5), "l": pytest.approx(0.5)}
    assert tr["final"] == {"f": pytest.approx(0.5), "l": pytest.approx(0.5)}
    assert tr["max_over_aircraft_at_8s"] == pytest.approx(0.5)


def test_path_length_per_aircraft() -> None:
    # follower flies the unit square's four sides (4 m) then stays; the leader 10 m straight
    qf = [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0), (0.0, 0.0)] + [(0.0, 0.0)] * 6
    m = compute_metrics(make_scenario(), make_traj(qf))
    assert m["path_length_m"] == {"f": pytest.approx(4.0), "l": pytest.approx(10.0)}


def test_identity_counts_and_json() -> None:
    m = compute_metrics(make_scenario(), make_traj(IN_STEP, stalls=(0, 2), escapes=(0, 1)))
    assert m["ids"] == ["f", "l"]
    assert m["leader"] == "l"
    assert m["method"] == "apf"
    assert m["plant"] == "di"
    assert m["navigation"] == "moving"
    assert m["stalls"] == {"f": 0, "l": 2}
    assert m["escapes"] == {"f": 0, "l": 1}
    assert m["stuck"] == {"f": False, "l": True}
    assert m["duration_s"] == 10.0 and m["samples"] == 11
    text = json.dumps(m, allow_nan=False)
    assert json.loads(text) == m


def test_no_obstacles_gives_null_clearance() -> None:
    m = compute_metrics(make_scenario(), make_traj(IN_STEP))
    assert m["min_clearance_m"] is None
    assert m["closest_approach"] == {"f": None, "l": None}
    json.dumps(m, allow_nan=False)


def test_closest_approach_side() -> None:
    # leader course (0,0) -> (10,0); obstacle at (5, -1): the leader passes north = left of it
    sc = make_scenario(obstacles=[(5.0, -1.0, 0.5)])
    m = compute_metrics(sc, make_traj(IN_STEP))
    ca = m["closest_approach"]["l"]
    assert ca == {"obstacle": "o1", "t_s": 5.0, "clearance_m": pytest.approx(0.5), "side": "left"}
    sc2 = make_scenario(obstacles=[(5.0, 1.0, 0.5)])
    assert compute_metrics(sc2, make_traj(IN_STEP))["closest_approach"]["l"]["side"] == "right"


def test_episode_counter() -> None:
    c = np.array([[1, 0], [1, 0], [0, 1], [1, 1], [0, 0], [1, 1]], dtype=bool)
    assert episodes(c).tolist() == [3, 2]
    assert episodes(np.zeros((0, 3), dtype=bool)).tolist() == [0, 0, 0]


def test_mismatched_trajectory_is_refused() -> None:
    tr = make_traj(IN_STEP)
    bad = Trajectory(
        ids=("x", "l"),
        t=tr.t,
        q=tr.q,
        psi=tr.psi,
        v=tr.v,
        heading_cmd=tr.heading_cmd,
        speed_cmd=tr.speed_cmd,
        gamma=tr.gamma,
        arrival_t=tr.arrival_t,
        stalls=tr.stalls,
        escapes=tr.escapes,
    )
    with pytest.raises(ValueError, match="ids"):
        compute_metrics(make_scenario(), bad)
    with pytest.raises(ValueError, match="obstacle ids"):
        compute_metrics(make_scenario(), tr, obstacle_ids=["a"])


def test_contacts_logged_by_the_runner_between_samples_count() -> None:
    # The samples never touch the obstacle, but the runner (which checks at the physics step)
    # logged a graze of o1 by the leader at t = 4.97 and one aircraft contact, in both
    # directions: one episode each, at the logged times.
    from dataclasses import replace

    from guidance.trajectory import FlightEvent

    sc = make_scenario(obstacles=[(5.0, 2.0, 0.5)])
    events = (
        FlightEvent(4.97, 1, "collision", "obstacle 0"),
        FlightEvent(6.02, 0, "collision", "aircraft 1"),
        FlightEvent(6.02, 1, "collision", "aircraft 0"),
        FlightEvent(7.0, 1, "stall", "not a contact"),
        FlightEvent(7.0, 1, "collision", "unparsable detail"),
    )
    tr = replace(make_traj(IN_STEP), events=events)
    m = compute_metrics(sc, tr)
    assert m["min_clearance_m"] == pytest.approx(1.5)  # the samples alone show no contact
    assert m["collisions_obstacle"] == 1 and m["collisions_aircraft"] == 1
    assert m["collisions"] == 2
    got = sorted((c["kind"], c["aircraft"], c["with"], c["first_t_s"]) for c in m["contacts"])
    assert got == [("aircraft", "f", "l", 6.02), ("obstacle", "l", "o1", 4.97)]
    # when the samples see the same contact, it is not counted twice
    qf = list(IN_STEP)
    qf[6] = (5.95, 0.0)
    tr2 = replace(make_traj(qf), events=events[1:3])
    assert compute_metrics(sc, tr2)["collisions_aircraft"] == 1
