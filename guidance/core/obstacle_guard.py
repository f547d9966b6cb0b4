"""E6 (extension beyond the paper and the spec): the fixed-wing heading guard.

The potential fields (eq 9) and the E1 sub-goals keep an aircraft off an obstacle's limit
circle (radius d_lim = r + m_s) as long as its heading leaves it room to turn. A slow
fixed-wing still turns on a circle: at v it needs about its turn radius R(v) = v / omega_lim
(eqs 18-19) plus what it flies while the turn starts to pass a limit circle it is pointed
at. Observation noise, a stale setpoint or a neighbour's push could leave one pointed at a
circle too close to turn away from: S6 under 2 cm of noise, uav1 at 1 m/s headed straight
for row 1's left obstacle 0.4 m from its limit circle, turned at the full rate and still
came to 0.13 m of the edge against m_s = 0.25 m.

The guard looks at every aircraft-obstacle pair closer than R(v) + v * react_s to the limit
circle: if the commanded heading points into the circle's cone seen from the aircraft
(within asin(d_lim / z) of the bearing to the centre), it is turned to the nearer edge of
the cone, the side the command already leans to (exactly at the bearing: the side the
aircraft's own heading leans to, then left). Of several such pairs the nearest decides.
The side is latched per aircraft for that obstacle while the guard turns it tick after tick
(a tick it does not, the latch goes): chosen afresh each tick, it chattered. Under a tick
of observation delay the heading the law saw zigzagged across the bearing, the command's
lean followed it, and the two tangents were commanded in turn (+-50 deg, tick by tick)
while the aircraft, whose heading only swung between them, flew on into the circle (S6
offline with a tick of delay: uav1 into o1 at -0.37 m; in 2 x 192 seeded runs with that
age, 11 such contacts without the latch and none with it). Pure numpy, the latch is the
caller's state; ltm-apf and the FW plant only (formation_law).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from guidance.core.kinematics import turn_rate_limit, wrap
from guidance.core.light_transmission import Pairs
from guidance.core.params import Limits

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.intp]


def guard_headings(
    heading: FloatArray,
    psi: FloatArray,
    v: FloatArray,
    pairs: Pairs,
    d_lim: FloatArray,
    ctrl: BoolArray,
    limits: Limits,
    react_s: float,
    latch: IntArray | None = None,
) -> tuple[FloatArray, BoolArray, IntArray | None]:
    """E6: the setpoint headings with the guard applied, which aircraft it turned, the latch.

    pairs: the aircraft-obstacle pairs of the tick (d = q_i - c_o, z = |d|); d_lim per
    obstacle. Headings of aircraft not under control are left as they are. latch: (N, 2)
    obstacle and side (+1 left / -1 right; -1, 0 where none) from the tick before, None for
    none at all; returned for the next tick: set where the guard turns (on the latched side
    if it turned that aircraft off the same obstacle the tick before), None if it turns none.
    """
    n = heading.shape[0]
    turned = np.zeros(n, dtype=bool)
    if pairs.k == 0:
        return heading, turned, None
    room = pairs.z - d_lim[pairs.o]
    # first against the reach at v_max (R(v) = max(v / w_max, R_min, v^2 / n_max) grows with
    # v): in flight clear of obstacles no pair is near and this is all the guard costs
    v_hi = limits.v_max_m_s
    r_hi = max(v_hi / limits.w_max_rad_s, limits.r_min_m, v_hi * v_hi / limits.n_max_m_s2)
    cand = np.flatnonzero(room < r_hi + v_hi * react_s)
    if cand.size == 0:
        return heading, turned, None
    ve = np.minimum(np.maximum(v[pairs.i[cand]], limits.v_min_m_s), v_hi)
    reach = ve / turn_rate_limit(ve, limits) + ve * react_s
    near = cand[(room[cand] < reach) & ctrl[pairs.i[cand]]]
    if near.size == 0:
        return heading, turned, None
    i = pairs.i[near]
    d = pairs.d[near]
    z = np.maximum(pairs.z[near], 1e-12)
    bearing = np.arctan2(-d[:, 1], -d[:, 0])  # toward the obstacle's centre
    half = np.arcsin(np.minimum(d_lim[pairs.o[near]] / z, 1.0))
    rel = wrap(heading[i] - bearing)
    inside = np.abs(rel) < half
    if not np.any(inside):
        return heading, turned, None
    i, bearing, half, rel = i[inside], bearing[inside], half[inside], rel[inside]
    o = pairs.o[near][inside]
    room_in = room[near][inside]
    # the nearest pair of each aircraft decides: the first of each aircraft's run, by room
    order = np.lexsort((room_in, i))
    first = order[np.r_[True, i[order][1:] != i[order][:-1]]]
    i, bearing, half, rel, o = i[first], bearing[first], half[first], rel[first], o[first]
    own = wrap(psi[i] - bearing)
    side = np.where(rel > 0.0, 1, np.where(rel < 0.0, -1, np.where(own < 0.0, -1, 1)))
    if latch is not None:
        side = np.where(latch[i, 0] == o, latch[i, 1], side)
    out_latch = np.tile(np.array([-1, 0], dtype=np.intp), (n, 1))
    out = heading.copy()
    out[i] = wrap(bearing + side * half)
    turned[i] = True
    out_latch[i, 0] = o
    out_latch[i, 1] = side
    return out, turned, out_latch
