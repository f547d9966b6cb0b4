"""Definition 2 / Algorithm 1: stall detection, k_p boosting and restoring; escapes E2 and E3.

Two detectors (spec 1.6, D14): the literal eq 11 (|q(t) - q(t - dt)| < lambda, persisting)
for the double integrator, and the windowed-centroid detector for the fixed-wing, whose
per-step displacement never falls below v_min dt. Both keep their history in a ring buffer
sampled at the control ticks; the state is explicit and returned anew by every function.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from guidance.core.avoidance_strategy import segment_circle_hits
from guidance.core.light_transmission import near_pairs

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]
BoolArray = NDArray[np.bool_]

MODE_NONE = 0
MODE_LM = 1  # E2: local-minimum escape
MODE_NR = 2  # E3: non-reachable escape
MODE_NAMES = ("none", "lm", "nr")
# history_record's eq 11 counter and windowed_stuck in plain floats up to this many aircraft
# (at N = 5 a numpy call's ~1 us, not arithmetic, is their cost: bench/bench_tick.py)
_SMALL_N = 16


@dataclass(frozen=True, slots=True)
class StallHistory:
    """Position history since the last reset, per aircraft (ring of 2 windows)."""

    buf: FloatArray  # (2W, N, 2)
    count: IntArray  # (N,) samples since reset
    pos: int  # ring slot of the newest sample
    q_prev: FloatArray  # (N, 2) previous sample (eq 11)
    lit_count: IntArray  # (N,) consecutive ticks under the eq 11 threshold
    sum_all: FloatArray  # (N, 2) sum of the whole ring (kept incrementally)
    sum_recent: FloatArray  # (N, 2) sum of the newest window

    @property
    def window(self) -> int:
        return int(self.buf.shape[0] // 2)


def window_ticks(t_w_s: float, control_dt_s: float) -> int:
    """Spec 1.6: the window T_w expressed in control ticks (at least 1)."""
    if not (t_w_s > 0.0 and control_dt_s > 0.0):
        raise ValueError(f"window_ticks: need T_w > 0 and dt > 0, got {t_w_s}, {control_dt_s}")
    return max(1, round(t_w_s / control_dt_s))


def history_init(q: FloatArray, window: int) -> StallHistory:
    """An empty history for N aircraft with a window of `window` ticks."""
    n = q.shape[0]
    return StallHistory(
        np.zeros((2 * window, n, 2)),
        np.zeros(n, dtype=np.intp),
        -1,
        np.array(q, dtype=np.float64),
        np.zeros(n, dtype=np.intp),
        np.zeros((n, 2)),
        np.zeros((n, 2)),
    )


def history_record(h: StallHistory, q: FloatArray, lambda_tick_m: float) -> StallHistory:
    """Append one sample; update the eq 11 persistence counter."""
    size = h.buf.shape[0]
    pos = (h.pos + 1) % size
    buf = h.buf.copy()
    # running sums: the overwritten sample leaves the ring, the one W back leaves the window
    sum_all = h.sum_all + q - buf[pos]
    sum_recent = h.sum_recent + q - buf[(pos - size // 2) % size]
    buf[pos] = q
    n = q.shape[0]
    if n <= _SMALL_N:  # eq 11's counter in floats: the same operations per aircraft
        lit_l = []
        for (x, y), (px, py), c, k in zip(
            q.tolist(), h.q_prev.tolist(), h.count.tolist(), h.lit_count.tolist(), strict=True
        ):
            sx, sy = x - px, y - py
            lit_l.append(k + 1 if math.sqrt(sx * sx + sy * sy) < lambda_tick_m and c > 0 else 0)
        lit = np.array(lit_l, dtype=np.intp).reshape(n)
    else:
        step = q - h.q_prev
        sx, sy = step[:, 0], step[:, 1]
        still = np.sqrt(sx * sx + sy * sy) < lambda_tick_m
        lit = np.where(still & (h.count > 0), h.lit_count + 1, 0).astype(np.intp, copy=False)
    return StallHistory(
        buf,
        h.count + 1,
        pos,
        buf[pos],  # a view of the copy of q just stored: no record writes into an old buf
        lit,
        sum_all,
        sum_recent,
    )


def history_reset(h: StallHistory, mask: BoolArray) -> StallHistory:
    """Spec 1.6: reset the history of the masked aircraft (on escape entry and exit)."""
    if not (mask).any():
        return h
    return replace(
        h,
        count=np.where(mask, 0, h.count).astype(np.intp),
        lit_count=np.where(mask, 0, h.lit_count).astype(np.intp),
    )


def windowed_stuck(h: StallHistory, lambda_w_m: float) -> BoolArray:
    """Spec 1.6: |mean q on (t-T_w, t] - mean on (t-2T_w, t-T_w]| < lambda_w, 2T_w of history."""
    w = h.window
    n = h.count.shape[0]
    if h.pos < 0:
        return np.zeros(n, dtype=bool)
    if n <= _SMALL_N:  # in floats: the same operations per aircraft
        count = h.count.tolist()
        if not any(c >= 2 * w for c in count):  # nobody has 2 T_w of history yet
            return np.zeros(n, dtype=bool)
        out = []
        for c, (rx, ry), (ax, ay) in zip(
            count, h.sum_recent.tolist(), h.sum_all.tolist(), strict=True
        ):
            dx, dy = (2.0 * rx - ax) / w, (2.0 * ry - ay) / w
            out.append(c >= 2 * w and math.sqrt(dx * dx + dy * dy) < lambda_w_m)
        return np.array(out, dtype=bool)
    full = h.count >= 2 * w
    if not np.count_nonzero(full):  # nobody has 2 T_w of history yet
        return full
    diff = (2.0 * h.sum_recent - h.sum_all) / w  # mean(recent) - mean(older)
    moved = np.sqrt(diff[:, 0] ** 2 + diff[:, 1] ** 2)
    return np.asarray(full & (moved < lambda_w_m), dtype=bool)


def literal_stuck(h: StallHistory, persist_ticks: int) -> BoolArray:
    """Eq 11 (Def. 2): |q(t) - q(t-1)| < lambda, here required on persist_ticks ticks in a row."""
    return np.asarray(h.lit_count >= persist_ticks, dtype=bool)


def goal_in_domain(
    goal: FloatArray, centre: FloatArray, d_lim: FloatArray, rho0_m: float
) -> BoolArray:
    """E3 trigger part: g_i lies in some repulsion domain D_o = (d_lim, d_lim + rho0]."""
    n = goal.shape[0]
    if centre.shape[0] == 0:
        return np.zeros(n, dtype=bool)
    pairs = near_pairs(goal, centre, float(np.max(d_lim)) + rho0_m)
    dl = d_lim[pairs.o]
    inside = (pairs.z > dl) & (pairs.z <= dl + rho0_m)
    return np.bincount(pairs.i[inside], minlength=n) > 0


def segment_clear(
    q: FloatArray, goal: FloatArray, centre: FloatArray, radius: FloatArray, skip_holding_goal: bool
) -> BoolArray:
    """The segment q_i -> g_i meets none of the circles (optionally ignoring those holding g_i)."""
    n = q.shape[0]
    ss, oo = segment_circle_hits(q, goal, centre, radius)
    if skip_holding_goal and ss.size:
        dg = goal[ss] - centre[oo]
        holds = np.sqrt(dg[:, 0] ** 2 + dg[:, 1] ** 2) <= radius[oo]
        ss = ss[~holds]
    return np.asarray(np.bincount(ss, minlength=n) == 0, dtype=bool)


def classify(
    q: FloatArray,
    goal: FloatArray,
    centre: FloatArray,
    d_lim: FloatArray,
    rho0_m: float,
) -> IntArray:
    """E2/E3: NR if g_i is in some D_o and q_i -> g_i is clear of the limit circles, else LM."""
    nr = goal_in_domain(goal, centre, d_lim, rho0_m) & segment_clear(
        q, goal, centre, d_lim, skip_holding_goal=False
    )
    return np.where(nr, MODE_NR, MODE_LM).astype(np.intp)


def nr_projection(force: FloatArray, e_goal: FloatArray) -> FloatArray:
    """E3: F <- F - min(0, F . e_g) e_g: drop the part of the repulsion pointing away from g_i."""
    dot = np.sum(force * e_goal, axis=1)
    return np.asarray(force - np.minimum(0.0, dot)[:, None] * e_goal, dtype=np.float64)


def lm_exit_ready(
    q: FloatArray, goal: FloatArray, centre: FloatArray, r_av: FloatArray
) -> BoolArray:
    """E2 exit: q_i -> g_i clear of every avoidance disc, discs holding g_i excepted."""
    return segment_clear(q, goal, centre, r_av, skip_holding_goal=True)


def lambda_per_tick(lambda_literal_m: float, control_dt_s: float) -> float:
    """Eq 11's lambda is given per 0.01 s step (0.05 m/s, spec D14); scale it to one tick."""
    return lambda_literal_m * (control_dt_s / 0.01)


def persist_ticks(literal_persist_steps: int, control_dt_s: float) -> int:
    """D14's persistence of 50 steps of 0.01 s, as control ticks."""
    return max(1, math.ceil(literal_persist_steps * 0.01 / control_dt_s - 1e-9))
