"""Contacts for many aircraft: the same result as `world.contacts`, in O(N log N + N M).

`world.contacts` forms every aircraft pair densely (O(N^2): 38 ms at N = 1000 here); the
server checks contacts on every physics step, so it uses this version: a k-d tree
(scipy's cKDTree.query_pairs) for aircraft pairs when N is large, a cached upper-triangle
mask when N is small, and the dense N x M test for the (few) obstacles.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from vehicle_sim.world import Contacts, FloatArray, ObstacleField

_KDTREE_FROM_N = 64
_EMPTY = np.zeros((0, 2), dtype=np.intp)


class ContactChecker:
    """Eqs 21-22's operational collisions (z < r_o, s < d_coll), fast for any N."""

    def __init__(self, n: int, obstacles: ObstacleField, aircraft_contact_m: float) -> None:
        self.n = n
        self.obstacles = obstacles
        self.d = float(aircraft_contact_m)
        self._r2 = obstacles.radius[None, :] ** 2
        self._upper: NDArray[np.bool_] = np.triu(np.ones((n, n), dtype=bool), k=1)

    def __call__(self, q: FloatArray) -> Contacts:
        obs = self.obstacles
        if obs.radius.size:
            dx = q[:, 0:1] - obs.centre[None, :, 0]
            dy = q[:, 1:2] - obs.centre[None, :, 1]
            hit_o = np.argwhere(dx * dx + dy * dy < self._r2).astype(np.intp)
        else:
            hit_o = _EMPTY
        if self.n < 2:
            hit_a = _EMPTY
        elif self.n >= _KDTREE_FROM_N:
            pairs = cKDTree(q).query_pairs(self.d, output_type="ndarray")
            # query_pairs uses <=; the contact is strict (<), as in world.contacts
            if pairs.size:
                dq = q[pairs[:, 0]] - q[pairs[:, 1]]
                pairs = pairs[np.sum(dq * dq, axis=1) < self.d**2]
                order = np.lexsort((pairs[:, 1], pairs[:, 0]))
                hit_a = pairs[order].astype(np.intp)
            else:
                hit_a = _EMPTY
        else:
            dx = q[:, 0:1] - q[None, :, 0]
            dy = q[:, 1:2] - q[None, :, 1]
            hit_a = np.argwhere((dx * dx + dy * dy < self.d**2) & self._upper).astype(np.intp)
        return Contacts(hit_o, hit_a)
