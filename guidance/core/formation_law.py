"""The formation control law, eq 20: u = u_alpha + u_beta + u_gamma, with eqs 32-33 and the methods.

Public API (pure, explicit state, no clock):

    law = GuidanceLaw(formation, params, limits, method, plant, control_dt_s)
    state = law.initial_state(q0, t0)
    state, out = law.tick(state, q, psi, v, obstacles, t, active=None)

Mid-flight changes: pass a new obstacle list every tick; change the target or the offsets
with `law.with_formation(new_formation)` (same aircraft count; the navigation point
re-anchors at its current position toward a new target); mark a lost aircraft with
`active[i] = False` (it leaves the graph and the others re-form, see `reform_adjacency`);
name a new leader with `promote_leader`. Arrived aircraft (D22) get no further commands
(u = 0, setpoint = their current heading and speed): the offline runner freezes them,
the service hands them to loiter; or, with `keep_arrived` (station keeping), they stay
under the law and the others see them moving.

Methods (spec section 0): `apf` (all k_p = 0 so w = 1; no Alg. 1 action, the stall
detector only flags), `ltm-literal` (LTM weights + Alg. 1 boosting), `ltm-apf` (plus E1-E3).

Where this departs from or extends the spec (each found by a failing case, see comments):
- E1 open sectors carry the eq 4-5 distance factor (avoidance_strategy.candidates);
- through an admitted gap the walls' repulsion loses its part pointing away from the
  sub-goal (as E3 does toward the goal);
- arrived (frozen) aircraft are E1 obstacles of radius d_coll (on the line to the goal), and
  for the FW plant with E4 off also when they lie on the current heading within
  `extra["frozen_look_m"]` (2.5 m);
- an E1 episode outlives its look-ahead block by `extra["e1_hold_s"]` (1 s), keeping the side;
  while it coasts so (the view clear) it flies on only through a gap it holds;
- E1 counts a gap whose sector contains the reference bearing as on the latched side
  (`e1_gap_ahead`), keeps a held gap off the latched side, and holds an open sector only
  while the same obstacle bounds it (formation_law._hold_passage);
- E1 keeps its latched side when the flip would need a turn whose minimum-radius circle cuts a
  limit circle (`e1_keep_side`; looks for the side in the +-pi view first), and keeps the
  passage it holds when that has left the view (which is centred on the goal's bearing) while
  still ahead of the heading and the flip would turn back, more than pi/2 off the heading
  (`e1_no_turn_back`, _held_ahead);
- E1 keeps a held gap one of whose walls has left the +-pi/2 view (it then shows as the open
  sector beyond the other wall) while the aircraft is short of it and it is still admissible
  (`e1_gap_out_of_view`, keep_gap_out_of_view);
- E4 predictive inter-aircraft separation (guidance/core/separation.py; `sep_*` parameters):
  closest point of approach within a horizon, shared by transmission P_f between two
  aircraft under control, all of it for the one meeting an arrived aircraft; once the
  navigation point has stopped, a pair that E5 will fly to their slots (both within
  `capture_r_m`, outside eq 10's domain) is judged along those pursuit paths, not the
  straight line (separation.pursuit_miss); for the FW plant, behind another aircraft within
  `sep_trail_m` through gaps whose wall both hold, a follower flies no faster than it
  (separation.trail_speed_cap: a gap one aircraft wide leaves E4 no sideways);
- D22 capture: while the slot lies inside the minimum turn circle, the FW flies straight
  (not while it separates from another aircraft, E4 or inside eq 10's domain);
  E5: within `capture_r_m` of the slot (and clear of obstacles, episodes and E4) it pursues
  the slot at up to the full turn rate;
- D22's freeze of an arrived aircraft is the offline runner's; with `keep_arrived` (the
  service's station keeping) it stays under the law and moving for the others;
- E7 (off by default: `keep_orbit_r_m` > 0, `keep_arrived`, moving navigation; departs
  from D5's navigation point that stops at the target; see LawParams for why it is off):
  once every active aircraft has arrived, or `keep_orbit_wait_s` after the
  point stopped, it goes on round a clockwise circle of `keep_orbit_r_m` through the target
  at `keep_orbit_v_m_s`, begun on the leader's heading, and the formation flies it rigidly
  (fixed-wings cannot stop: each pursuing its own fixed slot, their loops drifted out of
  phase and E4 threw one into a neighbour's; within 20 s of keeping S1 came below sep_d in
  16 of 40 seeds, none on the orbit (1.24 m least), S6 in 17 of 40, 3 on it:
  bench/bench_station_keeping.py, tests/core/test_station_keeping.py);
- E6 (FW): a commanded heading into an obstacle's limit circle nearer than the turn radius
  plus `guard_react_s` of flight is turned to the circle's tangent (obstacle_guard), on a
  side latched while the guard turns it off that obstacle tick after tick (LawState.guard_latch);
- u is capped by norm at U_ABS_MAX before the saturations (numerics only).
E1's refinements, E4 and E5 act in `ltm-apf` only: `apf` and `ltm-literal` fly bit for bit
as before them.

Speed (no effect on results): at N = 5 a numpy call's ~1 us overhead, not arithmetic, is
the cost of a tick, so the element-wise blocks (fw_command, obstacle_repulsion,
e1_episodes, follow_passages, _hold_passage, _choose's masks) have plain-float paths for
up to _SMALL_FLEET_N aircraft that do the same IEEE operations in the same order
(tests/core/test_fast_paths.py holds them to the vectorised forms, bit for bit). Arrays a
tick returns in its LawState are never written afterwards: unchanged ones are shared with
the next state, and the law's constant ones (all active, no sub-goals) are read-only.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import breadth_first_order
from scipy.spatial import cKDTree

from guidance.core import avoidance_strategy as avs
from guidance.core import escape as esc
from guidance.core import obstacle_guard as guard
from guidance.core import separation as sep
from guidance.core.kinematics import (
    Setpoint,
    TurnLead,
    inner_loop_gain,
    saturate,
    turn_rate_limit,
    wrap,
    wrap_float,
)
from guidance.core.light_transmission import (
    DENSE_PAIR_LIMIT,
    SMALL_PAIR_LIMIT,
    Pairs,
    filter_transmission,
    light_transmission,
    ltm_weight_table,
    near_pairs,
    pair_lists,
)
from guidance.core.params import EXTRA_DEFAULTS, LawParams, Limits, Method, NavMode, Plant
from guidance.core.potential_fields import (
    S_EFF_MIN_M,
    barrier_force,
    bump_s,
    phi_scalar,
    unit_normals,
)
from guidance.core.scenario import Formation, Obstacles


def _nz(mask: NDArray[np.bool_]) -> NDArray[np.intp]:
    """Indices of the true entries (np.flatnonzero without its ravel)."""
    return np.nonzero(mask)[0]


FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]
BoolArray = NDArray[np.bool_]

_NO_PAIRS = Pairs(
    np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.intp), np.zeros((0, 2)), np.zeros(0)
)
_NO_INDEX = np.zeros(0, dtype=np.intp)
_NO_INDEX.setflags(write=False)
_SMALL_PAIRS_N = 8  # _inter_pairs: up to this many aircraft, plain Python floats
# fw_command: up to this many aircraft in plain floats (at N = 5 numpy's ~1 us per call on
# tiny arrays, not arithmetic, is the cost of a tick: bench/bench_tick.py)
_SMALL_FLEET_N = 16
U_ABS_MAX = 1e6  # m/s^2: a finite ceiling on u before the saturations (spec 1.4 numerics)
HALF_PI = 0.5 * math.pi


def reform_adjacency(adjacency: FloatArray, active: BoolArray, leader: int) -> FloatArray:
    """Remove inactive aircraft from the graph so every active follower still reaches the leader.

    An active i that listened to a lost j inherits j's sources (transitively through lost
    aircraft); an active follower that still cannot reach the leader listens to it directly.
    A lost leader leaves the followers without one: call `promote_leader` first.
    """
    a = np.asarray(adjacency, dtype=np.float64) != 0.0
    n = a.shape[0]
    act = np.asarray(active, dtype=bool).reshape(-1)
    if a.shape != (n, n) or act.shape != (n,):
        raise ValueError(f"reform_adjacency: adjacency {a.shape} and active {act.shape} disagree")
    if not 0 <= leader < n:
        raise ValueError(f"reform_adjacency: leader {leader} is not an aircraft index")
    lost = ~act
    if np.count_nonzero(lost):
        for _ in range(n):
            via = (a[:, lost].astype(np.int64) @ a[lost, :].astype(np.int64)) > 0
            grown = a | via
            np.fill_diagonal(grown, False)
            if np.array_equal(grown, a):
                break
            a = grown
        a[lost, :] = False
        a[:, lost] = False
    a[leader, :] = False
    if act[leader]:
        reach = breadth_first_order(
            csr_matrix(a.T.astype(np.int8)), leader, directed=True, return_predecessors=False
        )
        ok = np.zeros(n, dtype=bool)
        ok[np.asarray(reach, dtype=np.intp)] = True
        orphan = act & ~ok
        orphan[leader] = False
        a[orphan, leader] = True
    out: FloatArray = a.astype(np.float64)
    return out


def promote_leader(
    formation: Formation, active: BoolArray, new_leader: int | None = None
) -> Formation:
    """Name a new leader (default: the active follower whose slot is nearest the old leader's).

    Slots are kept where they were: eps' = eps - eps[new], target' = target + eps[new], so
    every g_i = target + eps_i is unchanged; the graph is re-formed around the new leader.
    """
    act = np.asarray(active, dtype=bool).reshape(-1)
    if act.shape != (formation.n,):
        raise ValueError(f"promote_leader: active must have {formation.n} entries")
    if not np.count_nonzero(act):
        raise ValueError("promote_leader: no active aircraft to lead")
    if new_leader is None:
        d = np.sqrt(np.sum((formation.eps - formation.eps[formation.leader]) ** 2, axis=1))
        d = np.where(act, d, np.inf)
        if act[formation.leader]:
            d[formation.leader] = np.inf if np.sum(act) > 1 else 0.0
        new_leader = int(np.argmin(d))
    if not (0 <= new_leader < formation.n and act[new_leader]):
        raise ValueError(f"promote_leader: aircraft {new_leader} is not an active aircraft")
    shift = formation.eps[new_leader].copy()
    adj = np.array(formation.adjacency, dtype=np.float64)
    # the old leader (if still active) listens to the new one
    if act[formation.leader] and formation.leader != new_leader:
        adj[formation.leader, new_leader] = 1.0
    adj = reform_adjacency(adj, act, new_leader)
    return Formation(adj, formation.eps - shift, new_leader, formation.target + shift)


def consensus_term(
    q: FloatArray,
    p: FloatArray,
    eps: FloatArray,
    adjacency: FloatArray,
    w1: FloatArray,
    f_dis: FloatArray | None,
    prm: LawParams,
    deg: FloatArray | None = None,
) -> FloatArray:
    """Eq 20 u_alpha = f_dis sum_j a_ij [-c1a k_a w1 e_ij + c2a (p_j - p_i)] (D3, D4, D19).

    f_dis None: 1 for every aircraft; deg: the row sums of adjacency as a column, if known.
    """
    r = q - eps
    if deg is None:
        deg = np.add.reduce(adjacency, axis=1)[:, None]  # adjacency.sum(axis=1), no wrapper
    e_sum = deg * r - adjacency @ r
    p_sum = adjacency @ p - deg * p
    out: FloatArray = -prm.c1_alpha * prm.k_a * w1[:, None] * e_sum + prm.c2_alpha * p_sum
    if f_dis is not None:  # else x * 1.0, which is x
        out = f_dis[:, None] * out
    return out


def navigation_term(
    q: FloatArray, p: FloatArray, q_nav: FloatArray, p_nav: FloatArray, prm: LawParams
) -> FloatArray:
    """Eq 20 u_gamma = -c1g (q_i - q_nav,i) - c2g (p_i - p_nav,i) (D5)."""
    out: FloatArray = -prm.c1_gamma * (q - q_nav) - prm.c2_gamma * (p - p_nav)
    return out


def unreachable_by_turning(
    q: FloatArray,
    psi: FloatArray,
    v: FloatArray,
    goal: FloatArray,
    limits: Limits,
    cos_sin: tuple[FloatArray, FloatArray] | None = None,
    reach_m: float = 0.0,
) -> BoolArray:
    """D22 capture: the goal lies inside the minimum-radius turn circle on its own side.

    Extension of D22 (not in the spec): a fixed-wing cannot reach such a point by turning
    toward it and settles into a loiter around its slot just outside r_goal (seen in the
    Monte Carlo: orbits at 0.53-0.58 m with r_goal = R_min = 0.5 m). Flying straight until
    the goal leaves the circle, then turning in, is the Dubins way out.
    `cos_sin` = (cos psi, sin psi) when the caller has them already. With reach_m > 0 the
    goal counts as reached within reach_m, so it is out of reach only when the turn circle
    passes farther than that from it (centre within r_turn - reach_m of the goal).
    """
    r_turn = v / turn_rate_limit(v, limits)
    c, s = (np.cos(psi), np.sin(psi)) if cos_sin is None else cos_sin
    gx, gy = goal[:, 0], goal[:, 1]
    qx, qy = q[:, 0], q[:, 1]
    side = np.where(c * (gy - qy) - s * (gx - qx) >= 0.0, 1.0, -1.0)
    sr = side * r_turn
    # the same operations as q + sr (-s, c) column by column (bit for bit)
    ox = gx - (qx + sr * -s)
    oy = gy - (qy + sr * c)
    if reach_m > 0.0:
        inner = np.maximum(r_turn - reach_m, 0.0)
        return np.asarray(ox * ox + oy * oy < (inner * (1.0 - 1e-9)) ** 2, dtype=bool)
    return np.asarray(ox * ox + oy * oy < (r_turn * (1.0 - 1e-9)) ** 2, dtype=bool)


def fw_command(
    u: FloatArray,
    q: FloatArray,
    psi: FloatArray,
    v: FloatArray,
    cos_sin: tuple[FloatArray, FloatArray],
    goals: FloatArray,
    to_goal: FloatArray,
    dist_goal: FloatArray,
    ctrl: BoolArray,
    all_ctrl: bool,
    episode: BoolArray,
    repelled: BoolArray,
    separating: BoolArray,
    gamma_stopped: bool,
    capture_r_m: float,
    goal_reach_m: float,
    limits: Limits,
    turn: TurnLead,
    lead_v: float,
) -> tuple[FloatArray, FloatArray]:
    """Eqs 16-18 for the FW plant: the heading and speed setpoints of u (with D22 and E5).

    n = H^-1 u (eq 16, as kinematics.accel_to_overload, on the cos/sin the tick has already
    computed and with v clamped to [v_min, v_max] so H is invertible), saturated by eq 18;
    once the navigation point has stopped, the D22 capture (fly straight while the slot is
    inside the turn circle, `unreachable_by_turning`; with reach_m = goal_reach_m where E5
    can pursue) and, for capture_r_m > 0, E5 (below);
    then the setpoint that makes the inner loop fly n over one period (kinematics module:
    `turn` inverts the heading loop up to its saturation, lead_v = T / inner-loop gain).
    Aircraft not under control keep psi and v_eff.
    Up to _SMALL_FLEET_N aircraft in plain floats (`_fw_command_small`, bit for bit).
    """
    if q.shape[0] <= _SMALL_FLEET_N:
        return _fw_command_small(
            u, q, psi, v, cos_sin, goals, to_goal, dist_goal, ctrl, episode, repelled,
            separating, gamma_stopped, capture_r_m, goal_reach_m, limits, turn, lead_v,
        )  # fmt: skip
    c, s = cos_sin
    lim = limits
    v_eff = np.minimum(np.maximum(v, lim.v_min_m_s), lim.v_max_m_s)
    n_v = u[:, 0] * c + u[:, 1] * s
    n_psi = (u[:, 1] * c - u[:, 0] * s) / v_eff
    w_lim = turn_rate_limit(v_eff, lim)  # E5 and the heading step need it too
    n_v, n_psi = saturate(n_v, n_psi, v_eff, lim, w_lim)
    heading: FloatArray | None = None
    if gamma_stopped:
        # (not while separating from another aircraft, E4 or inside eq 10's domain: flying
        # straight then overrode the push away, and two aircraft station keeping at
        # neighbouring slots met head-on, each holding its heading, S1 over lossy links)
        straight = ctrl & ~episode & ~repelled & ~separating
        bare = unreachable_by_turning(q, psi, v_eff, goals, lim, (c, s))
        if capture_r_m > 0.0:
            # robustness extension (ltm-apf): where E5 will pursue (below), arrival is
            # entering the r_goal disc at up to the full turn rate, so the slot is out
            # of reach only if that turn's circle passes more than r_goal from it; the
            # bare test (the slot inside the circle) made fly-straight and turn-in
            # alternate round a slot 0.9-1 m away, an orbit that 2 cm of noise found
            # in S6 (uav4 arriving at 25 s, not 8.5 s). Where E5 does not pursue, the
            # PD law's gentler turn keeps the bare test (its orbit at 0.55 m)
            can_pursue = ~separating & (dist_goal < capture_r_m)
            if np.count_nonzero(can_pursue):
                wide = unreachable_by_turning(q, psi, v_eff, goals, lim, (c, s), goal_reach_m)
                bare = np.where(can_pursue, wide, bare)
        straight &= bare
        n_psi = np.where(straight, 0.0, n_psi)
        if capture_r_m > 0.0:
            # E5 (extension beyond the paper and the spec): pure pursuit of the slot at
            # up to the full turn rate once within capture_r of it, clear of obstacles,
            # of other aircraft (eq 10 domain, E4) and out of any episode; a pursuer
            # whose target lies outside its turn circles reaches it, while the PD law's
            # gentler turn can settle into an orbit just outside r_goal (Monte Carlo:
            # the leader orbiting its slot at 0.6 m for 30 s)
            pursue = ctrl & ~episode & ~repelled & ~separating & ~straight
            pursue &= dist_goal < capture_r_m
            if np.count_nonzero(pursue):
                off = wrap(np.arctan2(to_goal[:, 1], to_goal[:, 0]) - psi)
                n_pur = np.clip(off / turn.lead_s, -w_lim, w_lim)
                n_psi = np.where(pursue, n_pur, n_psi)
                # the pursuer flies the full rate the reach test assumes (TurnLead: the
                # linear step flew 105 of 115 deg/s at 1 m/s, a 0.54 m circle round
                # the slot, and an ArduPlane flight orbited its slot at 0.52-0.57 m)
                step = np.where(pursue, turn.steps(n_pur, w_lim), n_psi * turn.lead_s)
                heading = wrap(psi + step)
    if heading is None:
        heading = wrap(psi + n_psi * turn.lead_s)
    if not all_ctrl:
        heading = np.where(ctrl, heading, psi)
    speed = np.minimum(
        np.maximum(
            v_eff + (n_v * lead_v if all_ctrl else np.where(ctrl, n_v * lead_v, 0.0)),
            lim.v_min_m_s,
        ),
        lim.v_max_m_s,
    )
    return heading, speed


def obstacle_repulsion(
    pairs: Pairs,
    centre: FloatArray,
    d_lim: FloatArray,
    w2: FloatArray,
    p: FloatArray,
    p_nav: FloatArray,
    mode: IntArray | None,
    goals: FloatArray,
    to_goal: FloatArray,
    dist_goal: FloatArray,
    gap_bounds: IntArray | None,
    subgoal: FloatArray,
    q: FloatArray,
    prm: LawParams,
) -> tuple[FloatArray, BoolArray]:
    """Eq 20's u_beta from the obstacles (eq 9, D12, D20) and which aircraft are in a domain.

    Per (aircraft, obstacle) pair: the barrier force w2 c1_beta [phi(s) - phi(rho0)] along the
    normal (eq 33), less the damping c2_beta h(s) (Lambda . (p - p_nav)) of eqs 32-33;
    `mode` (ltm-apf: the escape modes) applies E3's projection to the pairs of an NR escape,
    `gap_bounds` (rows of an admitted E1 gap, else None) the E1 projection toward the
    sub-goal. Returns (u_beta (N, 2), repelled: some s_io <= rho0).
    Up to SMALL_PAIR_LIMIT pairs and _SMALL_FLEET_N aircraft in plain floats
    (`_obstacle_repulsion_small`, bit for bit).
    """
    n = q.shape[0]
    if pairs.k <= SMALL_PAIR_LIMIT and n <= _SMALL_FLEET_N:
        return _obstacle_repulsion_small(
            pairs, centre, d_lim, w2, p, p_nav, mode, goals, to_goal, dist_goal, gap_bounds,
            subgoal, prm, q,
        )  # fmt: skip
    u_beta = np.zeros((n, 2))
    repelled = np.zeros(n, dtype=bool)
    if not pairs.k:
        return u_beta, repelled
    pi = pairs.i
    dl = d_lim[pairs.o]
    nhat = unit_normals(pairs.d, pairs.z)
    s_o = pairs.z - dl  # the barrier's s (eq 9), also the bump's and the domain's
    mag = prm.c1_beta * w2[pi] * barrier_force(s_o, prm.b0_bar, prm.c0_m, prm.rho0_m)
    force = mag[:, None] * nhat
    if mode is not None:
        nr = mode[pi] == esc.MODE_NR
        if np.count_nonzero(nr):
            dg = goals[pi] - centre[pairs.o]
            zg = np.sqrt(dg[:, 0] ** 2 + dg[:, 1] ** 2)
            nr &= (zg > dl) & (zg <= dl + prm.rho0_m)
            if np.count_nonzero(nr):
                k = _nz(nr)
                eg = to_goal[pi[k]] / np.maximum(dist_goal[pi[k]], 1e-9)[:, None]
                force[k] = esc.nr_projection(force[k], eg)
    # E1 extension (departure from the spec): through a passage that Algorithm 2
    # admitted, the walls' repulsion keeps its lateral part but loses the part that
    # points back, away from the sub-goal (as E3 does toward the goal); otherwise the
    # two walls' summed push-back makes a local minimum at the mouth of every gap
    # (seen in random fields: a UAV circling in front of a 1.5 m gap).
    through: BoolArray | None = None
    if gap_bounds is not None:
        through = (pairs.o == gap_bounds[pi, 0]) | (pairs.o == gap_bounds[pi, 1])
    if through is not None and np.count_nonzero(through):
        k = _nz(through)
        to_s = subgoal[pi[k]] - q[pi[k]]
        es = to_s / np.maximum(np.sqrt(np.sum(to_s * to_s, axis=1)), 1e-9)[:, None]
        force[k] = esc.nr_projection(force[k], es)
    h = bump_s(s_o, prm.rho0_m)
    rel = p[pi] - p_nav[pi]
    radial = np.sum(nhat * rel, axis=1)
    force -= (prm.c2_beta * h * radial)[:, None] * nhat
    repelled[pi[s_o <= prm.rho0_m]] = True
    u_beta[:, 0] += np.bincount(pi, weights=force[:, 0], minlength=n)
    u_beta[:, 1] += np.bincount(pi, weights=force[:, 1], minlength=n)
    return u_beta, repelled


def _obstacle_repulsion_small(
    pairs: Pairs,
    centre: FloatArray,
    d_lim: FloatArray,
    w2: FloatArray,
    p: FloatArray,
    p_nav: FloatArray,
    mode: IntArray | None,
    goals: FloatArray,
    to_goal: FloatArray,
    dist_goal: FloatArray,
    gap_bounds: IntArray | None,
    subgoal: FloatArray,
    prm: LawParams,
    q: FloatArray,
) -> tuple[FloatArray, BoolArray]:
    """`obstacle_repulsion` in plain floats, bit for bit, for few pairs (~40 numpy calls fewer).

    The same IEEE operations per pair in the same order (potential_fields.barrier_force,
    bump_s and unit_normals, escape.nr_projection; a sum over the 2 columns is a + b, and
    np.bincount adds the pairs in order from 0.0); exp, expm1 and cos stay in numpy, one
    call each, since libm's results differ in the last bit. A pair outside its repulsion
    domain (s > rho0: barrier force 0, bump h(s) = 0, as s/rho0 >= 1 and cos(pi) = -1)
    adds a signed zero to a sum that starts at +0.0, so it is skipped.
    """
    n = q.shape[0]
    if not pairs.k:
        return np.zeros((n, 2)), np.zeros(n, dtype=bool)
    il, ol, zl, dvec = pair_lists(pairs)
    dll = d_lim.tolist()
    rho0 = prm.rho0_m
    s_all = [z - dll[o] for z, o in zip(zl, ol, strict=True)]  # eq 9's s per pair
    dom = [(j, s) for j, s in enumerate(s_all) if s <= rho0]
    if not dom:
        return np.zeros((n, 2)), np.zeros(n, dtype=bool)
    w2l = w2.tolist()
    b0, c0 = prm.b0_bar, prm.c0_m
    # eq 9 (barrier_phi): x = s_eff / c, s_eff = max(s, S_EFF_MIN_M); eqs 32-33 (bump_s):
    # the cosine's argument for the pairs on it
    nx_arr = np.array([-((S_EFF_MIN_M if s < S_EFF_MIN_M else s) / c0) for _, s in dom])
    em1, ex = np.expm1(nx_arr).tolist(), np.exp(nx_arr).tolist()
    on_cos = [m for m, (_, s) in enumerate(dom) if s / rho0 >= 0.5]
    cos_l = (
        np.cos(np.array([math.pi * (dom[m][1] / rho0 - 0.5) / 0.5 for m in on_cos])).tolist()
        if on_cos
        else []
    )
    mid = dict(zip(on_cos, cos_l, strict=True))
    phi_rho = _phi_scalar_cached(rho0, b0, c0)
    mode_l = mode.tolist() if mode is not None else None
    gb = gap_bounds.tolist() if gap_bounds is not None else None
    pl, pnl = p.tolist(), p_nav.tolist()
    c1b, c2b = prm.c1_beta, prm.c2_beta
    ub = [0.0] * (2 * n)  # u_beta row-major: (x, y) of aircraft i at 2 i, 2 i + 1
    rep = [False] * n
    for m, (j, _) in enumerate(dom):
        i, o, z = il[j], ol[j], zl[j]
        dx, dy = dvec[j]
        nx, ny = (dx / z, dy / z) if z > 0.0 else (0.0, 0.0)  # unit_normals
        om = -em1[m]
        mag = c1b * w2l[i] * (((b0 / c0) * ex[m]) / (om * om) - phi_rho)
        fx, fy = mag * nx, mag * ny
        if mode_l is not None and mode_l[i] == esc.MODE_NR:
            gx, gy = goals[i].tolist()
            cx, cy = centre[o].tolist()
            dgx, dgy = gx - cx, gy - cy
            zg = math.sqrt(dgx * dgx + dgy * dgy)
            dl = dll[o]
            if zg > dl and zg <= dl + rho0:
                tx, ty = to_goal[i].tolist()
                dg = max(float(dist_goal[i]), 1e-9)
                fx, fy = _project_small(fx, fy, tx / dg, ty / dg)
        if gb is not None and (o == gb[i][0] or o == gb[i][1]):
            sx, sy = subgoal[i].tolist()
            qx, qy = q[i].tolist()
            tx, ty = sx - qx, sy - qy
            ds = max(math.sqrt(tx * tx + ty * ty), 1e-9)
            fx, fy = _project_small(fx, fy, tx / ds, ty / ds)
        h = 0.5 * (1.0 + mid[m]) if m in mid else 1.0  # s/rho0 < 0.5: h = 1
        px, py = pl[i]
        vx, vy = pnl[i]
        radial = nx * (px - vx) + ny * (py - vy)
        damp = c2b * h * radial
        ub[2 * i] += fx - damp * nx
        ub[2 * i + 1] += fy - damp * ny
        rep[i] = True
    return np.array(ub, dtype=np.float64).reshape(n, 2), np.array(rep, dtype=bool)


@functools.lru_cache(maxsize=16)
def _phi_scalar_cached(rho: float, b_bar: float, c: float) -> float:
    """potential_fields.phi_scalar, once per parameter set (phi(rho) of eq 9, D12)."""
    return phi_scalar(rho, b_bar, c)


def _project_small(fx: float, fy: float, ex: float, ey: float) -> tuple[float, float]:
    """escape.nr_projection for one force: F - min(0, F . e) e."""
    dot = fx * ex + fy * ey
    m = min(0.0, dot)
    return fx - m * ex, fy - m * ey


def _fw_command_small(
    u: FloatArray,
    q: FloatArray,
    psi: FloatArray,
    v: FloatArray,
    cos_sin: tuple[FloatArray, FloatArray],
    goals: FloatArray,
    to_goal: FloatArray,
    dist_goal: FloatArray,
    ctrl: BoolArray,
    episode: BoolArray,
    repelled: BoolArray,
    separating: BoolArray,
    gamma_stopped: bool,
    capture_r_m: float,
    goal_reach_m: float,
    limits: Limits,
    turn: TurnLead,
    lead_v: float,
) -> tuple[FloatArray, FloatArray]:
    """`fw_command` in plain floats, bit for bit, for a small fleet (~50 numpy calls fewer).

    The same IEEE operations per aircraft in the same order: kinematics.saturate and
    turn_rate_limit (min/max against bounds that are never 0, so a tie cannot pick a
    signed zero), unreachable_by_turning (x**2 is x*x in numpy), kinematics.wrap (Python's
    float % is numpy's floor-mod); arctan2 stays in numpy (libm's differs in the last bit).
    """
    lim = limits
    v_min, v_max, a_t = lim.v_min_m_s, lim.v_max_m_s, lim.a_t_max_m_s2
    w_max, r_min, n_max = lim.w_max_rad_s, lim.r_min_m, lim.n_max_m_s2
    c, s = cos_sin[0].tolist(), cos_sin[1].tolist()
    psl, vl, ul = psi.tolist(), v.tolist(), u.tolist()
    ctl = ctrl.tolist()
    n = len(psl)
    if gamma_stopped:
        free = [
            a and not b and not r and not sp
            for a, b, r, sp in zip(
                ctl, episode.tolist(), repelled.tolist(), separating.tolist(), strict=True
            )
        ]
        ql, gl = q.tolist(), goals.tolist()
    off = None
    near: list[bool] | None = None  # E5 can pursue (free, not separating, within capture_r)
    if gamma_stopped and capture_r_m > 0.0:
        near = [
            f and not sp and d < capture_r_m
            for f, sp, d in zip(free, separating.tolist(), dist_goal.tolist(), strict=True)
        ]
        if any(near):  # the same heading error as the vectorised branch (one numpy call)
            off = (np.arctan2(to_goal[:, 1], to_goal[:, 0]) - psi).tolist()
    heading = [0.0] * n
    speed = [0.0] * n
    # min(max(x, lo), hi) written out (a call each costs more than the arithmetic)
    for i in range(n):
        ci, si, ve = c[i], s[i], vl[i]
        ve = v_min if ve < v_min else (v_max if ve > v_max else ve)
        ux, uy = ul[i]
        n_v = ux * ci + uy * si
        n_v = -a_t if n_v < -a_t else (a_t if n_v > a_t else n_v)
        vs = 1e-9 if ve < 1e-9 else ve
        w = vs / r_min  # turn_rate_limit(v_eff) = min(min(w_max, v / R_min), n_max / v)
        w = w_max if w > w_max else w
        w_n = n_max / vs
        w = w_n if w_n < w else w
        n_psi = (uy * ci - ux * si) / ve
        n_psi = -w if n_psi < -w else (w if n_psi > w else n_psi)
        pursued = False
        if gamma_stopped and free[i]:
            r_turn = ve / w
            (qx, qy), (gx, gy) = ql[i], gl[i]
            sr = (1.0 if ci * (gy - qy) - si * (gx - qx) >= 0.0 else -1.0) * r_turn
            ox = gx - (qx + sr * -si)
            oy = gy - (qy + sr * ci)
            if near is not None and near[i] and goal_reach_m > 0.0:
                inner = r_turn - goal_reach_m  # max(r_turn - reach, 0): never a signed 0
                rr = (0.0 if inner < 0.0 else inner) * (1.0 - 1e-9)
            else:
                rr = r_turn * (1.0 - 1e-9)
            if ox * ox + oy * oy < rr * rr:
                n_psi = 0.0
            elif off is not None and near is not None and near[i]:
                o = wrap_float(off[i]) / turn.lead_s
                n_psi = -w if o < -w else (w if o > w else o)
                pursued = True
        if ctl[i]:
            heading[i] = wrap_float(
                psl[i] + (turn.step(n_psi, w) if pursued else n_psi * turn.lead_s)
            )
            sp = ve + n_v * lead_v
        else:
            heading[i] = psl[i]
            sp = ve + 0.0
        speed[i] = v_min if sp < v_min else (v_max if sp > v_max else sp)
    return np.array(heading, dtype=np.float64), np.array(speed, dtype=np.float64)


@dataclass(frozen=True)
class CoreEvent:
    """Something the law noticed at this tick (the runner adds the time)."""

    aircraft: int
    kind: str  # "stall" | "escape_start" | "escape_end" | "arrived" | "limit_violation"
    detail: str = ""


@dataclass(frozen=True)
class Diagnostics:
    """Per-aircraft internals of one tick, for logs and tests."""

    p: FloatArray  # P(U_i), eq 7 (D6)
    p_filtered: FloatArray  # D11
    weights: FloatArray  # (N, 3) w1, w2, w3
    escape_mode: IntArray  # escape.MODE_* per aircraft
    episode: BoolArray  # E1 active
    stuck: BoolArray  # Alg. 1 detector output this tick
    subgoal: FloatArray  # (N, 2), NaN where no E1 sub-goal
    n_detected: IntArray  # n'
    collided: BoolArray  # Def. 1: inside a limit circle
    q_gamma: FloatArray  # (2,)
    p_gamma: FloatArray  # (2,)


@dataclass(frozen=True)
class TickOutput:
    """What the law commands: setpoints (FW), the acceleration u (DI plant), and what happened."""

    setpoint: Setpoint
    u: FloatArray  # (N, 2)
    arrived: BoolArray
    events: tuple[CoreEvent, ...]
    diagnostics: Diagnostics


@dataclass(frozen=True)
class LawState:
    """Everything the law remembers between ticks (returned anew by every tick)."""

    t: float  # time of the last tick (NaN before the first)
    gamma_anchor: FloatArray  # (2,) q_gamma at gamma_anchor_t
    gamma_anchor_t: float
    gamma_target: FloatArray  # (2,) the target the anchor heads for
    # E7 station-keeping orbit: when it began (NaN: not begun) and the heading it began on
    orbit_t0: float
    orbit_dir: float
    p_f: FloatArray  # (N,) filtered P (NaN before the first tick, D11)
    arrived: BoolArray
    arrival_t: FloatArray
    k_p: FloatArray  # (N, 3) current LTM coefficients (boosted during escapes)
    mode: IntArray  # escape mode
    mode_t0: FloatArray
    episode: BoolArray
    side: IntArray  # latched E1 side (+1 CCW / -1 CW / 0 none)
    blocked_t: FloatArray  # last time the E1 look-ahead was blocked (NaN: never)
    history: esc.StallHistory
    stalls: IntArray
    escapes: IntArray
    ever_stuck: BoolArray
    active: BoolArray
    adjacency: FloatArray  # effective (re-formed) adjacency
    source_adjacency: FloatArray  # the formation's adjacency it was made from
    source_leader: int
    # E4 pass side per ordered pair (i, j) while an encounter lasts: +1 / -1, 0 none
    sep_side: IntArray  # (N, N)
    # E1 passage held per aircraft (kind, bound a, bound b; -1 none): robustness hysteresis
    e1_pick: IntArray  # (N, 3)
    # E6 side latched per aircraft (obstacle index in the tick's list as e1_pick's bounds,
    # +1 left / -1 right; -1, 0 none), None while the guard turns no aircraft
    guard_latch: IntArray | None  # (N, 2)


_D = TypeVar("_D")


def _build(cls: type[_D], **fields: object) -> _D:
    """cls(**fields) without the frozen dataclass __init__ (one object.__setattr__ per field).

    For the per-tick LawState, Diagnostics and TickOutput, which have no __post_init__ and
    get every field from the tick (tests/core/test_fast_paths.py checks the field sets).
    """
    obj = object.__new__(cls)
    obj.__dict__.update(fields)
    return obj


def duv_z_le(d: FloatArray, reach: float) -> BoolArray:
    """|d| <= reach per row."""
    return np.asarray(d[:, 0] ** 2 + d[:, 1] ** 2 <= reach * reach, dtype=bool)


def _inter_pairs(
    q: FloatArray, present: BoolArray, reach: float, idx: IntArray | None = None
) -> tuple[IntArray, IntArray]:
    """Ordered pairs (i, j), i != j, of present aircraft within reach (dense or k-d tree).

    idx: the indices of the present aircraft, if known.
    """
    idx = _nz(present) if idx is None else idx
    n = idx.shape[0]
    if n < 2:
        e = np.zeros(0, dtype=np.intp)
        return e, e.copy()
    if n <= _SMALL_PAIRS_N:
        # plain floats for a small fleet: the same sums and comparison as the dense branch
        # (x**2 is x*x in numpy), in its row-major order
        # (each unordered pair once: (-x)*(-x) == x*x exactly, so the test is symmetric)
        pts = (q if n == q.shape[0] else q[idx]).tolist()
        ids = idx.tolist()
        r2 = reach * reach
        hits = []
        for a in range(n - 1):
            xa, ya = pts[a]
            for b in range(a + 1, n):
                xb, yb = pts[b]
                dx, dy = xa - xb, ya - yb
                if dx * dx + dy * dy <= r2:
                    hits.append((a, b))
        if not hits:  # the usual case: nobody near anybody
            e = np.zeros(0, dtype=np.intp)
            return e, e.copy()
        both = sorted(hits + [(b, a) for a, b in hits])  # the dense branch's row-major order
        il = [ids[a] for a, _ in both]
        jl = [ids[b] for _, b in both]
        return np.array(il, dtype=np.intp), np.array(jl, dtype=np.intp)
    qp = q[idx]
    if n * n <= DENSE_PAIR_LIMIT:
        dq = qp[:, None, :] - qp[None, :, :]
        z2 = dq[..., 0] ** 2 + dq[..., 1] ** 2
        np.fill_diagonal(z2, np.inf)
        ii, jj = np.nonzero(z2 <= reach * reach)
    else:
        pr = cKDTree(qp).query_pairs(reach, output_type="ndarray")
        ii = np.concatenate((pr[:, 0], pr[:, 1]))
        jj = np.concatenate((pr[:, 1], pr[:, 0]))
    return idx[ii].astype(np.intp), idx[jj].astype(np.intp)


def _read_only(a: FloatArray) -> FloatArray:
    """a, made read-only (an array the law made and keeps, see `GuidanceLaw.tick`)."""
    a.setflags(write=False)
    return a


def _full(
    shape: int | tuple[int, ...], value: float, dtype: type[np.generic] = np.float64
) -> NDArray[Any]:
    """np.full(shape, value, dtype) without its Python-level wrapper (np.empty + fill)."""
    out: NDArray[Any] = np.empty(shape, dtype=dtype)
    out.fill(value)
    return out


def _hold_passage(
    cand: avs.Candidates,
    chosen: IntArray,
    psi_ref: FloatArray,
    side: IntArray,
    going_on: BoolArray,
    held: IntArray,
    prm: LawParams,
) -> tuple[IntArray, IntArray]:
    """E1 robustness extension (departure from the spec): hysteresis on the chosen passage.

    Situation 3 picks the best P_k each tick, and two passages on the latched side whose
    P_k are within the tie tolerance swap with centimetres of position or a degree of
    heading (S6: the leader's sub-goal alternated between row 1's left gap and the open
    sector beyond obstacle 1, tick by tick, and it ended hugging that obstacle at 0.16 m).
    An episode that goes on keeps the passage it flew last tick (the same gap bounds, or the
    open sector on the same side bounded by the same obstacle's edge) while that passage is
    still admissible, on the latched side and its P_k is at least `e1_hold_ratio` of the
    best's; only a clearly better one takes over. The open sector's obstacle is part of its
    identity: when a nearer obstacle comes into view on that side, "the open sector on the
    right" is another passage (S4: uav4 held "right of o1", the way into the gap, as it
    became "right of o2", round the outside). A held gap is kept off the latched side: it
    is the passage being flown, no flip round an obstacle (S4: uav4's gap midpoint came to
    lie 12 deg left of its reference as it closed, and the latch on the right barred it).
    Nor is a held gap given up, whatever the ratio, for an open sector beyond one of its own
    walls: that is a turn back across the wall's face (S4 with stalls: uav4 left the gap 1 m
    short of it for the far side of o1 as the gap narrowed in its view; Monte Carlo seed 1:
    the one contact of 200 fields gone).
    Returns the choice and the passage identity (kind, a, b) per aircraft.
    """
    n = chosen.shape[0]
    ratio = float(prm.extra.get("e1_hold_ratio", EXTRA_DEFAULTS["e1_hold_ratio"]))
    if n <= _SMALL_FLEET_N and cand.aircraft.shape[0] <= 4 * SMALL_PAIR_LIMIT:
        return _hold_passage_small(cand, chosen, psi_ref, side, going_on, held, ratio)
    pick = np.full((n, 3), -1, dtype=np.intp)
    out = chosen.copy()
    if cand.aircraft.size == 0:
        return out, pick
    rel = wrap(cand.direction - psi_ref[cand.aircraft])
    cside = np.where(rel >= 0.0, 1, -1)  # (a gap's side is not tested: held off-side too)
    ident_b = np.where(cand.kind[:, None] == avs.KIND_GAP, cand.bounds, -1)
    ident_b[:, 0] = np.where(cand.kind == avs.KIND_GAP, ident_b[:, 0], cside)
    ident_b[:, 1] = np.where(cand.kind == avs.KIND_GAP, ident_b[:, 1], cand.edge)
    walls = math.isfinite(ratio)  # an infinite ratio switches the hold off, this rule too
    for i in _nz(going_on & (chosen >= 0) & (held[:, 0] >= 0)):
        rows = _nz(
            (cand.aircraft == i)
            & cand.admissible
            & (cand.kind == held[i, 0])
            & (ident_b[:, 0] == held[i, 1])
            & (ident_b[:, 1] == held[i, 2])
            & ((side[i] == 0) | (cside == side[i]) | (cand.kind == avs.KIND_GAP))
        )
        if rows.size and (
            cand.p[rows[0]] >= ratio * cand.p[chosen[i]]
            or (
                walls
                and held[i, 0] == avs.KIND_GAP
                and cand.edge[chosen[i]] in (held[i, 1], held[i, 2])
            )
        ):
            out[i] = rows[0]
    has = _nz(out >= 0)
    pick[has, 0] = cand.kind[out[has]]
    pick[has, 1:] = ident_b[out[has]]
    return out, pick


def e1_episodes(
    blocked: BoolArray,
    ctrl: BoolArray | None,
    t: float,
    hold_s: float,
    mode: IntArray,
    state: LawState,
    f_dis: float,
) -> tuple[FloatArray, BoolArray, IntArray, BoolArray, int, FloatArray | None]:
    """E1's episodes at t: (blocked_t, episode, side, going_on, episode count, f_dis).

    An aircraft under control (ctrl None: all) is in an episode while its look-ahead is
    blocked, for hold_s after it last was (hysteresis, extension: a momentary clear view
    does not drop the latched side), or in an E2 escape; the latched side carries over
    only within an episode that goes on (going_on: in one now and at the last tick).
    f_dis per aircraft (D19: f_dis in an episode or E2 escape, else 1), None if 1 for all.
    Up to _SMALL_FLEET_N aircraft in plain Python.
    """
    n = blocked.shape[0]
    if n <= _SMALL_FLEET_N:
        cl = [True] * n if ctrl is None else ctrl.tolist()
        bt: list[float] = []
        ep: list[bool] = []
        on: list[bool] = []
        sd: list[int] = []
        fd_l: list[float] = []
        any_lm = False
        for b, c, x, m, e0, s0 in zip(
            blocked.tolist(), cl, state.blocked_t.tolist(), mode.tolist(),
            state.episode.tolist(), state.side.tolist(), strict=True,
        ):  # fmt: skip
            lm = m == esc.MODE_LM
            any_lm = any_lm or lm
            x = t if b and c else x
            e = c and (b or (t - x) <= hold_s or lm)  # t - NaN (never blocked) <= hold: False
            o = e and e0
            bt.append(x)
            ep.append(e)
            on.append(o)
            sd.append(s0 if o else 0)
            fd_l.append(f_dis if e or lm else 1.0)
        flags = np.array(ep + on, dtype=bool).reshape(2, n)  # (rows: contiguous; cheaper)
        return (
            np.array(bt, dtype=np.float64),
            flags[0],
            np.array(sd, dtype=np.intp),
            flags[1],
            sum(ep),
            np.array(fd_l) if any_lm or any(ep) else None,
        )
    blocked_t = np.where(blocked if ctrl is None else blocked & ctrl, t, state.blocked_t)
    recent = (t - blocked_t) <= hold_s  # NaN (never blocked) compares False, quietly
    lm_mode = mode == esc.MODE_LM
    episode = blocked | recent | lm_mode
    if ctrl is not None:
        episode &= ctrl
    going_on = episode & state.episode
    side = np.where(going_on, state.side, 0).astype(np.intp, copy=False)
    n_episode = int(np.count_nonzero(episode))
    fd_a = (
        np.where(episode | lm_mode, f_dis, 1.0) if n_episode or np.count_nonzero(lm_mode) else None
    )
    return blocked_t, episode, side, going_on, n_episode, fd_a


def follow_passages(
    chosen: IntArray,
    chosen_side: IntArray,
    cand: avs.Candidates,
    q: FloatArray,
    v: FloatArray,
    fixed_wing: bool,
    v_min_m_s: float,
    v_ref_m_s: float,
    into: tuple[IntArray, FloatArray, IntArray, FloatArray, FloatArray],
) -> bool:
    """E1: aircraft with a chosen passage steer for its sub-goal; whether any has one.

    Writes, for each aircraft i with chosen[i] >= 0, into the arrays of `into` = (side,
    subgoal, gap_bounds, q_nav, p_nav): the latched side (if none yet), the passage's
    sub-goal and bounds, q_nav = the sub-goal, and p_nav = the velocity toward it at the
    reference speed (fixed-wing; v clamped to [v_min, v_ref]) or 0 (double integrator).
    Up to _SMALL_FLEET_N aircraft in plain floats (bit for bit: the same operations).
    """
    side, subgoal, gap_bounds, q_nav, p_nav = into
    if chosen.shape[0] <= _SMALL_FLEET_N:
        chl = chosen.tolist()
        if max(chl, default=-1) < 0:
            return False
        return _follow_rows(
            chl, chosen_side.tolist(), cand.as_rows(), q.tolist(), v.tolist(), fixed_wing,
            v_min_m_s, v_ref_m_s, into,
        )  # fmt: skip
    has = chosen >= 0
    if not np.count_nonzero(has):
        return False
    hi_a = _nz(has)
    subgoal[hi_a] = cand.subgoal[chosen[hi_a]]
    gap_bounds[hi_a] = cand.bounds[chosen[hi_a]]
    side[hi_a] = np.where(side[hi_a] == 0, chosen_side[hi_a], side[hi_a])
    _steer_for(hi_a, subgoal[hi_a], q, v, fixed_wing, v_min_m_s, v_ref_m_s, q_nav, p_nav)
    return True


def _steer_for(
    rows: IntArray,
    sub: FloatArray,
    q: FloatArray,
    v: FloatArray,
    fixed_wing: bool,
    v_min_m_s: float,
    v_ref_m_s: float,
    q_nav: FloatArray,
    p_nav: FloatArray,
) -> None:
    """E1: rows steer for their sub-goals `sub`: q_nav = sub, p_nav toward it at the speed
    clamped to [v_min, v_ref] (fixed-wing) or 0 (double integrator); in place."""
    q_nav[rows] = sub
    if fixed_wing:
        to_s = sub - q[rows]
        ds_a = np.maximum(np.sqrt(np.sum(to_s * to_s, axis=1)), 1e-9)
        sp_a = np.minimum(np.maximum(v[rows], v_min_m_s), v_ref_m_s)
        p_nav[rows] = (sp_a / ds_a)[:, None] * to_s
    else:
        p_nav[rows] = 0.0


def _follow_rows(
    chl: list[int],
    c_side: list[int],
    cr: avs.CandidateRows,
    ql: list[list[float]],
    vl: list[float],
    fixed_wing: bool,
    v_min_m_s: float,
    v_ref_m_s: float,
    into: tuple[IntArray, FloatArray, IntArray, FloatArray, FloatArray],
) -> bool:
    """`follow_passages` for a small fleet on lists (the same operations per aircraft)."""
    side, subgoal, gap_bounds, q_nav, p_nav = into
    c_sub, c_bounds = cr.subgoal, cr.bounds
    steered = False
    for i, c in enumerate(chl):
        if c < 0:
            continue
        steered = True
        sx, sy = c_sub[c]
        subgoal[i] = q_nav[i] = (sx, sy)
        gap_bounds[i] = c_bounds[c]
        if side[i] == 0:
            side[i] = c_side[i]
        if fixed_wing:
            tx, ty = sx - ql[i][0], sy - ql[i][1]
            ds = math.sqrt(tx * tx + ty * ty)
            ds = 1e-9 if ds < 1e-9 else ds
            sp = vl[i]
            sp = v_min_m_s if sp < v_min_m_s else (v_ref_m_s if sp > v_ref_m_s else sp)
            f = sp / ds
            p_nav[i] = (f * tx, f * ty)
        else:
            p_nav[i] = 0.0
    return steered


def _hold_passage_small(
    cand: avs.Candidates,
    chosen: IntArray,
    psi_ref: FloatArray,
    side: IntArray,
    going_on: BoolArray,
    held: IntArray,
    ratio: float,
) -> tuple[IntArray, IntArray]:
    """`_hold_passage` in plain Python, bit for bit, for a small fleet (~40 numpy calls fewer)."""
    n = chosen.shape[0]
    if cand.aircraft.size == 0:
        return chosen.copy(), _full((n, 3), -1, np.intp)
    out, pick = _hold_rows(
        cand.as_rows(), chosen.tolist(), psi_ref.tolist(), side.tolist(), going_on.tolist(),
        held.tolist(), ratio,
    )  # fmt: skip
    return np.array(out, dtype=np.intp).reshape(n), np.array(pick, dtype=np.intp).reshape(n, 3)


def _hold_rows(
    cr: avs.CandidateRows,
    chosen: list[int],
    pr: list[float],
    sides: list[int],
    going: list[bool],
    hl: list[list[int]],
    ratio: float,
) -> tuple[list[int], list[tuple[int, int, int]]]:
    """`_hold_passage_small` on lists (at least one candidate row): the choice, the picks.

    The same tests row by row, in the candidates' order (kinematics.wrap_float is wrap).
    """
    out = list(chosen)
    air, kind, pk, adm, direction = cr.aircraft, cr.kind, cr.p, cr.admissible, cr.direction
    memo: dict[int, tuple[int, tuple[int, int]]] = {}

    def side_ident(r: int) -> tuple[int, tuple[int, int]]:
        """Row r's side and identity: (kind, bounds a, b) for a gap, (kind, side, edge) for an
        open sector; per row on demand (each row's values depend on that row only)."""
        got = memo.get(r)
        if got is None:
            cs = 1 if wrap_float(direction[r] - pr[air[r]]) >= 0.0 else -1
            b = cr.bounds[r]
            got = memo[r] = (cs, (b[0], b[1]) if kind[r] == avs.KIND_GAP else (cs, cr.edge[r]))
        return got

    walls = math.isfinite(ratio)  # as _hold_passage
    for i in range(len(out)):
        if not (going[i] and out[i] >= 0 and hl[i][0] >= 0):
            continue
        k_i, b_i, sd = hl[i][0], (hl[i][1], hl[i][2]), sides[i]
        for r, a in enumerate(air):
            if a != i or not adm[r] or kind[r] != k_i:
                continue
            cs, ident = side_ident(r)
            if ident == b_i and (sd == 0 or cs == sd or k_i == avs.KIND_GAP):
                if pk[r] >= ratio * pk[out[i]] or (
                    walls and k_i == avs.KIND_GAP and cr.edge[out[i]] in b_i
                ):
                    out[i] = r
                break
    pick = [(kind[o], *side_ident(o)[1]) if o >= 0 else (-1, -1, -1) for o in out]
    return out, pick


def _coast_rows(
    chosen: list[int],
    pick: list[tuple[int, int, int]],
    held: list[list[int]],
    coasting: list[bool],
) -> None:
    """E1 coasting (see GuidanceLaw._e1_arrays), in place on both paths' lists: a coasting
    aircraft keeps its choice only if it is the gap it held; otherwise it steers for none and
    keeps the held passage's identity for when the look-ahead blocks again."""
    for i, c in enumerate(coasting):
        if c and not (held[i][0] == avs.KIND_GAP and list(pick[i]) == held[i]):
            chosen[i] = -1
            pick[i] = (held[i][0], held[i][1], held[i][2])


# `_held_ahead`: a held passage further than this off the goal's bearing is a detour away
# from the goal, not one that has just left the +-pi/2 view (S6 with a tick of age, seed 750:
# uav3 kept the o3-o5 gap 149 deg off it, went on south and round o5, in at 21.7 s; the
# passages kept in the cases that it mended lay 95-98 deg off). Over 2000 seeds of S6 with a
# tick of age, 50 misses with it against 52 without (46 with no refinement)
HELD_OFF_GOAL_MAX_RAD = 2.0 * math.pi / 3.0


def _held_ahead(
    wide: avs.CandidateRows, i: int, psi: float, psi_ref: float, held: Sequence[int]
) -> int:
    """E1 refinement (`e1_no_turn_back`; departure from the spec): the row of `wide` (the
    +-pi view) that is the passage aircraft i held last tick, admissible and within pi/2 of
    its heading; -1 if there is none, and then a flip that turns back stands.

    E1's view is centred on the goal's bearing, not on the heading, so the passage being
    flown leaves it while the aircraft, committed to that side, still flies toward it, and
    Situation 3 then ranks passages on the other side only. S6 with noise (seed 82 of
    `wirek`): uav3, latched right along o1's west face, lost the open sector beyond o3 at 90
    deg right of its goal's bearing but 28 deg right of its heading; the o2-o6 gap won by
    P_k, 130 deg to its left, and it circled in the pocket for 4 s.
    The held passage is the same gap (its bounds), or for an open sector on side s bounded
    by obstacle e, a passage on side s that e bounds: in the wider view the open sector
    beyond o3 is the o3-o7 gap. Only the held one, not the side's best by P_k: near the
    target the arrived aircraft's discs swing the view round, and there a turn back is the
    way in (taking the best found so made S6 with a tick of age late twice as often). Nor
    one more than HELD_OFF_GOAL_MAX_RAD off the goal's bearing.
    """
    kind_h, a, b = held[0], held[1], held[2]
    for r, air in enumerate(wide.aircraft):
        if air != i or not wide.admissible[r]:
            continue
        direction = wide.direction[r]
        rel_ref = wrap_float(direction - psi_ref)
        if abs(wrap_float(direction - psi)) > HALF_PI or abs(rel_ref) > HELD_OFF_GOAL_MAX_RAD:
            continue
        bounds = wide.bounds[r]
        if wide.kind[r] == avs.KIND_GAP and kind_h == avs.KIND_GAP:
            if bounds[0] == a and bounds[1] == b:
                return r
        elif kind_h != avs.KIND_GAP:
            cs = 1 if rel_ref >= 0.0 else -1  # its side, as _hold_rows names it
            edge_of = (
                b in (bounds[0], bounds[1]) if wide.kind[r] == avs.KIND_GAP else (wide.edge[r] == b)
            )
            if cs == a and edge_of:
                return r
    return -1


def keep_gap_out_of_view(
    pick: IntArray,
    held: IntArray,
    going_on: BoolArray,
    q: FloatArray,
    v: FloatArray,
    psi_ref: FloatArray,
    centre: FloatArray,
    d_lim: FloatArray,
    r_av: FloatArray,
    prm: LawParams,
    limits: Limits,
    fixed_wing: bool,
    into: tuple[IntArray, FloatArray, IntArray, FloatArray, FloatArray],
) -> tuple[IntArray, bool]:
    """E1 robustness extension (departure from the spec): a held gap whose wall left the view.

    E1's cones are clipped to psi_ref +- pi/2. An aircraft short of a gap whose axis lies
    far off its goal's bearing sees one wall leave that view as it nears the gap; the gap
    sector is then no longer bounded by that wall, and shows as the open sector beyond the
    other wall: the same way through, but another passage to `_hold_passage`, with the
    open sector's sub-goal round the wall and without the walls' projection of
    `obstacle_repulsion`. Seen in S6 under the wire's noise: uav3, pushed back from row 1's
    left gap into the pocket south of o2, took the o2-o6 gap, 75 deg off its goal's
    bearing; in its mouth o6 left the view, o2's full push turned it back, and it circled
    in the pocket for the rest of its LM escape, flipping between the two names of one
    passage (seeds 232 and 1139 of 2000: in at 22.7 and 19.3 s; 10.1 s and in time kept).
    It acts in the plain S6 too: the leader and uav4 keep the o2-o4 gap of row 2 for their
    last 7 ticks short of its line (o2 behind them), uav2 the o3-o5 gap (clearance 0.62 m
    before, 0.65 m after; arrivals within 0.1 s).
    So an aircraft whose episode goes on, that held the gap (a, b) last tick and now picks
    the open sector bounded by a or b, keeps the gap when the other wall's cone lies
    wholly outside the view, the gap is still admissible (Algorithm 2 from where it is)
    and it is short of the gap's line: the sub-goal M + (m_s + m_a) n on the goal's side
    (as avoidance_strategy.candidates), the bounds and the identity, written into `into`
    as follow_passages does. Returns the picks and whether any aircraft was kept.
    Frozen aircraft appended to the tick's obstacles (indices beyond `centre`) are not kept.
    """
    if not prm.e1_gap_out_of_view:
        return pick, False
    k = centre.shape[0]
    rows = _nz(
        going_on
        & (held[:, 0] == avs.KIND_GAP)
        & (held[:, 1] >= 0)
        & (held[:, 1] < k)
        & (held[:, 2] >= 0)
        & (held[:, 2] < k)
        & (pick[:, 0] == avs.KIND_OPEN)
        & ((pick[:, 2] == held[:, 1]) | (pick[:, 2] == held[:, 2]))
    )
    if not rows.size:
        return pick, False
    a, b = held[rows, 1], held[rows, 2]
    other = np.where(pick[rows, 2] == a, b, a)
    to_o = centre[other] - q[rows]
    z = np.sqrt(np.sum(to_o * to_o, axis=1))
    rel = np.abs(wrap(np.arctan2(to_o[:, 1], to_o[:, 0]) - psi_ref[rows]))
    half = np.arcsin(np.minimum(r_av[other] / np.maximum(z, 1e-12), 1.0))
    ok, gap = avs.gap_admissible(q[rows], a, b, centre, d_lim, limits.r_min_m, prm.l_b_m)
    pr = psi_ref[rows]
    toward = gap.normal[:, 0] * np.cos(pr) + gap.normal[:, 1] * np.sin(pr) >= 0.0
    n_goal = gap.normal * np.where(toward, 1.0, -1.0)[:, None]
    short = np.sum(n_goal * (q[rows] - gap.mid), axis=1) <= 0.0
    keep = ok & short & (rel - half >= HALF_PI)
    if not np.count_nonzero(keep):
        return pick, False
    _, subgoal, gap_bounds, q_nav, p_nav = into
    kept = rows[keep]
    sub = gap.mid[keep] + (prm.m_s_m + prm.m_a_m) * n_goal[keep]
    subgoal[kept] = sub
    gap_bounds[kept, 0] = a[keep]
    gap_bounds[kept, 1] = b[keep]
    _steer_for(kept, sub, q, v, fixed_wing, limits.v_min_m_s, prm.v_ref_m_s, q_nav, p_nav)
    pick = pick.copy()
    pick[kept] = held[kept]
    return pick, True


class GuidanceLaw:
    """Eq 20 with the LTM weights (eqs 1-10), Alg. 1 and E1-E3, over N aircraft (pure)."""

    def __init__(
        self,
        formation: Formation,
        params: LawParams,
        limits: Limits,
        method: Method,
        plant: Plant,
        control_dt_s: float,
        *,
        tau_heading_s: float = 0.05,
        tau_speed_s: float = 0.05,
        inner_dt_s: float | None = None,
        altitude_m: float = 50.0,
        keep_arrived: bool = False,
    ) -> None:
        if not (math.isfinite(control_dt_s) and control_dt_s > 0.0):
            raise ValueError(f"GuidanceLaw: control_dt_s must be > 0, got {control_dt_s!r}")
        # keep_arrived (station keeping, the service's default at the target): an arrived
        # aircraft stays under the law and counts as moving for the others. D22 freezes it
        # at its position, which the offline runner does; a fixed-wing cannot stop, and
        # flown on its last heading while the others treated it as static (u = 0, E1's
        # frozen obstacle, E4 at zero velocity) it met a neighbour circling its own slot
        # 1.5 m away (the takeoff join over MAVLink: 5 contacts in 40 runs)
        self.keep_arrived = bool(keep_arrived)
        # E7 (off by default): station keepers fly a rigid formation orbit (moving
        # navigation only: with a static navigation point the target is the reference
        # from the start)
        self._orbit_on = (
            self.keep_arrived and params.keep_orbit_r_m > 0.0 and params.nav_mode == NavMode.MOVING
        )
        self.formation = formation
        self.params = params
        self.limits = limits
        self.method = Method(method)
        self.plant = Plant(plant)
        self.control_dt_s = float(control_dt_s)
        self.tau_heading_s = tau_heading_s
        self.tau_speed_s = tau_speed_s
        self.inner_dt_s = inner_dt_s
        self.altitude_m = float(altitude_m)
        # the setpoint leads (kinematics): the heading's with its saturated inverse
        self._turn = TurnLead.build(control_dt_s, tau_heading_s, inner_dt_s)
        self._lead_v = control_dt_s / inner_loop_gain(control_dt_s, tau_speed_s, inner_dt_s)
        self._window = esc.window_ticks(params.t_w_s, control_dt_s)
        self._lambda_tick = esc.lambda_per_tick(params.lambda_literal_m, control_dt_s)
        self._persist = esc.persist_ticks(params.literal_persist_steps, control_dt_s)
        self._kp_nominal = np.array(
            (0.0, 0.0, 0.0) if self.method == Method.APF else params.k_p, dtype=np.float64
        )
        self._kp_boost = np.array(params.k_p_boost, dtype=np.float64)
        self._goals_memo: tuple[Formation, FloatArray] | None = None
        self._deg_memo: tuple[FloatArray, FloatArray] | None = None
        self._target_memo: tuple[Formation, FloatArray] | None = None
        self._obstacles_memo: tuple[Obstacles, FloatArray, FloatArray, FloatArray] | None = None
        n = formation.n
        self._all_active = np.ones(n, dtype=bool)
        self._all_index = np.arange(n, dtype=np.intp)
        self._no_subgoal = _full((n, 2), np.nan)
        self._no_bounds = _full((n, 2), -1, np.intp)
        self._no_pick = _full((n, 3), -1, np.intp)
        for a in (self._all_active, self._all_index, self._no_subgoal, self._no_bounds):
            a.setflags(write=False)
        self._no_pick.setflags(write=False)

    def with_formation(self, formation: Formation) -> GuidanceLaw:
        """The same law for a changed target, offsets or graph (same number of aircraft)."""
        if formation.n != self.formation.n:
            raise ValueError(
                f"with_formation: {formation.n} aircraft, the law has {self.formation.n}"
            )
        law = GuidanceLaw.__new__(GuidanceLaw)
        law.__dict__.update(self.__dict__)
        law.formation = formation
        return law

    # ------------------------------------------------------------------ state
    def initial_state(self, q0: FloatArray, t0: float) -> LawState:
        """State at t0: the navigation point starts at the leader (moving) or target (static)."""
        q0 = self._check_q(q0)
        if not math.isfinite(t0):
            raise ValueError("initial_state: t0 must be finite")
        n = q0.shape[0]
        f = self.formation
        anchor = (
            np.array(q0[f.leader], dtype=np.float64)
            if self.params.nav_mode == NavMode.MOVING
            else np.array(f.target, dtype=np.float64)
        )
        active = np.ones(n, dtype=bool)
        return LawState(
            t=math.nan,
            gamma_anchor=anchor,
            gamma_anchor_t=float(t0),
            gamma_target=np.array(f.target, dtype=np.float64),
            orbit_t0=math.nan,
            orbit_dir=math.nan,
            p_f=np.full(n, np.nan),
            arrived=np.zeros(n, dtype=bool),
            arrival_t=np.full(n, np.nan),
            k_p=np.tile(self._kp_nominal, (n, 1)),
            mode=np.zeros(n, dtype=np.intp),
            mode_t0=np.full(n, np.nan),
            episode=np.zeros(n, dtype=bool),
            side=np.zeros(n, dtype=np.intp),
            blocked_t=np.full(n, np.nan),
            history=esc.history_init(q0, self._window),
            stalls=np.zeros(n, dtype=np.intp),
            escapes=np.zeros(n, dtype=np.intp),
            ever_stuck=np.zeros(n, dtype=bool),
            active=active,
            adjacency=_read_only(reform_adjacency(f.adjacency, active, f.leader)),
            source_adjacency=f.adjacency,
            source_leader=f.leader,
            sep_side=np.zeros((n, n), dtype=np.intp),
            e1_pick=np.full((n, 3), -1, dtype=np.intp),
            guard_latch=None,
        )

    def _check_q(self, q: FloatArray) -> FloatArray:
        q = np.asarray(q, dtype=np.float64)
        n = self.formation.n
        if q.shape != (n, 2):
            raise ValueError(f"q must have shape ({n}, 2), got {q.shape}")
        if np.count_nonzero(np.isfinite(q)) != q.size:
            raise ValueError("q must be finite")
        return q

    def gamma(self, state: LawState, t: float) -> tuple[FloatArray, FloatArray, bool]:
        """D5: the navigation point q_gamma(t), its velocity p_gamma and whether it has stopped.

        With the E7 orbit begun (station keeping, `keep_arrived`): the point on the clockwise
        circle of keep_orbit_r_m through the target, left at orbit_t0 on heading orbit_dir
        and flown at keep_orbit_v_m_s; it never stops.
        """
        # plain floats (2 components): the same IEEE operations as the array expressions
        target = state.gamma_target
        tx, ty = target.tolist()
        if t >= state.orbit_t0:  # (NaN: not begun; before it began, as it was then)
            prm = self.params
            r, speed = prm.keep_orbit_r_m, prm.keep_orbit_v_m_s
            th0 = state.orbit_dir + 0.5 * math.pi  # the target seen from the circle's centre
            th = th0 - speed / r * (t - state.orbit_t0)
            return (
                np.array((tx + r * (math.cos(th) - math.cos(th0)),
                          ty + r * (math.sin(th) - math.sin(th0)))),
                np.array((speed * math.sin(th), -speed * math.cos(th))),
                False,
            )  # fmt: skip
        ax, ay = state.gamma_anchor.tolist()
        dx, dy = tx - ax, ty - ay
        dist = math.hypot(dx, dy)
        if self.params.nav_mode == NavMode.STATIC or dist <= 1e-12:
            return np.array(target, dtype=np.float64), np.zeros(2), True
        ex, ey = dx / dist, dy / dist
        v_ref = self.params.v_ref_m_s
        travelled = v_ref * max(0.0, t - state.gamma_anchor_t)
        if travelled >= dist:
            return np.array(target, dtype=np.float64), np.zeros(2), True
        return (
            np.array((ax + travelled * ex, ay + travelled * ey)),
            np.array((v_ref * ex, v_ref * ey)),
            False,
        )

    def _gamma_stop_t(self, state: LawState) -> float:
        """When the moving navigation point reaches the target (D5)."""
        (ax, ay), (tx, ty) = state.gamma_anchor.tolist(), state.gamma_target.tolist()
        return state.gamma_anchor_t + math.hypot(tx - ax, ty - ay) / self.params.v_ref_m_s

    # ------------------------------------------------------------------ tick
    def tick(
        self,
        state: LawState,
        q: FloatArray,
        psi: FloatArray,
        v: FloatArray,
        obstacles: Obstacles,
        t: float,
        active: BoolArray | None = None,
    ) -> tuple[LawState, TickOutput]:
        """One control tick of eq 20 for every aircraft (see the module docstring)."""
        prm, lim, f = self.params, self.limits, self.formation
        n = f.n
        q = self._check_q(q)
        psi = np.asarray(psi, dtype=np.float64).reshape(-1)
        v = np.asarray(v, dtype=np.float64).reshape(-1)
        if psi.shape != (n,) or v.shape != (n,):
            raise ValueError(f"psi and v must have {n} entries, got {psi.shape}, {v.shape}")
        if n <= _SMALL_FLEET_N:  # the same tests on floats (cheaper than 5 numpy calls)
            vl = v.tolist()
            if not all(map(math.isfinite, psi.tolist() + vl)):
                raise ValueError("psi and v must be finite")
            if vl and min(vl) < 0.0:
                raise ValueError("v must be >= 0 (a speed)")
        else:
            if np.count_nonzero(np.isfinite(psi)) + np.count_nonzero(np.isfinite(v)) != 2 * n:
                raise ValueError("psi and v must be finite")
            if n and np.minimum.reduce(v) < 0.0:  # (finite: the minimum is not NaN)
                raise ValueError("v must be >= 0 (a speed)")
        if not math.isfinite(t):
            raise ValueError("t must be finite")
        if state.p_f.shape != (n,):
            raise ValueError("tick: the state belongs to a law with another number of aircraft")
        first = math.isnan(state.t)
        if not first and t < state.t:
            raise ValueError(f"tick: time went backwards ({t} < {state.t})")
        dt = 0.0 if first else t - state.t
        # all active: the law's own read-only all-True array (shared by the states)
        act = self._all_active if active is None else np.array(active, dtype=bool)
        if act.shape != (n,):
            raise ValueError(f"active must have {n} entries, got {act.shape}")
        events: list[CoreEvent] = []
        ltm_apf = self.method == Method.LTM_APF
        boosting = self.method != Method.APF

        # graph (re-formed when the active set or the formation changed)
        adjacency = state.adjacency
        same_graph = state.source_leader == f.leader and (
            state.source_adjacency is f.adjacency
            or np.array_equal(state.source_adjacency, f.adjacency)
        )
        if not (same_graph and (act is state.active or act.tolist() == state.active.tolist())):
            adjacency = reform_adjacency(f.adjacency, act, f.leader)
            adjacency.setflags(write=False)  # the states' (and the row-sum memo's) own

        # navigation point (re-anchored if the target changed)
        gamma_anchor, gamma_anchor_t = state.gamma_anchor, state.gamma_anchor_t
        target = self._target_memo  # (formation, its target as the states' read-only copy)
        if target is None or target[0] is not f:
            target_copy = np.array(f.target, dtype=np.float64)
            target_copy.setflags(write=False)
            target = self._target_memo = (f, target_copy)
        # a state this law made for this formation holds that copy: the same target
        if state.gamma_target is not target[1] and (
            state.gamma_target.tolist() != np.asarray(f.target, dtype=np.float64).tolist()
        ):
            qg_now, _, _ = self.gamma(state, state.t if not first else t)
            gamma_anchor, gamma_anchor_t = qg_now, (state.t if not first else t)
            state = replace(
                state,
                gamma_anchor=gamma_anchor,
                gamma_anchor_t=gamma_anchor_t,
                gamma_target=np.array(f.target, dtype=np.float64),
                orbit_t0=math.nan,  # (a new target: the orbit, if any, ends where it is)
                orbit_dir=math.nan,
            )
        if self._orbit_on and math.isnan(state.orbit_t0):
            t_stop = self._gamma_stop_t(state)
            if t >= t_stop and (
                t >= t_stop + prm.keep_orbit_wait_s or bool(np.all(state.arrived | ~act))
            ):
                # the orbit begins on the leader's heading, so the slots start moving the
                # way the formation is already flying round them
                state = replace(state, orbit_t0=float(t), orbit_dir=float(psi[f.leader]))
        q_gamma, p_gamma, gamma_stopped = self.gamma(state, t)

        # arrival (D22): first entry into |q_i - g_i| <= r_goal
        memo = self._goals_memo  # f.goals is a new array per call; the slots change rarely
        if memo is None or memo[0] is not f:
            memo = self._goals_memo = (f, f.goals)
        goals = memo[1]
        to_goal = goals - q
        dist_goal = np.sqrt(to_goal[:, 0] ** 2 + to_goal[:, 1] ** 2)
        arrived, arrival_t = state.arrived, state.arrival_t
        at_goal = dist_goal <= prm.r_goal_m
        if np.count_nonzero(at_goal):  # else nobody arrives now
            new_arrival = act & ~state.arrived & at_goal
            arrived = state.arrived | new_arrival
            arrival_t = np.where(new_arrival, t, state.arrival_t)
            for i in _nz(new_arrival) if np.count_nonzero(new_arrival) else ():
                events.append(CoreEvent(int(i), "arrived"))
        ctrl = act & ~arrived if np.count_nonzero(arrived) and not self.keep_arrived else act

        c = np.cos(psi)
        s = np.sin(psi)
        p = np.empty((n, 2))
        np.multiply(v, c, out=p[:, 0])
        np.multiply(v, s, out=p[:, 1])
        all_ctrl = np.count_nonzero(ctrl) == n  # then np.where(ctrl, x, y) is x
        if not all_ctrl:
            p[~ctrl] = 0.0

        # obstacles and the LTM (eqs 1-7)
        centre, radius = obstacles.centre, obstacles.radius
        obs = self._obstacles_memo  # the same (read-only) obstacles from tick to tick, usually
        if obs is None or obs[0] is not obstacles or obs[1] is not radius:
            d_lim_new = radius + prm.m_s_m
            obs = self._obstacles_memo = (obstacles, radius, d_lim_new, d_lim_new + prm.m_a_m)
        d_lim, r_av = obs[2], obs[3]
        ci = self._all_index if all_ctrl else _nz(ctrl)
        if all_ctrl:  # ci = 0..n-1: q[ci] is q and ci[sub.i] is sub.i
            pairs = near_pairs(q, centre, prm.dr_max_m, checked=True)
        else:
            sub = near_pairs(q[ci], centre, prm.dr_max_m, checked=True)
            pairs = Pairs(ci[sub.i], sub.o, sub.d, sub.z)
        ltm = light_transmission(
            q, psi, pairs, centre, d_lim, prm.delta, prm.dr_max_m, prm.ltm_normalize
        )
        p_now = ltm.p if all_ctrl else np.where(ctrl, ltm.p, 1.0)
        # D11: initialise P_f = P at the first tick (P_f is never NaN after it)
        p_f = p_now.copy() if first else filter_transmission(state.p_f, p_now, dt, prm.tau_p_s)
        for i in _nz(ltm.collided & ctrl) if np.count_nonzero(ltm.collided) else ():
            events.append(CoreEvent(int(i), "limit_violation"))

        # Alg. 1: exits first, then new stalls (Def. 2, E2, E3)
        history = esc.history_record(state.history, q, self._lambda_tick)
        # the state's arrays are never written once returned: a tick copies one before it
        # changes it (rarely: on an escape's start or end) and shares the others
        mode, mode_t0, k_p = state.mode, state.mode_t0, state.k_p
        stalls, escapes = state.stalls, state.escapes
        exit_now = np.zeros(n, dtype=bool)
        if boosting and np.count_nonzero(mode):  # mode != MODE_NONE (which is 0)
            mode, mode_t0, k_p = mode.copy(), mode_t0.copy(), k_p.copy()
            in_esc = ctrl & (mode != esc.MODE_NONE)
            age = t - mode_t0
            lm = in_esc & (mode == esc.MODE_LM)
            if np.count_nonzero(lm):
                ready = np.zeros(n, dtype=bool)
                lm_i = _nz(lm & (age >= prm.t_esc_min_s))
                if lm_i.size:
                    ready[lm_i] = esc.lm_exit_ready(q[lm_i], goals[lm_i], centre, r_av)
                exit_now |= lm & (ready | (age >= prm.t_esc_max_s))
            exit_now |= in_esc & (mode == esc.MODE_NR) & (age >= prm.t_esc_max_s)
            exit_now |= (mode != esc.MODE_NONE) & (arrived | ~act)
            for i in _nz(exit_now) if np.count_nonzero(exit_now) else ():
                events.append(CoreEvent(int(i), "escape_end", esc.MODE_NAMES[int(mode[i])]))
            mode[exit_now] = esc.MODE_NONE
            mode_t0[exit_now] = np.nan
            k_p[exit_now] = self._kp_nominal
            history = esc.history_reset(history, exit_now)
        if self.plant == Plant.DI:
            stuck = esc.literal_stuck(history, self._persist)
            if ltm_apf:
                # robustness extension (ltm-apf): eq 11 compares one tick's displacement with
                # lambda = 0.5 mm, so observation noise of ~1 cm (MAVLink's resolution) keeps
                # it from ever firing (S2 with 2 cm of noise: the NR escape never started);
                # the windowed-centroid detector (spec 1.6) averages T_w of samples and also
                # flags the stall
                stuck = stuck | esc.windowed_stuck(history, prm.lambda_w_m)
        else:
            stuck = esc.windowed_stuck(history, prm.lambda_w_m)
        n_stuck = np.count_nonzero(stuck)
        if n_stuck:  # else it stays all False
            stuck = stuck & ctrl & (mode == esc.MODE_NONE) & ~exit_now
            n_stuck = np.count_nonzero(stuck)
        ever_stuck = state.ever_stuck | stuck if n_stuck else state.ever_stuck
        if n_stuck:
            stall_i = _nz(stuck)
            stalls, escapes = stalls.copy(), escapes.copy()
            if mode is state.mode:
                mode, mode_t0, k_p = mode.copy(), mode_t0.copy(), k_p.copy()
            stalls[stall_i] += 1
            for i in stall_i:
                events.append(CoreEvent(int(i), "stall"))
            if boosting:
                kinds = esc.classify(q[stall_i], goals[stall_i], centre, d_lim, prm.rho0_m)
                mode[stall_i] = kinds
                mode_t0[stall_i] = t
                k_p[stall_i] = self._kp_boost
                escapes[stall_i] += 1
                for i, kind in zip(stall_i, kinds, strict=True):
                    events.append(CoreEvent(int(i), "escape_start", esc.MODE_NAMES[int(kind)]))
            history = esc.history_reset(history, stuck)
        weights = ltm_weight_table(p_f, k_p, prm.p_floor, prm.w_cap)
        w1, w2, w3 = weights[:, 0], weights[:, 1], weights[:, 2]

        # navigation reference (D5, D22)
        q_nav = f.eps + q_gamma  # (N, 2)
        p_nav = np.empty((n, 2))
        p_nav[:] = p_gamma
        if self.plant == Plant.FW and gamma_stopped:
            unit_g = to_goal / np.maximum(dist_goal, 1e-9)[:, None]
            p_nav = lim.v_min_m_s * unit_g

        # E1: avoidance episodes (ltm-apf only)
        if not ltm_apf:  # ltm-apf sets episode, side and f_dis in E1 below
            episode = np.zeros(n, dtype=bool)
            side = np.zeros(n, dtype=np.intp)
            f_dis = None  # 1 for all
            e1_pick = state.e1_pick
        # no sub-goals, no gap bounds: the law's read-only arrays, copied if E1 sets some
        subgoal, gap_bounds = self._no_subgoal, self._no_bounds
        any_gap = False  # gap_bounds still all -1 (no pair can be `through` a gap)
        blocked_t = state.blocked_t
        sep_on = ltm_apf and prm.sep_enabled
        if ltm_apf:
            # Extension: aircraft that have arrived (D22: frozen, loitering at their slot)
            # are static for the others, so E1 avoids them like obstacles of radius d_coll
            # (the paper's Gamma_o counts neighbours as obstacles); a late aircraft would
            # otherwise fly into a frozen one that sits on its straight line to its slot.
            e_pairs, e_centre, e_dlim, e_rav = pairs, centre, d_lim, r_av
            frozen = _NO_INDEX if all_ctrl else _nz(act & ~ctrl)  # (arrived & act, unless kept)
            fp = _NO_PAIRS
            if frozen.size and ci.size:
                f_r = np.full(frozen.size, float(prm.extra.get("frozen_r_m", prm.d_coll_u_m)))
                e_centre = np.concatenate((centre, q[frozen]))
                e_dlim = np.concatenate((d_lim, f_r + prm.m_s_m))
                e_rav = e_dlim + prm.m_a_m
                fp = near_pairs(q[ci], q[frozen], prm.dr_max_m, checked=True)
                e_pairs = Pairs(
                    np.concatenate((pairs.i, ci[fp.i])),
                    np.concatenate((pairs.o, fp.o + centre.shape[0])),
                    np.concatenate((pairs.d, fp.d)),
                    np.concatenate((pairs.z, fp.z)),
                )
            blocked = avs.look_ahead_blocked(q, goals, e_pairs, e_centre, e_rav, prm.dr_max_m)
            # With E4 on, the heading look is left to E4, which predicts the encounter
            # instead of flagging every frozen aircraft near the heading: near the slots,
            # where the neighbours sit 1.5 m apart, the look kept starting episodes whose
            # sub-goals led away from the slot (Monte Carlo: orbits, never arrived; S6)
            if self.plant == Plant.FW and frozen.size and ci.size and fp.k and not sep_on:
                # a frozen aircraft on the current heading (not only toward the goal) also
                # starts an episode: a fixed-wing flies its heading for a while before it
                # can turn toward its slot
                look = float(prm.extra.get("frozen_look_m", EXTRA_DEFAULTS["frozen_look_m"]))
                ai = ci[fp.i]
                ahead = q[ai] + look * np.column_stack((np.cos(psi[ai]), np.sin(psi[ai])))
                near = (
                    avs.segment_point_distance(q[ai], ahead, q[frozen][fp.o])
                    < e_rav[centre.shape[0] + fp.o]
                )
                blocked[ai[near]] = True
            # Hysteresis (extension): an episode lasts e1_hold_s after the look-ahead clears,
            # so a momentary clear view does not drop the latched side and flip it on the
            # next block (seen in the Monte Carlo: a side flip steered into an obstacle).
            hold = float(prm.extra.get("e1_hold_s", EXTRA_DEFAULTS["e1_hold_s"]))
            # f_dis None: 1 for all (no episode, no E2 escape: the usual case)
            blocked_t, episode, side, going_on, n_episode, f_dis = e1_episodes(
                blocked, None if all_ctrl else ctrl, t, hold, mode, state, prm.f_dis
            )
            e1_pick = self._no_pick
            # no detected disc (e_pairs empty): no candidate passage, so _choose picks none,
            # _hold_passage holds none and follow_passages writes nothing; the sub-goals,
            # bounds and picks stay the law's read-only "none" arrays (the same values)
            if n_episode and e_pairs.k:
                # coasting: in the e1_hold_s after the look-ahead cleared (no E2 escape); such
                # an aircraft flies on only through a gap it holds, takes no new passage
                coast = episode & ~blocked & (mode != esc.MODE_LM)
                coasting = coast if coast.any() else None
                subgoal, gap_bounds = subgoal.copy(), gap_bounds.copy()
                psi_ref = np.arctan2(to_goal[:, 1], to_goal[:, 0])
                into = (side, subgoal, gap_bounds, q_nav, p_nav)
                if n <= _SMALL_FLEET_N and avs.small_rows(n, e_pairs.k):
                    # _choose, _hold_passage and follow_passages on lists from one end to
                    # the other (their small paths' steps, without the arrays in between)
                    e1_pick, any_gap = self._e1_rows(
                        q, psi, psi_ref, v, episode, side, going_on, state.e1_pick, e_pairs,
                        e_centre, e_dlim, e_rav, into, coasting,
                    )  # fmt: skip
                else:
                    e1_pick, any_gap = self._e1_arrays(
                        q, psi, psi_ref, v, episode, side, going_on, state.e1_pick, e_pairs,
                        e_centre, e_dlim, e_rav, into, coasting,
                    )  # fmt: skip
                e1_pick, kept = keep_gap_out_of_view(
                    e1_pick, state.e1_pick, going_on, q, v, psi_ref, centre, d_lim, r_av,
                    prm, lim, self.plant == Plant.FW, into,
                )  # fmt: skip
                any_gap = any_gap or kept

        # u_alpha: consensus with the graph (eq 20, D2-D4, D19)
        deg = self._deg_memo  # the adjacency's row sums, made again when it is re-formed
        if deg is None or deg[0] is not adjacency:
            deg = self._deg_memo = (adjacency, np.add.reduce(adjacency, axis=1)[:, None])
        u_alpha = consensus_term(q, p, f.eps, adjacency, w1, f_dis, prm, deg[1])

        # u_beta: obstacles (eq 9, D12, D20) and neighbours (eq 10, D13)
        u_beta, repelled = obstacle_repulsion(
            pairs,
            centre,
            d_lim,
            w2,
            p,
            p_nav,
            mode if ltm_apf else None,
            goals,
            to_goal,
            dist_goal,
            gap_bounds if any_gap else None,
            subgoal,
            q,
            prm,
        )
        # E4 (extension, ltm-apf only): one pair search covers both the eq 10 domain and the
        # CPA range; outside its domain the eq 10 force and its damping are exactly 0
        reach_u = prm.d_lim_u_m + prm.rho1_m
        separating = np.zeros(n, dtype=bool)  # E4 acting or inside the eq 10 domain
        trail_cap: FloatArray | None = None  # E4 in trail: speed caps, None where none
        sep_side = state.sep_side  # E4 sides: pairs no longer in range drop theirs (below)
        if np.count_nonzero(sep_side):
            sep_side = np.zeros((n, n), dtype=np.intp)
        ii, jj = _inter_pairs(
            q,
            act,
            max(reach_u, prm.sep_range_m) if sep_on else reach_u,
            self._all_index if act is self._all_active else None,
        )
        if ii.size:
            keep = ctrl[ii]
            ii, jj = ii[keep], jj[keep]
            duv = q[ii] - q[jj]
            if sep_on and ii.size:
                # right of way: an arrived (frozen) aircraft does not manoeuvre, so the other
                # takes the whole correction; two controlled aircraft share it in proportion
                # to their filtered transmission P_f (eq 7): the one with more free room
                # gives way to the one hemmed in by obstacles
                pf_i, pf_j = p_f[ii], p_f[jj]
                share = np.where(ctrl[jj], (pf_i + 1e-3) / (pf_i + pf_j + 2e-3), 1.0)
                if prm.sep_overtake:
                    # robustness extension: the overtaking aircraft gives way (the rules of
                    # the air). i in the rear sector of j (within 60 deg of j's tail) on a
                    # course within 60 deg of j's takes all of the correction, j none. Shared,
                    # the one ahead was pushed sideways too: in S4 uav4, catching uav2 up at
                    # the mouth of the gap, pushed it into obstacle 1's barrier, which turned
                    # it back out (with 2 cm + 1 deg of noise, 4 of 16 seeds; none with this)
                    pi_, pj_ = p[ii], p[jj]
                    vi, vj = np.maximum(v[ii], 1e-9), np.maximum(v[jj], 1e-9)
                    zq = np.sqrt(np.sum(duv * duv, axis=1))
                    par = np.sum(pi_ * pj_, axis=1) >= 0.5 * vi * vj
                    behind = -np.sum(duv * pj_, axis=1) >= 0.5 * zq * vj  # i in j's rear sector
                    ahead = np.sum(duv * pi_, axis=1) >= 0.5 * zq * vi  # j in i's rear sector
                    both = ctrl[jj] & par
                    share = np.where(both & behind & ~ahead, 1.0, share)
                    share = np.where(both & ahead & ~behind, 0.0, share)
                # robustness extension: a pass side per pair with hysteresis, between two
                # aircraft under control (separation.separation_accel_sided), so cm of noise
                # in the predicted miss cannot reverse the push from tick to tick. Not with a
                # frozen aircraft: there only i moves, and its own turn is what carries the
                # miss across (S1: uav4 turning into its slot by the frozen uav2)
                latch = prm.sep_latch
                acc, side_now = sep.separation_accel_sided(
                    duv,
                    p[ii] - p[jj],
                    share,
                    state.sep_side[ii, jj] if latch else None,
                    prm.sep_d_m,
                    prm.sep_horizon_s,
                    prm.sep_t_floor_s,
                    prm.sep_gain,
                    prm.sep_a_max_m_s2,
                    # the closing-speed margin is for the other's manoeuvres: none when
                    # the other is frozen (it does not turn)
                    np.where(ctrl[jj], prm.sep_tau_s, 0.0),
                    prm.sep_deadband_m,
                    ctrl[jj],  # sides between two aircraft under control only
                )
                if latch:
                    sep_side = np.zeros((n, n), dtype=np.intp)
                    sep_side[ii, jj] = side_now
                # E4 in trail (FW): only where two aircraft or more hold gaps. Not the
                # leader: it paces the formation and makes row 1's choice (S6). Held back
                # behind uav1, it gave up the left gap for the right one in 2 of 2000 seeds
                # with the wire's noise; with followers only held back, in none (and in 1
                # of 2000 with 0.2 s stalls too)
                if (
                    prm.sep_trail_m > 0.0
                    and self.plant == Plant.FW
                    and np.count_nonzero(episode) > 1  # (one call where nobody is in one)
                    and np.count_nonzero(episode & (e1_pick[:, 0] == 0)) > 1
                ):
                    follower = episode.copy()
                    follower[f.leader] = False
                    trail_cap = sep.trail_speed_cap(
                        duv, ii, jj, psi, v, e1_pick, episode, follower, prm.sep_trail_m,
                        lim.v_min_m_s,
                    )  # fmt: skip
                in_eq10 = duv_z_le(duv, reach_u)  # pairs inside eq 10's domain
                cap_r = prm.capture_r_m
                if gamma_stopped and cap_r > 0.0 and self.plant == Plant.FW:
                    # robustness extension: within capture_r of its slot a fixed-wing pursues
                    # the slot (E5) and turns at up to the full rate, so its path is the line
                    # to the slot, not its heading; E4's straight-line CPA against a frozen
                    # neighbour then swept across it during the turn, and with cm of noise
                    # its push reversed and kept E5 off (S1: uav4 circling its slot 1.5 m from
                    # the frozen uav2, arriving at 16-20 s). Judge that line instead: no push
                    # while it clears the frozen aircraft by sep_d (eq 10 still guards)
                    cap = (
                        ~ctrl[jj]
                        & (dist_goal[ii] < cap_r)
                        & ((acc[:, 0] != 0.0) | (acc[:, 1] != 0.0))
                    )
                    if np.count_nonzero(cap):
                        kc = _nz(cap)
                        miss = avs.segment_point_distance(q[ii[kc]], goals[ii[kc]], q[jj[kc]])
                        acc[kc[miss >= prm.sep_d_m]] = 0.0
                    # the same between two aircraft under control that both pursue their
                    # slots (station keeping, or arriving side by side): each circles its
                    # own slot, turning 100 deg and more within the horizon, and their
                    # straight-line CPA foresaw meetings their circles never have. E4's push
                    # then threw one into the other's circle (S6-px4, uav1 and uav5 circling
                    # slots 2.1 m apart: 0.145 m; 0.82 m judged as here). Judge the paths E5
                    # flies them (separation.pursuit_miss); outside eq 10's domain only,
                    # where E5 is what flies them
                    both = (
                        ctrl[jj]
                        & (dist_goal[ii] < cap_r)
                        & (dist_goal[jj] < cap_r)
                        & ~(episode[ii] | episode[jj] | repelled[ii] | repelled[jj])
                        & ((acc[:, 0] != 0.0) | (acc[:, 1] != 0.0))
                        & ~in_eq10
                    )
                    if np.count_nonzero(both):
                        kb = _nz(both)
                        v_eff = np.minimum(np.maximum(v, lim.v_min_m_s), lim.v_max_m_s)
                        miss = sep.pursuit_miss(
                            q, psi, v_eff, goals, turn_rate_limit(v_eff, lim), ii[kb], jj[kb],
                            self._turn.lead_s, prm.sep_horizon_s,
                            self.control_dt_s,
                        )  # fmt: skip
                        acc[kb[miss >= prm.sep_d_m]] = 0.0
                u_beta[:, 0] += np.bincount(ii, weights=acc[:, 0], minlength=n)
                u_beta[:, 1] += np.bincount(ii, weights=acc[:, 1], minlength=n)
                busy = (acc[:, 0] != 0.0) | (acc[:, 1] != 0.0) | (in_eq10 & ctrl[jj])
                separating[ii[busy]] = True
            zuv = np.sqrt(duv[:, 0] ** 2 + duv[:, 1] ** 2)
            nhat = unit_normals(duv, zuv)
            s_u = zuv - prm.d_lim_u_m
            mag = prm.c1_beta * w3[ii] * barrier_force(s_u, prm.b1_bar, prm.c1_m, prm.rho1_m)
            h = bump_s(s_u, prm.rho1_m)
            radial = np.sum(nhat * (p[ii] - p[jj]), axis=1)
            force = (mag - prm.c2_beta * h * radial)[:, None] * nhat
            u_beta[:, 0] += np.bincount(ii, weights=force[:, 0], minlength=n)
            u_beta[:, 1] += np.bincount(ii, weights=force[:, 1], minlength=n)

        # u_gamma: navigation (eq 20)
        u_gamma = navigation_term(q, p, q_nav, p_nav, prm)

        u = u_alpha + u_beta + u_gamma
        if not all_ctrl:
            u = np.where(ctrl[:, None], u, 0.0)
        # not finite (cannot happen by construction; never pass it on) or above U_ABS_MAX:
        # one test finds both (|u|^2 is NaN or inf if u is; sqrt is monotonic and
        # sqrt(U_ABS_MAX^2) = U_ABS_MAX), the guarded computation runs only then
        u0, u1 = u[:, 0], u[:, 1]
        if not np.maximum.reduce(u0 * u0 + u1 * u1) <= U_ABS_MAX * U_ABS_MAX:
            if np.count_nonzero(np.isfinite(u)) != u.size:
                u = np.nan_to_num(u, nan=0.0, posinf=U_ABS_MAX, neginf=-U_ABS_MAX)
            u_norm = np.sqrt(u[:, 0] ** 2 + u[:, 1] ** 2)
            if np.count_nonzero(u_norm > U_ABS_MAX):  # else the factor below is exactly 1.0
                u = (
                    u * np.minimum(1.0, U_ABS_MAX / np.maximum(u_norm, 1e-300))[:, None]
                )  # direction kept

        # kinematics (eqs 16-19)
        guard_latch: IntArray | None = None
        if self.plant == Plant.FW:
            heading, speed = fw_command(
                u,
                q,
                psi,
                v,
                (c, s),
                goals,
                to_goal,
                dist_goal,
                ctrl,
                all_ctrl,
                episode,
                repelled,
                separating,
                gamma_stopped,
                prm.capture_r_m if ltm_apf else 0.0,
                prm.r_goal_m if ltm_apf and prm.capture_r_m > 0.0 else 0.0,
                lim,
                self._turn,
                self._lead_v,
            )
            if trail_cap is not None:
                speed = np.minimum(speed, trail_cap)
            if ltm_apf and prm.guard_react_s > 0.0 and pairs.k:
                # E6: no heading into a limit circle too near to turn away from
                heading, _, guard_latch = guard.guard_headings(
                    heading, psi, v, pairs, d_lim, ctrl, lim, prm.guard_react_s,
                    state.guard_latch,
                )  # fmt: skip
            setpoint = Setpoint(heading, speed, _full(n, self.altitude_m))
        else:
            norm = np.sqrt(np.sum(u * u, axis=1))
            u = u * np.minimum(1.0, lim.a_di_m_s2 / np.maximum(norm, 1e-12))[:, None]
            p_next = p + u * self.control_dt_s
            heading = np.where(ctrl, np.arctan2(p_next[:, 1], p_next[:, 0]), psi)
            speed = np.minimum(
                np.maximum(np.sqrt(np.sum(p_next * p_next, axis=1)), 0.0), lim.v_max_m_s
            )
            setpoint = Setpoint(heading, speed, _full(n, self.altitude_m))

        new_state = _build(
            LawState,
            t=float(t),
            gamma_anchor=gamma_anchor,
            gamma_anchor_t=gamma_anchor_t,
            gamma_target=target[1],
            orbit_t0=state.orbit_t0,
            orbit_dir=state.orbit_dir,
            p_f=p_f,
            arrived=arrived,
            arrival_t=arrival_t,
            k_p=k_p,
            mode=mode,
            mode_t0=mode_t0,
            episode=episode,
            side=side,
            blocked_t=blocked_t,
            history=history,
            stalls=stalls,
            escapes=escapes,
            ever_stuck=ever_stuck,
            active=act,
            adjacency=adjacency,
            source_adjacency=f.adjacency,
            source_leader=f.leader,
            sep_side=sep_side,
            e1_pick=e1_pick,
            guard_latch=guard_latch,
        )
        diag = _build(
            Diagnostics,
            p=ltm.p,
            p_filtered=p_f,
            weights=weights,
            escape_mode=mode,
            episode=episode,
            stuck=stuck,
            subgoal=subgoal,
            n_detected=ltm.n_detected,
            collided=ltm.collided,
            q_gamma=q_gamma,
            p_gamma=p_gamma,
        )
        out = _build(
            TickOutput,
            setpoint=setpoint,
            u=u,
            arrived=arrived,
            events=tuple(events),
            diagnostics=diag,
        )
        return new_state, out

    def _choose(
        self,
        q: FloatArray,
        psi: FloatArray,
        psi_ref: FloatArray,
        rows: BoolArray,
        side: IntArray,
        pairs: Pairs,
        centre: FloatArray,
        d_lim: FloatArray,
        r_av: FloatArray,
        held: IntArray | None = None,
    ) -> tuple[IntArray, IntArray, avs.Candidates]:
        """E1 candidates and Situation-3 selection; rows without a passage retry with FOV +-pi.

        held: the passage each aircraft held last tick, (kind, a, b) as _hold_passage gives it,
        -1 where its episode does not go on (None: none held; `e1_no_turn_back`).
        """
        prm, n = self.params, q.shape[0]
        margin = prm.m_s_m + prm.m_a_m

        def find(mask: BoolArray, fov: float) -> avs.Candidates:
            return avs.candidates(
                q,
                psi_ref,
                mask,
                pairs,
                centre,
                d_lim,
                r_av,
                fov,
                prm.delta,
                prm.dr_max_m,
                self.limits.r_min_m,
                prm.l_b_m,
                margin,
            )

        if n <= _SMALL_FLEET_N and avs.small_rows(n, pairs.k):  # lists, ~25 numpy calls fewer
            lists = (q.tolist(), psi.tolist(), psi_ref.tolist(), rows.tolist(), side.tolist())
            chl, csl, cr = self._choose_rows(
                q, psi, pairs, centre, d_lim, r_av, lists, None if held is None else held.tolist()
            )
            return np.array(chl, dtype=np.intp), np.array(csl, dtype=np.intp), cr.candidates()
        cand = find(rows, 0.5 * math.pi)
        chosen, chosen_side = avs.select(
            cand, n, psi, psi_ref, side, prm.tie_tolerance, prm.e1_gap_ahead
        )
        # E1 extension (departure from the spec): when the latched side has no passage left in
        # the +-pi/2 field of view (its edge leaves the FOV as the aircraft flies round the
        # obstacle), look for it in the +-pi view before giving the side up; a flip to the
        # other side asks a fixed-wing already committed to one side for a turn back across
        # the obstacle's face (seen in the Monte Carlo: contacts under turn-rate saturation)
        # flip: a choice off the latched side; retry (in the +-pi view): no passage, or a flip
        # whose turn cannot be flown (_unflyable), or with e1_no_turn_back one that turns more
        # than pi/2 off the heading, which gives way only to the passage held (_held_ahead)
        flip = rows & (side != 0) & (chosen >= 0) & (chosen_side != side)
        back = np.zeros(n, dtype=bool)  # flips that turn back: retried for the held passage
        if prm.e1_keep_side and np.count_nonzero(flip) and pairs.k:
            if prm.e1_no_turn_back and held is not None:
                turn = wrap(cand.direction[np.maximum(chosen, 0)] - psi)
                back = flip & (np.abs(turn) > HALF_PI) & (held[:, 0] >= 0)
            flip = self._unflyable(flip, cand.direction, chosen, q, psi, pairs, centre, d_lim)
            back &= ~flip
            flip |= back
        else:
            flip[:] = False
        retry_all = rows & ((chosen < 0) | flip)
        retry = retry_all if np.count_nonzero(retry_all) else None
        if retry is not None:
            wide = find(retry, math.pi)
            ch2, cs2 = avs.select(wide, n, psi, psi_ref, side, prm.tie_tolerance, prm.e1_gap_ahead)
            off = cand.aircraft.shape[0]
            if wide.aircraft.shape[0]:  # else no row of ch2 is >= 0: nothing changes
                cand = avs.Candidates(
                    np.concatenate((cand.aircraft, wide.aircraft)),
                    np.concatenate((cand.kind, wide.kind)),
                    np.concatenate((cand.direction, wide.direction)),
                    np.concatenate((cand.p, wide.p)),
                    np.concatenate((cand.subgoal, wide.subgoal)),
                    np.concatenate((cand.admissible, wide.admissible)),
                    np.concatenate((cand.width, wide.width)),
                    np.concatenate((cand.bounds, wide.bounds)),
                    edge=np.concatenate((cand.edge, wide.edge)),
                )
                use = retry & (ch2 >= 0) & ((chosen < 0) | (cs2 == side)) & ~back
                if np.count_nonzero(back):  # a turn back gives way only to the held passage
                    assert held is not None  # (back is set only with it)
                    wr = wide.as_rows()
                    for i in _nz(back).tolist():
                        r = _held_ahead(wr, i, float(psi[i]), float(psi_ref[i]), held[i].tolist())
                        if r >= 0:
                            ch2[i], cs2[i], use[i] = r, side[i], True
                chosen = np.where(use, ch2 + off, chosen)
                chosen_side = np.where(use, cs2, chosen_side)
        return chosen.astype(np.intp, copy=False), chosen_side.astype(np.intp, copy=False), cand

    def _e1_arrays(
        self,
        q: FloatArray,
        psi: FloatArray,
        psi_ref: FloatArray,
        v: FloatArray,
        episode: BoolArray,
        side: IntArray,
        going_on: BoolArray,
        held: IntArray,
        pairs: Pairs,
        centre: FloatArray,
        d_lim: FloatArray,
        r_av: FloatArray,
        into: tuple[IntArray, FloatArray, IntArray, FloatArray, FloatArray],
        coasting: BoolArray | None = None,
    ) -> tuple[IntArray, bool]:
        """E1 for the aircraft in an episode: passage choice, hold and steering (writes `into`,
        see follow_passages). Returns (the passages' identities, whether any has one).

        Robustness extension: a `coasting` aircraft (its look-ahead clear, the episode kept
        by e1_hold_s for its side) steers only for the gap it holds, if that gap is still its
        passage; it takes no new passage and no open sector, whose sub-goal is a way round an
        obstacle it no longer needs to go round (S4 with host stalls: uav4, past the gap with
        a clear view of its slot, took the open sector beyond o1 behind it). Its held
        passage's identity is kept for when the look-ahead blocks again.
        """
        held_on = np.where(going_on[:, None], held, -1)  # as _hold_passage reads it
        chosen, chosen_side, cand = self._choose(
            q, psi, psi_ref, episode, side, pairs, centre, d_lim, r_av, held_on
        )
        chosen, e1_pick = _hold_passage(cand, chosen, psi_ref, side, going_on, held, self.params)
        if coasting is not None:
            chl, pick = chosen.tolist(), [(a, b, c) for a, b, c in e1_pick.tolist()]
            _coast_rows(chl, pick, held.tolist(), coasting.tolist())
            chosen = np.array(chl, dtype=np.intp)
            e1_pick = np.array(pick, dtype=np.intp).reshape(-1, 3)
        any_gap = follow_passages(
            chosen, chosen_side, cand, q, v, self.plant == Plant.FW, self.limits.v_min_m_s,
            self.params.v_ref_m_s, into,
        )  # fmt: skip
        return e1_pick, any_gap

    def _e1_rows(
        self,
        q: FloatArray,
        psi: FloatArray,
        psi_ref: FloatArray,
        v: FloatArray,
        episode: BoolArray,
        side: IntArray,
        going_on: BoolArray,
        held: IntArray,
        pairs: Pairs,
        centre: FloatArray,
        d_lim: FloatArray,
        r_av: FloatArray,
        into: tuple[IntArray, FloatArray, IntArray, FloatArray, FloatArray],
        coasting: BoolArray | None = None,
    ) -> tuple[IntArray, bool]:
        """`_e1_arrays` for a small fleet on lists, bit for bit (the same steps as its small
        paths: _choose_rows, _hold_rows, _follow_rows)."""
        n = q.shape[0]
        ql, pr, sl = q.tolist(), psi_ref.tolist(), side.tolist()
        hl = held.tolist()
        held_on = [h if g else [-1, -1, -1] for h, g in zip(hl, going_on.tolist(), strict=True)]
        chl, csl, cr = self._choose_rows(
            q, psi, pairs, centre, d_lim, r_av, (ql, psi.tolist(), pr, episode.tolist(), sl),
            held_on,
        )  # fmt: skip
        if not cr.aircraft:  # as _hold_passage: nothing chosen, nothing held
            if coasting is None:
                return _full((n, 3), -1, np.intp), False
            none = [(-1, -1, -1)] * n
            _coast_rows([-1] * n, none, hl, coasting.tolist())
            return np.array(none, dtype=np.intp).reshape(n, 3), False
        ratio = float(
            self.params.extra.get("e1_hold_ratio", EXTRA_DEFAULTS["e1_hold_ratio"])
        )  # as _hold_passage
        chl, pick = _hold_rows(cr, chl, pr, sl, going_on.tolist(), hl, ratio)
        if coasting is not None:
            _coast_rows(chl, pick, hl, coasting.tolist())
        e1_pick = np.array(pick, dtype=np.intp).reshape(n, 3)
        if max(chl) < 0:
            return e1_pick, False
        any_gap = _follow_rows(
            chl, csl, cr, ql, v.tolist(), self.plant == Plant.FW, self.limits.v_min_m_s,
            self.params.v_ref_m_s, into,
        )  # fmt: skip
        return e1_pick, any_gap

    def _choose_rows(
        self,
        q: FloatArray,
        psi: FloatArray,
        pairs: Pairs,
        centre: FloatArray,
        d_lim: FloatArray,
        r_av: FloatArray,
        lists: tuple[list[list[float]], list[float], list[float], list[bool], list[int]],
        held: list[list[int]] | None = None,
    ) -> tuple[list[int], list[int], avs.CandidateRows]:
        """`_choose` for a small fleet on lists, bit for bit: the same steps on the candidate
        rows (avs.candidate_rows, avs.select_rows), the choice and its side as lists.

        lists: q, psi, psi_ref, rows and side as lists; held as in `_choose`.
        """
        prm, n = self.params, q.shape[0]
        ql, hl, pr, rl, sl = lists
        margin = prm.m_s_m + prm.m_a_m

        def find(mask: list[bool], fov: float) -> avs.CandidateRows:
            return avs.candidate_rows(
                ql, pr, mask, pairs, centre, d_lim, r_av, fov, prm.delta, prm.dr_max_m,
                self.limits.r_min_m, prm.l_b_m, margin,
            )  # fmt: skip

        cr = find(rl, 0.5 * math.pi)
        chl, csl = avs.select_rows(cr, n, hl, pr, sl, prm.tie_tolerance, prm.e1_gap_ahead)
        # flips and retries as in `_choose`
        flips = [
            r and s != 0 and c >= 0 and cs != s
            for r, s, c, cs in zip(rl, sl, chl, csl, strict=True)
        ]
        back = [False] * n  # flips that turn back, as in `_choose`
        if prm.e1_keep_side and any(flips) and pairs.k:
            if prm.e1_no_turn_back and held is not None:
                dl = cr.direction
                back = [
                    f and held[i][0] >= 0 and abs(wrap_float(dl[chl[i]] - hl[i])) > HALF_PI
                    for i, f in enumerate(flips)
                ]
            flips = self._unflyable(
                np.array(flips), np.array(cr.direction), np.array(chl, dtype=np.intp), q, psi,
                pairs, centre, d_lim,
            ).tolist()  # fmt: skip
            back = [t and not f for t, f in zip(back, flips, strict=True)]
            flips = [t or f for t, f in zip(back, flips, strict=True)]
        else:
            flips = [False] * n
        retry = [r and (c < 0 or f) for r, c, f in zip(rl, chl, flips, strict=True)]
        if not any(retry):
            return chl, csl, cr
        wide = find(retry, math.pi)
        ch2, cs2 = avs.select_rows(wide, n, hl, pr, sl, prm.tie_tolerance, prm.e1_gap_ahead)
        if not wide.aircraft:  # no row of ch2 is >= 0: nothing changes
            return chl, csl, cr
        off = len(cr.aircraft)
        cr = avs.CandidateRows(
            cr.aircraft + wide.aircraft, cr.kind + wide.kind, cr.direction + wide.direction,
            cr.p + wide.p, cr.subgoal + wide.subgoal, cr.admissible + wide.admissible,
            cr.bounds + wide.bounds, cr.width + wide.width, cr.edge + wide.edge,
        )  # fmt: skip
        for i in range(n):
            if back[i]:  # a turn back gives way only to the held passage (as in `_choose`)
                assert held is not None  # (back is set only with it)
                r = _held_ahead(wide, i, hl[i], pr[i], held[i])
                if r >= 0:
                    chl[i], csl[i] = r + off, sl[i]
            elif retry[i] and ch2[i] >= 0 and (chl[i] < 0 or cs2[i] == sl[i]):
                chl[i], csl[i] = ch2[i] + off, cs2[i]
        return chl, csl, cr

    def _unflyable(
        self,
        flip: BoolArray,
        direction: FloatArray,
        chosen: IntArray,
        q: FloatArray,
        psi: FloatArray,
        pairs: Pairs,
        centre: FloatArray,
        d_lim: FloatArray,
    ) -> BoolArray:
        """The side flips (rows of `flip`) whose turn cannot be flown (see `_choose`)."""
        n = q.shape[0]
        # only a flip whose turn cannot be flown: the minimum-radius turn circle on the
        # side of the turn toward the new sub-goal cuts an obstacle's limit circle
        turn = wrap(direction[np.maximum(chosen, 0)] - psi)  # the candidates' directions
        r_turn = self.limits.r_min_m  # v / min(w_max, v / R_min) = R_min for v <= v_max
        sgn = np.where(turn >= 0.0, r_turn, -r_turn)
        turn_c = q + sgn[:, None] * np.column_stack((-np.sin(psi), np.cos(psi)))
        k = _nz(flip[pairs.i])
        pi_, po = pairs.i[k], pairs.o[k]
        dc = turn_c[pi_] - centre[po]
        cuts = dc[:, 0] ** 2 + dc[:, 1] ** 2 < (r_turn + d_lim[po]) ** 2
        out: BoolArray = flip & (np.bincount(pi_[cuts], minlength=n) > 0)
        return out
