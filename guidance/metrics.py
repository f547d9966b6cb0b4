"""Metrics of one flight (spec section 6; paper Definitions 3-4, eqs 21-23).

`compute_metrics(scenario, trajectory)` turns a `Trajectory` (from the offline runner or a
flight over MAVLink) into a JSON-serialisable dict: plain Python floats, ints, strings,
lists and dicts, with `None` where a value does not exist (never NaN or inf).

Definitions (spec section 6 and D22):
- slot of aircraft i: g_i = q_T + eps_i; arrival = first entry into ||q_i - g_i|| <= r_goal;
- clearance z_io - r_o (a contact, eq 22, is clearance < 0; a safety violation is < m_s);
- separation ||q_i - q_j|| (a contact, eq 21, is separation < d_coll_u);
- formation error e_F(t) = max over i != leader of ||q_i - q_l - eps_i|| (eq 23);
- tracking error e_T,i(t) = ||q_i - q_gamma - eps_i||.
Contacts are counted as episodes: a maximal run of consecutive samples in which one pair
(aircraft-obstacle or aircraft-aircraft) is in contact counts once.
"""

from __future__ import annotations

import math
import re
from typing import Any

import numpy as np
from numpy.typing import NDArray

from guidance.core.scenario import Scenario
from guidance.trajectory import Trajectory

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

# Times at which the spec's acceptance criteria read the formation and tracking errors
# (S0: e_F on [5 s, first arrival], max_i e_T,i(8 s); S4: e_F(8 s)).
FORMATION_WINDOW_START_S = 5.0
CHECK_TIME_S = 8.0


def _num(x: float | np.floating[Any] | np.integer[Any]) -> float | None:
    """A finite float, or None (JSON has no NaN)."""
    value = float(x)
    return value if math.isfinite(value) else None


def _nums(a: FloatArray) -> list[float | None]:
    return [_num(x) for x in np.asarray(a, dtype=np.float64).reshape(-1)]


def _check(scenario: Scenario, traj: Trajectory) -> None:
    n = scenario.formation.n
    if tuple(traj.ids) != tuple(scenario.ids):
        raise ValueError(f"trajectory ids {traj.ids} differ from the scenario's {scenario.ids}")
    t_len = traj.t.shape[0]
    if t_len == 0:
        raise ValueError("trajectory has no samples")
    if traj.q.shape != (t_len, n, 2):
        raise ValueError(f"trajectory q has shape {traj.q.shape}, expected ({t_len}, {n}, 2)")
    if not np.all(np.isfinite(traj.q)) or not np.all(np.isfinite(traj.t)):
        raise ValueError("trajectory t and q must be finite")
    if t_len > 1 and np.any(np.diff(traj.t) <= 0):
        raise ValueError("trajectory t must be strictly increasing")


def episodes(contact: BoolArray) -> NDArray[np.int64]:
    """Number of contact episodes per pair: rising edges along axis 0 of a (T, ...) mask."""
    c = np.asarray(contact, dtype=bool)
    if c.shape[0] == 0:
        return np.zeros(c.shape[1:], dtype=np.int64)
    starts = c[0].astype(np.int64) + np.sum(c[1:] & ~c[:-1], axis=0)
    return np.asarray(starts, dtype=np.int64)


_CONTACT_DETAIL = re.compile(r"^(obstacle|aircraft) (\d+)$")


