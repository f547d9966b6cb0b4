"""The fixed-wing avoidance strategy: Situations 1-3, Algorithm 2, realised by the episode E1.

Spec 1.8 (gap feasibility, limit incident angles theta_1/theta_2 via kappa, dead-end test D18,
the theta_3 vs theta_4 tie rule with an exact tie going CCW) and E1 (look-ahead, candidate
passages, sub-goals, latched side). Vectorised over candidate rows; no loop over pairs,
except in the plain-float paths for few pairs (`_look_ahead_blocked_small`,
`_candidates_small`, `_select_small`: bit-identical, tests/core/test_fast_paths.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from guidance.core.kinematics import wrap
from guidance.core.light_transmission import (
    DENSE_PAIR_LIMIT,
    SMALL_AIRCRAFT_LIMIT,
    SMALL_PAIR_LIMIT,
    TWO_PI,
    Pairs,
    cone,
    cone_lists,
    pair_lists,
)


def _nz(mask: NDArray[np.bool_]) -> NDArray[np.intp]:
    """Indices of the true entries (np.flatnonzero without its ravel)."""
    return np.nonzero(mask)[0]


FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]
BoolArray = NDArray[np.bool_]

# Situation 3's exact tie (spec 1.8: CCW, left, wins) is taken as a deviation from the velocity
# within this of the smallest. Robustness departure from a literal 1e-6 rad: over MAVLink the
# velocity's direction is known to ~1 deg (course from cm/s velocities) and the passages'
# directions to a few tenths of one (~1 cm positions), so between symmetric passages (S3a's
# saddle, S6's equal gaps) "the smaller angle to the velocity" was the noise's choice (S3a:
# the leader went right in 3 of 8 seeds with 2 cm of noise); 0.1 rad (5.7 deg) is several
# times that noise, and below it the choice falls to the fixed CCW rule.
EXACT_TIE_RAD = 0.1
KIND_GAP = 0
KIND_OPEN = 1
# up to this many obstacles the plain-float E1 path tests a dead end against each in a loop
_DEAD_END_LOOP_LIMIT = 16


def _norm(v: FloatArray) -> FloatArray:
    return np.asarray(np.sqrt(v[..., 0] * v[..., 0] + v[..., 1] * v[..., 1]), dtype=np.float64)


def segment_point_distance(p0: FloatArray, p1: FloatArray, c: FloatArray) -> FloatArray:
    """Distance from points c to segments [p0, p1] (row-wise broadcast)."""
    seg = p1 - p0
    seg2 = np.maximum(seg[..., 0] ** 2 + seg[..., 1] ** 2, 1e-24)
    w = c - p0
    t = np.minimum(np.maximum((w[..., 0] * seg[..., 0] + w[..., 1] * seg[..., 1]) / seg2, 0.0), 1.0)
    foot = p0 + t[..., None] * seg - c
    return _norm(foot)


def segment_circle_hits(
    p0: FloatArray, p1: FloatArray, centre: FloatArray, radius: FloatArray
) -> tuple[IntArray, IntArray]:
    """Pairs (segment s, circle o) with dist(circle centre, segment s) < radius_o (culled)."""
    c_n, m = p0.shape[0], centre.shape[0]
    if c_n == 0 or m == 0:
        empty = np.zeros(0, dtype=np.intp)
        return empty, empty.copy()
    if c_n * m <= DENSE_PAIR_LIMIT:
        dist = segment_point_distance(p0[:, None, :], p1[:, None, :], centre[None, :, :])
        ss, oo = np.nonzero(dist < radius[None, :])
        return ss.astype(np.intp), oo.astype(np.intp)
    mid = 0.5 * (p0 + p1)
    reach = 0.5 * _norm(p1 - p0) + float(np.max(radius))
    lists = cKDTree(centre).query_ball_point(mid, reach, return_sorted=False)
    lens = np.fromiter((len(x) for x in lists), dtype=np.intp, count=c_n)
    if lens.sum() == 0:
        empty = np.zeros(0, dtype=np.intp)
        return empty, empty.copy()
    ss = np.repeat(np.arange(c_n, dtype=np.intp), lens)
    oo = np.concatenate([np.asarray(x, dtype=np.intp) for x in lists if len(x)])
    dist = segment_point_distance(p0[ss], p1[ss], centre[oo])
    keep = dist < radius[oo]
    return ss[keep], oo[keep]


@dataclass(frozen=True, slots=True)
class Gap:
    """Spec 1.8 geometry of the gaps between obstacles a and b, one row per gap."""

    width: FloatArray  # g = d' between the limit circles
    mid: FloatArray  # M
    e_ab: FloatArray  # unit a -> b
    normal: FloatArray  # n, oriented so that n . (M - q) > 0
    theta: FloatArray  # incidence of the line q -> M, > 0 tilted toward b


def gap_geometry(
    q: FloatArray, ca: FloatArray, cb: FloatArray, da: FloatArray, db: FloatArray
) -> Gap:
    """Spec 1.8: g = |c_b - c_a| - d_a - d_b, M, normal n and incidence theta of q -> M."""
    ab = cb - ca
    dist = np.maximum(_norm(ab), 1e-12)
    e_ab = ab / dist[:, None]
    width = dist - da - db
    mid = ca + (da + 0.5 * width)[:, None] * e_ab
    normal = np.column_stack((-e_ab[:, 1], e_ab[:, 0]))
    to_mid = mid - q
    flip = np.sum(normal * to_mid, axis=1) < 0.0
    normal = np.where(flip[:, None], -normal, normal)
    h = to_mid / np.maximum(_norm(to_mid), 1e-12)[:, None]
    theta = np.arctan2(np.sum(h * e_ab, axis=1), np.sum(h * normal, axis=1))
    return Gap(width, mid, e_ab, normal, theta)


def kappa(ell: FloatArray, d: FloatArray, r_min_m: float) -> FloatArray:
    """Situation 2 [R]: cos(theta) >= kappa = (2Rd - l^2 - 2ld) / (2R(l + d))."""
    ell = np.asarray(ell, dtype=np.float64)
    d = np.asarray(d, dtype=np.float64)
    if (ell + d <= 0.0).any() or not r_min_m > 0.0:
        raise ValueError("kappa: need l + d > 0 and R_min > 0")
    return np.asarray(
        (2.0 * r_min_m * d - ell * ell - 2.0 * ell * d) / (2.0 * r_min_m * (ell + d)),
        dtype=np.float64,
    )


def incidence_limits(
    width: FloatArray, da: FloatArray, db: FloatArray, r_min_m: float
) -> tuple[FloatArray, FloatArray]:
    """Situation 2: theta_1 = arccos(clip(kappa_b)), theta_2 = -arccos(clip(kappa_a)), l = g/2."""
    ell = np.maximum(0.5 * np.asarray(width, dtype=np.float64), 0.0)
    theta1 = np.arccos(np.minimum(np.maximum(kappa(ell, db, r_min_m), -1.0), 1.0))
    theta2 = -np.arccos(np.minimum(np.maximum(kappa(ell, da, r_min_m), -1.0), 1.0))
    return theta1, theta2


def dead_end(
    gap: Gap,
    a: IntArray,
    b: IntArray,
    centre: FloatArray,
    d_lim: FloatArray,
    l_b_m: float,
) -> BoolArray:
    """D18 (Fig. 2): the segment [M, M + L_b n] meets a limit circle other than a's and b's."""
    ss, oo = segment_circle_hits(gap.mid, gap.mid + l_b_m * gap.normal, centre, d_lim)
    other = (oo != a[ss]) & (oo != b[ss])
    return np.bincount(ss[other], minlength=gap.mid.shape[0]) > 0


def gap_admissible(
    q: FloatArray,
    a: IntArray,
    b: IntArray,
    centre: FloatArray,
    d_lim: FloatArray,
    r_min_m: float,
    l_b_m: float,
) -> tuple[BoolArray, Gap]:
    """Algorithm 2 / Situations 1-2 + D18: g > 0, theta in [theta_2, theta_1], no dead end.

    Situation 1 (g > 2 R_min) needs no special case: there kappa < 0, so every forward
    incidence passes (spec 1.8 check). Evaluated at B = M with the incidence of q -> M (D17).
    """
    da, db = d_lim[a], d_lim[b]
    gap = gap_geometry(q, centre[a], centre[b], da, db)
    theta1, theta2 = incidence_limits(gap.width, da, db, r_min_m)
    ok = (gap.width > 0.0) & (gap.theta <= theta1) & (gap.theta >= theta2)
    ok &= ~dead_end(gap, a, b, centre, d_lim, l_b_m)
    return ok, gap


def look_ahead_blocked(
    q: FloatArray,
    goal: FloatArray,
    pairs: Pairs,
    centre: FloatArray,
    r_av: FloatArray,
    dr_max_m: float,
) -> BoolArray:
    """E1 trigger: the look-ahead toward g_i meets a detected avoidance disc not holding g_i."""
    n = q.shape[0]
    if pairs.k == 0:
        return np.zeros(n, dtype=bool)
    if pairs.k <= SMALL_PAIR_LIMIT and n <= SMALL_AIRCRAFT_LIMIT:
        return _look_ahead_blocked_small(q, goal, pairs, centre, r_av, dr_max_m)
    to_goal = goal - q
    dist = np.maximum(_norm(to_goal), 1e-12)
    end = q + np.minimum(1.0, dr_max_m / dist)[:, None] * to_goal
    c = centre[pairs.o]
    hit = segment_point_distance(q[pairs.i], end[pairs.i], c) < r_av[pairs.o]
    hit &= _norm(goal[pairs.i] - c) > r_av[pairs.o]
    return np.bincount(pairs.i[hit], minlength=n) > 0


def _look_ahead_blocked_small(
    q: FloatArray,
    goal: FloatArray,
    pairs: Pairs,
    centre: FloatArray,
    r_av: FloatArray,
    dr_max_m: float,
) -> BoolArray:
    """`look_ahead_blocked` in plain floats for few pairs (the same operations, bit for bit)."""
    n = q.shape[0]
    ql, gl, cl, rl = q.tolist(), goal.tolist(), centre.tolist(), r_av.tolist()
    out = [False] * n
    seg: dict[int, tuple[float, float, float]] = {}
    il, ol, _, _ = pair_lists(pairs)
    for i, o in zip(il, ol, strict=True):
        if out[i]:
            continue
        q0, q1 = ql[i]
        sg = seg.get(i)
        if sg is None:
            t0, t1 = gl[i][0] - q0, gl[i][1] - q1
            dist = max(math.sqrt(t0 * t0 + t1 * t1), 1e-12)
            f = min(1.0, dr_max_m / dist)
            s0, s1 = (q0 + f * t0) - q0, (q1 + f * t1) - q1
            sg = seg[i] = (s0, s1, max(s0 * s0 + s1 * s1, 1e-24))
        s0, s1, s2 = sg
        c0, c1 = cl[o]
        w0, w1 = c0 - q0, c1 - q1
        t = min(max((w0 * s0 + w1 * s1) / s2, 0.0), 1.0)
        f0, f1 = (q0 + t * s0) - c0, (q1 + t * s1) - c1
        r = rl[o]
        if math.sqrt(f0 * f0 + f1 * f1) < r:
            g0, g1 = gl[i][0] - c0, gl[i][1] - c1
            if math.sqrt(g0 * g0 + g1 * g1) > r:
                out[i] = True
    return np.array(out, dtype=bool)


@dataclass(frozen=True, slots=True)
class Candidates:
    """E1 candidate passages, one row each, sorted by aircraft."""

    aircraft: IntArray
    kind: IntArray  # KIND_GAP or KIND_OPEN
    direction: FloatArray  # absolute bearing (the gap midpoint, or the open sector's edge)
    p: FloatArray  # transmission P_k
    subgoal: FloatArray  # (C, 2)
    admissible: BoolArray
    width: FloatArray  # |S_k|
    # obstacles bounding a gap passage (a, b), -1 for open sectors; (C, 2)
    bounds: IntArray = field(default_factory=lambda: np.zeros((0, 2), dtype=np.intp))
    # the same rows as Python lists, from the small path (None otherwise): its small-fleet
    # consumers (_select_small, the law's _hold_passage_small and follow_passages) read
    # these instead of turning the arrays back into lists
    rows: CandidateRows | None = field(default=None, compare=False, repr=False)
    # the obstacle whose edge bounds an open sector, -1 for gaps; (C,): a held open sector
    # is the same passage only while the same obstacle bounds it (formation_law._hold_passage)
    edge: IntArray = field(default_factory=lambda: np.zeros(0, dtype=np.intp))

    def as_rows(self) -> CandidateRows:
        """The rows as lists: the small path's own, else the arrays' `tolist()`."""
        if self.rows is not None:
            return self.rows
        return CandidateRows(
            self.aircraft.tolist(), self.kind.tolist(), self.direction.tolist(),
            self.p.tolist(), self.subgoal.tolist(), self.admissible.tolist(),
            self.bounds.tolist(), self.width.tolist(), self.edge.tolist(),
        )  # fmt: skip


class CandidateRows(NamedTuple):
    """`Candidates`' columns as lists (the values the arrays hold, `tolist()` of each).

    A NamedTuple: made once or twice per E1 tick, ~1 us cheaper than a frozen dataclass.
    """

    aircraft: list[int]
    kind: list[int]
    direction: list[float]
    p: list[float]
    subgoal: list[tuple[float, float]]
    admissible: list[bool]
    bounds: list[tuple[int, int]]
    width: list[float]
    edge: list[int]

    def candidates(self) -> Candidates:
        """The rows as `Candidates` arrays (carrying these lists)."""
        if self is _NO_ROWS:
            return _NO_CANDIDATES
        c_n = len(self.aircraft)
        fl = np.array(self.direction + self.p + self.width, dtype=np.float64).reshape(3, c_n)
        ix = np.array(self.aircraft + self.kind, dtype=np.intp).reshape(2, c_n)  # (flat: cheaper)
        return Candidates(
            ix[0],
            ix[1],
            fl[0],
            fl[1],
            np.array(self.subgoal).reshape(c_n, 2),
            np.array(self.admissible, dtype=bool),
            fl[2],
            np.array(self.bounds, dtype=np.intp).reshape(c_n, 2),
            self,
            np.array(self.edge, dtype=np.intp),
        )


def _linear_sectors(
    i: IntArray, lo: FloatArray, hi: FloatArray, fov: float
) -> tuple[IntArray, IntArray, IntArray, FloatArray, FloatArray, IntArray]:
    """Free sectors of [-fov, fov] left by intervals [lo, hi] per aircraft (sorted, merged).

    Returns per sector: aircraft, lower bounding interval (-1 = FOV edge), upper bounding
    interval (-1 = FOV edge), sector start, sector end, kind. Interval indices refer to the
    arrays given.
    """
    order = np.lexsort((lo, i))
    i_s, lo_s, hi_s = i[order], lo[order], hi[order]
    key = i_s * 16.0 + 8.0
    hk = hi_s + key
    cum = np.maximum.accumulate(hk)
    ends = cum - key
    pos = np.arange(i_s.shape[0])
    setter = np.maximum.accumulate(np.where(hk == cum, pos, 0))
    change = np.empty(i_s.shape[0], dtype=bool)
    change[0] = True
    np.not_equal(i_s[1:], i_s[:-1], out=change[1:])
    first = _nz(change)
    last = np.r_[first[1:] - 1, i_s.shape[0] - 1]
    not_last = np.ones(i_s.shape[0], dtype=bool)
    not_last[last] = False
    k = _nz(not_last)
    inner = lo_s[k + 1] - ends[k] > 0.0
    k = k[inner]
    low_open = lo_s[first] > -fov
    up_open = ends[last] < fov
    f, la = first[low_open], last[up_open]
    nf, ng = f.size, f.size + k.size
    src = np.concatenate((f, k, la))  # positions (in sorted order) each sector starts from
    nxt = src.copy()
    nxt[nf:ng] += 1
    air = i_s[src]
    lower = order[setter[src]]
    lower[:nf] = -1
    upper = order[nxt]
    upper[ng:] = -1
    start = ends[src]
    start[:nf] = -fov
    stop = lo_s[nxt]
    stop[ng:] = fov
    kind = np.full(src.size, KIND_OPEN, dtype=np.intp)
    kind[nf:ng] = KIND_GAP
    srt = np.argsort(air, kind="stable")
    return (
        air[srt].astype(np.intp),
        lower[srt].astype(np.intp),
        upper[srt].astype(np.intp),
        start[srt],
        stop[srt],
        kind[srt].astype(np.intp),
    )


def candidates(
    q: FloatArray,
    psi_ref: FloatArray,
    rows: BoolArray,
    pairs: Pairs,
    centre: FloatArray,
    d_lim: FloatArray,
    r_av: FloatArray,
    fov: float,
    delta: float,
    dr_max_m: float,
    r_min_m: float,
    l_b_m: float,
    subgoal_margin_m: float,
) -> Candidates:
    """E1: cones of radius r_av clipped to psi_ref +- fov, their free sectors as passages.

    Gap sectors (two obstacles): Situations 1-2 and D18 decide admissibility,
    P_k = (|S|/2pi) e^{-delta (dr_max - |q - M|)}, sub-goal M + (m_s + m_a) n.
    Open sectors (one FOV limit): direction = the obstacle edge, P_k = |S|/2pi,
    sub-goal q + l_e e(phi_e) with l_e = sqrt(z^2 - r_av^2) + r_av.
    """
    if pairs.k <= SMALL_PAIR_LIMIT and q.shape[0] <= SMALL_AIRCRAFT_LIMIT:
        return _candidates_small(
            q,
            psi_ref,
            rows,
            pairs,
            centre,
            d_lim,
            r_av,
            fov,
            delta,
            dr_max_m,
            r_min_m,
            l_b_m,
            subgoal_margin_m,
        )
    sel = rows[pairs.i]
    if not (sel).any():
        e_i = np.zeros(0, dtype=np.intp)
        e_f = np.zeros(0)
        return Candidates(e_i, e_i, e_f, e_f, np.zeros((0, 2)), np.zeros(0, bool), e_f)
    idx = _nz(sel)
    sub = Pairs(pairs.i[idx], pairs.o[idx], pairs.d[idx], pairs.z[idx])
    beta, alpha = cone(sub, r_av)
    rel = wrap(beta - psi_ref[sub.i])
    lo, hi = rel - alpha, rel + alpha
    # cones crossing +-pi also appear on the other side (only matters for a wide FOV: a cone
    # is at most pi/2 on each side of its bearing, so with fov <= pi/2 the copy is clipped away)
    src = np.arange(sub.k)
    if fov > 0.5 * math.pi:
        wrap_hi = hi > math.pi
        wrap_lo = lo < -math.pi
        all_src = np.concatenate((src, src[wrap_hi], src[wrap_lo]))
        all_lo = np.concatenate((lo, lo[wrap_hi] - TWO_PI, lo[wrap_lo] + TWO_PI))
        all_hi = np.concatenate((hi, hi[wrap_hi] - TWO_PI, hi[wrap_lo] + TWO_PI))
    else:
        all_src, all_lo, all_hi = src, lo, hi
    all_lo, all_hi = np.maximum(all_lo, -fov), np.minimum(all_hi, fov)
    keep = all_hi > all_lo
    all_src, all_lo, all_hi = all_src[keep], all_lo[keep], all_hi[keep]
    all_i = sub.i[all_src]
    if all_i.size == 0:
        e_i = np.zeros(0, dtype=np.intp)
        e_f = np.zeros(0)
        return Candidates(e_i, e_i, e_f, e_f, np.zeros((0, 2)), np.zeros(0, bool), e_f)
    air, lower, upper, start, stop, kind = _linear_sectors(all_i, all_lo, all_hi, fov)
    width = stop - start
    c_n = air.shape[0]
    direction = np.zeros(c_n)
    p = width / TWO_PI
    subgoal = np.zeros((c_n, 2))
    admissible = np.ones(c_n, dtype=bool)
    bounds = np.full((c_n, 2), -1, dtype=np.intp)
    edge_o = np.full(c_n, -1, dtype=np.intp)
    qa = q[air]
    is_gap = kind == KIND_GAP
    if (is_gap).any():
        g = _nz(is_gap)
        oa = sub.o[all_src[lower[g]]]
        ob = sub.o[all_src[upper[g]]]
        ok, gap = gap_admissible(qa[g], oa, ob, centre, d_lim, r_min_m, l_b_m)
        ok &= oa != ob
        admissible[g] = ok
        bounds[g, 0] = oa
        bounds[g, 1] = ob
        dist_m = np.minimum(np.maximum(_norm(gap.mid - qa[g]), 0.0), dr_max_m)
        p[g] = width[g] / TWO_PI * np.exp(-delta * (dr_max_m - dist_m))
        # robustness departure: the sub-goal lies beyond the gap on the goal's side (normal
        # oriented along psi_ref), not on the side away from q: the latter flips when the
        # aircraft crosses the gap line, and put the sub-goal back behind it (S6 under
        # noise: uav3 circling in row 2's gap for seconds, the passed gap still its passage)
        pr = psi_ref[air[g]]
        toward = gap.normal[:, 0] * np.cos(pr) + gap.normal[:, 1] * np.sin(pr) >= 0.0
        n_goal = np.where(toward[:, None], gap.normal, -gap.normal)
        subgoal[g] = gap.mid + subgoal_margin_m * n_goal
        to_sub = gap.mid - qa[g]
        direction[g] = np.arctan2(to_sub[:, 1], to_sub[:, 0])
    op = _nz(~is_gap)
    if op.size:
        edge_rel = np.where(lower[op] < 0, stop[op], start[op])
        edge = np.where(lower[op] < 0, upper[op], lower[op])
        src_pair = all_src[edge]
        phi = wrap(psi_ref[air[op]] + edge_rel)
        z_e = sub.z[src_pair]
        r_e = r_av[sub.o[src_pair]]
        ell = np.sqrt(np.maximum(z_e * z_e - r_e * r_e, 0.0)) + r_e
        # Departure from spec E1 (which has P_k = |S|/2pi here): the distance factor of eqs 4-5
        # applies to open sectors too, with Delta r = z_e (eq 5, row 1), as it does to gaps
        # with Delta r = |q - M|; otherwise a sector truncated by the FOV next to a near
        # obstacle outranks one next to a far obstacle (S6's asymmetric flankers).
        p[op] = (
            width[op]
            / TWO_PI
            * np.exp(-delta * (dr_max_m - np.minimum(np.maximum(z_e, 0.0), dr_max_m)))
        )
        direction[op] = phi
        subgoal[op] = qa[op] + ell[:, None] * np.column_stack((np.cos(phi), np.sin(phi)))
        edge_o[op] = sub.o[src_pair]
    return Candidates(air, kind, direction, p, subgoal, admissible, width, bounds, edge=edge_o)


def select(
    cand: Candidates,
    n: int,
    heading: FloatArray,
    psi_ref: FloatArray,
    side: IntArray,
    tie_tolerance: float,
    gap_ahead: bool = True,
) -> tuple[IntArray, IntArray]:
    """Situation 3 / Alg. 2: best P_k; within tie_tolerance the smaller angle to the velocity
    wins (theta_3 vs theta_4); an exact tie goes CCW (left). Only the latched side (sign of
    the direction relative to psi_ref, 0 = not latched) is considered when it has a passage.

    A gap whose sector contains psi_ref (|direction - psi_ref| <= |S_k| / 2) lies on both
    sides: it counts as on the latched side (gap_ahead: robustness extension, see
    `passage_side`; LawParams.e1_gap_ahead).

    Returns (chosen candidate row per aircraft, -1 if none; side of the choice, +1 / -1).
    """
    if cand.aircraft.shape[0] <= 4 * SMALL_PAIR_LIMIT and n <= SMALL_AIRCRAFT_LIMIT:
        return _select_small(cand, n, heading, psi_ref, side, tie_tolerance, gap_ahead)
    chosen = np.full(n, -1, dtype=np.intp)
    chosen_side = np.zeros(n, dtype=np.intp)
    ok = _nz(cand.admissible)
    if ok.size == 0:
        return chosen, chosen_side
    air = cand.aircraft[ok]
    want = side[air]
    cside = passage_side(cand, ok, psi_ref, want if gap_ahead else np.zeros_like(want))
    on_side = (want == 0) | (cside == want)
    has_side = np.bincount(air[on_side], minlength=n) > 0
    keep = on_side | ~has_side[air]
    ok, air, cside = ok[keep], air[keep], cside[keep]
    p = cand.p[ok]
    best = np.full(n, -np.inf)
    np.maximum.at(best, air, p)
    near = p >= (1.0 - tie_tolerance) * best[air]
    ok, air, cside, p = ok[near], air[near], cside[near], p[near]
    rel_v = wrap(cand.direction[ok] - heading[air])
    dev = np.abs(rel_v)
    dmin = np.full(n, np.inf)
    np.minimum.at(dmin, air, dev)
    close = dev <= dmin[air] + EXACT_TIE_RAD
    ok, air, cside, rel_v = ok[close], air[close], cside[close], rel_v[close]
    # exact tie: the most counter-clockwise direction (largest signed angle) wins
    order = np.lexsort((rel_v, air))
    last = np.r_[_nz(air[order][1:] != air[order][:-1]), order.size - 1]
    pick = order[last]
    chosen[air[pick]] = ok[pick]
    chosen_side[air[pick]] = cside[pick]
    return chosen, chosen_side


def passage_side(
    cand: Candidates, rows: IntArray, psi_ref: FloatArray, latched: IntArray
) -> IntArray:
    """The side (+1 CCW / -1 CW of psi_ref) of candidate rows, as E1 latches it.

    Robustness extension: a gap whose sector contains the reference bearing (|direction -
    psi_ref| <= |S_k| / 2) is on the latched side whichever it is (`latched` per row; 0:
    none, then its sign). By the sign alone such a gap changed side with centimetres of
    drift across the line to its midpoint, and the latch then barred the gap straight ahead
    (S4 with host stalls: uav4, latched right, lost the gap as its midpoint came to lie 1
    degree left of its reference, and went round the outside of o2).
    """
    rel = wrap(cand.direction[rows] - psi_ref[cand.aircraft[rows]])
    sign = np.where(rel >= 0.0, 1, -1)
    ahead = (cand.kind[rows] == KIND_GAP) & (np.abs(rel) <= 0.5 * cand.width[rows])
    return np.where(ahead & (latched != 0), latched, sign).astype(np.intp, copy=False)


def passage_side_row(
    kind: int, direction: float, width: float, psi_ref: float, latched: int
) -> int:
    """`passage_side` of one row in plain floats (the same operations)."""
    rel = _wrap1(direction - psi_ref)
    if latched != 0 and kind == KIND_GAP and abs(rel) <= 0.5 * width:
        return latched
    return 1 if rel >= 0.0 else -1


def _wrap1(x: float) -> float:
    """`wrap` of one float (the same operations)."""
    return math.pi - ((math.pi - x) % TWO_PI)


def _make_empty_candidates() -> Candidates:
    e_i = np.zeros(0, dtype=np.intp)
    e_f = np.zeros(0)
    out = Candidates(e_i, e_i, e_f, e_f, np.zeros((0, 2)), np.zeros(0, bool), e_f)
    for a in (e_i, e_f, out.subgoal, out.admissible, out.bounds, out.edge):
        a.setflags(write=False)  # shared by every call: nobody may write into it
    return out


# no candidate: one read-only instance for the small path (7 arrays fewer per call)
_NO_CANDIDATES = _make_empty_candidates()
_NO_ROWS = CandidateRows([], [], [], [], [], [], [], [], [])


def _candidates_small(
    q: FloatArray,
    psi_ref: FloatArray,
    rows: BoolArray,
    pairs: Pairs,
    centre: FloatArray,
    d_lim: FloatArray,
    r_av: FloatArray,
    fov: float,
    delta: float,
    dr_max_m: float,
    r_min_m: float,
    l_b_m: float,
    subgoal_margin_m: float,
) -> Candidates:
    """`candidates` in plain floats for few pairs, bit for bit (tests/core/test_fast_paths.py)."""
    return candidate_rows(
        q.tolist(), psi_ref.tolist(), rows.tolist(), pairs, centre, d_lim, r_av, fov, delta,
        dr_max_m, r_min_m, l_b_m, subgoal_margin_m,
    ).candidates()  # fmt: skip


def small_rows(n: int, k: int) -> bool:
    """Whether `candidate_rows` serves n aircraft with k pairs (the small path's limits)."""
    return k <= SMALL_PAIR_LIMIT and n <= SMALL_AIRCRAFT_LIMIT


def candidate_rows(
    ql: list[list[float]],
    pr: list[float],
    rl: list[bool],
    pairs: Pairs,
    centre: FloatArray,
    d_lim: FloatArray,
    r_av: FloatArray,
    fov: float,
    delta: float,
    dr_max_m: float,
    r_min_m: float,
    l_b_m: float,
    subgoal_margin_m: float,
) -> CandidateRows:
    """`_candidates_small` on lists (q, psi_ref and rows as lists; _NO_ROWS: no candidate),
    for the law's small E1 path.

    The same operations in the same order as candidates, _linear_sectors, gap_admissible
    and dead_end; arctan2, arcsin, arccos and exp stay in numpy (one call each over all
    rows), whose results differ from libm's in the last bit.
    """
    il, ol, zl, _ = pair_lists(pairs)
    sel = [j for j in range(pairs.k) if rl[il[j]]]
    if not sel:
        return _NO_ROWS
    beta, alpha = cone_lists(pairs, r_av)  # elementwise: the same values as on the subset
    # intervals (pair index, lo, hi) relative to psi_ref, the +-pi copies, clipped to the FOV
    src: list[int] = []
    lo_l: list[float] = []
    hi_l: list[float] = []
    raw = []
    for j in sel:
        rel = _wrap1(beta[j] - pr[il[j]])
        raw.append((j, rel - alpha[j], rel + alpha[j]))
    if fov > 0.5 * math.pi:
        raw += [(j, lo - TWO_PI, hi - TWO_PI) for j, lo, hi in raw if hi > math.pi] + [
            (j, lo + TWO_PI, hi + TWO_PI) for j, lo, hi in raw if lo < -math.pi
        ]
    for j, lo, hi in raw:
        lo, hi = max(lo, -fov), min(hi, fov)
        if hi > lo:
            src.append(j)
            lo_l.append(lo)
            hi_l.append(hi)
    n_int = len(src)
    if n_int == 0:
        return _NO_ROWS
    ai_l = [il[j] for j in src]
    # _linear_sectors: per aircraft, merged intervals; sectors in order low-open, gaps, up-open
    order = [0] if n_int == 1 else sorted(range(n_int), key=lambda x: (ai_l[x], lo_l[x]))
    air: list[int] = []
    lower: list[int] = []
    upper: list[int] = []
    start: list[float] = []
    stop: list[float] = []
    kind: list[int] = []
    g0 = 0
    while g0 < n_int:
        a = ai_l[order[g0]]
        g1 = g0 + 1
        while g1 < n_int and ai_l[order[g1]] == a:
            g1 += 1
        grp = order[g0:g1]
        key = a * 16.0 + 8.0
        cum = -math.inf
        setter = 0
        ends = []
        setters = []
        for x in grp:
            hk = hi_l[x] + key
            if hk >= cum:
                cum = hk
                setter = x
            ends.append(cum - key)
            setters.append(setter)
        if lo_l[grp[0]] > -fov:
            air.append(a)
            lower.append(-1)
            upper.append(grp[0])
            start.append(-fov)
            stop.append(lo_l[grp[0]])
            kind.append(KIND_OPEN)
        for m in range(len(grp) - 1):
            if lo_l[grp[m + 1]] - ends[m] > 0.0:
                air.append(a)
                lower.append(setters[m])
                upper.append(grp[m + 1])
                start.append(ends[m])
                stop.append(lo_l[grp[m + 1]])
                kind.append(KIND_GAP)
        if ends[-1] < fov:
            air.append(a)
            lower.append(setters[-1])
            upper.append(-1)
            start.append(ends[-1])
            stop.append(fov)
            kind.append(KIND_OPEN)
        g0 = g1
    c_n = len(air)
    width = [b - a for a, b in zip(start, stop, strict=True)]
    ravl = r_av.tolist()
    direction = [0.0] * c_n
    subgoal = [(0.0, 0.0)] * c_n
    admissible = [True] * c_n
    bounds = [(-1, -1)] * c_n
    edge_o = [-1] * c_n
    expo = [0.0] * c_n  # the distance factor's exponent per row
    gaps = [r for r in range(c_n) if kind[r] == KIND_GAP]
    if gaps:
        cl, dl = centre.tolist(), d_lim.tolist()  # (only the gaps need them)
        geo = []
        at_y: list[float] = []
        at_x: list[float] = []
        cos_arg: list[float] = []
        for r in gaps:
            oa, ob = ol[src[lower[r]]], ol[src[upper[r]]]
            q0, q1 = ql[air[r]]
            ca0, ca1 = cl[oa]
            ab0, ab1 = cl[ob][0] - ca0, cl[ob][1] - ca1
            da, db = dl[oa], dl[ob]
            dist = max(math.sqrt(ab0 * ab0 + ab1 * ab1), 1e-12)
            e0, e1 = ab0 / dist, ab1 / dist
            g = dist - da - db
            mid0, mid1 = ca0 + (da + 0.5 * g) * e0, ca1 + (da + 0.5 * g) * e1
            n0, n1 = -e1, e0
            tm0, tm1 = mid0 - q0, mid1 - q1
            if n0 * tm0 + n1 * tm1 < 0.0:
                n0, n1 = -n0, -n1
            hn = max(math.sqrt(tm0 * tm0 + tm1 * tm1), 1e-12)
            h0, h1 = tm0 / hn, tm1 / hn
            at_y.append(h0 * e0 + h1 * e1)
            at_x.append(h0 * n0 + h1 * n1)
            ell = max(0.5 * g, 0.0)
            for d in (db, da):  # kappa: theta_1 from b, theta_2 from a
                if ell + d <= 0.0 or not r_min_m > 0.0:
                    raise ValueError("kappa: need l + d > 0 and R_min > 0")
                kap = (2.0 * r_min_m * d - ell * ell - 2.0 * ell * d) / (2.0 * r_min_m * (ell + d))
                cos_arg.append(min(max(kap, -1.0), 1.0))
            geo.append((oa, ob, q0, q1, g, mid0, mid1, n0, n1))
        for _, _, q0, q1, _, mid0, mid1, _, _ in geo:
            at_y.append(mid1 - q1)
            at_x.append(mid0 - q0)
        ang = np.arctan2(np.array(at_y), np.array(at_x)).tolist()
        acs = np.arccos(np.array(cos_arg)).tolist()
        n_g = len(gaps)
        deferred: list[tuple[int, int, int, float, float, float, float]] = []
        for k_g, (r, (oa, ob, q0, q1, g, mid0, mid1, n0, n1)) in enumerate(
            zip(gaps, geo, strict=True)
        ):
            theta = ang[k_g]
            theta1, theta2 = acs[2 * k_g], -acs[2 * k_g + 1]
            ok = g > 0.0 and theta <= theta1 and theta >= theta2
            if ok and len(cl) > _DEAD_END_LOOP_LIMIT:
                deferred.append((r, oa, ob, mid0, mid1, n0, n1))  # tested below, vectorised
            elif ok:  # D18 dead end: [M, M + L_b n] meets a limit circle other than a's, b's
                p1_0, p1_1 = mid0 + l_b_m * n0, mid1 + l_b_m * n1
                s0, s1 = p1_0 - mid0, p1_1 - mid1
                s2 = max(s0 * s0 + s1 * s1, 1e-24)
                for o, (c0, c1) in enumerate(cl):
                    if o in (oa, ob):
                        continue
                    w0, w1 = c0 - mid0, c1 - mid1
                    t = min(max((w0 * s0 + w1 * s1) / s2, 0.0), 1.0)
                    f0, f1 = (mid0 + t * s0) - c0, (mid1 + t * s1) - c1
                    if math.sqrt(f0 * f0 + f1 * f1) < dl[o]:
                        ok = False
                        break
            admissible[r] = ok and oa != ob
            bounds[r] = (oa, ob)
            dm0, dm1 = mid0 - q0, mid1 - q1
            dist_m = min(max(math.sqrt(dm0 * dm0 + dm1 * dm1), 0.0), dr_max_m)
            expo[r] = -delta * (dr_max_m - dist_m)
            # the sub-goal on the goal's side of the gap: see `candidates`
            if n0 * math.cos(pr[air[r]]) + n1 * math.sin(pr[air[r]]) < 0.0:
                n0, n1 = -n0, -n1
            subgoal[r] = (mid0 + subgoal_margin_m * n0, mid1 + subgoal_margin_m * n1)
            direction[r] = ang[n_g + k_g]
        if deferred:  # many obstacles: dead_end's own (culled) search, the same arithmetic
            arr = np.array([x[3:] for x in deferred])
            mid, normal = arr[:, :2], arr[:, 2:]
            ss, oo = segment_circle_hits(mid, mid + l_b_m * normal, centre, d_lim)
            ab = np.array([x[1:3] for x in deferred], dtype=np.intp)
            other = (oo != ab[ss, 0]) & (oo != ab[ss, 1])
            dead = np.bincount(ss[other], minlength=len(deferred)) > 0
            for dfr, de in zip(deferred, dead.tolist(), strict=True):
                if de:
                    admissible[dfr[0]] = False
    for r in range(c_n):
        if kind[r] == KIND_GAP:
            continue
        if lower[r] < 0:
            edge_rel, edge = stop[r], upper[r]
        else:
            edge_rel, edge = start[r], lower[r]
        j = src[edge]
        phi = _wrap1(pr[air[r]] + edge_rel)
        z_e = zl[j]
        r_e = ravl[ol[j]]
        ell = math.sqrt(max(z_e * z_e - r_e * r_e, 0.0)) + r_e
        # the eqs 4-5 distance factor on open sectors: see `candidates`
        expo[r] = -delta * (dr_max_m - min(max(z_e, 0.0), dr_max_m))
        direction[r] = phi
        edge_o[r] = ol[j]
        q0, q1 = ql[air[r]]
        subgoal[r] = (q0 + ell * math.cos(phi), q1 + ell * math.sin(phi))
    xi = np.exp(np.array(expo)).tolist()
    p = [w / TWO_PI * x for w, x in zip(width, xi, strict=True)]
    return CandidateRows(air, kind, direction, p, subgoal, admissible, bounds, width, edge_o)


def _select_small(
    cand: Candidates,
    n: int,
    heading: FloatArray,
    psi_ref: FloatArray,
    side: IntArray,
    tie_tolerance: float,
    gap_ahead: bool = True,
) -> tuple[IntArray, IntArray]:
    """`select` in plain floats for few candidates (the same operations, bit for bit)."""
    chosen, chosen_side = select_rows(
        cand.as_rows(),
        n,
        heading.tolist(),
        psi_ref.tolist(),
        side.tolist(),
        tie_tolerance,
        gap_ahead,
    )
    return np.array(chosen, dtype=np.intp), np.array(chosen_side, dtype=np.intp)


def select_rows(
    cr: CandidateRows,
    n: int,
    hl: list[float],
    pr: list[float],
    sl: list[int],
    tie_tolerance: float,
    gap_ahead: bool = True,
) -> tuple[list[int], list[int]]:
    """`_select_small` on lists: (heading, psi_ref, side) as lists, the choice as lists."""
    adm = cr.admissible
    ok = [r for r in range(len(adm)) if adm[r]]
    chosen = [-1] * n
    chosen_side = [0] * n
    if ok:
        air_l, dl, pl = cr.aircraft, cr.direction, cr.p
        rows = []
        has_side = [False] * n
        for r in ok:
            a = air_l[r]
            cs = passage_side_row(cr.kind[r], dl[r], cr.width[r], pr[a], sl[a] if gap_ahead else 0)
            on = sl[a] == 0 or cs == sl[a]
            has_side[a] = has_side[a] or on
            rows.append((r, a, cs, on))
        rows = [x for x in rows if x[3] or not has_side[x[1]]]
        best = [-math.inf] * n
        for r, a, _, _ in rows:
            if pl[r] > best[a]:
                best[a] = pl[r]
        rows = [x for x in rows if pl[x[0]] >= (1.0 - tie_tolerance) * best[x[1]]]
        rel_v = [_wrap1(dl[x[0]] - hl[x[1]]) for x in rows]
        dmin = [math.inf] * n
        for x, rv in zip(rows, rel_v, strict=True):
            if abs(rv) < dmin[x[1]]:
                dmin[x[1]] = abs(rv)
        top: dict[int, tuple[float, int, int]] = {}
        for x, rv in zip(rows, rel_v, strict=True):
            r, a, cs, _ = x
            # exact tie: the most counter-clockwise direction (largest signed angle) wins,
            # the later row among equal angles (as the stable lexsort of `select`)
            if abs(rv) <= dmin[a] + EXACT_TIE_RAD and (a not in top or rv >= top[a][0]):
                top[a] = (rv, r, cs)
        for a, (_, r, cs) in top.items():
            chosen[a] = r
            chosen_side[a] = cs
    return chosen, chosen_side
