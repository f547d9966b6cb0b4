"""A small hand-made scenario and trajectory for the writer and plot tests."""

from __future__ import annotations

import math

import numpy as np
import pytest

from guidance.core.params import LawParams
from guidance.core.scenario import Formation, Obstacles, Scenario, StartState
from guidance.trajectory import Trajectory


def two_aircraft(obstacles: bool = True) -> tuple[Scenario, Trajectory]:
    """Leader 'l' flies x = t east along y = 0 (psi 0); follower 'f' 1 m behind heading north
    (psi pi/2) at t = 0, then east; no command at the first sample."""
    n_t = 11
    t = np.arange(n_t, dtype=np.float64)
    q = np.zeros((n_t, 2, 2))
    q[:, 1, 0] = t
    q[:, 0, 0] = t - 1.0
    psi = np.zeros((n_t, 2))
    psi[0, 0] = math.pi / 2
    heading_cmd = np.zeros((n_t, 2))
    heading_cmd[0, :] = np.nan
    heading_cmd[1, 0] = -math.pi / 2
    speed_cmd = np.full((n_t, 2), 1.5)
    speed_cmd[0, :] = np.nan
    sc = Scenario(
        ids=("f", "l"),
        formation=Formation(
            adjacency=np.array([[0.0, 1.0], [0.0, 0.0]]),
            eps=np.array([(-1.0, 0.0), (0.0, 0.0)]),
            leader=1,
            target=np.array((10.0, 0.0)),
        ),
        obstacles=(
            Obstacles(np.array([(5.0, 1.5)]), np.array([0.5])) if obstacles else Obstacles.none()
        ),
        start=StartState(q=q[0], psi=psi[0], v=np.ones(2)),
        params=LawParams(),
    )
    tr = Trajectory(
        ids=("f", "l"),
        t=t,
        q=q,
        psi=psi,
        v=np.ones((n_t, 2)),
        heading_cmd=heading_cmd,
        speed_cmd=speed_cmd,
        gamma=q[:, 1, :].copy(),
        arrival_t=np.array([10.0, 10.0]),
        stalls=np.zeros(2, dtype=np.int64),
        escapes=np.zeros(2, dtype=np.int64),
    )
    return sc, tr


@pytest.fixture
def flight() -> tuple[Scenario, Trajectory]:
    return two_aircraft()
