"""Mission files: YAML -> strict pydantic models -> the core's frozen `Scenario`.

The format is fixed by `missions/paper-fig8-obstacles.yaml` and the team's contract (README,
"Mission format"). Validation is strict: unknown keys, wrong types (a string where a number
belongs, a number where an id belongs), out-of-range values, dangling references between
sections and a formation graph in which some follower cannot reach the leader are all
refused by `load_mission` with one `MissionError` naming the file, the line, the field path
(e.g. `formation.offsets.uav7`) and what was expected.

Headings in files are compass degrees (0 north, 90 east, clockwise); `Mission.to_scenario`
converts them once to the core's ENU radians (psi = radians(90 - heading), wrapped).
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import fields as dc_fields
from dataclasses import replace as dc_replace
from pathlib import Path
from typing import Annotated, Any, Literal, get_args, get_origin, get_type_hints

import numpy as np
import yaml
from pydantic import (
    AllowInfNan,
    BaseModel,
    ConfigDict,
    Field,
    PrivateAttr,
    Strict,
    ValidationError,
    field_validator,
    model_validator,
)

from guidance.core.params import G0, LawParams, Limits, Method, NavMode, Plant
from guidance.core.scaling import scale_params
from guidance.core.scenario import Formation, Obstacles, Scenario, StartState
from guidance.errors import MissionError
from guidance.geo import compass_deg_to_enu_rad
from guidance.mavlink.errors import UrlError
from guidance.mavlink.urls import ConnectionUrl

__all__ = [
    "AircraftSpec",
    "Mission",
    "load_mission",
    "mission_from_dict",
]

# ---------------------------------------------------------------------------------------------
# value types

Real = Annotated[float, Strict(), AllowInfNan(False)]  # int or float, finite; never a string
PositiveReal = Annotated[float, Strict(), AllowInfNan(False), Field(gt=0.0)]
NonNegReal = Annotated[float, Strict(), AllowInfNan(False), Field(ge=0.0)]
Bool = Annotated[bool, Strict()]
Text = Annotated[str, Strict()]
# Ids end up in MQTT topics, file names and CSV cells: no '/', '+', '#', spaces or commas.
Ident = Annotated[str, Strict(), Field(pattern=r"^[A-Za-z][A-Za-z0-9_-]{0,31}$")]
Vec2 = tuple[Real, Real]

ID_RULE = "an id: a letter then up to 31 letters, digits, '_' or '-'"


class _FieldError(ValueError):
    """A cross-field problem at `path` (relative to the model that raised it)."""

    def __init__(self, path: Sequence[str | int], expected: str) -> None:
        self.path = tuple(path)
        self.expected = expected
        super().__init__(expected)


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


# ---------------------------------------------------------------------------------------------
# sections


class Origin(_Model):
    """Geodetic origin of the local ENU frame."""

    lat_deg: Annotated[float, Strict(), AllowInfNan(False), Field(ge=-90.0, le=90.0)]
    lon_deg: Annotated[float, Strict(), AllowInfNan(False), Field(ge=-180.0, le=180.0)]
    alt_m: Real = 0.0


class AircraftSpec(_Model):
    """One aircraft: its id, role, MAVLink system id, the URL the service dials, autopilot."""

    id: Ident
    role: Literal["leader", "follower"]
    system_id: Annotated[int, Strict(), Field(ge=1, le=254)]
    url: Text
    autopilot: Literal["px4", "ardupilot", "auto"] = "auto"

    @field_validator("url")
    @classmethod
    def _url(cls, value: str) -> str:
        try:
            ConnectionUrl.parse(value)
        except UrlError as exc:
            forms = "; ".join(f.split("  ")[0].strip() for f in exc.accepted)
            raise ValueError(f"a connection URL ({exc.reason}); accepted forms: {forms}") from None
        return value

    @property
    def connection(self) -> ConnectionUrl:
        """The parsed URL."""
        return ConnectionUrl.parse(self.url)


class FormationSpec(_Model):
    """Leader, desired offsets eps_i (paper Fig. 6) and who listens to whom (a_ij = 1, D1)."""

    leader: Ident
    offsets: dict[Ident, Vec2] = Field(default_factory=dict)
    neighbours: dict[Ident, list[Ident]] = Field(default_factory=dict)


class ObstacleSpec(_Model):
    """A static disc obstacle (Assumption 1)."""

    id: Ident
    centre: Vec2
    radius: PositiveReal


class ScaleSpec(_Model):
    """The mission's scale against the paper's (guidance/core/scaling.py): the law's defaults,
    tuned on the paper's toy aircraft, are carried over with every length times `length` and
    every time times `time`. `params:` and `limits:` are in the mission's own units."""

    length: PositiveReal = 1.0
    time: PositiveReal = 1.0


