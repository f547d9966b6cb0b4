"""OBSTACLE_DISTANCE (id 330) range sensor: 72 sectors of 5 degrees around the aircraft.

Conventions (common.xml OBSTACLE_DISTANCE): distances in cm; 0 = practically touching;
max_distance + 1 = no obstacle in range; UINT16_MAX = unknown / not used. The sim reports in
MAV_FRAME_BODY_FRD (frame 12) with angle_offset 0 (sector 0 straight ahead) and
increment_f = 5 deg clockwise, so all 72 sectors are used. min_distance is 0: the simulated
sensor measures any distance up to its range, so every reading is a real one.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from vehicle_sim.world import FloatArray

SECTORS = 72
INCREMENT_DEG = 5.0
UINT16_MAX = 65535
MAV_FRAME_BODY_FRD = 12
MAV_DISTANCE_SENSOR_LASER = 0


def ray_distances(
    q: FloatArray, psi: float, centre: FloatArray, radius: FloatArray, range_m: float
) -> FloatArray:
    """Distance along each of the 72 body rays to the nearest disc (inf if none within range)."""
    ang = psi - np.radians(INCREMENT_DEG) * np.arange(SECTORS)  # clockwise from the nose, ENU
    d = np.stack((np.cos(ang), np.sin(ang)), axis=1)  # (72, 2)
    if radius.size == 0:
        return np.full(SECTORS, np.inf)
    oc = centre - q[None, :]  # (M, 2)
    b = d @ oc.T  # (72, M)
    c2 = np.sum(oc * oc, axis=1) - radius**2  # (M,)
    disc = b * b - c2[None, :]
    hit = (disc >= 0.0) & (b > 0.0)
    t = np.where(hit, b - np.sqrt(np.maximum(disc, 0.0)), np.inf)
    t = np.where(c2[None, :] <= 0.0, 0.0, t)  # inside a disc: touching in every direction
    out = np.min(t, axis=1)
    return np.where(out <= range_m, out, np.inf)


def encode_cm(dist_m: FloatArray, range_m: float) -> NDArray[np.uint16]:
    """Metres -> the message's cm array, with max_distance + 1 for 'nothing seen'."""
    max_cm = min(round(range_m * 100.0), UINT16_MAX - 2)
    cm = np.where(np.isfinite(dist_m), np.round(dist_m * 100.0), max_cm + 1)
    return np.clip(cm, 0, max_cm + 1).astype(np.uint16)