def event_contacts(traj: Trajectory, m: int) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Contact episodes the runner itself logged ("collision" events), which it detects at the
    physics step, finer than the samples: (N, M) aircraft-obstacle and (N, N) aircraft-pair
    counts (symmetric: the larger of the two directions when both are logged)."""
    n = traj.n
    obstacle = np.zeros((n, m), dtype=np.int64)
    directed = np.zeros((n, n), dtype=np.int64)
    for ev in traj.events:
        match = _CONTACT_DETAIL.match(ev.detail) if ev.kind == "collision" else None
        if match is None or not 0 <= ev.aircraft < n:
            continue
        other = int(match.group(2))
        if match.group(1) == "obstacle" and other < m:
            obstacle[ev.aircraft, other] += 1
        elif match.group(1) == "aircraft" and other < n and other != ev.aircraft:
            directed[ev.aircraft, other] += 1
    return obstacle, np.maximum(directed, directed.T)


def _first_contact_times(traj: Trajectory) -> dict[tuple[str, int, int], float]:
    """Earliest logged collision time per (kind, aircraft, other); aircraft pairs as (i < j)."""
    out: dict[tuple[str, int, int], float] = {}
    for ev in traj.events:
        match = _CONTACT_DETAIL.match(ev.detail) if ev.kind == "collision" else None
        if match is None:
            continue
        kind, other = match.group(1), int(match.group(2))
        a, b = (ev.aircraft, other) if kind == "obstacle" else sorted((ev.aircraft, other))
        key = (kind, int(a), int(b))
        out[key] = min(out.get(key, math.inf), float(ev.t))
    return out


def clearance_series(scenario: Scenario, traj: Trajectory) -> FloatArray:
    """z_io(t) - r_o for every sample, aircraft and obstacle: shape (T, N, M)."""
    obs = scenario.obstacles
    d = traj.q[:, :, None, :] - obs.centre[None, None, :, :]
    return np.asarray(np.hypot(d[..., 0], d[..., 1]) - obs.radius[None, None, :], np.float64)


def separation_series(traj: Trajectory) -> FloatArray:
    """||q_i(t) - q_j(t)|| for every sample and pair: shape (T, N, N), inf on the diagonal."""
    d = traj.q[:, :, None, :] - traj.q[:, None, :, :]
    s = np.hypot(d[..., 0], d[..., 1])
    n = traj.q.shape[1]
    s[:, np.arange(n), np.arange(n)] = np.inf
    return np.asarray(s, dtype=np.float64)


def formation_error_series(scenario: Scenario, traj: Trajectory) -> FloatArray:
    """Eq. (23) residual: e_F(t) = max over i != leader of ||q_i - q_l - eps_i||, shape (T,)."""
    f = scenario.formation
    rel = traj.q - traj.q[:, f.leader : f.leader + 1, :] - f.eps[None, :, :]
    err = np.hypot(rel[..., 0], rel[..., 1])
    mask = np.arange(f.n) != f.leader
    if not np.any(mask):
        return np.zeros(traj.t.shape[0])
    return np.asarray(np.max(err[:, mask], axis=1), dtype=np.float64)


def tracking_error_series(scenario: Scenario, traj: Trajectory) -> FloatArray:
    """Spec 6: e_T,i(t) = ||q_i - q_gamma - eps_i||, shape (T, N)."""
    rel = traj.q - traj.gamma[:, None, :] - scenario.formation.eps[None, :, :]
    return np.asarray(np.hypot(rel[..., 0], rel[..., 1]), dtype=np.float64)


def goal_distance_series(scenario: Scenario, traj: Trajectory) -> FloatArray:
    """||q_i(t) - g_i||, shape (T, N)."""
    rel = traj.q - scenario.formation.goals[None, :, :]
    return np.asarray(np.hypot(rel[..., 0], rel[..., 1]), dtype=np.float64)


def arrival_times(scenario: Scenario, traj: Trajectory) -> FloatArray:
    """Spec D22: first time ||q_i - g_i|| <= r_goal, NaN if never, shape (N,).

    Takes the earlier of the first such sample and the runner's own `arrival_t` (which the
    offline runner detects at the physics step, finer than the samples).
    """
    inside = goal_distance_series(scenario, traj) <= scenario.params.r_goal_m
    first = np.argmax(inside, axis=0)
    sampled = np.where(np.any(inside, axis=0), traj.t[first], np.nan)
    own = np.asarray(traj.arrival_t, dtype=np.float64).reshape(-1)
    if own.shape != sampled.shape:
        raise ValueError(f"trajectory arrival_t has shape {own.shape}, expected {sampled.shape}")
    return np.asarray(np.fmin(sampled, own), dtype=np.float64)


def path_lengths(traj: Trajectory) -> FloatArray:
    """Length of each aircraft's sampled path, shape (N,)."""
    d = np.diff(traj.q, axis=0)
    return np.asarray(np.sum(np.hypot(d[..., 0], d[..., 1]), axis=0), dtype=np.float64)


