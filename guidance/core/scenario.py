"""What a mission becomes for the core: the formation, the obstacles, the start, as arrays.

`guidance.mission` (pydantic, files) builds these once; the core and the runners only see
these frozen, validated objects.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from guidance.core.params import LawParams, Limits, Method, Plant

FloatArray = NDArray[np.float64]


def _frozen(a: object, shape_tail: tuple[int, ...], name: str) -> FloatArray:
    arr = np.array(a, dtype=np.float64)
    if arr.ndim != 1 + len(shape_tail) or arr.shape[1:] != shape_tail:
        raise ValueError(
            f"{name} must have shape (n, {', '.join(map(str, shape_tail))}), got {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class Formation:
    """The formation of eq 20: directed graph, desired offsets, leader, target (spec D1, D4, D5).

    adjacency[i, j] = 1 means aircraft i receives from j (spec D1); the leader has a zero row.
    eps[i] is the desired offset of aircraft i from the virtual point, eps[leader] = 0.
    """

    adjacency: FloatArray  # (N, N)
    eps: FloatArray  # (N, 2)
    leader: int
    target: FloatArray  # (2,)

    def __post_init__(self) -> None:
        adj = np.array(self.adjacency, dtype=np.float64)
        n = adj.shape[0]
        if adj.shape != (n, n):
            raise ValueError(f"Formation.adjacency must be square, got {adj.shape}")
        if np.any(np.diag(adj) != 0):
            raise ValueError("Formation.adjacency must have a zero diagonal")
        adj.setflags(write=False)
        object.__setattr__(self, "adjacency", adj)
        eps = _frozen(self.eps, (2,), "Formation.eps")
        if eps.shape[0] != n:
            raise ValueError(f"Formation.eps has {eps.shape[0]} rows for {n} aircraft")
        object.__setattr__(self, "eps", eps)
        if not 0 <= self.leader < n:
            raise ValueError(
                f"Formation.leader {self.leader} is not an aircraft index (0..{n - 1})"
            )
        target = np.array(self.target, dtype=np.float64).reshape(2)
        if not np.all(np.isfinite(target)):
            raise ValueError("Formation.target must be finite")
        target.setflags(write=False)
        object.__setattr__(self, "target", target)

    @property
    def n(self) -> int:
        return int(self.adjacency.shape[0])

    @property
    def goals(self) -> FloatArray:
        """Final slot of each aircraft, g_i = q_T + eps_i (spec section 0)."""
        return self.target[None, :] + self.eps


@dataclass(frozen=True)
class Obstacles:
    """Static disc obstacles (Assumption 1): centres (M, 2) and physical radii (M,)."""

    centre: FloatArray
    radius: FloatArray

    def __post_init__(self) -> None:
        c = _frozen(self.centre if len(self.centre) else np.zeros((0, 2)), (2,), "Obstacles.centre")
        r = np.array(self.radius, dtype=np.float64).reshape(-1)
        if r.shape[0] != c.shape[0]:
            raise ValueError(f"Obstacles: {c.shape[0]} centres but {r.shape[0]} radii")
        if not np.all(np.isfinite(r)) or np.any(r <= 0):
            raise ValueError("Obstacles.radius must be finite and > 0")
        r.setflags(write=False)
        object.__setattr__(self, "centre", c)
        object.__setattr__(self, "radius", r)

    @property
    def m(self) -> int:
        return int(self.radius.shape[0])

    @staticmethod
    def none() -> Obstacles:
        return Obstacles(np.zeros((0, 2)), np.zeros(0))


@dataclass(frozen=True)
class StartState:
    """Initial state of every aircraft (spec section 4, 'Initial state')."""

    q: FloatArray  # (N, 2) position, m, ENU
    psi: FloatArray  # (N,) heading, rad, CCW from east
    v: FloatArray  # (N,) speed, m/s

    def __post_init__(self) -> None:
        object.__setattr__(self, "q", _frozen(self.q, (2,), "StartState.q"))
        for name in ("psi", "v"):
            arr = np.array(getattr(self, name), dtype=np.float64).reshape(-1)
            if arr.shape[0] != self.q.shape[0] or not np.all(np.isfinite(arr)):
                raise ValueError(f"StartState.{name} must be {self.q.shape[0]} finite values")
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)


@dataclass(frozen=True)
class Scenario:
    """Everything the core and the offline runner need to fly one mission."""

    ids: tuple[str, ...]
    formation: Formation
    obstacles: Obstacles
    start: StartState
    method: Method = Method.LTM_APF
    plant: Plant = Plant.FW
    params: LawParams = field(default_factory=LawParams)
    limits: Limits = field(default_factory=Limits)
    control_rate_hz: float = 20.0
    physics_dt_s: float = 0.01
    duration_s: float = 40.0
    altitude_m: float = 50.0  # commanded altitude (the law is 2-D; spec section 0)

    def __post_init__(self) -> None:
        n = len(self.ids)
        if self.formation.n != n or self.start.q.shape[0] != n:
            raise ValueError(
                f"Scenario: {n} ids, {self.formation.n} in the formation, "
                f"{self.start.q.shape[0]} start states"
            )
        if not self.control_rate_hz > 0 or not self.physics_dt_s > 0 or not self.duration_s > 0:
            raise ValueError("Scenario: control_rate_hz, physics_dt_s, duration_s must be > 0")
        if self.physics_dt_s > 1.0 / self.control_rate_hz + 1e-12:
            raise ValueError("Scenario: physics_dt_s must not exceed the control period")
