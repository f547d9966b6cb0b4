"""Eqs 12-19: H, n = H^-1 u, the constraints, the setpoint lead, FW = DI without saturation."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from guidance.core import kinematics as km
from guidance.core.formation_law import consensus_term, navigation_term
from guidance.core.params import G0, LawParams, Limits
from vehicle_sim.world import AirframeLimits, PlantState, fw_step, fw_steps

LIM = Limits()
A_PAPER = np.array(
    [[0, 1, 1, 1, 1], [0, 0, 0, 0, 1], [0, 1, 0, 0, 1], [0, 0, 0, 0, 1], [0, 0, 0, 0, 0]], float
)
EPS = np.array([[-1.5, 1.5], [-1.5, -1.5], [-3, 1.5], [-3, -1.5], [0, 0]])


@settings(max_examples=50, deadline=None)
@given(st.floats(-math.pi, math.pi), st.floats(0.1, 10.0))
def test_h_times_h_inverse_is_identity(psi, v) -> None:
    h = km.h_matrix(np.array([psi]), np.array([v]))
    hi = km.h_inverse(np.array([psi]), np.array([v]))
    assert np.allclose(h[0] @ hi[0], np.eye(2), atol=1e-12)
    assert np.linalg.det(h[0]) == pytest.approx(v)


def test_overload_is_h_inverse_times_u() -> None:
    rng = np.random.default_rng(1)
    u = rng.normal(size=(6, 2))
    psi = rng.uniform(-3, 3, size=6)
    v = rng.uniform(1, 7, size=6)
    n_v, n_psi = km.accel_to_overload(u, psi, v)
    ref = np.einsum("nij,nj->ni", km.h_inverse(psi, v), u)
    assert np.allclose(np.stack((n_v, n_psi), axis=1), ref)


def test_r_min_and_v_max_of_eq_19() -> None:
    assert km.min_turn_radius(2.0, 8.0) == pytest.approx(0.5)
    assert LIM.v_max_m_s == pytest.approx(math.sqrt(0.5 * 10 * G0))
    assert LIM.v_max_m_s == pytest.approx(7.00, abs=0.01)
    assert km.min_turn_radius(LIM.v_max_m_s, LIM.n_max_m_s2) == pytest.approx(LIM.r_min_m)
    # omega_lim binds at v / R_min: 2 rad/s at v_min (spec section 4)
    assert km.turn_rate_limit(np.array([1.0]), LIM)[0] == pytest.approx(2.0)


@settings(max_examples=80, deadline=None)
@given(
    st.floats(-1e4, 1e4), st.floats(-1e4, 1e4), st.floats(-math.pi, math.pi), st.floats(1.0, 7.0)
)
def test_saturation_keeps_every_constraint(ux, uy, psi, v) -> None:
    u = np.array([[ux, uy]])
    n_v, n_psi = km.accel_to_overload(u, np.array([psi]), np.array([v]))
    n_v, n_psi = km.saturate(n_v, n_psi, np.array([v]), LIM)
    assert abs(n_v[0]) <= LIM.a_t_max_m_s2 + 1e-12
    assert abs(n_psi[0]) <= LIM.w_max_rad_s + 1e-12
    assert abs(n_psi[0]) <= v / LIM.r_min_m + 1e-12  # turning radius >= R_min
    assert abs(n_psi[0]) * v <= LIM.n_max_m_s2 + 1e-9  # lateral load <= n_max
    _q, _psi2, v2 = km.fw_euler_step(
        np.zeros((1, 2)), np.array([psi]), np.array([v]), n_v, n_psi, LIM, 0.01
    )
    assert LIM.v_min_m_s <= v2[0] <= LIM.v_max_m_s
    sp = km.setpoint_from_overload(
        np.array([psi]), np.array([v]), n_v, n_psi, LIM, 50.0, 0.05, 0.6, 0.6
    )
    assert LIM.v_min_m_s <= sp.speed_m_s[0] <= LIM.v_max_m_s
    assert -math.pi < sp.heading_rad[0] <= math.pi


def test_setpoint_lead_reproduces_the_spec_integration_through_the_inner_loop() -> None:
    af = AirframeLimits()
    control_dt, dt = 0.05, 0.01
    gain = km.inner_loop_gain(control_dt, af.tau_heading_s, dt)
    assert gain == pytest.approx(1 - 0.8**5)
    psi0, v0 = np.array([0.3]), np.array([5.0])
    n_v, n_psi = np.array([1.0]), np.array([0.5])
    sp = km.setpoint_from_overload(psi0, v0, n_v, n_psi, LIM, 50.0, control_dt, gain, gain)
    state = PlantState.initial(np.zeros((1, 2)), psi0, v0)
    for _ in range(5):
        state = fw_step(state, sp.heading_rad, sp.speed_m_s, sp.altitude_m, af, dt)
    # over one control period the heading and speed change as psi += n_psi T, v += n_v T
    assert state.psi[0] - psi0[0] == pytest.approx(n_psi[0] * control_dt, abs=1e-12)
    assert state.v[0] - v0[0] == pytest.approx(n_v[0] * control_dt, abs=1e-12)


def _law_u(q: np.ndarray, p: np.ndarray, prm: LawParams) -> np.ndarray:
    """Eq 20 without obstacles, static target, constant weights: a smooth u(q, p)."""
    w1 = np.full(5, 1.3)
    goal = np.array([15.0, 15.0])
    q_nav = goal[None, :] + EPS
    return consensus_term(q, p, EPS, A_PAPER, w1, np.ones(5), prm) + navigation_term(
        q, p, q_nav, np.zeros((5, 2)), prm
    )


def test_fw_and_di_agree_without_saturation() -> None:
    # eq 16 makes the FW plant (eq 12 with n = H^-1 u) the DI of eq 17 when nothing saturates;
    # integrate both with RK4 (spec 1.7: optional) and compare the positions.
    prm = replace(LawParams(), c1_gamma=0.2, c2_gamma=0.5)
    q0 = np.array([[-0.5, 2.5], [-2.5, -0.5], [-2.0, 3.0], [-4.0, -2.5], [0.0, 0.0]])
    psi0, v0 = np.full(5, math.pi / 4), np.full(5, 2.5)
    dt, steps = 0.01, 300

    def fw_deriv(x: np.ndarray) -> np.ndarray:
        q, v, psi = x[:, :2], x[:, 2], x[:, 3]
        p = km.velocity(psi, v)
        n_v, n_psi = km.accel_to_overload(_law_u(q, p, prm), psi, v)
        dq, dv, dpsi = km.fw_derivative(psi, v, n_v, n_psi)
        return np.column_stack((dq, dv, dpsi))

    def di_deriv(x: np.ndarray) -> np.ndarray:
        q, p = x[:, :2], x[:, 2:]
        return np.column_stack((p, _law_u(q, p, prm)))

    def rk4(f, x):
        k1 = f(x)
        k2 = f(x + 0.5 * dt * k1)
        k3 = f(x + 0.5 * dt * k2)
        k4 = f(x + dt * k3)
        return x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)

    xf = np.column_stack((q0, v0, psi0))
    xd = np.column_stack((q0, km.velocity(psi0, v0)))
    worst_u, slowest = 0.0, np.inf
    for _ in range(steps):
        xf, xd = rk4(fw_deriv, xf), rk4(di_deriv, xd)
        q, p = xd[:, :2], xd[:, 2:]
        worst_u = max(worst_u, float(np.max(np.abs(_law_u(q, p, prm)))))
        slowest = min(slowest, float(np.min(xf[:, 2])))
    # no saturation was active: |n_v| within a_t, v within limits, turn within omega_lim
    assert worst_u < LIM.a_t_max_m_s2 and slowest > LIM.v_min_m_s
    assert np.max(np.abs(xf[:, :2] - xd[:, :2])) < 1e-6
    assert np.max(np.abs(xd[:, :2] - q0)) > 1.0  # they did fly somewhere


def test_singular_h_raises() -> None:
    with pytest.raises(ValueError, match="v > 0"):
        km.h_inverse(np.array([0.0]), np.array([0.0]))
    with pytest.raises(ValueError, match="speed"):
        km.accel_to_overload(np.zeros((1, 2)), np.zeros(1), np.array([-1.0]))
    with pytest.raises(ValueError, match="finite"):
        km.accel_to_overload(np.array([[np.inf, 0.0]]), np.zeros(1), np.ones(1))
    with pytest.raises(ValueError):
        km.inner_loop_gain(0.0, 0.05)


def test_wrap_maps_to_half_open_interval() -> None:
    a = km.wrap(np.array([math.pi, -math.pi, 3 * math.pi, 0.1]))
    assert a.tolist() == pytest.approx([math.pi, math.pi, math.pi, 0.1])


def test_predict_on_arc_follows_the_turn_up_to_the_heading_last_sent() -> None:
    # three aircraft at the origin heading east at 2 m/s, turning left at 1 rad/s, predicted
    # 0.5 s ahead: on the circle of radius 2 m; the second sent a heading 0.2 rad left (it
    # stops turning there), the third one to its right (its turn reverses: no turn predicted)
    q = np.zeros((3, 2))
    psi, v, rate = np.zeros(3), np.full(3, 2.0), np.ones(3)
    toward = np.array([np.nan, 0.2, -0.3])
    q1, psi1 = km.predict_on_arc(q, psi, v, rate, 0.5, toward)
    assert psi1 == pytest.approx([0.5, 0.2, 0.0])
    assert q1[0] == pytest.approx([2.0 * math.sin(0.5), 2.0 * (1.0 - math.cos(0.5))])
    assert np.hypot(*q1[1]) == pytest.approx(1.0, rel=0.01)  # 1 m flown, along the arc
    assert q1[2] == pytest.approx([1.0, 0.0])  # straight ahead
    # no setpoint: the bare arc, as the first; ages per aircraft (0: where it is)
    q2, psi2 = km.predict_on_arc(q, psi, v, rate, np.array([0.5, 0.0, 0.5]))
    assert psi2 == pytest.approx([0.5, 0.0, 0.5]) and q2[1] == pytest.approx([0.0, 0.0])
    assert q2[2] == pytest.approx(q1[0])


def test_predict_through_setpoints_flies_the_simulated_inner_loop() -> None:
    # five aircraft fly four random setpoints, a control period each, in vehicle_sim's
    # plant; predicted from where they started, through the same four (the oldest in force
    # at the sample), they end where the plant put them
    rng = np.random.default_rng(7)
    n, period, dt = 5, 0.05, 0.01
    af = AirframeLimits()
    start = PlantState.initial(
        rng.normal(0, 3, (n, 2)), rng.uniform(-3, 3, n), rng.uniform(2, 6, n)
    )
    heading, speed = rng.uniform(-3, 3, (4, n)), rng.uniform(1, 7, (4, n))
    truth = start
    for k in range(4):
        truth = fw_steps(truth, heading[k], speed[k], np.zeros(n), af, dt, 5)
    effect = (np.arange(4) - 4) * period
    q, psi, v, covered = km.predict_through_setpoints(
        start.q, start.psi, start.v, np.full(n, 4 * period), effect, heading, speed, LIM, dt,
    )  # fmt: skip
    assert covered.all()
    assert q == pytest.approx(truth.q, abs=1e-9)
    assert np.abs(km.wrap(psi - truth.psi)).max() < 1e-9
    assert v == pytest.approx(truth.v, abs=1e-9)
    # a sample taken later (two periods of age) flies only the setpoints since it
    mid = start
    for k in range(2):
        mid = fw_steps(mid, heading[k], speed[k], np.zeros(n), af, dt, 5)
    q2, _, _, _ = km.predict_through_setpoints(
        mid.q, mid.psi, mid.v, np.full(n, 2 * period), effect, heading, speed, LIM, dt,
    )  # fmt: skip
    assert q2 == pytest.approx(truth.q, abs=1e-9)


def test_predict_through_setpoints_leaves_what_it_cannot_know() -> None:
    # aircraft 0 flies east at 4 m/s on its own heading: a straight line; aircraft 1 was not
    # under the law's setpoints for part of its age (NaN), aircraft 2's sample predates every
    # setpoint known, aircraft 3 is of age 0: those three are returned as given
    q = np.zeros((4, 2))
    psi, v = np.zeros(4), np.full(4, 4.0)
    age = np.array([0.1, 0.1, 0.3, 0.0])
    effect = np.array([-0.2, -0.1, -0.05])
    heading = np.array([[0.0, 0.0, 1.0, 1.0], [0.0, np.nan, 1.0, 1.0], [0.0, 0.0, 1.0, 1.0]])
    speed = np.full((3, 4), 4.0)
    q1, psi1, v1, covered = km.predict_through_setpoints(
        q, psi, v, age, effect, heading, speed, LIM, 0.01
    )
    assert covered.tolist() == [True, False, False, True]
    assert q1[0] == pytest.approx([0.4, 0.0]) and psi1[0] == 0.0 and v1[0] == 4.0
    assert (q1[1:] == 0.0).all() and (psi1[1:] == 0.0).all() and (v1[1:] == 4.0).all()
    # nothing sent at all: nothing covered but the sample of age 0
    _, _, _, none = km.predict_through_setpoints(
        q, psi, v, age, np.empty(0), np.empty((0, 4)), np.empty((0, 4)), LIM, 0.01
    )
    assert none.tolist() == [False, False, False, True]
    with pytest.raises(ValueError, match="dt_s"):
        km.predict_through_setpoints(q, psi, v, age, effect, heading, speed, LIM, 0.0)


def test_predict_through_setpoints_turns_at_the_rate_limit() -> None:
    # a reversal asked of an aircraft at 2 m/s with R_min 1 m: it turns at 2 rad/s (eq 18),
    # not at err / tau, and keeps its speed
    lim = replace(LIM, r_min_m=1.0, w_max_rad_s=5.0)
    _, psi, v, _ = km.predict_through_setpoints(
        np.zeros((1, 2)), np.zeros(1), np.full(1, 2.0), np.full(1, 0.2), np.array([-0.2]),
        np.full((1, 1), 3.0), np.full((1, 1), 2.0), lim, 0.01,
    )  # fmt: skip
    assert psi[0] == pytest.approx(0.4) and v[0] == pytest.approx(2.0)


@pytest.mark.parametrize(("tau", "dt"), [(0.05, 0.01), (0.02, 0.01), (0.05, 0.05), (0.05, 0.025)])
@pytest.mark.parametrize("v", [1.0, 3.0, 6.5])
def test_turn_lead_flies_the_requested_turn_up_to_the_limit(
    tau: float, dt: float, v: float
) -> None:
    # through vehicle_sim's inner loop (first-order, tau, saturated at omega_lim(v)) over one
    # control period the heading turns n_psi T, as the spec's integration does, at any
    # fraction of the limit; the linear step n_psi T / gain falls short above about 2/3 of
    # it, and 8 % short at the limit for the bundled airframe at 1 m/s
    T = 0.05
    af = replace(AirframeLimits(), tau_heading_s=tau, tau_speed_s=tau)
    lim = replace(LIM, tau_heading_s=tau, tau_speed_s=tau)
    turn = km.TurnLead.build(T, tau, dt)
    w = km.turn_rate_limit(np.array([v]), lim)
    for frac in (-1.0, -0.8, 0.3, 0.6, 0.7, 0.85, 0.95, 1.0):
        n_psi = w * frac
        step = turn.steps(n_psi, w)
        assert turn.step(float(n_psi[0]), float(w[0])) == step[0]  # the float path, bit for bit
        state = PlantState.initial(np.zeros((1, 2)), np.array([0.3]), np.array([v]))
        state = fw_steps(state, state.psi + step, state.v, state.alt, af, dt, round(T / dt))
        assert state.psi[0] - 0.3 == pytest.approx(n_psi[0] * T, rel=1e-9, abs=1e-12)


def test_the_linear_step_flies_the_full_rate_8_per_cent_short() -> None:
    # why TurnLead exists: n_psi T / gain at n_psi = omega_lim (1 m/s, the bundled airframe)
    # turns 0.919 of omega_lim T per period, a 0.544 m circle where R_min = r_goal = 0.5 m
    turn = km.TurnLead.build(0.05, 0.05, 0.01)
    w = km.turn_rate_limit(np.array([1.0]), LIM)
    state = PlantState.initial(np.zeros((1, 2)), np.array([0.3]), np.array([1.0]))
    state = fw_steps(
        state, state.psi + w * turn.lead_s, state.v, state.alt, AirframeLimits(), 0.01, 5
    )
    assert (state.psi[0] - 0.3) / (w[0] * 0.05) == pytest.approx(0.919, abs=0.002)


def test_turn_lead_of_a_continuous_loop_is_within_a_per_cent_of_it() -> None:
    # inner_dt None: the loop is continuous (here a 1000-step Euler loop); the step is exact
    # at its knees and linear between them
    T, tau = 0.05, 0.05
    turn = km.TurnLead.build(T, tau)
    af = AirframeLimits()
    w = km.turn_rate_limit(np.array([1.0]), LIM)
    for frac in (0.5, 0.7, 0.8, 0.9, 1.0):
        state = PlantState.initial(np.zeros((1, 2)), np.array([0.0]), np.array([1.0]))
        state = fw_steps(state, turn.steps(w * frac, w), state.v, state.alt, af, T / 1000, 1000)
        assert state.psi[0] == pytest.approx(w[0] * frac * T, rel=0.01)
    assert turn.steps(w * 0.5, w)[0] == w[0] * 0.5 * turn.lead_s  # below the knee: linear


def test_turn_lead_is_the_linear_step_below_saturation_and_odd() -> None:
    turn = km.TurnLead.build(0.05, 0.05, 0.01)
    w = np.full(4, 2.0)
    n_psi = np.array([0.0, 0.5, -0.5, 1.2])  # below the first knee: |n_psi| T / w <= tau gain
    assert np.array_equal(turn.steps(n_psi, w), n_psi * turn.lead_s)
    hi = np.array([1.9, -1.9, 2.0, -2.0])
    assert np.array_equal(turn.steps(hi, w), -turn.steps(-hi, w))
    # the full rate needs the loop saturated all period: e = w (tau + T - dt)
    assert turn.steps(np.array([2.0]), np.array([2.0]))[0] == pytest.approx(2.0 * 0.09)
