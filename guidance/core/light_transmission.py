"""The light transmission model (LTM): free angle, distance factor, P(U_i) (eqs 1-7, Def. 1).

Everything works on a *pair list*: the (aircraft, obstacle) pairs within the detection range
dr_max (eq 6), found densely for small fleets and with scipy's cKDTree for large ones, so a
tick costs O(N k + M log M) instead of O(N M) when obstacles are far (range culling).
Up to SMALL_PAIR_LIMIT pairs the LTM runs in plain floats instead (the same operations, bit
for bit: tests/core/test_fast_paths.py), since at N = 5 numpy's per-call cost dominates.
Angles are radians CCW from +x (spec section 0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree


def _nz(mask: NDArray[np.bool_]) -> NDArray[np.intp]:
    """Indices of the true entries (np.flatnonzero without its ravel)."""
    return np.nonzero(mask)[0]


FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]
BoolArray = NDArray[np.bool_]

TWO_PI = 2.0 * math.pi
# Pairs below this many (N * M) are found densely; above, with a k-d tree (bench/bench_tick.py).
DENSE_PAIR_LIMIT = 4096
_GROUP_STRIDE = 16.0  # > 3*pi: keeps per-aircraft cumulative maxima apart in one array
# Up to this many pairs (and aircraft) the LTM runs in plain floats (`_ltm_small`): at N = 5
# a numpy call's ~1-3 us overhead, not arithmetic, is the cost (bench/bench_tick.py).
SMALL_PAIR_LIMIT = 48
SMALL_AIRCRAFT_LIMIT = 64
# Up to this many aircraft the eqs 8-10 weights run in floats (ltm_weight_table)
SMALL_ELEMENTWISE_N = 16


@dataclass(frozen=True, slots=True)
class Pairs:
    """(aircraft i, obstacle o) pairs with z_io <= reach, sorted by i (spec 1.1).

    d = q_i - c_o, z = |d|; the pair list is the detected set O_i of eq 6 when reach = dr_max.
    """

    i: IntArray
    o: IntArray
    d: FloatArray
    z: FloatArray
    # the bearings beta (eq 1) as floats, once per pair list: the LTM and E1's candidates
    # (with another radius, the same beta) both need them (see `bearings`)
    _beta: list[float] | None = field(default=None, init=False, compare=False, repr=False)
    # i, o, z and d as lists, once per pair list, for the small paths (see `pair_lists`)
    _lists: PairLists | None = field(default=None, init=False, compare=False, repr=False)

    @property
    def k(self) -> int:
        return int(self.i.shape[0])


PairLists = tuple[list[int], list[int], list[float], list[list[float]]]


def pair_lists(pairs: Pairs) -> PairLists:
    """(i, o, z, d) of the pairs as lists, made once per Pairs (its arrays are never written):
    the LTM, E1's look-ahead and candidates and the obstacle repulsion all read them."""
    got = pairs._lists
    if got is None:
        got = (pairs.i.tolist(), pairs.o.tolist(), pairs.z.tolist(), pairs.d.tolist())
        object.__setattr__(pairs, "_lists", got)  # a memo, not a change of the pair list
    return got


def bearings(pairs: Pairs) -> list[float]:
    """`cone`'s beta as floats, computed once per Pairs (its arrays are never written).

    arctan2 stays in numpy, on new contiguous arrays as in `cone` (whose -d[:, 1], -d[:, 0]
    are new arrays), since libm's results differ.
    """
    beta = pairs._beta
    if beta is None:
        dv = pair_lists(pairs)[3]
        beta = np.arctan2(np.array([-y for _, y in dv]), np.array([-x for x, _ in dv])).tolist()
        object.__setattr__(pairs, "_beta", beta)  # a memo, not a change of the pair list
    return beta


def _check_points(q: FloatArray, name: str) -> FloatArray:
    arr = np.asarray(q, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"{name} must have shape (n, 2), got {arr.shape}")
    if not (np.isfinite(arr)).all():
        raise ValueError(f"{name} must be finite")
    return arr