class LimitsSpec(_Model):
    """Fixed-wing limits of eqs 18-19 (spec D21); w_max defaults to v_max / r_min."""

    r_min_m: PositiveReal = 0.5
    n_max_g: PositiveReal = 10.0
    v_min_m_s: PositiveReal = 1.0
    v_max_m_s: PositiveReal = 7.0
    a_t_max_m_s2: PositiveReal = 5.0
    w_max_rad_s: PositiveReal | None = None
    a_di_m_s2: PositiveReal = 20.0
    # the autopilot's response to a heading / speed setpoint (first-order time constants, s):
    # the law's setpoint lead and the sample prediction model it, the bundled simulator flies
    # it; the default is the bundled simulator's
    heading_tau_s: PositiveReal = 0.05
    speed_tau_s: PositiveReal = 0.05

    @model_validator(mode="after")
    def _consistent(self) -> LimitsSpec:
        if not self.v_min_m_s < self.v_max_m_s:
            raise _FieldError(
                ["v_min_m_s"], f"a speed below v_max_m_s ({self.v_max_m_s}), got {self.v_min_m_s}"
            )
        return self

    def to_limits(self) -> Limits:
        """The core's `Limits` (n_max in m/s^2 = n_max_g * 9.80665)."""
        w_max = self.w_max_rad_s if self.w_max_rad_s is not None else self.v_max_m_s / self.r_min_m
        return Limits(
            r_min_m=self.r_min_m,
            n_max_m_s2=self.n_max_g * G0,
            v_min_m_s=self.v_min_m_s,
            v_max_m_s=self.v_max_m_s,
            w_max_rad_s=w_max,
            a_t_max_m_s2=self.a_t_max_m_s2,
            a_di_m_s2=self.a_di_m_s2,
            tau_heading_s=self.heading_tau_s,
            tau_speed_s=self.speed_tau_s,
        )


class SigningSpec(_Model):
    """MAVLink 2 signing key source: exactly one of an environment variable or a file."""

    key_env: Annotated[str, Strict(), Field(pattern=r"^[A-Za-z_][A-Za-z0-9_]*$")] | None = None
    key_file: Text | None = None

    @model_validator(mode="after")
    def _one(self) -> SigningSpec:
        if (self.key_env is None) == (self.key_file is None):
            raise _FieldError([], "exactly one of key_env (a variable name) or key_file (a path)")
        return self


class LinkSpec(_Model):
    """Link supervision: heartbeat loss, command acks and retries, signing."""

    heartbeat_timeout_s: PositiveReal = 3.0
    command_timeout_s: PositiveReal = 1.0
    command_retries: Annotated[int, Strict(), Field(ge=0, le=100)] = 3
    signing: SigningSpec | None = None


class TakeoffSpec(_Model):
    """Optional take-off before the formation flight."""

    enabled: Bool = False
    altitude_m: PositiveReal = 50.0


class SensingSpec(_Model):
    """Onboard sensing the service uses besides the mission's obstacle list."""

    obstacle_distance: Bool = False


