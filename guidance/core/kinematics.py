"""The fixed-wing model and its constraints: H_i, n_i = H_i^-1 u_i, eqs 12-19, and the Setpoint.

How a setpoint reproduces the spec's FW integration (spec 1.7). The spec integrates
v += n_v dt, psi += n_psi dt. Over MAVLink (and in `vehicle_sim.world.fw_step`) the law can
only command a heading and a speed, which the autopilot's inner loop approaches first-order
with time constant tau, rate-limited by omega_lim(v). If the setpoint is held for one control
period T, a first-order loop closes the fraction (1 - r) of the commanded step, where
r = exp(-T/tau) (continuous) or (1 - dt/tau)^(T/dt) (the simulator's Euler loop of step dt).
Commanding heading = psi + n_psi * T / (1 - r) therefore makes the heading change over the
period equal n_psi * T, as the spec's integration does; likewise for speed. Within the
period the turn rate is front-loaded (not constant). Where the inner loop saturates, the
linear step falls short, and at omega_lim no later tick can make it up: `TurnLead` inverts
the saturated heading loop. The law flies it where it relies on the full rate, E5's pursuit
of a slot (formation_law.fw_command); every other heading, and the speed, keep the linear
step.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from guidance.core.params import Limits

FloatArray = NDArray[np.float64]


def wrap(angle: FloatArray) -> FloatArray:
    """Map angles to (-pi, pi] (spec section 0)."""
    return np.asarray(np.pi - np.mod(np.pi - angle, 2.0 * np.pi), dtype=np.float64)


def wrap_float(angle: float) -> float:
    """`wrap` of one Python float, bit for bit (Python's float % is numpy's floor-mod)."""
    return math.pi - ((math.pi - angle) % (2.0 * math.pi))


def velocity(psi: FloatArray, v: FloatArray) -> FloatArray:
    """Eq 13: p = v (cos psi, sin psi)."""
    return np.stack((v * np.cos(psi), v * np.sin(psi)), axis=-1)


def predict_on_arc(
    q: FloatArray,
    psi: FloatArray,
    v: FloatArray,
    rate: FloatArray,
    age_s: FloatArray | float,
    toward: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray]:
    """q, psi of a sample predicted age_s ahead along its arc of constant course rate, not
    past the heading `toward` (the setpoint last sent, where the inner loop stops turning;
    NaN: none): the service's prediction of a sample's age plus the round trip, and the
    offline model of it (guidance.simulate, obs_delay_ticks). age_s per aircraft or one.
    Across 0.1-0.2 s of latency the bare arc of an aircraft reversing its turn was 40-70 deg
    off, and the law's answer made it reverse again (S1 over lossy links)."""
    dchi = rate * age_s
    if toward is not None:
        has = np.isfinite(toward)
        err = np.angle(np.exp(1j * (np.where(has, toward, psi) - psi)))
        held = np.minimum(np.maximum(dchi, np.minimum(err, 0.0)), np.maximum(err, 0.0))
        dchi = np.where(has, held, dchi)
        rate = np.where(np.asarray(age_s) > 0.0, dchi / np.maximum(age_s, 1e-12), rate)
    small = np.abs(dchi) < 1e-6
    safe = np.where(small, 1.0, rate)
    c, s = np.cos(psi), np.sin(psi)
    dx = np.where(small, v * c * age_s, v / safe * (np.sin(psi + dchi) - s))
    dy = np.where(small, v * s * age_s, -v / safe * (np.cos(psi + dchi) - c))
    return q + np.stack((dx, dy), axis=1), np.angle(np.exp(1j * (psi + dchi)))