def _value_at(t: FloatArray, series: FloatArray, at: float) -> float | None:
    """The sample at the last time <= at (None before the first sample)."""
    idx = int(np.searchsorted(t, at + 1e-9, side="right")) - 1
    return None if idx < 0 else _num(series[idx])


def _series_stats(e: FloatArray) -> dict[str, float | None]:
    return {
        "max": _num(np.max(e)),
        "mean": _num(np.mean(e)),
        "rms": _num(np.sqrt(np.mean(e * e))),
        "final": _num(e[-1]),
    }


def _closest_approach(
    scenario: Scenario, traj: Trajectory, clear: FloatArray, obstacle_ids: list[str]
) -> list[dict[str, Any] | None]:
    """Per aircraft: the obstacle approached closest, when, and on which side it passed.

    Side is relative to the aircraft's straight course from its start to its slot: "left"
    when e_course x (q_i - q_o) > 0 (the aircraft is counter-clockwise of the course line
    through the obstacle centre), "right" otherwise.

    Spec S3a writes the left-pass test as (q_5 - q_o) x e_course > 0; with the usual 2-D
    cross product a x b = a_x b_y - a_y b_x that sign means "right", contradicting its own
    words ("passes on the left", "CCW"). We follow the words: left = counter-clockwise.
    """
    out: list[dict[str, Any] | None] = []
    if scenario.obstacles.m == 0:
        return [None] * traj.n
    goals = scenario.formation.goals
    for i in range(traj.n):
        k_t, k_o = np.unravel_index(int(np.argmin(clear[:, i, :])), clear[:, i, :].shape)
        course = goals[i] - traj.q[0, i]
        rel = traj.q[k_t, i] - scenario.obstacles.centre[k_o]
        cross = float(course[0] * rel[1] - course[1] * rel[0])
        out.append(
            {
                "obstacle": obstacle_ids[int(k_o)],
                "t_s": _num(traj.t[k_t]),
                "clearance_m": _num(clear[k_t, i, k_o]),
                "side": "left" if cross > 0 else "right",
            }
        )
    return out