def near_pairs(
    q: FloatArray, centre: FloatArray, reach_m: float, *, checked: bool = False
) -> Pairs:
    """Eq 6: the pairs with z_io = |q_i - c_o| <= reach_m (dense or k-d tree).

    checked=True skips validating q and centre (the law has validated both already).
    """
    if not checked:
        q = _check_points(q, "q")
        centre = _check_points(centre, "obstacle centre")
        if not (math.isfinite(reach_m) and reach_m >= 0.0):
            raise ValueError(f"reach_m must be finite and >= 0, got {reach_m!r}")
    n, m = q.shape[0], centre.shape[0]
    if n == 0 or m == 0:
        empty_i = np.zeros(0, dtype=np.intp)
        return Pairs(empty_i, empty_i.copy(), np.zeros((0, 2)), np.zeros(0))
    if n * m <= DENSE_PAIR_LIMIT:
        # all n*m differences as rows (i, o) in row-major order; the selected rows keep it
        d_all = (q[:, None, :] - centre[None, :, :]).reshape(-1, 2)
        dx, dy = d_all[:, 0], d_all[:, 1]
        z2 = dx * dx + dy * dy
        k = (z2 <= reach_m * reach_m).nonzero()[0]
        ii, oo = np.divmod(k, m)
        return Pairs(ii, oo, d_all[k], np.sqrt(z2[k]))
    tree_q = cKDTree(q)
    tree_c = cKDTree(centre)
    sdm = tree_q.sparse_distance_matrix(tree_c, reach_m, output_type="ndarray")
    ii = np.asarray(sdm["i"], dtype=np.intp)
    oo = np.asarray(sdm["j"], dtype=np.intp)
    order = np.lexsort((oo, ii))
    ii, oo = ii[order], oo[order]
    d = q[ii] - centre[oo]
    z = np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1])
    return Pairs(ii, oo, d, z)


