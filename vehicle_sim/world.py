"""Vectorised plants and the obstacle world: fixed-wing (eqs 12-19) and double integrator (eq 17).

Pure functions over explicit state and an explicit dt; the loop that owns time is elsewhere
(the offline runner in `guidance.simulate`, the MAVLink server in `vehicle_sim.server`).
Frame: x east, y north (ENU), heading psi counter-clockwise from east, SI units.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

G0 = 9.80665


def wrap(angle: FloatArray) -> FloatArray:
    """Map angles to (-pi, pi]."""
    return np.asarray(np.pi - np.mod(np.pi - angle, 2.0 * np.pi), dtype=np.float64)


@dataclass(frozen=True, slots=True)
class AirframeLimits:
    """Constraints of eqs 18-19 plus an altitude channel; defaults are the paper's (spec 4)."""

    v_min_m_s: float = 1.0
    v_max_m_s: float = math.sqrt(0.5 * 10.0 * G0)
    w_max_rad_s: float = math.sqrt(0.5 * 10.0 * G0) / 0.5
    r_min_m: float = 0.5
    n_max_m_s2: float = 10.0 * G0
    a_t_max_m_s2: float = 5.0
    climb_max_m_s: float = 3.0
    a_di_m_s2: float = 20.0
    # inner-loop time constants of the simulated autopilot's heading / speed / altitude holds
    tau_heading_s: float = 0.05
    tau_speed_s: float = 0.05
    tau_alt_s: float = 1.0

    def __post_init__(self) -> None:
        for name in self.__slots__:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"AirframeLimits.{name} must be finite and > 0, got {value!r}")
        if not self.v_min_m_s < self.v_max_m_s:
            raise ValueError("AirframeLimits: v_min_m_s must be below v_max_m_s")

    def turn_rate_limit(self, v: FloatArray) -> FloatArray:
        """Eq 18: |psi_dot| <= min(w_max, v / R_min, n_max / v) (spec D21)."""
        v_safe = np.maximum(v, 1e-9)
        return np.minimum(
            np.minimum(self.w_max_rad_s, v_safe / self.r_min_m), self.n_max_m_s2 / v_safe
        )


@dataclass(frozen=True, slots=True)
class PlantState:
    """State of all N aircraft at time t (read-only arrays; step returns a new state)."""

    t: float
    q: FloatArray  # (N, 2) m
    psi: FloatArray  # (N,) rad
    v: FloatArray  # (N,) m/s, along-track speed (FW) or |p| (DI)
    alt: FloatArray  # (N,) m above home
    p: FloatArray  # (N, 2) m/s velocity

    @staticmethod
    def initial(
        q: FloatArray, psi: FloatArray, v: FloatArray, alt: FloatArray | None = None, t: float = 0.0
    ) -> PlantState:
        q = np.array(q, dtype=np.float64).reshape(-1, 2)
        psi = wrap(np.array(psi, dtype=np.float64).reshape(-1))
        v = np.array(v, dtype=np.float64).reshape(-1)
        alt_arr = np.zeros(q.shape[0]) if alt is None else np.array(alt, dtype=np.float64)
        p = v[:, None] * np.stack((np.cos(psi), np.sin(psi)), axis=1)
        return PlantState(t, q, psi, v, alt_arr.reshape(-1), p)

    @property
    def n(self) -> int:
        return int(self.q.shape[0])


def fw_step(
    state: PlantState,
    heading_cmd: FloatArray,
    speed_cmd: FloatArray,
    alt_cmd: FloatArray,
    limits: AirframeLimits,
    dt: float,
    active: BoolArray | None = None,
) -> PlantState:
    """Eq 12 with constraints 18-19, semi-implicit Euler (spec 1.7), under a simulated inner loop.

    The inner loop is what an autopilot's heading and airspeed holds do: a first-order
    approach to the commanded heading and speed, saturated by the turn-rate limit
    omega_lim(v) and the along-track acceleration limit. `active=False` rows are frozen
    (not yet flying, or crashed).
    """
    return fw_steps(state, heading_cmd, speed_cmd, alt_cmd, limits, dt, 1, active)