class TlsSpec(_Model):
    """TLS for the MQTT bridge."""

    ca_file: Text


class MqttSpec(_Model):
    """MQTT bridge: broker URL, topic prefix, credentials, publication rate."""

    url: Text
    topic_prefix: Annotated[
        str, Strict(), Field(pattern=r"^[A-Za-z0-9_.-]+(/[A-Za-z0-9_.-]+)*$")
    ] = "ltm-guidance"
    client_id: Text | None = None
    username: Text | None = None
    password_env: Annotated[str, Strict(), Field(pattern=r"^[A-Za-z_][A-Za-z0-9_]*$")] | None = None
    tls: TlsSpec | None = None
    state_rate_hz: Annotated[float, Strict(), AllowInfNan(False), Field(gt=0.0, le=100.0)] = 5.0
    near_miss_margin_m: NonNegReal = 0.25

    @field_validator("url")
    @classmethod
    def _url(cls, value: str) -> str:
        # imported here: the bridge package pulls in aiomqtt, which a mission file does not need
        from guidance.bridge.config import BrokerUrl
        from guidance.bridge.errors import BridgeConfigError

        try:
            BrokerUrl.parse(value)
        except BridgeConfigError as exc:
            raise ValueError(
                f"a broker URL mqtt://HOST[:PORT] or mqtts://... ({exc.expected})"
            ) from None
        return value


class BridgeSpec(_Model):
    """Bridges to other systems (observers of the service's events)."""

    mqtt: MqttSpec | None = None


class StartSpec(_Model):
    """Start state of one aircraft in the simulator; heading in compass degrees."""

    x: Real
    y: Real
    heading_deg: Annotated[float, Strict(), AllowInfNan(False), Field(ge=-360.0, le=360.0)]
    speed_m_s: NonNegReal
    alt_m: Real | None = None


class RangeSensorSpec(_Model):
    """Simulated OBSTACLE_DISTANCE range sensor."""

    enabled: Bool = False
    range_m: PositiveReal = 5.0
    rate_hz: Annotated[float, Strict(), AllowInfNan(False), Field(gt=0.0, le=1000.0)] = 10.0


class SimSpec(_Model):
    """What the simulator (and `guidance simulate`) reads: time step, start states, world."""

    physics_dt_s: Annotated[float, Strict(), AllowInfNan(False), Field(gt=0.0, le=1.0)] = 0.01
    # 5x by default, as the shipped missions: at 10x a 0.1 s stall of the service's loop is
    # PX4's 1 s offboard-loss timeout (about one `make demo` in 6 ended in AUTO.LOITER)
    speed: Annotated[float, Strict(), AllowInfNan(False), Field(gt=0.0, le=1000.0)] = 5.0
    seed: Annotated[int, Strict(), Field(ge=0, le=2**63 - 1)] = 0
    start: dict[Ident, StartSpec] = Field(default_factory=dict)
    start_frozen: Bool = True
    start_on_ground: Bool = False
    extra_obstacles: list[ObstacleSpec] = Field(default_factory=list)
    telemetry_rate_hz: Annotated[float, Strict(), AllowInfNan(False), Field(gt=0.0, le=1000.0)] = (
        50.0
    )
    range_sensor: RangeSensorSpec = Field(default_factory=RangeSensorSpec)
    position_noise_m: NonNegReal = 0.0


# ---------------------------------------------------------------------------------------------
# params: any field of LawParams, checked against the dataclass itself so the two never drift

_PARAM_HINTS: dict[str, Any] = {
    f.name: get_type_hints(LawParams)[f.name] for f in dc_fields(LawParams) if f.name != "nav_mode"
}


def _param_kind(hint: Any) -> str:
    if hint is float:
        return "a number"
    if hint is bool:
        return "true or false"
    if hint is int:
        return "an integer"
    if get_origin(hint) is tuple:
        return f"a list of {len(get_args(hint))} numbers"
    return "a mapping of names to numbers"


