"""The real-scale mission (missions/sitl-fig8-obstacles.yaml: the paper's S1 x 120, 15 m/s,
1.2 g turns) flown over MAVLink against vehicle_sim in both flavours, judged from the
simulator's ground truth by S1's acceptance (spec section 6) carried to its scale: what a
user pointing the service at PX4 or ArduPilot SITL flies first."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from guidance.events import Phase

MISSION = "sitl-fig8-obstacles.yaml"
TIME = 20.0  # the mission's scale.time: S1's 15 s is 300 s here
# vehicle seconds per wall second. PX4's offboard-loss failsafe (COM_OF_LOSS_T = 1 s of
# vehicle time) fires after a 1 s / speed gap in the setpoint stream: at 10x a 0.1 s stall of
# a loaded test machine's event loop lost OFFBOARD in 2 of 6 runs, so PX4 flies at 5x (0.2 s).
# ArduPlane's GCS failsafe waits FS_LONG_TIMEOUT = 5 s, so 10x is safe there.
SPEED = {"px4": 5.0, "ardupilot": 10.0}


@pytest.mark.slow
@pytest.mark.parametrize("flavour", ["px4", "ardupilot"])
async def test_real_scale_mission_flies_over_mavlink(flavour: str, fly: Any) -> None:
    flight = await fly(MISSION, flavour, speed=SPEED[flavour])
    m = flight.metrics
    assert m is not None
    assert flight.result.reason == "arrived", flight.result
    prm = flight.config.scenario.params
    # arrival from the truth: each aircraft within r_goal (+1 % for the wire's resolution)
    tr = flight.result.trajectory
    goals = flight.config.scenario.formation.goals
    d = np.hypot(*(tr.q - goals[None, :, :]).transpose(2, 0, 1))
    inside = d <= prm.r_goal_m * 1.01
    assert inside.any(axis=0).all(), d.min(axis=0)
    arrivals = tr.t[np.argmax(inside, axis=0)]
    assert np.all(arrivals <= 15.0 * TIME), arrivals
    assert m["collisions"] == 0 and flight.sim_collisions == [], m["contacts"]
    assert m["min_clearance_m"] >= prm.m_s_m, m["min_clearance_per_aircraft_m"]
    assert m["min_separation_m"] >= prm.d_coll_u_m
    assert set(flight.result.phases.values()) == {Phase.HANDED_BACK}
    allowed = {"LOITER", "GUIDED"} if flavour == "ardupilot" else {"LOITER"}
    assert set(flight.truth_modes.values()) <= allowed, flight.truth_modes