def fw_steps(
    state: PlantState,
    heading_cmd: FloatArray,
    speed_cmd: FloatArray,
    alt_cmd: FloatArray,
    limits: AirframeLimits,
    dt: float,
    steps: int,
    active: BoolArray | None = None,
) -> PlantState:
    """`steps` calls of `fw_step` under the same commands, bit for bit, in one call.

    Per-call overhead dominates at small N (a numpy call costs about 1 us): the commands
    are converted once, np.clip is spelled np.minimum(np.maximum(...)) (the same values,
    a third of the cost) and frozen rows are restored once at the end (rows do not
    interact, and a frozen row keeps its start values at every step).
    """
    if not dt > 0.0:
        raise ValueError(f"fw_step: dt must be > 0, got {dt!r}")
    if steps < 1:
        raise ValueError(f"fw_steps: steps must be >= 1, got {steps!r}")
    mn, mx = np.minimum, np.maximum
    n = state.n
    v_min, v_max = limits.v_min_m_s, limits.v_max_m_s
    w_max, r_min, n_max = limits.w_max_rad_s, limits.r_min_m, limits.n_max_m_s2
    two_pi = 2.0 * np.pi
    # rows: heading / speed / altitude channel, so each step's three first-order loops
    # (error / tau, clipped to the channel's rate limits) are one numpy call each
    x = np.empty((3, n))
    x[0], x[1], x[2] = state.psi, state.v, state.alt
    cmd = np.empty((3, n))
    cmd[0] = np.asarray(heading_cmd, dtype=np.float64)
    cmd[1] = mn(mx(np.asarray(speed_cmd, dtype=np.float64), v_min), v_max)
    cmd[2] = np.asarray(alt_cmd, dtype=np.float64)
    tau = np.array(
        [
            [max(limits.tau_heading_s, dt)],
            [max(limits.tau_speed_s, dt)],
            [max(limits.tau_alt_s, dt)],
        ]
    )
    hi = np.empty((3, n))
    lo = np.empty((3, n))
    hi[1], lo[1] = limits.a_t_max_m_s2, -limits.a_t_max_m_s2
    hi[2], lo[2] = limits.climb_max_m_s, -limits.climb_max_m_s
    t, q, p = state.t, state.q, state.p
    for _ in range(steps):
        err = cmd - x
        turn = err[0]  # wrap(x) = pi - mod(pi - x, 2 pi), as `wrap`, in place
        np.subtract(np.pi, turn, out=turn)
        np.mod(turn, two_pi, out=turn)
        np.subtract(np.pi, turn, out=turn)
        v_safe = mx(x[1], 1e-9)  # AirframeLimits.turn_rate_limit, inline
        w_lim = mn(mn(w_max, v_safe / r_min), n_max / v_safe)
        hi[0] = w_lim
        np.negative(w_lim, out=lo[0])
        rate = err / tau  # omega, along-track acceleration, climb rate
        np.maximum(rate, lo, out=rate)
        np.minimum(rate, hi, out=rate)
        x = x + rate * dt
        v = x[1]
        np.maximum(v, v_min, out=v)
        np.minimum(v, v_max, out=v)
        psi = x[0]
        np.subtract(np.pi, psi, out=psi)
        np.mod(psi, two_pi, out=psi)
        np.subtract(np.pi, psi, out=psi)
        p = np.empty((n, 2))
        np.multiply(v, np.cos(psi), out=p[:, 0])
        np.multiply(v, np.sin(psi), out=p[:, 1])
        q = q + p * dt
        t = t + dt
    psi, v, alt = x[0], x[1], x[2]
    if active is not None and not np.all(active):
        keep = ~np.asarray(active, dtype=bool)
        q[keep], psi[keep], v[keep], alt[keep] = (
            state.q[keep],
            state.psi[keep],
            state.v[keep],
            state.alt[keep],
        )
        p[keep] = state.p[keep]
    return PlantState(t, q, psi, v, alt, p)