def _check_number(path: list[str | int], value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise _FieldError(path, f"a number, got {value!r}")
    if not math.isfinite(value) or value < 0:
        raise _FieldError(path, f"a finite number >= 0, got {value!r}")
    return float(value)


def _check_params(raw: Any) -> dict[str, Any]:
    """Type-check a `params:` mapping against LawParams' fields (nav_mode: use `navigation`)."""
    if raw is None:
        return {}
    if not isinstance(raw, dict):
        raise _FieldError([], f"a mapping of LawParams fields, got {raw!r}")
    out: dict[str, Any] = {}
    for key, value in raw.items():
        path: list[str | int] = [key]
        if key == "nav_mode":
            raise _FieldError(path, "no nav_mode here: set the top-level `navigation` key")
        hint = _PARAM_HINTS.get(key)
        if hint is None:
            known = ", ".join(sorted(_PARAM_HINTS))
            raise _FieldError(path, f"a field of LawParams; unknown key {key!r} (known: {known})")
        if hint is float:
            out[key] = _check_number(path, value)
        elif hint is bool:
            if not isinstance(value, bool):
                raise _FieldError(path, f"true or false, got {value!r}")
            out[key] = value
        elif hint is int:
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise _FieldError(path, f"an integer >= 0, got {value!r}")
            out[key] = value
        elif get_origin(hint) is tuple:
            size = len(get_args(hint))
            if not isinstance(value, list | tuple) or len(value) != size:
                raise _FieldError(path, f"{_param_kind(hint)}, got {value!r}")
            out[key] = tuple(_check_number([*path, k], v) for k, v in enumerate(value))
        else:  # extra: dict[str, float]
            if not isinstance(value, dict):
                raise _FieldError(path, f"{_param_kind(hint)}, got {value!r}")
            out[key] = {str(k): _check_number([*path, str(k)], v) for k, v in value.items()}
    return out


_LAWPARAMS_FIELD = re.compile(r"LawParams\.(\w+)")


# ---------------------------------------------------------------------------------------------
# the mission


class Mission(_Model):
    """A validated mission file (see the README's "Mission format")."""

    version: Literal[1]
    name: Annotated[str, Strict(), Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")]
    description: Text = ""
    origin: Origin
    aircraft: Annotated[list[AircraftSpec], Field(min_length=1, max_length=254)]
    formation: FormationSpec
    target: Vec2
    obstacles: list[ObstacleSpec] = Field(default_factory=list)
    method: Method = Method.LTM_APF
    plant: Plant = Plant.FW
    navigation: NavMode = NavMode.MOVING
    control_rate_hz: Annotated[float, Strict(), AllowInfNan(False), Field(gt=0.0, le=1000.0)] = 20.0
    altitude_m: Real = 50.0
    duration_s: Annotated[float, Strict(), AllowInfNan(False), Field(gt=0.0, le=86400.0)] = 40.0
    limits: LimitsSpec = Field(default_factory=LimitsSpec)
    scale: ScaleSpec = Field(default_factory=ScaleSpec)
    params: dict[str, Any] = Field(default_factory=dict)
    link: LinkSpec = Field(default_factory=LinkSpec)
    on_leader_lost: Literal["new_leader", "loiter_all"] = "new_leader"
    final_action: Literal["loiter", "return"] = "loiter"
    takeoff: TakeoffSpec = Field(default_factory=TakeoffSpec)
    sensing: SensingSpec = Field(default_factory=SensingSpec)
    bridge: BridgeSpec = Field(default_factory=BridgeSpec)
    sim: SimSpec = Field(default_factory=SimSpec)
    _source: str = PrivateAttr(default="<mission>")  # the file it came from, for messages

    @property
    def source(self) -> str:
        """The file this mission was loaded from (or what `mission_from_dict` was told)."""
        return self._source

    @field_validator("params", mode="before")
    @classmethod
    def _params(cls, value: Any) -> dict[str, Any]:
        return _check_params(value)

    @model_validator(mode="after")
    def _cross_check(self) -> Mission:
        ids = [a.id for a in self.aircraft]
        index = {a: k for k, a in enumerate(ids)}
        known = ", ".join(ids)
        for k, a in enumerate(self.aircraft):
            if ids.index(a.id) != k:
                raise _FieldError(["aircraft", k, "id"], f"a unique aircraft id; {a.id!r} repeats")
        sids = [a.system_id for a in self.aircraft]
        for k, a in enumerate(self.aircraft):
            first = sids.index(a.system_id)
            if first != k:
                raise _FieldError(
                    ["aircraft", k, "system_id"],
                    f"a unique MAVLink system id; {a.system_id} is already {ids[first]}'s",
                )
        leaders = [a.id for a in self.aircraft if a.role == "leader"]
        if len(leaders) != 1:
            raise _FieldError(
                ["aircraft"], f"exactly one aircraft with role leader, found {len(leaders)}"
            )
        f = self.formation
        if f.leader not in index:
            raise _FieldError(
                ["formation", "leader"], f"an aircraft of this mission ({known}), got {f.leader!r}"
            )
        if f.leader != leaders[0]:
            raise _FieldError(
                ["formation", "leader"],
                f"the aircraft with role leader ({leaders[0]}), got {f.leader!r}",
            )
        for key, off in f.offsets.items():
            if key not in index:
                raise _FieldError(
                    ["formation", "offsets", key],
                    f"offsets only for aircraft of this mission ({known}); {key!r} is not one",
                )
            if key == f.leader and off != (0.0, 0.0):
                raise _FieldError(
                    ["formation", "offsets", key],
                    f"[0, 0] or no entry for the leader (spec D1: eps_l = 0), got {list(off)}",
                )
        for name in ids:
            if name != f.leader and name not in f.offsets:
                raise _FieldError(
                    ["formation", "offsets"],
                    f"an offset [x, y] for every follower; {name} has none",
                )
        for key, listens in f.neighbours.items():
            if key not in index:
                raise _FieldError(
                    ["formation", "neighbours", key],
                    f"neighbours only for aircraft of this mission ({known}); {key!r} is not one",
                )
            for k, j in enumerate(listens):
                if j not in index:
                    raise _FieldError(
                        ["formation", "neighbours", key, k],
                        f"an aircraft of this mission ({known}), got {j!r}",
                    )
                if j == key:
                    raise _FieldError(
                        ["formation", "neighbours", key, k], f"another aircraft than {key} itself"
                    )
                if listens.index(j) != k:
                    raise _FieldError(
                        ["formation", "neighbours", key, k], f"each neighbour once; {j} repeats"
                    )
        if f.neighbours.get(f.leader):
            raise _FieldError(
                ["formation", "neighbours", f.leader],
                "an empty list for the leader (spec D1: the leader listens to no one)",
            )
        stranded = _not_reaching(f.leader, ids, f.neighbours)
        if stranded:
            raise _FieldError(
                ["formation", "neighbours"],
                "a connected graph: every follower must reach the leader "
                f"{f.leader} by following neighbour links; {', '.join(stranded)} cannot",
            )
        obs_ids = [o.id for o in self.obstacles] + [o.id for o in self.sim.extra_obstacles]
        for k, o in enumerate(self.obstacles):
            if obs_ids.index(o.id) != k:
                raise _FieldError(["obstacles", k, "id"], f"a unique obstacle id; {o.id!r} repeats")
        for k, o in enumerate(self.sim.extra_obstacles):
            if obs_ids.index(o.id) != len(self.obstacles) + k:
                raise _FieldError(
                    ["sim", "extra_obstacles", k, "id"], f"a unique obstacle id; {o.id!r} repeats"
                )
        for key in self.sim.start:
            if key not in index:
                raise _FieldError(
                    ["sim", "start", key],
                    f"start states only for aircraft of this mission ({known}); {key!r} is not one",
                )
        missing = [a for a in ids if a not in self.sim.start]
        if self.sim.start and missing:
            raise _FieldError(
                ["sim", "start"], f"a start state for every aircraft; missing {', '.join(missing)}"
            )
        for key, st in self.sim.start.items():
            if st.speed_m_s > self.limits.v_max_m_s:
                raise _FieldError(
                    ["sim", "start", key, "speed_m_s"],
                    f"a speed <= limits.v_max_m_s ({self.limits.v_max_m_s}), got {st.speed_m_s}",
                )
        if self.sim.physics_dt_s > 1.0 / self.control_rate_hz + 1e-12:
            raise _FieldError(
                ["sim", "physics_dt_s"],
                f"a physics step no longer than the control period 1/control_rate_hz = "
                f"{1.0 / self.control_rate_hz:g} s, got {self.sim.physics_dt_s}",
            )
        try:
            self.law_params()
        except ValueError as exc:
            m = _LAWPARAMS_FIELD.search(str(exc))
            raise _FieldError(["params", m.group(1)] if m else ["params"], str(exc)) from None
        try:
            self.limits.to_limits()
        except ValueError as exc:
            raise _FieldError(["limits"], str(exc)) from None
        return self

    # -- views ----------------------------------------------------------------------------

    @property
    def ids(self) -> tuple[str, ...]:
        """Aircraft ids in file order (the core's aircraft index order)."""
        return tuple(a.id for a in self.aircraft)

    def aircraft_by_id(self, aircraft_id: str) -> AircraftSpec:
        """The aircraft named `aircraft_id` (KeyError if none)."""
        for a in self.aircraft:
            if a.id == aircraft_id:
                return a
        raise KeyError(aircraft_id)

    def law_params(self, navigation: NavMode | None = None) -> LawParams:
        """The mission's LawParams: the defaults carried to the mission's `scale:`, then the
        `params:` overrides (as written, in the mission's units), the navigation mode."""
        nav = navigation if navigation is not None else self.navigation
        if self.scale.length == 1.0 and self.scale.time == 1.0:
            return LawParams(**self.params, nav_mode=nav)
        base = scale_params(LawParams(nav_mode=nav), self.scale.length, self.scale.time)
        given = dict(self.params)
        given["extra"] = {**base.extra, **given.get("extra", {})}
        return dc_replace(base, **given)

    def obstacle_ids(self) -> list[str]:
        """Ids of the obstacles the service knows (not the simulator's extra ones)."""
        return [o.id for o in self.obstacles]

    def to_scenario(
        self,
        method: Method | None = None,
        plant: Plant | None = None,
        navigation: NavMode | None = None,
    ) -> Scenario:
        """The core's frozen Scenario; `method`, `plant`, `navigation` override the file's."""
        ids = self.ids
        n = len(ids)
        index = {a: k for k, a in enumerate(ids)}
        f = self.formation
        adjacency = np.zeros((n, n))
        for key, listens in f.neighbours.items():
            for j in listens:
                adjacency[index[key], index[j]] = 1.0  # a_ij = 1: i receives from j (D1)
        eps = np.array([f.offsets.get(a, (0.0, 0.0)) for a in ids], dtype=np.float64)
        missing = [a for a in ids if a not in self.sim.start]
        if missing:
            raise MissionError(
                self._source,
                "sim.start",
                f"a start state for every aircraft to simulate; missing {', '.join(missing)}",
            )
        starts = [self.sim.start[a] for a in ids]
        start = StartState(
            q=np.array([(s.x, s.y) for s in starts], dtype=np.float64),
            psi=compass_deg_to_enu_rad(np.array([s.heading_deg for s in starts])),
            v=np.array([s.speed_m_s for s in starts], dtype=np.float64),
        )
        obstacles = (
            Obstacles(
                np.array([o.centre for o in self.obstacles], dtype=np.float64),
                np.array([o.radius for o in self.obstacles], dtype=np.float64),
            )
            if self.obstacles
            else Obstacles.none()
        )
        return Scenario(
            ids=ids,
            formation=Formation(
                adjacency=adjacency,
                eps=eps,
                leader=index[f.leader],
                target=np.array(self.target, dtype=np.float64),
            ),
            obstacles=obstacles,
            start=start,
            method=method if method is not None else self.method,
            plant=plant if plant is not None else self.plant,
            params=self.law_params(navigation),
            limits=self.limits.to_limits(),
            control_rate_hz=self.control_rate_hz,
            physics_dt_s=self.sim.physics_dt_s,
            duration_s=self.duration_s,
            altitude_m=self.altitude_m,
        )


def _not_reaching(
    leader: str, ids: Sequence[str], neighbours: Mapping[str, list[str]]
) -> list[str]:
    """Followers from which no chain of 'listens to' links leads to the leader."""
    # Walk backwards from the leader: j reaches the leader if it listens to someone who does.
    reaches = {leader}
    changed = True
    while changed:
        changed = False
        for a in ids:
            if a not in reaches and any(j in reaches for j in neighbours.get(a, [])):
                reaches.add(a)
                changed = True
    return [a for a in ids if a not in reaches]


# ---------------------------------------------------------------------------------------------
# loading


class _StrictLoader(yaml.SafeLoader):
    """SafeLoader that refuses duplicate keys (PyYAML would silently keep the last one)."""


def _construct_mapping(loader: _StrictLoader, node: yaml.MappingNode) -> dict[Any, Any]:
    seen: set[Any] = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node)
        if key in seen:
            raise yaml.constructor.ConstructorError(
                "while constructing a mapping",
                node.start_mark,
                f"found duplicate key {key!r}",
                key_node.start_mark,
            )
        seen.add(key)
    return loader.construct_mapping(node)


_StrictLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)


