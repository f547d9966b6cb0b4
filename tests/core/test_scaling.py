"""Dimensional scaling (guidance/core/scaling.py): a scaled law is the same law, scaled.

With L and T powers of two every multiplication by a scale factor is exact in binary floating
point, so the scaled flight must equal the paper-scale flight times the factors bit for bit,
not only approximately: a parameter given the wrong dimension (or a constant in the code that
carries a unit and is not scaled) changes some decision and breaks the equality.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from guidance.core.formation_law import GuidanceLaw
from guidance.core.params import LawParams, Limits
from guidance.core.scaling import DIMENSIONS, scale_params
from guidance.core.scenario import Formation, Obstacles, Scenario, StartState
from guidance.mission import load_mission
from guidance.simulate import make_law, simulate
from guidance.trajectory import Trajectory

MISSIONS = Path(__file__).resolve().parents[2] / "missions"


def test_every_field_has_a_dimension_and_no_stale_entry() -> None:
    names = {f.name for f in dataclasses.fields(LawParams)}
    assert set(DIMENSIONS) == names


def test_scale_of_one_is_the_identity_and_powers_compose() -> None:
    p = LawParams()
    one = scale_params(p, 1.0, 1.0)
    assert dataclasses.replace(one, extra={}) == p
    twice = scale_params(scale_params(p, 2.0, 4.0), 4.0, 0.5)
    assert twice == scale_params(p, 8.0, 2.0)
    assert twice.rho0_m == 8.0 * p.rho0_m and twice.v_ref_m_s == 4.0 * p.v_ref_m_s
    assert twice.delta == p.delta / 8.0 and twice.c1_gamma == p.c1_gamma / 4.0
    assert twice.b0_bar == p.b0_bar * 16.0 and twice.extra["e1_hold_s"] == 2.0


def test_bad_scales_and_unknown_extra_keys_are_refused() -> None:
    with pytest.raises(ValueError, match="scale"):
        scale_params(LawParams(), 0.0, 1.0)
    with pytest.raises(ValueError, match="scale"):
        scale_params(LawParams(), 1.0, float("nan"))
    with pytest.raises(ValueError, match="mystery"):
        scale_params(LawParams(extra={"mystery": 1.0}), 2.0, 1.0)


def _scaled_scenario(sc: Scenario, length: float, time: float) -> Scenario:
    f = sc.formation
    lim = sc.limits
    return dataclasses.replace(
        sc,
        formation=Formation(f.adjacency, f.eps * length, f.leader, f.target * length),
        obstacles=Obstacles(sc.obstacles.centre * length, sc.obstacles.radius * length),
        start=StartState(sc.start.q * length, sc.start.psi, sc.start.v * length / time),
        params=scale_params(sc.params, length, time),
        limits=Limits(
            r_min_m=lim.r_min_m * length,
            n_max_m_s2=lim.n_max_m_s2 * length / time**2,
            v_min_m_s=lim.v_min_m_s * length / time,
            v_max_m_s=lim.v_max_m_s * length / time,
            w_max_rad_s=lim.w_max_rad_s / time,
            a_t_max_m_s2=lim.a_t_max_m_s2 * length / time**2,
            a_di_m_s2=lim.a_di_m_s2 * length / time**2,
        ),
        control_rate_hz=sc.control_rate_hz / time,
        physics_dt_s=sc.physics_dt_s * time,
        duration_s=sc.duration_s * time,
    )


@pytest.mark.parametrize("mission", ["paper-fig8-obstacles", "paper-fig13-multi-obstacle"])
def test_length_scaled_flight_is_the_same_flight_bit_for_bit(mission: str) -> None:
    sc = load_mission(MISSIONS / f"{mission}.yaml").to_scenario()
    base = simulate(sc)
    big = simulate(_scaled_scenario(sc, 64.0, 1.0))
    assert np.array_equal(big.q, base.q * 64.0)
    assert np.array_equal(big.psi, base.psi)
    assert np.array_equal(big.heading_cmd, base.heading_cmd, equal_nan=True)
    assert [(e.t, e.kind) for e in big.events] == [(e.t, e.kind) for e in base.events]


def _replay(
    law: GuidanceLaw, traj: Trajectory, obstacles: Obstacles, time: float
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """The law's commands on a recorded trajectory's states, with times x `time`."""
    headings, speeds = [], []
    state = law.initial_state(traj.q[0], float(traj.t[0]) * time)
    for k in range(traj.t.shape[0]):
        t = float(traj.t[k]) * time
        state, out = law.tick(state, traj.q[k], traj.psi[k], traj.v[k] / time, obstacles, t)
        headings.append(out.setpoint.heading_rad.copy())
        speeds.append(out.setpoint.speed_m_s.copy())
    return headings, speeds


def test_time_scaled_law_gives_the_same_commands_bit_for_bit() -> None:
    # the plant's inner loop is not part of the law, so time scaling is checked on the law
    # itself: fed the same states with t x 2 (and speeds / 2), it must command the same
    # headings and half the speeds at every tick, holds, filters and escape clocks included
    sc = load_mission(MISSIONS / "paper-fig8-obstacles.yaml").to_scenario()
    traj = simulate(sc)
    slow = _scaled_scenario(sc, 1.0, 2.0)
    law_a = make_law(sc)
    law_b = GuidanceLaw(
        slow.formation,
        slow.params,
        slow.limits,
        slow.method,
        slow.plant,
        1.0 / slow.control_rate_hz,
        tau_heading_s=law_a.tau_heading_s * 2.0,
        tau_speed_s=law_a.tau_speed_s * 2.0,
        inner_dt_s=slow.physics_dt_s,
        altitude_m=slow.altitude_m,
    )
    h_a, s_a = _replay(law_a, traj, sc.obstacles, 1.0)
    h_b, s_b = _replay(law_b, traj, sc.obstacles, 2.0)
    assert len(h_a) > 50
    for k, (ha, hb, sa, sb) in enumerate(zip(h_a, h_b, s_a, s_b, strict=True)):
        assert np.array_equal(ha, hb), k
        assert np.array_equal(sa, sb * 2.0), k