def di_step(
    state: PlantState,
    accel_cmd: FloatArray,
    limits: AirframeLimits,
    dt: float,
    active: BoolArray | None = None,
) -> PlantState:
    """Eq 17, the double integrator: p += sat_{a_DI}(u) dt, |p| <= v_max, q += p dt (spec 1.7)."""
    if not dt > 0.0:
        raise ValueError(f"di_step: dt must be > 0, got {dt!r}")
    u = np.asarray(accel_cmd, dtype=np.float64).reshape(-1, 2)
    norm = np.sqrt(np.sum(u * u, axis=1))
    u = u * np.minimum(1.0, limits.a_di_m_s2 / np.maximum(norm, 1e-12))[:, None]
    p = state.p + u * dt
    speed = np.sqrt(np.sum(p * p, axis=1))
    p = p * np.minimum(1.0, limits.v_max_m_s / np.maximum(speed, 1e-12))[:, None]
    if active is not None and not np.all(active):
        p[~np.asarray(active, dtype=bool)] = 0.0
    q = state.q + p * dt
    speed = np.sqrt(np.sum(p * p, axis=1))
    moving = speed > 1e-9
    psi = np.where(moving, np.arctan2(p[:, 1], p[:, 0]), state.psi)
    return replace(state, t=state.t + dt, q=q, p=p, v=speed, psi=psi)


@dataclass(frozen=True, slots=True)
class ObstacleField:
    """Static disc obstacles: centres (M, 2) m and physical radii (M,) m."""

    centre: FloatArray
    radius: FloatArray

    @staticmethod
    def empty() -> ObstacleField:
        return ObstacleField(np.zeros((0, 2)), np.zeros(0))


@dataclass(frozen=True, slots=True)
class Contacts:
    """Contacts at one instant: aircraft-obstacle pairs (i, o) and aircraft pairs (i, j), i < j."""

    obstacle: NDArray[np.intp]  # (K, 2)
    aircraft: NDArray[np.intp]  # (L, 2)


_TRIU: dict[int, tuple[NDArray[np.intp], NDArray[np.intp]]] = {}


def _triu(n: int) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """np.triu_indices(n, k=1), cached by n (contacts runs every physics step)."""
    iu = _TRIU.get(n)
    if iu is None:
        a, b = np.triu_indices(n, k=1)
        iu = _TRIU[n] = (a.astype(np.intp), b.astype(np.intp))
        if len(_TRIU) > 64:  # fleets change size rarely; keep the cache small
            _TRIU.pop(next(iter(_TRIU)))
    return iu


def contacts(q: FloatArray, obstacles: ObstacleField, aircraft_contact_m: float) -> Contacts:
    """Collisions of eqs 21-22 in their operational form (spec section 2): z < r_o, s < d_coll."""
    q = np.asarray(q, dtype=np.float64)
    if obstacles.radius.size:
        d = q[:, None, :] - obstacles.centre[None, :, :]
        dx, dy = d[..., 0], d[..., 1]
        z2 = dx * dx + dy * dy
        hit_o = np.argwhere(z2 < obstacles.radius * obstacles.radius)
    else:
        hit_o = np.zeros((0, 2), dtype=np.intp)
    if q.shape[0] > 1:
        iu0, iu1 = _triu(q.shape[0])
        dq = q[iu0] - q[iu1]
        sx, sy = dq[:, 0], dq[:, 1]
        close = _nz(sx * sx + sy * sy < aircraft_contact_m**2)
        hit_a = np.empty((close.shape[0], 2), dtype=np.intp)
        hit_a[:, 0] = iu0[close]
        hit_a[:, 1] = iu1[close]
    else:
        hit_a = np.zeros((0, 2), dtype=np.intp)
    return Contacts(hit_o.astype(np.intp, copy=False), hit_a)


def _nz(mask: BoolArray) -> NDArray[np.intp]:
    return np.nonzero(mask)[0]