def _format_path(path: Sequence[str | int]) -> str:
    out = ""
    for p in path:
        if isinstance(p, int):
            out += f"[{p}]"
        else:
            out += ("." if out else "") + p
    return out


def _node_at(root: yaml.Node | None, path: Sequence[str | int]) -> tuple[yaml.Node | None, bool]:
    """The YAML node at `path` (or the deepest ancestor found), and whether it was found."""
    node = root
    for p in path:
        if isinstance(node, yaml.MappingNode):
            hit = [(k, v) for k, v in node.value if k.value == p or k.value == str(p)]
            if not hit:
                return node, False
            node = hit[0][1]
        elif isinstance(node, yaml.SequenceNode) and isinstance(p, int) and p < len(node.value):
            node = node.value[p]
        else:
            return node, False
    return node, True


def _key_node(root: yaml.Node | None, path: Sequence[str | int]) -> yaml.Node | None:
    """The key node of the last element of `path`, for unknown-key errors."""
    parent, found = _node_at(root, path[:-1])
    if found and isinstance(parent, yaml.MappingNode):
        for k, _ in parent.value:
            if k.value == path[-1]:
                return k  # type: ignore[no-any-return]
    return None


def _allowed_keys(path: Sequence[str | int]) -> list[str] | None:
    """Keys a model accepts at `path` (the parent of an unknown key)."""
    hint: Any = Mission
    for p in path:
        hint = _unwrap(hint)
        if isinstance(hint, type) and issubclass(hint, BaseModel) and isinstance(p, str):
            info = hint.model_fields.get(p)
            if info is None:
                return None
            hint = info.annotation
        elif get_origin(hint) is list and isinstance(p, int):
            hint = get_args(hint)[0]
        elif get_origin(hint) is dict:
            hint = get_args(hint)[1]
        else:
            return None
    hint = _unwrap(hint)
    if isinstance(hint, type) and issubclass(hint, BaseModel):
        return list(hint.model_fields)
    return None