def predict_through_setpoints(
    q: FloatArray,
    psi: FloatArray,
    v: FloatArray,
    age_s: FloatArray,
    effect_s: FloatArray,
    heading: FloatArray,
    speed: FloatArray,
    limits: Limits,
    dt_s: float,
) -> tuple[FloatArray, FloatArray, FloatArray, NDArray[np.bool_]]:
    """q, psi, v of each sample predicted age_s ahead by flying eq 12 under the inner loop
    through the setpoints sent since: the service's prediction of a sample's age plus the
    round trip, and the offline model of it (guidance.simulate, obs_delay_ticks).

    effect_s (K,), ascending: when each setpoint sent took effect, relative to the moment
    predicted to (<= 0); between two, an aircraft flies the older (an autopilot holds the
    last setpoint it received). heading / speed (K, N): what each asked of each aircraft;
    NaN: that aircraft was not under the law's setpoints then (loitering, handed back).
    The inner loop is the one the law's setpoint lead assumes (module docstring): a
    first-order approach of time constant tau (limits.tau_heading_s / tau_speed_s),
    rate-limited by omega_lim(v) (eq 18) and by a_t,max, in semi-implicit Euler steps of at
    most dt_s, as vehicle_sim.world.fw_steps.
    covered[i] is False where a setpoint is not known for all of row i's age; those rows are
    returned as given, for the caller to predict otherwise (a row of age 0 is covered).

    Why not the arc of the sample's course rate (predict_on_arc): from two control ticks of
    age the setpoints flown since the sample are no longer the one it was turning toward,
    and the arc's error put the slot capture into a 3-tick limit cycle (S1 offline with two
    ticks of age: late in 83-200 of 200 seeded flights on the arc, in none through these).
    """
    n = psi.shape[0]
    age = np.maximum(np.asarray(age_s, dtype=np.float64).reshape(n), 0.0)
    eff = np.asarray(effect_s, dtype=np.float64).reshape(-1)
    k_n = eff.shape[0]
    q_out, psi_out, v_out = q.copy(), psi.copy(), v.copy()
    moving = age > 0.0
    if k_n == 0 or not moving.any():
        return q_out, psi_out, v_out, ~moving  # (a sample of age 0 needs no prediction)
    if not dt_s > 0.0:
        raise ValueError(f"predict_through_setpoints: dt_s must be > 0, got {dt_s!r}")
    hdg = np.asarray(heading, dtype=np.float64).reshape(k_n, n)
    spd = np.asarray(speed, dtype=np.float64).reshape(k_n, n)
    # every row takes the same number of steps, each of its own length (age / steps <= dt)
    steps = max(1, math.ceil(float(age.max()) / dt_s - 1e-9))
    h = age / steps
    # the setpoint in force at the start of every step, all steps at once; one taking
    # effect within 1 us of a step's start counts from that step (the offline times are
    # multiples of the control period, up to rounding)
    t = -age[None, :] + np.arange(steps)[:, None] * h[None, :]
    j = np.searchsorted(eff, t + 1e-6, side="right") - 1
    rows = np.arange(n)[None, :]
    cmd_h = np.where(j >= 0, hdg[np.maximum(j, 0), rows], np.nan)
    cmd_v = np.where(j >= 0, spd[np.maximum(j, 0), rows], np.nan)
    covered = (np.isfinite(cmd_h).all(axis=0) & np.isfinite(cmd_v).all(axis=0)) | ~moving
    go = covered & moving
    if not go.any():
        return q_out, psi_out, v_out, covered
    cmd_h, hg = cmd_h[:, go], h[go]
    cmd_v = np.minimum(np.maximum(cmd_v[:, go], limits.v_min_m_s), limits.v_max_m_s)
    inv_tau_h = 1.0 / np.maximum(limits.tau_heading_s, hg)
    inv_tau_v = 1.0 / np.maximum(limits.tau_speed_s, hg)
    v_min, v_max, a_max = limits.v_min_m_s, limits.v_max_m_s, limits.a_t_max_m_s2
    w_max, r_min, n_max = limits.w_max_rad_s, limits.r_min_m, limits.n_max_m_s2
    x_q, x_psi, x_v = q[go].copy(), psi[go].copy(), v[go].copy()
    for k in range(steps):
        err = wrap(cmd_h[k] - x_psi)
        v_safe = np.maximum(x_v, 1e-9)
        w_lim = np.minimum(np.minimum(w_max, v_safe / r_min), n_max / v_safe)
        rate = np.minimum(np.maximum(err * inv_tau_h, -w_lim), w_lim)
        acc = np.minimum(np.maximum((cmd_v[k] - x_v) * inv_tau_v, -a_max), a_max)
        x_psi = wrap(x_psi + rate * hg)
        x_v = np.minimum(np.maximum(x_v + acc * hg, v_min), v_max)
        x_q = x_q + velocity(x_psi, x_v) * hg[:, None]
    q_out[go], psi_out[go], v_out[go] = x_q, x_psi, x_v
    return q_out, psi_out, v_out, covered


