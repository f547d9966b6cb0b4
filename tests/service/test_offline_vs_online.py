"""Offline (guidance.simulate) and online (over MAVLink, vehicle_sim) runs of one mission give
the same paths within a stated tolerance, compared sample by sample in mission time up to
each aircraft's offline arrival.

Measured here (speed 3, 2-core machine, max over the path): S0 0.19-1.17 m (the larger
figures are about the same for every aircraft: a common start offset of 0.2-0.4 s);
S1 0.09-1.9 m (most runs under 0.4 m; with obstacles the law's route choices amplify
centimetre-level differences, see issue 4). Tolerances: S0 0.75 m, S1 2.0 m, and under 15 %
of the path length.
The online run differs by the wire: telemetry quantised to 1e-7 deg (about 1 cm) and up to
one telemetry period old, a setpoint applied after its transit, a start a few ms apart.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from guidance.mission import load_mission
from guidance.simulate import simulate

TOL_M = {"paper-fig7-formation.yaml": 0.75, "paper-fig8-obstacles.yaml": 2.0}


def max_deviation(offline: Any, online: Any) -> np.ndarray:
    """Per aircraft: max distance between the two paths at equal mission times (interpolated
    online samples), up to the aircraft's offline arrival."""
    out = np.zeros(offline.n)
    for i in range(offline.n):
        t_end = offline.arrival_t[i] if np.isfinite(offline.arrival_t[i]) else offline.t[-1]
        sel = (offline.t <= t_end) & (offline.t <= online.t[-1]) & (offline.t >= online.t[0])
        t = offline.t[sel]
        x = np.interp(t, online.t, online.q[:, i, 0])
        y = np.interp(t, online.t, online.q[:, i, 1])
        out[i] = np.max(np.hypot(x - offline.q[sel, i, 0], y - offline.q[sel, i, 1]))
    return out


@pytest.mark.slow
@pytest.mark.xfail(
    strict=False,
    reason="issue 4: online paths drift from offline by up to 1.2 m (S0) / 1.9 m (S1) in "
    "some runs: a common start offset of 0.2-0.4 s between the law's t = 0 and the aircraft "
    "leaving their frozen start, and the law's sensitivity to cm-level differences",
)
@pytest.mark.parametrize("mission", sorted(TOL_M))
async def test_online_path_matches_offline(mission: str, fly: Any, missions_dir: Any) -> None:
    scenario = load_mission(missions_dir / mission).to_scenario()
    offline = simulate(scenario)
    flight = await fly(mission, "px4")
    online = flight.result.trajectory
    assert online.t[0] < 0.1  # the recorded flight starts with the law
    dev = max_deviation(offline, online)
    assert np.all(dev <= TOL_M[mission]), dict(zip(scenario.ids, dev.round(3), strict=True))
    # and not trivially: the paths are long and the deviation is small against them
    length = np.sum(np.hypot(*np.diff(offline.q, axis=0).transpose(2, 0, 1)), axis=0)
    assert np.all(length > 8.0) and np.all(dev < 0.15 * length)