def compute_metrics(
    scenario: Scenario,
    trajectory: Trajectory,
    *,
    obstacle_ids: list[str] | None = None,
) -> dict[str, Any]:
    """Spec section 6 metrics of one flight, as a JSON-serialisable dict (None for n/a)."""
    traj = trajectory
    _check(scenario, traj)
    p = scenario.params
    t = np.asarray(traj.t, dtype=np.float64)
    n, m = scenario.formation.n, scenario.obstacles.m
    ids = list(scenario.ids)
    obs_ids = obstacle_ids if obstacle_ids is not None else [f"o{k + 1}" for k in range(m)]
    if len(obs_ids) != m:
        raise ValueError(f"{len(obs_ids)} obstacle ids for {m} obstacles")

    arrival = arrival_times(scenario, traj)
    reached = bool(np.all(np.isfinite(arrival)))
    goal_dist = goal_distance_series(scenario, traj)

    clear = clearance_series(scenario, traj)  # (T, N, M)
    obstacle_contacts = episodes(clear < 0.0)  # (N, M)
    safety_violations = episodes(clear < p.m_s_m)
    sep = separation_series(traj)  # (T, N, N)
    iu, ju = np.triu_indices(n, k=1)
    pair_sep = sep[:, iu, ju]  # (T, pairs)
    aircraft_contacts = episodes(pair_sep < p.d_coll_u_m)  # (pairs,)
    # a contact shorter than a sample period shows only in the runner's own events
    logged_o, logged_a = event_contacts(traj, m)
    obstacle_contacts = np.maximum(obstacle_contacts, logged_o)
    aircraft_contacts = np.maximum(aircraft_contacts, logged_a[iu, ju])

    contacts: list[dict[str, Any]] = []
    first_logged = _first_contact_times(traj)
    for i, o in zip(*np.nonzero(obstacle_contacts), strict=True):
        touching = clear[:, i, o] < 0.0
        first = float(t[int(np.argmax(touching))]) if np.any(touching) else math.inf
        first = min(first, first_logged.get(("obstacle", int(i), int(o)), math.inf))
        contacts.append(
            {
                "kind": "obstacle",
                "aircraft": ids[int(i)],
                "with": obs_ids[int(o)],
                "episodes": int(obstacle_contacts[i, o]),
                "first_t_s": _num(first),
            }
        )
    for k in np.nonzero(aircraft_contacts)[0]:
        touching = pair_sep[:, k] < p.d_coll_u_m
        first = float(t[int(np.argmax(touching))]) if np.any(touching) else math.inf
        first = min(first, first_logged.get(("aircraft", int(iu[k]), int(ju[k])), math.inf))
        contacts.append(
            {
                "kind": "aircraft",
                "aircraft": ids[int(iu[k])],
                "with": ids[int(ju[k])],
                "episodes": int(aircraft_contacts[k]),
                "first_t_s": _num(first),
            }
        )

    e_f = formation_error_series(scenario, traj)
    first_arrival = float(np.nanmin(arrival)) if np.any(np.isfinite(arrival)) else math.inf
    window = (t >= FORMATION_WINDOW_START_S) & (t <= first_arrival)
    formation = _series_stats(e_f)
    formation["max_from_5s_to_first_arrival"] = (
        _num(np.max(e_f[window])) if np.any(window) else None
    )
    formation["at_8s"] = _value_at(t, e_f, CHECK_TIME_S)

    e_t = tracking_error_series(scenario, traj)
    at8 = int(np.searchsorted(t, CHECK_TIME_S + 1e-9, side="right")) - 1
    tracking = {
        "max": dict(zip(ids, _nums(np.max(e_t, axis=0)), strict=True)),
        "final": dict(zip(ids, _nums(e_t[-1]), strict=True)),
        "max_over_aircraft_at_8s": _num(np.max(e_t[at8])) if at8 >= 0 else None,
    }

    per_min_clear = np.min(clear, axis=(0, 2)) if m else np.full(n, np.nan)
    per_min_sep = np.min(sep, axis=(0, 2)) if n > 1 else np.full(n, np.nan)

    return {
        "ids": ids,
        "leader": ids[scenario.formation.leader],
        "method": str(scenario.method),
        "plant": str(scenario.plant),
        "navigation": str(p.nav_mode),
        "duration_s": _num(t[-1] - t[0]),
        "samples": int(t.shape[0]),
        "reached": reached,
        "time_to_target_s": _num(np.max(arrival)) if reached else None,
        "arrival_s": dict(zip(ids, _nums(arrival), strict=True)),
        "arrived_count": int(np.sum(np.isfinite(arrival))),
        "final_goal_distance_m": dict(zip(ids, _nums(goal_dist[-1]), strict=True)),
        "collisions": int(np.sum(obstacle_contacts) + np.sum(aircraft_contacts)),
        "collisions_obstacle": int(np.sum(obstacle_contacts)),
        "collisions_aircraft": int(np.sum(aircraft_contacts)),
        "contacts": contacts,
        "safety_violations": int(np.sum(safety_violations)),
        "safety_margin_m": _num(p.m_s_m),
        "collision_distance_m": _num(p.d_coll_u_m),
        "min_separation_m": _num(np.min(pair_sep)) if n > 1 else None,
        "min_clearance_m": _num(np.min(clear)) if m else None,
        "min_clearance_per_aircraft_m": dict(zip(ids, _nums(per_min_clear), strict=True)),
        "min_separation_per_aircraft_m": dict(zip(ids, _nums(per_min_sep), strict=True)),
        "closest_approach": dict(
            zip(ids, _closest_approach(scenario, traj, clear, obs_ids), strict=True)
        ),
        "formation_error_m": formation,
        "tracking_error_m": tracking,
        "path_length_m": dict(zip(ids, _nums(path_lengths(traj)), strict=True)),
        "stalls": dict(zip(ids, [int(x) for x in traj.stalls], strict=True)),
        "escapes": dict(zip(ids, [int(x) for x in traj.escapes], strict=True)),
        "stuck": dict(zip(ids, [bool(x > 0) for x in traj.stalls], strict=True)),
    }


def succeeded(metrics: dict[str, Any]) -> bool:
    """A mission succeeded when every aircraft reached its slot with no collision."""
    return bool(metrics["reached"]) and int(metrics["collisions"]) == 0