def predict_sample(
    q: FloatArray,
    psi: FloatArray,
    v: FloatArray,
    rate: FloatArray,
    age_s: FloatArray,
    effect_s: FloatArray,
    heading: FloatArray,
    speed: FloatArray,
    limits: Limits,
    dt_s: float,
    toward: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """q, psi, v of each sample predicted age_s ahead: through the setpoints sent since it
    (predict_through_setpoints) where they are all known; elsewhere (the first ticks, an
    aircraft just back under the law) on the arc of its course rate, not past the heading
    `toward` last sent (predict_on_arc), its speed as sampled."""
    q_p, psi_p, v_p, known = predict_through_setpoints(
        q, psi, v, age_s, effect_s, heading, speed, limits, dt_s
    )
    if not known.all():
        arc = ~known
        age = np.asarray(age_s, dtype=np.float64).reshape(psi.shape[0])
        q_p[arc], psi_p[arc] = predict_on_arc(
            q[arc], psi[arc], v[arc], rate[arc], age[arc], None if toward is None else toward[arc]
        )
    return q_p, psi_p, v_p


def h_matrix(psi: FloatArray, v: FloatArray) -> FloatArray:
    """Eqs 14-15: H = [[cos psi, -v sin psi], [sin psi, v cos psi]], shape (N, 2, 2)."""
    c, s = np.cos(psi), np.sin(psi)
    return np.stack((np.stack((c, -v * s), axis=-1), np.stack((s, v * c), axis=-1)), axis=-2)


def h_inverse(psi: FloatArray, v: FloatArray) -> FloatArray:
    """Eq 16: H^-1 = [[cos psi, sin psi], [-sin psi / v, cos psi / v]] (det H = v)."""
    v = np.asarray(v, dtype=np.float64)
    if (~np.isfinite(v)).any() or (v <= 0.0).any():
        raise ValueError("h_inverse: H is singular unless every speed v > 0 (det H = v)")
    c, s = np.cos(psi), np.sin(psi)
    return np.stack((np.stack((c, s), axis=-1), np.stack((-s / v, c / v), axis=-1)), axis=-2)


def accel_to_overload(
    u: FloatArray, psi: FloatArray, v: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Eq 16: n_v = u . (cos psi, sin psi), n_psi = (-u_x sin psi + u_y cos psi) / v (D21)."""
    v = np.asarray(v, dtype=np.float64)
    if (~np.isfinite(v)).any() or (v <= 0.0).any():
        raise ValueError("accel_to_overload: every speed v must be finite and > 0 (det H = v)")
    if not (np.isfinite(u)).all():
        raise ValueError("accel_to_overload: u must be finite")
    c, s = np.cos(psi), np.sin(psi)
    n_v = u[:, 0] * c + u[:, 1] * s
    n_psi = (-u[:, 0] * s + u[:, 1] * c) / v
    return n_v, n_psi


def turn_rate_limit(v: FloatArray, limits: Limits) -> FloatArray:
    """Eqs 18-19 (D21): omega_lim(v) = min(w_max, v / R_min, n_max / v)."""
    v_safe = np.maximum(v, 1e-9)
    return np.minimum(
        np.minimum(limits.w_max_rad_s, v_safe / limits.r_min_m), limits.n_max_m_s2 / v_safe
    )


def min_turn_radius(v: FloatArray | float, n_max_m_s2: float) -> FloatArray:
    """Eq 19: R_min = v^2 / n_max."""
    return np.asarray(np.asarray(v, dtype=np.float64) ** 2 / n_max_m_s2, dtype=np.float64)


def saturate(
    n_v: FloatArray,
    n_psi: FloatArray,
    v: FloatArray,
    limits: Limits,
    w_lim: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray]:
    """Eq 18: |n_v| <= a_t,max, |n_psi| <= omega_lim(v) (v_min <= v <= v_max: the speed clip).

    `w_lim` = turn_rate_limit(v) when the caller has it already.
    """
    n_v = np.minimum(np.maximum(n_v, -limits.a_t_max_m_s2), limits.a_t_max_m_s2)
    w = turn_rate_limit(v, limits) if w_lim is None else w_lim
    return n_v, np.minimum(np.maximum(n_psi, -w), w)


def fw_derivative(
    psi: FloatArray, v: FloatArray, n_v: FloatArray, n_psi: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Eq 12: (x', y') = v (cos psi, sin psi), v' = n_v, psi' = n_psi."""
    return velocity(psi, v), n_v, n_psi


def fw_euler_step(
    q: FloatArray,
    psi: FloatArray,
    v: FloatArray,
    n_v: FloatArray,
    n_psi: FloatArray,
    limits: Limits,
    dt: float,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Spec 1.7 FW step: v <- clip(v + n_v dt), psi <- wrap(psi + n_psi dt), q += v e(psi) dt."""
    v_new = np.minimum(np.maximum(v + n_v * dt, limits.v_min_m_s), limits.v_max_m_s)
    psi_new = wrap(psi + n_psi * dt)
    return q + velocity(psi_new, v_new) * dt, psi_new, v_new


def inner_loop_gain(control_dt_s: float, tau_s: float, inner_dt_s: float | None = None) -> float:
    """Fraction of a held step a first-order inner loop closes in one control period."""
    if not (control_dt_s > 0.0 and tau_s > 0.0):
        raise ValueError(
            f"inner_loop_gain: need control_dt > 0 and tau > 0, got {control_dt_s}, {tau_s}"
        )
    if inner_dt_s is None:
        return 1.0 - math.exp(-control_dt_s / tau_s)
    if not inner_dt_s > 0.0:
        raise ValueError(f"inner_loop_gain: inner_dt_s must be > 0, got {inner_dt_s}")
    steps = max(1, round(control_dt_s / inner_dt_s))
    factor = 1.0 - min(1.0, inner_dt_s / tau_s)
    return 1.0 - factor**steps


@dataclass(frozen=True, slots=True)
class TurnLead:
    """The heading step that makes a rate-limited first-order loop turn n_psi T in one period.

    Eq 16's n_psi flown through the inner loop (module docstring). Below the loop's
    saturation the step is n_psi T / gain (`lead_s`). Above it the loop turns at omega_lim
    for part of the period and first-order after, so the linear step falls short: at
    |n_psi| = omega_lim by 8 % (105 deg/s flown of 115 at 1 m/s, T = 0.05 s, tau = 0.05 s,
    a 0.54 m circle for a 0.5 m one), and the next tick cannot make it up. ArduPlane's
    S6 flight then orbited its slot at 0.52-0.57 m, never within r_goal = 0.5 m (D22's
    reach test assumed the full rate). Above saturation the step is therefore the inverse
    of the loop's turn, piecewise linear between `knees`: with k of the m inner steps
    saturated (step dt, f = 1 - dt/tau, A_k = 1 - f^(m-k)) the loop turns
    k w dt + (e - k w dt) A_k for a step e, and e = w (tau + T - dt) turns the full w T.
    Exact for the simulator's Euler loop at constant speed; for a continuous loop
    (inner_dt None) m = 64 steps of decay exp(-dt/tau), exact at the knees.
    """

    lead_s: float  # T / gain: the linear regime, as setpoint_from_overload
    period_s: float  # T
    knees: tuple[float, ...]  # the largest |n_psi| T / w flown with k inner steps saturated
    sat_s: tuple[float, ...]  # k dt, k = 0..m-1
    inv_a: tuple[float, ...]  # 1 / A_k (k = 0 is never used: k >= 1 above the first knee)
    # the three tuples as arrays, for `steps` (not compared: == of arrays is not a bool)
    _arrays: tuple[FloatArray, FloatArray, FloatArray] = field(compare=False, repr=False)

    @classmethod
    def build(cls, control_dt_s: float, tau_s: float, inner_dt_s: float | None = None) -> TurnLead:
        """For control period T, loop time constant tau and the loop's step (None: continuous)."""
        gain = inner_loop_gain(control_dt_s, tau_s, inner_dt_s)
        if inner_dt_s is None:
            m = 64
            dt = control_dt_s / m
            tau, f = tau_s, math.exp(-dt / tau_s)
        else:
            m = max(1, round(control_dt_s / inner_dt_s))
            dt = inner_dt_s
            tau = max(tau_s, dt)  # the simulator's loop (vehicle_sim.world.fw_steps)
            f = 1.0 - min(1.0, dt / tau)
        a = [1.0 - f ** (m - k) for k in range(m)]
        knees = tuple(k * dt + tau * a[k] for k in range(m))
        sat_s = tuple(k * dt for k in range(m))
        inv_a = tuple(1.0 / x if x > 0.0 else math.inf for x in a)
        arrays = (np.array(knees), np.array(sat_s), np.array(inv_a))
        return cls(control_dt_s / gain, control_dt_s, knees, sat_s, inv_a, arrays)

    def steps(self, n_psi: FloatArray, w_lim: FloatArray) -> FloatArray:
        """heading - psi for turn rates n_psi (|n_psi| <= w_lim, eq 18), per aircraft."""
        step = n_psi * self.lead_s
        d = np.abs(n_psi) * (self.period_s / w_lim)
        sat = d > self.knees[0]
        if not np.count_nonzero(sat):
            return step
        knees, sat_s, inv_a = self._arrays
        ds = d[sat]
        k = np.minimum(np.searchsorted(knees, ds), knees.shape[0] - 1)
        ks = sat_s[k]
        e = w_lim[sat] * (ks + (ds - ks) * inv_a[k])
        step[sat] = np.copysign(e, n_psi[sat])
        return step

    def step(self, n_psi: float, w_lim: float) -> float:
        """`steps` for one aircraft in plain floats, bit for bit."""
        d = abs(n_psi) * (self.period_s / w_lim)
        if not d > self.knees[0]:
            return n_psi * self.lead_s
        k = min(bisect.bisect_left(self.knees, d), len(self.knees) - 1)
        ks = self.sat_s[k]
        return math.copysign(w_lim * (ks + (d - ks) * self.inv_a[k]), n_psi)


@dataclass(frozen=True, slots=True)
class Setpoint:
    """What each aircraft is commanded: heading (ENU, CCW from east), airspeed, altitude."""

    heading_rad: FloatArray  # (N,)
    speed_m_s: FloatArray  # (N,)
    altitude_m: FloatArray  # (N,)


def setpoint_from_overload(
    psi: FloatArray,
    v: FloatArray,
    n_v: FloatArray,
    n_psi: FloatArray,
    limits: Limits,
    altitude_m: float,
    control_dt_s: float,
    heading_gain: float,
    speed_gain: float,
) -> Setpoint:
    """Eqs 16-18 as a setpoint: heading = psi + n_psi T / gain, speed = v + n_v T / gain."""
    heading = wrap(psi + n_psi * (control_dt_s / heading_gain))
    speed = np.minimum(
        np.maximum(v + n_v * (control_dt_s / speed_gain), limits.v_min_m_s), limits.v_max_m_s
    )
    return Setpoint(heading, speed, np.full(psi.shape[0], float(altitude_m)))
