"""What the service tells its observers, and what operators may ask of it.

The service owns the control loop; observers (the terminal view, the MQTT bridge, the
recorder) only receive these values through `FleetObserver`, whose methods must return at
once (never await, never block the tick). Operator commands travel the other way as
validated `OperatorCommand` values on an `asyncio.Queue` that the service drains between
ticks with `get_nowait()`, so nothing an operator or a broker does can stall a tick.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from typing import Protocol


class Phase(StrEnum):
    """Lifecycle of one aircraft in the service (issue 4)."""

    CONNECTING = "connecting"  # waiting for heartbeat and a valid position
    TAKEOFF = "takeoff"
    ENTERING = "entering"  # switching to GUIDED / OFFBOARD
    FORMATION = "formation"  # flying under the law
    PAUSED = "paused"  # operator pause: loitering
    ARRIVED = "arrived"  # at its slot: loitering (or the mission's final action)
    LOST = "lost"  # link lost; out of the formation graph
    HANDED_BACK = "handed_back"  # loiter / return commanded, the service lets go
    # the autopilot left the guided interface by itself (failsafe, pilot, another GCS): the
    # service lets go without fighting it, out of the formation graph, no more setpoints
    EXTERNAL = "external"


@dataclass(frozen=True, slots=True)
class AircraftStatus:
    """One aircraft as the service sees it at one tick."""

    id: str
    system_id: int
    phase: Phase
    lat_deg: float
    lon_deg: float
    alt_m: float
    x_m: float  # local ENU around the mission origin
    y_m: float
    heading_rad: float  # ENU, counter-clockwise from east (the core's convention)
    speed_m_s: float
    link_ok: bool
    last_seen_s: float  # age of the freshest telemetry, vehicle time
    distance_to_target_m: float


@dataclass(frozen=True, slots=True)
class FleetSnapshot:
    """The fleet at one control tick."""

    t_s: float  # mission time, from the vehicles' own clocks
    tick: int
    aircraft: tuple[AircraftStatus, ...]
    formation_error_m: float


class EventKind(StrEnum):
    PHASE = "phase"  # detail: "old->new"
    LINK_LOST = "link_lost"
    LINK_BACK = "link_back"
    STALL = "stall"  # Alg. 1 fired
    ESCAPE_START = "escape_start"
    ESCAPE_END = "escape_end"
    NEAR_MISS = "near_miss"
    COLLISION = "collision"
    LEADER_CHANGE = "leader_change"
    COMMAND = "command"  # an operator command took effect
    MISSION_END = "mission_end"


@dataclass(frozen=True, slots=True)
class ServiceEvent:
    t_s: float
    kind: EventKind
    aircraft: str | None  # None: the whole fleet
    detail: str = ""


@dataclass(frozen=True, slots=True)
class OperatorCommand:
    """A validated operator request (MQTT bridge, or any other front end).

    kind: "pause" | "resume" | "abort" | "set_target" | "set_formation" | "add_obstacle" |
    "remove_obstacle". `args` carries the validated arguments: set_target {"x_m", "y_m"};
    set_formation {"offsets": {id: (x_m, y_m)}}; add_obstacle {"id", "x_m", "y_m", "radius_m"};
    remove_obstacle {"id"}. The service answers through `reply(accepted, reason)`.
    """

    command_id: str
    kind: str
    args: dict[str, object] = field(default_factory=dict)


class FleetObserver(Protocol):
    """Receives the service's output. Every method must return without blocking."""

    def on_state(self, snapshot: FleetSnapshot) -> None: ...

    def on_event(self, event: ServiceEvent) -> None: ...

    def on_metrics(self, metrics: dict[str, object]) -> None: ...

    def on_command_result(self, command: OperatorCommand, accepted: bool, reason: str) -> None: ...