def _unwrap(hint: Any) -> Any:
    """Strip Annotated[...] and Optional[...]."""
    while True:
        origin = get_origin(hint)
        if origin is Annotated:
            hint = get_args(hint)[0]
            continue
        args = [a for a in get_args(hint) if a is not type(None)]
        if origin is not None and len(args) == 1 and type(None) in get_args(hint):
            hint = args[0]
            continue
        return hint


def _describe(err: Mapping[str, Any], path: Sequence[str | int]) -> str:
    kind = err["type"]
    given = err.get("input")
    if kind == "extra_forbidden":
        allowed = _allowed_keys(path[:-1])
        where = f"; allowed here: {', '.join(allowed)}" if allowed else ""
        return f"no key {path[-1]!r} here{where}"
    if kind == "missing":
        return "a value (this key is required)"
    msg = str(err["msg"])
    msg = msg.removeprefix("Value error, ")
    msg = msg[0].lower() + msg[1:] if msg else msg
    msg = msg.removeprefix("input should be ")
    if kind in ("value_error", "assertion_error"):
        return msg
    if kind in ("enum", "literal_error"):
        msg = "one of " + msg
    elif kind in ("greater_than", "greater_than_equal", "less_than", "less_than_equal"):
        msg = "a value " + msg
    shown = repr(given)
    if len(shown) > 60:
        shown = shown[:57] + "..."
    return f"{msg}, got {shown}"


