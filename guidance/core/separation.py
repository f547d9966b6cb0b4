"""E4 (extension beyond the paper and the spec): predictive inter-aircraft separation.

The paper's eq 10 repulsion (and the spec's D13 damping) acts on the present distance only,
inside d_lim,u + rho1 = 1.2 m. A fixed-wing cannot stop and turns no tighter than R_min, so a
purely reactive barrier comes too late for crossing courses: in the 200-field Monte Carlo
(bench/bench_montecarlo.py) fixed-wings crossing each other, or flying into an arrived
(frozen, D22) aircraft, closed below d_coll,u, and a late barrier push in one field threw an
aircraft into an obstacle. E4 looks ahead instead: for every pair within `sep_range_m` it
takes the closest point of approach (CPA) of straight flight at the present velocities
within `sep_horizon_s`, and if the predicted miss distance is below `sep_d_m` it asks for the
constant acceleration that would open the miss distance to `sep_d_m` by the CPA time,
pointing along the predicted relative position at CPA. The wanted miss distance grows with
the closing speed (`sep_tau_s`, between two manoeuvring aircraft only): a straight-line CPA
underestimates an encounter of two turning aircraft (Monte Carlo: two fixed-wings turning
into each other while one rounded an obstacle). The FW kinematics (eqs 16-18) turn the
acceleration into heading and speed within the turn-rate and speed limits, as any other
part of u.

Right of way: the responsibility is shared (half each) between two aircraft under control;
an arrived (frozen) aircraft does not manoeuvre, so the other takes it all. A dead head-on
course (miss distance 0, no preferred side) is resolved by both turning right, as in the
rules of the air; the push for i is the right-hand normal of the relative velocity p_i - p_j,
and for j (whose relative velocity is the opposite) the opposite vector, so they split.

Station keeping: two fixed-wings circling neighbouring slots turn 100 deg and more within
the horizon, so their straight-line CPA predicts meetings that their circles never have; the
caller then judges such a pair along the paths E5 will fly them (`pursuit_miss`), not along
their headings.

Only `ltm-apf` uses E4; `apf` and `ltm-literal` stay the paper's baseline and the paper.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from guidance.core.kinematics import wrap

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]
BoolArray = NDArray[np.bool_]

_TINY = 1e-12


def cpa(dq: FloatArray, dv: FloatArray, horizon_s: float) -> tuple[FloatArray, FloatArray]:
    """E4: time of closest approach t* in [0, horizon] and the relative position m = dq + dv t*.

    dq = q_i - q_j and dv = p_i - p_j per pair, (K, 2); straight flight at constant velocity.
    """
    dv2 = dv[:, 0] ** 2 + dv[:, 1] ** 2
    closing = -(dq[:, 0] * dv[:, 0] + dq[:, 1] * dv[:, 1])
    t_star = np.where(closing > 0.0, closing / np.maximum(dv2, _TINY), 0.0)
    t_star = np.minimum(t_star, horizon_s)
    m = dq + dv * t_star[:, None]
    return t_star, m


def separation_accel(
    dq: FloatArray,
    dv: FloatArray,
    share: FloatArray,
    d_sep_m: float,
    horizon_s: float,
    t_floor_s: float,
    gain: float,
    a_max_m_s2: float,
    tau_s: FloatArray | float = 0.0,
) -> FloatArray:
    """E4: per pair, gain * share * 2 (d_want - d_cpa) / max(t*, t_floor)^2 along m/|m|, capped.

    d_want = d_sep + tau |dv|. 2 (d_want - d_cpa) / t*^2 is the constant acceleration that
    moves the relative position at CPA by the missing distance in the time left; nothing is
    asked of a pair that is separating (no CPA ahead) or whose predicted miss is >= d_want.
    """
    return separation_accel_sided(
        dq, dv, share, None, d_sep_m, horizon_s, t_floor_s, gain, a_max_m_s2, tau_s
    )[0]


def separation_accel_sided(
    dq: FloatArray,
    dv: FloatArray,
    share: FloatArray,
    side: IntArray | None,
    d_sep_m: float,
    horizon_s: float,
    t_floor_s: float,
    gain: float,
    a_max_m_s2: float,
    tau_s: FloatArray | float = 0.0,
    deadband_m: float = 0.0,
    sided: BoolArray | None = None,
) -> tuple[FloatArray, IntArray]:
    """`separation_accel` with a pass-side latch per pair; returns (acceleration, side).

    Robustness extension of E4 (departure from the plain m/|m| push): m/|m| reverses when
    the predicted miss m passes through zero, and over MAVLink (positions to ~1 cm, headings
    from cm/s velocities) a predicted miss of 1-4 cm changed sign from one tick to the next
    (S4: uav4 behind uav2 in the gap, pushed left and right in turn, ended round the far side
    of an obstacle). So each pair's passing side is a decision with hysteresis:
    - side[k] = +1: the pair passes with m to the left of dv (cross(dv, m) > 0), -1: right,
      0: no decision yet (a new encounter). cross(dv, m) is the same for (i, j) and (j, i),
      so the two aircraft of a pair agree on it;
    - a new encounter takes the side m lies on when the lateral miss cross(dv, m)/|dv| is at
      least deadband_m; inside the deadband it is a head-on for this purpose and turns right
      (side -1, the dead head-on rule of the module doc): a choice the noise cannot make;
    - a decided side changes only when the lateral miss lies at least deadband_m on the
      other side (a real change of geometry, not noise);
    - the push is m/|m| when m lies on the decided side, otherwise the unit normal of dv on
      that side;
    - the side returned is 0 for pairs that are not closing (the encounter is over); the
      caller keeps the rest for the next tick.
    With side None every pair is pushed along m/|m| (dead head-on: right), as before; with
    `sided` given, only the pairs it marks take a side, the rest are pushed as before.
    """
    if not (d_sep_m > 0.0 and horizon_s > 0.0 and t_floor_s > 0.0):
        raise ValueError(
            f"separation_accel: need d_sep, horizon, t_floor > 0, got {d_sep_m}, "
            f"{horizon_s}, {t_floor_s}"
        )
    # one pass in plain columns, then the push only for the pairs it concerns (the usual
    # case in formation flight is none of them: keep the tick cheap)
    dqx, dqy, dvx, dvy = dq[:, 0], dq[:, 1], dv[:, 0], dv[:, 1]
    dv2 = dvx * dvx + dvy * dvy
    closing = -(dqx * dvx + dqy * dvy)
    t_star = np.minimum(np.maximum(closing, 0.0) / np.maximum(dv2, _TINY), horizon_s)
    mx, my = dqx + dvx * t_star, dqy + dvy * t_star
    d2 = mx * mx + my * my
    # the wanted miss distance grows with the closing speed by tau_s (per pair or one value;
    # a time-based margin, like TCAS's DMOD next to its tau): a straight-line CPA foresees a
    # fast encounter with a manoeuvring aircraft worse than a slow one
    speed = np.sqrt(dv2)
    d_want = d_sep_m + tau_s * speed
    on = (closing > 0.0) & (d2 < d_want * d_want)
    out: FloatArray = np.zeros_like(dq, dtype=np.float64)
    side_out: IntArray = np.zeros(dq.shape[0], dtype=np.intp)
    if side is not None:
        # the encounter goes on while the pair closes: its side is kept even while E4 asks
        # nothing (a miss hovering about d_want must not re-decide it)
        keep = closing > 0.0 if sided is None else (closing > 0.0) & sided
        side_out = np.where(keep, side, 0).astype(np.intp)
    if not on.any():
        return out, side_out
    k = np.nonzero(on)[0]
    d = np.sqrt(d2[k])
    want = d_want[k] if np.ndim(d_want) else np.full(k.size, float(d_want))
    # direction: away from the other at CPA; a dead head-on course turns right (module doc)
    # hypot, not sqrt(dv2): a tiny relative velocity must still give a unit normal (closing > 0
    # means dv != 0 here, so sp > 0)
    sp = np.hypot(dvx[k], dvy[k])
    head_on = d <= 1e-6
    safe_d = np.where(head_on, 1.0, d)
    nx = np.where(head_on, dvy[k] / sp, mx[k] / safe_d)
    ny = np.where(head_on, -dvx[k] / sp, my[k] / safe_d)
    if side is not None:
        cross = dvx[k] * my[k] - dvy[k] * mx[k]  # |dv| times the signed lateral miss
        band = deadband_m * sp
        sd = side_out[k]
        sd = np.where(sd == 0, np.where(cross >= band, 1, -1), sd)  # new: left only if clear
        sd = np.where(np.abs(cross) >= band, np.where(cross > 0.0, 1, -1), sd)  # clear evidence
        use = np.ones(k.size, dtype=bool) if sided is None else sided[k]
        side_out[k] = np.where(use, sd, 0)
        agree = (cross * sd > 0.0) & (d > 1e-6)
        wrong_side = use & ~agree
        safe_d = np.where(agree, d, 1.0)
        # otherwise the unit normal of dv on the decided side: left (-dvy, dvx) for +1
        nx = np.where(use, np.where(agree, mx[k] / safe_d, -sd * dvy[k] / sp), nx)
        ny = np.where(use, np.where(agree, my[k] / safe_d, sd * dvx[k] / sp), ny)
    t_eff = np.maximum(t_star[k], t_floor_s)
    if side is not None:
        # pushed to the decided side from the other: the miss must travel through zero, so
        # the distance to cover is want + |m|, not want - |m|
        d = np.where(wrong_side, -d, d)
    mag = np.minimum(gain * share[k] * 2.0 * (want - d) / (t_eff * t_eff), a_max_m_s2)
    out[k, 0] = mag * nx
    out[k, 1] = mag * ny
    return out, side_out


def trail_speed_cap(
    duv: FloatArray,
    ii: IntArray,
    jj: IntArray,
    psi: FloatArray,
    v: FloatArray,
    pick: IntArray,
    episode: BoolArray,
    capped: BoolArray,
    d_trail_m: float,
    v_min_m_s: float,
) -> FloatArray:
    """E4 in trail (extension, FW): per aircraft the speed it may fly behind another in a gap.

    Pairs (ii[k], jj[k]) with duv[k] = q_i - q_j. Where both are in E1 episodes holding gaps
    (pick kind 0: rows (0, a, b) of obstacle indices) that share a wall, j lies within
    d_trail_m of i and within 60 deg of i's heading, and i may be held back (`capped`: the
    law passes its followers), i flies no faster than j (nor slower than v_min). Returns
    (N,) caps, +inf where none applies.

    Why: a gap of S6 is 1.3 m wide within the safety margins, room for one aircraft abreast,
    and four of the five take row 1's left one. Behind another in such a gap, consensus and
    the navigation point pull a follower on, and E4 pushes it along the predicted miss,
    sideways, where the walls are; along the gap, at the speed of the one ahead, is the way
    through. Over 2000 seeds of S6 (the wire's noise with station keeping; with 0.2 s stalls
    too; with a tick of age) the failing runs went from 18, 105 and 50 to 16, 93 and 41
    (45 fixed, 22 broken) and the mean least separation rose in all three (bench/RESULTS.md).
    """
    n = psi.shape[0]
    cap = np.full(n, np.inf)
    if not ii.size or d_trail_m <= 0.0:
        return cap
    both = capped[ii] & episode[ii] & episode[jj] & (pick[ii, 0] == 0) & (pick[jj, 0] == 0)
    if not np.count_nonzero(both):
        return cap
    a1, a2 = pick[ii, 1], pick[ii, 2]
    b1, b2 = pick[jj, 1], pick[jj, 2]
    shared = (a1 == b1) | (a1 == b2) | (a2 == b1) | (a2 == b2)
    z = np.sqrt(duv[:, 0] ** 2 + duv[:, 1] ** 2)
    # j ahead of i: q_j - q_i = -duv within 60 deg of i's heading
    ahead = -(duv[:, 0] * np.cos(psi[ii]) + duv[:, 1] * np.sin(psi[ii])) >= 0.5 * z
    k = both & shared & (z < d_trail_m) & (z > 0.0) & ahead
    if np.count_nonzero(k):
        np.minimum.at(cap, ii[k], np.maximum(v[jj[k]], v_min_m_s))
    return cap


def pairs_clear(q: FloatArray, p: FloatArray, horizon_s: float, d_m: float) -> bool:
    """Whether every pair of the (N, 2) positions q, velocities p stays d_m apart over the
    next horizon_s of straight flight (`cpa`): the moment to hand a fleet to the autopilots'
    loiters, which separate nobody (guidance.service, station keeping)."""
    n = q.shape[0]
    if n < 2:
        return True
    i, j = np.triu_indices(n, 1)
    _, m = cpa(q[i] - q[j], p[i] - p[j], horizon_s)
    return bool(np.all(m[:, 0] ** 2 + m[:, 1] ** 2 >= d_m * d_m))


def pursuit_miss(
    q: FloatArray,
    psi: FloatArray,
    v: FloatArray,
    goal: FloatArray,
    w_lim: FloatArray,
    i: IntArray,
    j: IntArray,
    lead_s: float,
    horizon_s: float,
    dt_s: float,
) -> FloatArray:
    """E4 with E5: per pair (i[k], j[k]), the least distance over horizon_s while both pursue
    their slots, flown in dt_s steps at constant speed v with E5's turn rate
    clip(wrap(bearing to goal - psi) / lead_s, -w_lim, w_lim) (formation_law.fw_command).

    Each aircraft's path is flown once however many pairs it is in; q, psi, v, goal, w_lim
    are per aircraft, (N, 2) or (N,). The D22 straight leg is not modelled: with
    r_goal = R_min it never applies at v_min, the station keepers' speed.
    """
    if not (lead_s > 0.0 and horizon_s > 0.0 and dt_s > 0.0):
        raise ValueError(
            f"pursuit_miss: need lead, horizon, dt > 0, got {lead_s}, {horizon_s}, {dt_s}"
        )
    who, back = np.unique(np.concatenate([i, j]), return_inverse=True)
    a, b = back[: i.size], back[i.size :]
    x, y, h = q[who, 0].copy(), q[who, 1].copy(), psi[who].copy()
    gx, gy, sp, wl = goal[who, 0], goal[who, 1], v[who], w_lim[who]
    best = np.hypot(x[a] - x[b], y[a] - y[b])
    for _ in range(max(1, int(np.ceil(horizon_s / dt_s - 1e-9)))):
        off = wrap(np.arctan2(gy - y, gx - x) - h)
        h = h + np.clip(off / lead_s, -wl, wl) * dt_s
        x = x + sp * np.cos(h) * dt_s
        y = y + sp * np.sin(h) * dt_s
        best = np.minimum(best, np.hypot(x[a] - x[b], y[a] - y[b]))
    out: FloatArray = best
    return out


def loiter_entry_miss(
    q: FloatArray,
    psi: FloatArray,
    v: FloatArray,
    centre: FloatArray,
    radius_m: float,
    w_lim: FloatArray,
    lead_s: float,
    horizon_s: float,
    dt_s: float,
) -> float:
    """The least distance between any two aircraft over horizon_s while each flies from
    where it is onto its clockwise loiter circle (centre (N, 2), radius_m): the loiter
    vector field heading phi - pi/2 - atan(2 (rd - r) / r), phi the bearing from the centre
    and rd the distance to it (vehicle_sim's LOITER; the usual fixed-wing loiter guidance,
    clockwise as PX4's and ArduPlane's default), tracked at the turn rate
    clip(wrap(field - psi) / lead_s, -w_lim, w_lim), at constant speed v.

    Station keepers circle slots 1.5 m apart, each at any heading, and their loiter circles
    are spread metres away: two on their way there, each turning round, met (S1 with lossy
    links: uav1 and uav3 touched 0.8 s after both entered AUTO.LOITER, once in 100 runs).
    Once handed back nobody separates them, so the service hands back only when these
    paths keep clear (guidance.service._clear_to_hand_back).
    """
    if not (lead_s > 0.0 and horizon_s > 0.0 and dt_s > 0.0 and radius_m > 0.0):
        raise ValueError(
            f"loiter_entry_miss: need radius, lead, horizon, dt > 0, got {radius_m}, {lead_s}, "
            f"{horizon_s}, {dt_s}"
        )
    n = q.shape[0]
    if n < 2:
        return math.inf
    i, j = np.triu_indices(n, 1)
    x, y, h = q[:, 0].copy(), q[:, 1].copy(), np.asarray(psi, dtype=np.float64).copy()
    cx, cy = centre[:, 0], centre[:, 1]
    best = float(np.min(np.hypot(x[i] - x[j], y[i] - y[j])))
    # Euler steps of a quarter of the lead at most, each one judged: at dt = lead the lag
    # is a one-step jump, and the model then flew apart where the simulator's aircraft came
    # 0.14 m closer (the service's own call has dt = lead = one control period).
    sub = max(1, math.ceil(4.0 * dt_s / lead_s - 1e-9))
    step = dt_s / sub
    for _ in range(max(1, int(np.ceil(horizon_s / dt_s - 1e-9))) * sub):
        rx, ry = x - cx, y - cy
        field = (
            np.arctan2(ry, rx)
            - 0.5 * np.pi
            - np.arctan(2.0 * (np.hypot(rx, ry) - radius_m) / radius_m)
        )
        h = h + np.clip(wrap(field - h) / lead_s, -w_lim, w_lim) * step
        x = x + v * np.cos(h) * step
        y = y + v * np.sin(h) * step
        best = min(best, float(np.min(np.hypot(x[i] - x[j], y[i] - y[j]))))
    return best
