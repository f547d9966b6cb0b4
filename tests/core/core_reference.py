"""Slow, plainly written per-pair references for the vectorised core (the test oracle).

Nothing here is vectorised on purpose: loops over aircraft and obstacles, plain floats.
"""

from __future__ import annotations

import math

import numpy as np

TWO_PI = 2.0 * math.pi


def free_angle_ref(q: tuple[float, float], obstacles: list[tuple[float, float, float]]) -> float:
    """Largest free sector left by the cones asin(d/z) around each (x, y, d_lim) obstacle.

    Every cone end not inside another cone starts a free sector that runs CCW to the
    nearest cone start; A is the longest such sector (0 if every end is covered).
    """
    cones = []
    for x, y, d in obstacles:
        dx, dy = x - q[0], y - q[1]
        z = math.hypot(dx, dy)
        alpha = math.asin(min(1.0, d / z)) if z > 0 else math.pi / 2
        beta = math.atan2(dy, dx)
        cones.append(((beta - alpha) % TWO_PI, 2 * alpha))
    if not cones:
        return TWO_PI
    best = 0.0
    for s_k, w_k in cones:
        end = (s_k + w_k) % TWO_PI
        covered = any((end - s_j) % TWO_PI < w_j - 1e-12 for s_j, w_j in cones)
        if covered:
            continue
        run = min((s_j - end) % TWO_PI for s_j, _ in cones)
        if run == 0.0:
            continue
        best = max(best, run)
    return best


def phi_ref(s: float, b: float, c: float) -> float:
    s = max(s, 1e-3)
    return (b / c) * math.exp(-s / c) / (1.0 - math.exp(-s / c)) ** 2


def repulsion_sum_ref(
    q: np.ndarray,
    centre: np.ndarray,
    d_lim: np.ndarray,
    w2: np.ndarray,
    b: float,
    c: float,
    rho: float,
) -> np.ndarray:
    """Eq 9 (C1) force sum_o w2 (phi(s) - phi(rho)) n_io for every aircraft, by loops."""
    out = np.zeros_like(q)
    for i in range(q.shape[0]):
        for o in range(centre.shape[0]):
            dx, dy = q[i, 0] - centre[o, 0], q[i, 1] - centre[o, 1]
            z = math.hypot(dx, dy)
            s = z - d_lim[o]
            if s > rho or z == 0.0:
                continue
            f = w2[i] * (phi_ref(s, b, c) - phi_ref(rho, b, c))
            out[i, 0] += f * dx / z
            out[i, 1] += f * dy / z
    return out


def attraction_gradient_ref(
    q: np.ndarray, eps: np.ndarray, adjacency: np.ndarray, w1: np.ndarray, k_a: float
) -> np.ndarray:
    out = np.zeros_like(q)
    for i in range(q.shape[0]):
        for j in range(q.shape[0]):
            if adjacency[i, j]:
                for k in range(2):
                    out[i, k] += k_a * w1[i] * (q[i, k] - q[j, k] - (eps[i, k] - eps[j, k]))
    return out


def bump_ref(z: float, d_lim: float, rho: float) -> float:
    sr = (z - d_lim) / rho
    if sr < 0.5:
        return 1.0
    if sr <= 1.0:
        return 0.5 * (1.0 + math.cos(math.pi * (sr - 0.5) / 0.5))
    return 0.0


def separation_accel_ref(
    dq: np.ndarray,
    dv: np.ndarray,
    share: np.ndarray,
    d_sep: float,
    horizon: float,
    t_floor: float,
    gain: float,
    a_max: float,
    tau: np.ndarray,
) -> np.ndarray:
    """E4, pair by pair in plain floats: CPA of straight flight, then the capped push."""
    out = np.zeros_like(dq)
    for k in range(dq.shape[0]):
        px, py = float(dq[k, 0]), float(dq[k, 1])
        vx, vy = float(dv[k, 0]), float(dv[k, 1])
        closing = -(px * vx + py * vy)
        if closing <= 0.0:
            continue  # separating or parallel: no CPA ahead
        t = min(closing / max(vx * vx + vy * vy, 1e-12), horizon)
        mx, my = px + vx * t, py + vy * t
        d = math.hypot(mx, my)
        want = d_sep + float(tau[k]) * math.hypot(vx, vy)
        if d >= want:
            continue
        if d > 1e-6:
            nx, ny = mx / d, my / d
        else:  # dead head-on: turn right of the relative velocity
            sp = math.hypot(vx, vy)
            nx, ny = vy / sp, -vx / sp
        te = max(t, t_floor)
        mag = min(gain * float(share[k]) * 2.0 * (want - d) / (te * te), a_max)
        out[k, 0], out[k, 1] = mag * nx, mag * ny
    return out
