"""The record of one flight, offline or over MAVLink: what metrics, plots and CSV are made from.

Both runners produce a `Trajectory`: `guidance.simulate` from the plant it steps, the
service from the simulator's ground truth (or, against a real autopilot, from telemetry).
Samples are taken at the control rate.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class FlightEvent:
    """Something that happened to one aircraft at time t (stall, escape, collision, ...)."""

    t: float
    aircraft: int  # index into Trajectory.ids, -1 for the whole fleet
    kind: str  # "stall", "escape_start", "escape_end", "arrived", "collision", "lost", ...
    detail: str = ""


@dataclass(frozen=True)
class Trajectory:
    """Time series of the fleet: T samples of N aircraft."""

    ids: tuple[str, ...]
    t: FloatArray  # (T,) s
    q: FloatArray  # (T, N, 2) m, ENU
    psi: FloatArray  # (T, N) rad, CCW from east
    v: FloatArray  # (T, N) m/s
    heading_cmd: FloatArray  # (T, N) rad, commanded (NaN where none was sent)
    speed_cmd: FloatArray  # (T, N) m/s, commanded (NaN where none was sent)
    gamma: FloatArray  # (T, 2) the virtual navigation point q_gamma
    arrival_t: FloatArray  # (N,) first arrival time (spec D22), NaN if never
    stalls: NDArray[np.int64]  # (N,) Alg. 1 stall detections
    escapes: NDArray[np.int64]  # (N,) escapes entered (E2 LM / E3 NR)
    events: tuple[FlightEvent, ...] = field(default_factory=tuple)

    @property
    def n(self) -> int:
        return len(self.ids)
