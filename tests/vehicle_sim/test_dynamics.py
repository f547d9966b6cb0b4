"""The simulated inner loop never violates a limit, whatever the commands (hypothesis)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from vehicle_sim.autopilot import GuidanceTable, Kind, guidance_commands
from vehicle_sim.world import AirframeLimits, PlantState, fw_step, wrap

LIM = AirframeLimits(
    v_min_m_s=1.0, v_max_m_s=7.0, w_max_rad_s=14.0, r_min_m=0.5, n_max_m_s2=98.0665
)

command = st.tuples(
    st.sampled_from([Kind.HEADING, Kind.POINT, Kind.PATH, Kind.LOITER]),
    st.floats(-10.0, 10.0),  # heading rad (any, wrapped by the law)
    st.floats(-5.0, 20.0),  # speed, often outside [v_min, v_max]
    st.floats(-100.0, 200.0),  # altitude
    st.floats(-50.0, 50.0),
    st.floats(-50.0, 50.0),
)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.lists(command, min_size=3, max_size=3), min_size=1, max_size=8))
def test_limits_hold_under_random_command_sequences(seq: list[list[tuple]]) -> None:
    n = 3
    state = PlantState.initial(np.zeros((n, 2)), np.zeros(n), np.full(n, 2.5), np.full(n, 50.0))
    table = GuidanceTable.create(n)
    dt = 0.01
    for cmds in seq:
        for i, (k, h, v, a, x, y) in enumerate(cmds):
            table.kind[i] = int(k)
            table.heading[i], table.speed[i], table.alt[i] = h, v, a
            table.point[i] = (x, y)
            d = np.array([np.cos(h), np.sin(h)])
            table.direction[i] = d
            table.radius[i] = 2.0
        for _ in range(40):
            hc, sc, ac, active = guidance_commands(table, state, LIM)
            new = fw_step(state, hc, sc, ac, LIM, dt, active)
            assert np.all(np.isfinite(new.q)) and np.all(np.isfinite(new.psi))
            assert np.all(new.v >= LIM.v_min_m_s - 1e-12) and np.all(new.v <= LIM.v_max_m_s + 1e-12)
            turn = np.abs(wrap(new.psi - state.psi)) / dt
            assert np.all(turn <= LIM.turn_rate_limit(state.v) + 1e-9)
            r = new.v / np.maximum(turn, 1e-12)  # turn radius >= R_min, load <= n_max
            assert np.all(
                (turn < 1e-9) | (r >= LIM.r_min_m - 1e-9) | (new.v * turn <= LIM.n_max_m_s2 + 1e-6)
            )
            assert np.all(np.abs(new.v - state.v) <= LIM.a_t_max_m_s2 * dt + 1e-12)
            assert np.all(np.abs(new.alt - state.alt) <= LIM.climb_max_m_s * dt + 1e-12)
            state = new


def test_loiter_circles_at_least_r_min_around_its_centre() -> None:
    state = PlantState.initial(
        np.array([[10.0, 0.0]]), np.array([0.0]), np.array([2.5]), np.array([50.0])
    )
    table = GuidanceTable.create(1)
    table.kind[0] = Kind.LOITER
    table.point[0] = (0.0, 0.0)
    table.radius[0] = 2.0
    table.speed[0] = 2.5
    table.alt[0] = 50.0
    d = []
    for step in range(6000):
        hc, sc, ac, active = guidance_commands(table, state, LIM)
        state = fw_step(state, hc, sc, ac, LIM, 0.01, active)
        if step > 3000:
            d.append(float(np.hypot(*state.q[0])))
    assert min(d) > 1.8 and max(d) < 2.2  # converged onto the 2 m circle