def _errors(exc: ValidationError) -> Iterator[tuple[tuple[str | int, ...], str]]:
    for err in exc.errors():
        # '[key]' marks an error in a mapping's key rather than its value: the path is the same
        loc: tuple[str | int, ...] = tuple(p for p in err["loc"] if p != "[key]")
        original = (err.get("ctx") or {}).get("error")
        if isinstance(original, _FieldError):
            yield loc + original.path, original.expected
        else:
            yield loc, _describe(err, loc)


def mission_from_dict(data: Any, path: str = "<mission>", root: yaml.Node | None = None) -> Mission:
    """Validate already-parsed mission data; errors name `path` (and a line, given `root`)."""
    if not isinstance(data, dict):
        raise MissionError(
            path, "", f"a mapping of mission keys at the top, got {type(data).__name__}"
        )
    try:
        mission = Mission.model_validate(data)
    except ValidationError as exc:
        found = list(_errors(exc))
        # An unknown key is usually a misspelt known one: report it before the 'missing' it causes.
        kinds = [e["type"] for e in exc.errors()]
        first = kinds.index("extra_forbidden") if "extra_forbidden" in kinds else 0
        loc, expected = found[first]
        node = _key_node(root, loc) if root is not None and loc else None
        if node is None:
            node, _ = _node_at(root, loc)
        line = node.start_mark.line + 1 if node is not None else None
        more = exc.error_count() - 1
        if more:
            expected += f" (and {more} more problem{'s' if more > 1 else ''})"
        raise MissionError(path, _format_path(loc), expected, line) from None
    mission._source = path
    return mission


def load_mission(path: str | Path) -> Mission:
    """Read and validate a mission file; raises MissionError (file, line, field, expected)."""
    name = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise MissionError(name, "", f"a readable mission file ({exc.strerror or exc})") from None
    except UnicodeDecodeError:
        raise MissionError(name, "", "a UTF-8 text file") from None
    try:
        data = yaml.load(text, Loader=_StrictLoader)  # a SafeLoader subclass
        root = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line = mark.line + 1 if mark is not None else None
        problem = exc.problem or "invalid YAML"
        context = f" ({exc.context})" if exc.context else ""
        raise MissionError(name, "", f"valid YAML: {problem}{context}", line) from None
    except yaml.YAMLError as exc:
        raise MissionError(name, "", f"valid YAML: {exc}") from None
    if data is None:
        raise MissionError(name, "", "a mission (the file is empty)")
    return mission_from_dict(data, name, root)