def cone(pairs: Pairs, d_lim: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Eq 1 / D10: bearing beta_o and tangent half-angle alpha_o = asin(min(1, d_lim/z))."""
    beta = np.arctan2(-pairs.d[:, 1], -pairs.d[:, 0])
    ratio = np.minimum(1.0, d_lim[pairs.o] / np.maximum(pairs.z, 1e-12))
    return beta, np.arcsin(ratio)


def cone_lists(pairs: Pairs, d_lim: FloatArray) -> tuple[list[float], list[float]]:
    """`cone` as lists of floats, its element-wise steps in floats (for the small paths).

    arctan2 and arcsin stay in numpy, each on a new contiguous array as in `cone` (whose
    -d[:, 1], -d[:, 0] and ratio are new arrays), since libm's results differ.
    """
    _, ol, zl, _ = pair_lists(pairs)
    return bearings(pairs), _alpha_of_lists(zl, ol, d_lim.tolist())


def _alpha_of_lists(zl: list[float], ol: list[int], dl: list[float]) -> list[float]:
    """`cone`'s alpha from the pairs' z, o and d_lim as lists (arcsin in numpy)."""
    ratio = []
    for z, o in zip(zl, ol, strict=True):
        x = dl[o] / (1e-12 if z < 1e-12 else z)  # min(1, d_lim / max(z, 1e-12))
        ratio.append(1.0 if x > 1.0 else x)
    out: list[float] = np.arcsin(np.array(ratio)).tolist()
    return out


@dataclass(frozen=True, slots=True)
class FreeSector:
    """The maximum free sector of each aircraft (eq 7 row 3 and 'maximum free motion angle').

    angle: A(U_i) in [0, 2 pi]; a, b: pair indices of the obstacles bounding it (-1 if none);
    start: the sector's start bearing (CCW from a to b); n_detected: n'.
    """

    angle: FloatArray
    a: IntArray
    b: IntArray
    start: FloatArray
    n_detected: IntArray


def _groups(i_sorted: IntArray) -> tuple[IntArray, IntArray, IntArray]:
    """First and last positions of each run of equal ids, and each element's run number."""
    k = i_sorted.shape[0]
    change = np.empty(k, dtype=bool)
    change[0] = True
    np.not_equal(i_sorted[1:], i_sorted[:-1], out=change[1:])
    first = _nz(change)
    last = np.empty_like(first)
    last[:-1] = first[1:] - 1
    last[-1] = k - 1
    run = np.cumsum(change) - 1
    return first, last, run


def max_free_sector(i: IntArray, lo: FloatArray, width: FloatArray, n: int) -> FreeSector:
    """Eqs 1, 7 (D8): merge cones [lo, lo+width] on the circle per aircraft; largest free gap.

    Vectorised: intervals sorted by (aircraft, start); a cumulative maximum of the ends (kept
    apart per aircraft by a stride) merges overlapping cones; the part of the last cluster
    that wraps past 2 pi covers the start of the circle.
    """
    angle = np.full(n, TWO_PI)
    a_idx = np.full(n, -1, dtype=np.intp)
    b_idx = np.full(n, -1, dtype=np.intp)
    start = np.zeros(n)
    count = np.bincount(i, minlength=n).astype(np.intp) if i.size else np.zeros(n, np.intp)
    if i.size == 0:
        return FreeSector(angle, a_idx, b_idx, start, count)
    lo = np.mod(lo, TWO_PI)
    order = np.lexsort((lo, i))
    i_s = i[order]
    lo_s = lo[order]
    hi_s = lo_s + width[order]
    key = i_s * _GROUP_STRIDE
    hk = hi_s + key
    cum = np.maximum.accumulate(hk)
    ends = cum - key
    pos = np.arange(i_s.shape[0])
    setter = np.maximum.accumulate(np.where(hk == cum, pos, 0))
    first, last, run = _groups(i_s)
    overflow = ends[last] - TWO_PI  # how far the last cluster wraps past 2 pi
    ovf = overflow[run]
    setter_last = setter[last][run]
    nxt = np.minimum(pos + 1, pos.shape[0] - 1)
    is_last = np.zeros(pos.shape[0], dtype=bool)
    is_last[last] = True
    gap_begin = np.where(ovf > ends, ovf, ends)
    gap_a = np.where(ovf > ends, setter_last, setter)
    gap = np.where(is_last, lo_s[first][run] + TWO_PI - ends, lo_s[nxt] - gap_begin)
    gap_b = np.where(is_last, first[run], nxt)
    gap_begin = np.where(is_last, ends, gap_begin)
    best = np.lexsort((gap, run))[last]
    ids = i_s[first]
    angle[ids] = np.minimum(np.maximum(gap[best], 0.0), TWO_PI)
    a_idx[ids] = order[gap_a[best]]
    b_idx[ids] = order[gap_b[best]]
    start[ids] = np.mod(gap_begin[best], TWO_PI)
    return FreeSector(angle, a_idx, b_idx, start, count)


def distance_to_gap(
    q: FloatArray,
    heading: FloatArray,
    pairs: Pairs,
    centre: FloatArray,
    sector: FreeSector,
    dr_max_m: float,
) -> FloatArray:
    """Eq 5 with D9: Delta r = |q_i - B|, B = heading ray on segment [c_a, c_b], else the foot.

    n' = 1 (or a = b): Delta r = z_ia. Clipped to [0, dr_max] (eq 6).
    """
    n = q.shape[0]
    dr = np.full(n, dr_max_m)
    has = sector.a >= 0
    if not (has).any():
        return dr
    same_all = has & (sector.a == sector.b)
    dr[same_all] = np.minimum(np.maximum(pairs.z[sector.a[same_all]], 0.0), dr_max_m)
    has &= ~same_all  # n' = 1 or one cluster: Delta r = z_ia (done); the rest need B
    if not has.any():
        return dr
    idx = _nz(has)
    pa, pb = sector.a[idx], sector.b[idx]
    za = pairs.z[pa]
    ca, cb = centre[pairs.o[pa]], centre[pairs.o[pb]]
    qi = q[idx]
    seg = cb - ca
    h = np.column_stack((np.cos(heading[idx]), np.sin(heading[idx])))
    w = ca - qi
    # ray q + t h meets ca + s seg: solve [h, -seg] [t, s]^T = w
    den = h[:, 0] * (-seg[:, 1]) - h[:, 1] * (-seg[:, 0])
    safe = np.where(np.abs(den) > 1e-12, den, 1.0)
    t = (w[:, 0] * (-seg[:, 1]) - w[:, 1] * (-seg[:, 0])) / safe
    s = (h[:, 0] * w[:, 1] - h[:, 1] * w[:, 0]) / safe
    hit = (np.abs(den) > 1e-12) & (t >= 0.0) & (s >= 0.0) & (s <= 1.0)
    seg2 = np.maximum(seg[:, 0] ** 2 + seg[:, 1] ** 2, 1e-24)
    s_foot = np.minimum(np.maximum(-(w[:, 0] * seg[:, 0] + w[:, 1] * seg[:, 1]) / seg2, 0.0), 1.0)
    foot = ca + s_foot[:, None] * seg - qi
    d_foot = np.sqrt(foot[:, 0] ** 2 + foot[:, 1] ** 2)
    d_ray = np.abs(t)  # |h| = 1
    value = np.where(hit, d_ray, d_foot)
    same = pairs.o[pa] == pairs.o[pb]
    value = np.where(same, za, value)
    dr[idx] = np.minimum(np.maximum(value, 0.0), dr_max_m)
    return dr


def transmission(
    angle: FloatArray,
    delta_r: FloatArray,
    n_detected: IntArray,
    collided: BoolArray,
    delta: float,
    dr_max_m: float,
    normalize: bool = True,
) -> FloatArray:
    """Eqs 3-7 with D6 and Def. 1: P = (A/2pi) exp(-delta (dr_max - dr)); 1 if n'=0; 0 on collision.

    normalize=False restores eq 7 as printed, P = (A/2pi) exp(delta dr) (spec D6).
    """
    dr = np.minimum(np.maximum(delta_r, 0.0), dr_max_m)
    xi = np.exp(-delta * (dr_max_m - dr)) if normalize else np.exp(delta * dr)
    p = np.minimum(np.maximum(angle, 0.0), TWO_PI) / TWO_PI * xi
    p = np.where(n_detected == 0, 1.0, p)
    return np.where(collided, 0.0, p)


@dataclass(frozen=True, slots=True)
class LtmResult:
    """P(U_i) and what it was made from, per aircraft."""

    p: FloatArray
    free_angle: FloatArray
    delta_r: FloatArray
    n_detected: IntArray
    collided: BoolArray  # Def. 1: some z_io <= d_lim (a safety violation)
    sector: FreeSector


def light_transmission(
    q: FloatArray,
    heading: FloatArray,
    pairs: Pairs,
    centre: FloatArray,
    d_lim: FloatArray,
    delta: float,
    dr_max_m: float,
    normalize: bool = True,
) -> LtmResult:
    """Eqs 1-7, Def. 1: free angle (n' = 0, 1, >= 2), distance factor and P for every aircraft."""
    n = q.shape[0]
    if pairs.k <= SMALL_PAIR_LIMIT and n <= SMALL_AIRCRAFT_LIMIT:
        return _ltm_small(q, heading, pairs, centre, d_lim, delta, dr_max_m, normalize)
    return _ltm_vectorised(q, heading, pairs, centre, d_lim, delta, dr_max_m, normalize)


def _ltm_vectorised(
    q: FloatArray,
    heading: FloatArray,
    pairs: Pairs,
    centre: FloatArray,
    d_lim: FloatArray,
    delta: float,
    dr_max_m: float,
    normalize: bool = True,
) -> LtmResult:
    """`light_transmission` over arrays (any size)."""
    n = q.shape[0]
    beta, alpha = cone(pairs, d_lim)
    sector = max_free_sector(pairs.i, beta - alpha, 2.0 * alpha, n)
    dr = distance_to_gap(q, heading, pairs, centre, sector, dr_max_m)
    inside = pairs.z <= d_lim[pairs.o]
    collided = np.bincount(pairs.i[inside], minlength=n) > 0 if pairs.k else np.zeros(n, dtype=bool)
    p = transmission(sector.angle, dr, sector.n_detected, collided, delta, dr_max_m, normalize)
    return LtmResult(p, sector.angle, dr, sector.n_detected, collided, sector)


def _ltm_small(
    q: FloatArray,
    heading: FloatArray,
    pairs: Pairs,
    centre: FloatArray,
    d_lim: FloatArray,
    delta: float,
    dr_max_m: float,
    normalize: bool = True,
) -> LtmResult:
    """`_ltm_vectorised` in plain floats, bit for bit, for few pairs.

    The same operations in the same order (max_free_sector's strided cumulative maximum
    included); the transcendental functions stay in numpy (one call each), whose results
    differ from libm's in the last bit.
    """
    n = q.shape[0]
    angle = [TWO_PI] * n
    a_idx = [-1] * n
    b_idx = [-1] * n
    start = [0.0] * n
    count = [0] * n
    dr = [dr_max_m] * n
    collided = [False] * n
    k = pairs.k
    if k:
        il, ol, zl, _ = pair_lists(pairs)
        dl = d_lim.tolist()
        beta_l, alpha_l = bearings(pairs), _alpha_of_lists(zl, ol, dl)
        lo = [(b - a) % TWO_PI for b, a in zip(beta_l, alpha_l, strict=True)]
        wd = [2.0 * a for a in alpha_l]
        order = [0] if k == 1 else sorted(range(k), key=lambda j: (il[j], lo[j]))
        cl: list[list[float]] | None = None  # the centres, when a gap's segment needs them
        ql = q.tolist()
        hl = heading.tolist()
        g0 = 0
        while g0 < k:
            ai = il[order[g0]]
            g1 = g0 + 1
            while g1 < k and il[order[g1]] == ai:
                g1 += 1
            grp = order[g0:g1]
            size = g1 - g0
            key = ai * _GROUP_STRIDE
            los = [lo[j] for j in grp]
            ends = []
            setters = []
            cum = -math.inf
            setter = 0
            for m, j in enumerate(grp):
                hk = (lo[j] + wd[j]) + key
                if hk >= cum:
                    cum = hk
                    setter = m
                ends.append(cum - key)
                setters.append(setter)
            ovf = ends[-1] - TWO_PI
            s_last = setters[-1]
            best_gap = -math.inf
            best_a = best_b = 0
            best_begin = 0.0
            for m in range(size):
                e = ends[m]
                if ovf > e:
                    begin, ga = ovf, s_last
                else:
                    begin, ga = e, setters[m]
                if m == size - 1:
                    gap, gb, begin = (los[0] + TWO_PI) - e, 0, e
                else:
                    gap, gb = los[m + 1] - begin, m + 1
                if gap >= best_gap:
                    best_gap, best_a, best_b, best_begin = gap, ga, gb, begin
            angle[ai] = min(max(best_gap, 0.0), TWO_PI)
            pa, pb = grp[best_a], grp[best_b]
            a_idx[ai], b_idx[ai] = pa, pb
            start[ai] = best_begin % TWO_PI
            count[ai] = size
            collided[ai] = any(zl[j] <= dl[ol[j]] for j in grp)
            # eq 5 with D9 (distance_to_gap)
            if pa == pb:
                dr[ai] = min(max(zl[pa], 0.0), dr_max_m)
            else:
                oa, ob = ol[pa], ol[pb]
                if oa == ob:
                    value = zl[pa]
                else:
                    if cl is None:
                        cl = centre.tolist()
                    ca0, ca1 = cl[oa]
                    seg0, seg1 = cl[ob][0] - ca0, cl[ob][1] - ca1
                    qi0, qi1 = ql[ai]
                    h0, h1 = math.cos(hl[ai]), math.sin(hl[ai])
                    w0, w1 = ca0 - qi0, ca1 - qi1
                    den = h0 * (-seg1) - h1 * (-seg0)
                    ok = abs(den) > 1e-12
                    safe = den if ok else 1.0
                    t = (w0 * (-seg1) - w1 * (-seg0)) / safe
                    sr = (h0 * w1 - h1 * w0) / safe
                    if ok and t >= 0.0 and sr >= 0.0 and sr <= 1.0:
                        value = abs(t)
                    else:
                        seg2 = max(seg0 * seg0 + seg1 * seg1, 1e-24)
                        sf = min(max(-(w0 * seg0 + w1 * seg1) / seg2, 0.0), 1.0)
                        f0 = (ca0 + sf * seg0) - qi0
                        f1 = (ca1 + sf * seg1) - qi1
                        value = math.sqrt(f0 * f0 + f1 * f1)
                dr[ai] = min(max(value, 0.0), dr_max_m)
            g0 = g1
    # eqs 3-7 (transmission); dr is already in [0, dr_max], and P = 1 where n' = 0
    seen = [i for i in range(n) if count[i] and not collided[i]]
    p = [0.0 if hit else 1.0 for hit in collided]
    if seen:
        if normalize:
            xi = np.exp(np.array([-delta * (dr_max_m - dr[i]) for i in seen])).tolist()
        else:
            xi = np.exp(np.array([delta * dr[i] for i in seen])).tolist()
        for i, x in zip(seen, xi, strict=True):
            p[i] = min(max(angle[i], 0.0), TWO_PI) / TWO_PI * x
    # three arrays made, their rows handed out (each row is its own contiguous memory)
    fl = np.array(p + angle + dr + start, dtype=np.float64).reshape(4, n)  # (flat: cheaper)
    ix = np.array(a_idx + b_idx + count, dtype=np.intp).reshape(3, n)
    sector = FreeSector(fl[1], ix[0], ix[1], fl[3], ix[2])
    return LtmResult(fl[0], fl[1], fl[2], ix[2], np.array(collided, dtype=bool), sector)


def filter_transmission(p_f: FloatArray, p: FloatArray, dt_s: float, tau_s: float) -> FloatArray:
    """D11: first-order low-pass P_f += (dt/tau)(P - P_f); a P = 0 is applied at once."""
    if not (math.isfinite(dt_s) and dt_s >= 0.0) or not tau_s > 0.0:
        raise ValueError(f"filter_transmission: need dt >= 0 and tau > 0, got {dt_s}, {tau_s}")
    gain = min(1.0, dt_s / tau_s)
    out: FloatArray = np.asarray(p_f + gain * (p - p_f), dtype=np.float64)
    if out.ndim == 0:
        return np.where(p <= 0.0, 0.0, out)
    out[np.asarray(p) <= 0.0] = 0.0  # np.where(p <= 0, 0, out) without its cost on tiny arrays
    return out


def ltm_weights(
    p_f: FloatArray, k_p: FloatArray, p_floor: float, w_cap: float
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Eqs 8-10 (D7): w1 = 1 + k_p1 P, w2 = min(cap, 1 + k_p2/max(P, floor)), w3 likewise.

    k_p is (N, 3) (per aircraft, since Alg. 1 boosts one aircraft at a time).
    """
    pf = np.maximum(p_f, p_floor)
    w1 = 1.0 + k_p[:, 0] * p_f
    w23 = np.minimum(w_cap, 1.0 + k_p[:, 1:] / pf[:, None])  # w2 and w3 in one pass
    return w1, w23[:, 0], w23[:, 1]


def ltm_weight_table(p_f: FloatArray, k_p: FloatArray, p_floor: float, w_cap: float) -> FloatArray:
    """`ltm_weights` as one (N, 3) array of (w1, w2, w3) rows (eqs 8-10, D7).

    Up to SMALL_ELEMENTWISE_N aircraft in plain floats (the same operations; NaN passes
    through max and min as in numpy).
    """
    n = p_f.shape[0]
    if n <= SMALL_ELEMENTWISE_N and p_floor > 0.0:
        rows = []
        for a, (k1, k2, k3) in zip(p_f.tolist(), k_p.tolist(), strict=True):
            fl = p_floor if a < p_floor else a
            w2, w3 = 1.0 + k2 / fl, 1.0 + k3 / fl
            rows.append((1.0 + k1 * a, w_cap if w2 > w_cap else w2, w_cap if w3 > w_cap else w3))
        return np.array(rows, dtype=np.float64).reshape(n, 3)
    w1, w2, w3 = ltm_weights(p_f, k_p, p_floor, w_cap)
    out = np.empty((n, 3))
    out[:, 0] = w1
    out[:, 1] = w2
    out[:, 2] = w3
    return out
