"""The potential fields with LTM weights and their analytic gradients (eqs 8-10, spec 1.3-1.5).

The weights w1, w2, w3 are per-aircraft scalars held constant when differentiating (D11).
Obstacle and inter-aircraft repulsion use the C1 form of D12: U and grad U vanish on the
boundary of the repulsion domain. Sums over pairs use `np.bincount`, so there is no Python
loop over pairs anywhere.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]

S_EFF_MIN_M = 1e-3  # spec 1.4 numerics: the barrier force is huge but finite inside d_lim


def _scatter(idx: IntArray, values: FloatArray, n: int) -> FloatArray:
    """Sum (K, 2) pair values into (N, 2) rows by aircraft index."""
    out = np.empty((n, 2))
    out[:, 0] = np.bincount(idx, weights=values[:, 0], minlength=n)
    out[:, 1] = np.bincount(idx, weights=values[:, 1], minlength=n)
    return out


def barrier_phi(s: FloatArray, b_bar: float, c: float) -> FloatArray:
    """Eq 9 (spec 1.4): phi(s) = (b/c) e^{-s/c} / (1 - e^{-s/c})^2 = -dU/ds of b/(e^{s/c} - 1)."""
    s_eff = np.maximum(s, S_EFF_MIN_M)
    neg_x = -(s_eff / c)
    one_minus = -np.expm1(neg_x)
    return np.asarray((b_bar / c) * np.exp(neg_x) / (one_minus * one_minus), dtype=np.float64)


def barrier_potential(s: FloatArray, b_bar: float, c: float, rho: float) -> FloatArray:
    """Eq 9, C1 form (D12): b/(e^{s/c}-1) - b/(e^{rho/c}-1) + phi(rho)(s - rho); 0 past rho."""
    s_eff = np.maximum(s, S_EFF_MIN_M)
    phi_rho = phi_scalar(rho, b_bar, c)
    u = b_bar / np.expm1(s_eff / c) - b_bar / math.expm1(rho / c) + phi_rho * (s_eff - rho)
    return np.where(s <= rho, u, 0.0)


def phi_scalar(s: float, b_bar: float, c: float) -> float:
    """Eq 9 (spec 1.4): phi at one distance, in plain floats (for phi(rho), once)."""
    x = max(s, S_EFF_MIN_M) / c
    return (b_bar / c) * math.exp(-x) / (-math.expm1(-x)) ** 2


def barrier_force(s: FloatArray, b_bar: float, c: float, rho: float) -> FloatArray:
    """Eq 9 / D12: the magnitude phi(s) - phi(rho) of -dU/ds on the domain, 0 outside."""
    return np.where(s <= rho, barrier_phi(s, b_bar, c) - phi_scalar(rho, b_bar, c), 0.0)


def attraction_potential(
    q: FloatArray, eps: FloatArray, adjacency: FloatArray, w1: FloatArray, k_a: float
) -> FloatArray:
    """Eq 8 (D3, D4): U_i = sum_j a_ij (k_a/2) w1_i |q_i - q_j - (eps_i - eps_j)|^2."""
    r = q - eps
    e = r[:, None, :] - r[None, :, :]
    sq = np.sum(e * e, axis=2)
    return np.asarray(0.5 * k_a * w1 * np.sum(adjacency * sq, axis=1), dtype=np.float64)


def attraction_gradient(
    q: FloatArray, eps: FloatArray, adjacency: FloatArray, w1: FloatArray, k_a: float
) -> FloatArray:
    """Eq 8: grad_{q_i} U_i = k_a w1_i sum_j a_ij e_ij, e_ij = q_i - q_j - (eps_i - eps_j)."""
    r = q - eps
    deg = np.asarray(adjacency.sum(axis=1)).reshape(-1)
    s = np.asarray(adjacency @ r)
    return np.asarray((k_a * w1)[:, None] * (deg[:, None] * r - s), dtype=np.float64)


def unit_normals(d: FloatArray, z: FloatArray) -> FloatArray:
    """Eq 33: Lambda = (q_i - q_o)/|q_i - q_o|, and 0 where z = 0."""
    if np.count_nonzero(z > 0.0) == z.shape[0]:  # the usual case: the same d / z, fewer calls
        out: FloatArray = d / z[:, None]
        return out
    safe = np.where(z > 0.0, z, 1.0)
    return np.where((z > 0.0)[:, None], d / safe[:, None], 0.0)


def obstacle_potential(
    z: FloatArray, d_lim: FloatArray, w2: FloatArray, b_bar: float, c: float, rho: float
) -> FloatArray:
    """Eq 9 (C1 form, D12): U = w2 [b/(e^{s/c}-1) - b/(e^{rho/c}-1) + phi(rho)(s-rho)]."""
    return w2 * barrier_potential(z - d_lim, b_bar, c, rho)


def obstacle_gradient(
    i: IntArray,
    d: FloatArray,
    z: FloatArray,
    d_lim: FloatArray,
    w2: FloatArray,
    b_bar: float,
    c: float,
    rho: float,
    n: int,
) -> tuple[FloatArray, FloatArray]:
    """Eq 9: per pair grad_{q_i} U = -w2 [phi(s) - phi(rho)] n_io, and the per-aircraft sum.

    i, d, z describe the pairs (d = q_i - c_o); d_lim and w2 are per pair.
    Returns (pair gradients (K, 2), summed gradients (N, 2)).
    """
    mag = w2 * barrier_force(z - d_lim, b_bar, c, rho)
    g = -mag[:, None] * unit_normals(d, z)
    return g, _scatter(i, g, n)


def bump(z: FloatArray, d_lim: FloatArray | float, rho: float) -> FloatArray:
    """Eqs 32-33 (spec 1.9): h = 1 for s_r < 0.5, cosine to 0 at s_r = 1, s_r = (z - d_lim)/rho."""
    return bump_s(z - d_lim, rho)


def bump_s(s: FloatArray, rho: float) -> FloatArray:
    """Eqs 32-33 as `bump`, given s = z - d_lim already (s_r = s / rho)."""
    sr = s / rho
    if not np.count_nonzero((sr >= 0.5) & (sr <= 1.0)):  # no pair on the cosine: skip it
        return np.where(sr < 0.5, 1.0, 0.0)
    mid = 0.5 * (1.0 + np.cos(math.pi * (sr - 0.5) / 0.5))
    return np.where(sr < 0.5, 1.0, np.where(sr <= 1.0, mid, 0.0))
