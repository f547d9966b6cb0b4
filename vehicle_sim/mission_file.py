"""The parts of a mission YAML file that the simulator reads (independently of guidance.mission).

Only the keys the simulator needs are read; every other key is ignored (the guidance service
validates the whole file). Errors name the file, the field and what was expected.

URL convention (RULES.md): the aircraft's `url` is what the SERVICE dials.
`udpin://H:P` (or MAVProxy's `udpin:H:P`): the service listens on P, so the simulated aircraft
sends to 127.0.0.1:P and answers whoever talks to it (PX4 SITL: instance i -> 14540 + i).
`udpout://H:P` (or `udpout:H:P`): the simulator listens on P.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import yaml

Flavour = Literal["px4", "ardupilot"]
LinkDirection = Literal["sim_sends", "sim_listens"]


class SimConfigError(ValueError):
    """A mission file (or CLI value) the simulator cannot use: names source, field, expectation."""

    def __init__(self, source: str, field_name: str, expected: str) -> None:
        self.source = source
        self.field_name = field_name
        self.expected = expected
        where = f"{source}: {field_name}" if field_name else source
        super().__init__(f"{where}: {expected}")


@dataclass(frozen=True, slots=True)
class SimUrl:
    """Where one simulated aircraft sends or listens, derived from the service's URL."""

    direction: LinkDirection  # sim_sends: the service listens (udpin); sim_listens: udpout
    host: str
    port: int

    def service_url(self) -> str:
        """The URL as the service should dial it (MAVSDK form)."""
        scheme = "udpin" if self.direction == "sim_sends" else "udpout"
        return f"{scheme}://{self.host}:{self.port}"


_URL_RE = re.compile(r"^(udpin|udpout|udp)(?::|://)(?P<host>[^:/]*):(?P<port>\d+)$")


def parse_sim_url(url: str, source: str = "<url>", field_name: str = "url") -> SimUrl:
    """Parse `udpin://H:P`, `udpout://H:P` (or the MAVProxy forms `udpin:H:P`, `udpout:H:P`)."""
    m = _URL_RE.match(url.strip())
    if m is None:
        raise SimConfigError(
            source,
            field_name,
            f"a UDP URL udpin://HOST:PORT or udpout://HOST:PORT (or udpin:HOST:PORT), got {url!r}"
            " (the simulator speaks UDP only)",
        )
    scheme = m.group(1)
    port = int(m.group("port"))
    if not 0 <= port <= 65535:
        raise SimConfigError(source, field_name, f"a port in 0..65535, got {port}")
    host = m.group("host") or "127.0.0.1"
    if host in ("0.0.0.0", ""):
        host = "127.0.0.1"
    # MAVSDK's deprecated udp:// means listen (udpin)
    direction: LinkDirection = "sim_listens" if scheme == "udpout" else "sim_sends"
    return SimUrl(direction, host, port)


@dataclass(frozen=True, slots=True)
class AircraftSpec:
    id: str
    system_id: int
    url: SimUrl
    flavour: Flavour
    auto: bool = False  # the file said `autopilot: auto` (so --flavour may choose)


@dataclass(frozen=True, slots=True)
class ObstacleSpec:
    id: str
    centre: tuple[float, float]
    radius: float


@dataclass(frozen=True, slots=True)
class StartSpec:
    x: float
    y: float
    heading_deg: float  # compass: 0 north, 90 east
    speed_m_s: float
    alt_m: float | None = None


@dataclass(frozen=True, slots=True)
class RangeSensorSpec:
    enabled: bool = False
    range_m: float = 5.0
    rate_hz: float = 10.0


@dataclass(frozen=True, slots=True)
class LimitsSpec:
    r_min_m: float = 0.5
    n_max_g: float = 10.0
    v_min_m_s: float = 1.0
    v_max_m_s: float = 7.0
    a_t_max_m_s2: float = 5.0
    w_max_rad_s: float | None = None
    heading_tau_s: float = 0.05  # the simulated autopilot's heading / speed holds
    speed_tau_s: float = 0.05


@dataclass(frozen=True, slots=True)
class SimSection:
    physics_dt_s: float = 0.01
    speed: float = 10.0
    seed: int = 0
    start: Mapping[str, StartSpec] = field(default_factory=dict)
    start_frozen: bool = True
    start_on_ground: bool = False
    extra_obstacles: tuple[ObstacleSpec, ...] = ()
    telemetry_rate_hz: float = 50.0
    range_sensor: RangeSensorSpec = RangeSensorSpec()
    position_noise_m: float = 0.0


@dataclass(frozen=True, slots=True)
class SigningSpec:
    key_env: str | None = None
    key_file: str | None = None


@dataclass(frozen=True, slots=True)
class SimMission:
    """What the simulator needs from a mission file."""

    source: str
    origin_lat_deg: float
    origin_lon_deg: float
    origin_alt_m: float
    aircraft: tuple[AircraftSpec, ...]
    obstacles: tuple[ObstacleSpec, ...]
    limits: LimitsSpec
    altitude_m: float
    sim: SimSection
    signing: SigningSpec | None = None

    def all_obstacles(self) -> tuple[ObstacleSpec, ...]:
        """The simulator's world: the mission's obstacles plus sim.extra_obstacles."""
        return self.obstacles + self.sim.extra_obstacles


class _Reader:
    """Typed access to a YAML mapping with errors naming the dotted field."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, fname: str, expected: str) -> SimConfigError:
        return SimConfigError(self.source, fname, expected)

    def mapping(self, value: Any, fname: str) -> Mapping[str, Any]:
        if value is None:
            return {}
        if not isinstance(value, Mapping):
            raise self.fail(fname, f"a mapping, got {type(value).__name__}")
        return value

    def number(
        self,
        m: Mapping[str, Any],
        key: str,
        fname: str,
        default: float | None = None,
        positive: bool = False,
        nonneg: bool = False,
    ) -> float:
        if key not in m or m[key] is None:
            if default is None:
                raise self.fail(f"{fname}.{key}" if fname else key, "a number (missing)")
            return default
        v = m[key]
        name = f"{fname}.{key}" if fname else key
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(float(v)):
            raise self.fail(name, f"a finite number, got {v!r}")
        fv = float(v)
        if positive and not fv > 0.0:
            raise self.fail(name, f"a number > 0, got {v!r}")
        if nonneg and fv < 0.0:
            raise self.fail(name, f"a number >= 0, got {v!r}")
        return fv

    def boolean(self, m: Mapping[str, Any], key: str, fname: str, default: bool) -> bool:
        v = m.get(key, default)
        if not isinstance(v, bool):
            raise self.fail(f"{fname}.{key}", f"true or false, got {v!r}")
        return v

    def xy(self, v: Any, fname: str) -> tuple[float, float]:
        if (
            not isinstance(v, list | tuple)
            or len(v) != 2
            or not all(
                isinstance(c, int | float) and not isinstance(c, bool) and math.isfinite(c)
                for c in v
            )
        ):
            raise self.fail(fname, f"a pair of finite numbers [x, y], got {v!r}")
        return (float(v[0]), float(v[1]))

    def obstacles(self, v: Any, fname: str) -> tuple[ObstacleSpec, ...]:
        if v is None:
            return ()
        if not isinstance(v, list):
            raise self.fail(fname, f"a list of {{id, centre, radius}}, got {type(v).__name__}")
        out = []
        for k, item in enumerate(v):
            m = self.mapping(item, f"{fname}[{k}]")
            oid = str(m.get("id", f"{fname}{k}"))
            centre = self.xy(m.get("centre"), f"{fname}[{k}].centre")
            radius = self.number(m, "radius", f"{fname}[{k}]", positive=True)
            out.append(ObstacleSpec(oid, centre, radius))
        return tuple(out)


def parse_sim_mission(
    data: Any, source: str = "<mission>", flavour_for_auto: Flavour = "px4"
) -> SimMission:
    """Read the simulator's part of an already-loaded mission mapping."""
    r = _Reader(source)
    top = r.mapping(data, "")
    origin = r.mapping(top.get("origin"), "origin")
    if not origin:
        raise r.fail("origin", "a mapping {lat_deg, lon_deg, alt_m} (missing)")
    lat = r.number(origin, "lat_deg", "origin")
    lon = r.number(origin, "lon_deg", "origin")
    if not -90.0 <= lat <= 90.0:
        raise r.fail("origin.lat_deg", f"a latitude in [-90, 90], got {lat}")
    if not -180.0 <= lon <= 180.0:
        raise r.fail("origin.lon_deg", f"a longitude in [-180, 180], got {lon}")
    alt0 = r.number(origin, "alt_m", "origin", default=0.0)

    raw_ac = top.get("aircraft")
    if not isinstance(raw_ac, list) or not raw_ac:
        raise r.fail("aircraft", "a non-empty list of {id, system_id, url, autopilot}")
    aircraft: list[AircraftSpec] = []
    seen_ids: set[str] = set()
    seen_sys: set[int] = set()
    for k, item in enumerate(raw_ac):
        m = r.mapping(item, f"aircraft[{k}]")
        aid = m.get("id")
        if not isinstance(aid, str) or not aid:
            raise r.fail(f"aircraft[{k}].id", f"a non-empty string, got {aid!r}")
        if aid in seen_ids:
            raise r.fail(f"aircraft[{k}].id", f"a unique id, {aid!r} appears twice")
        sysid = m.get("system_id")
        if isinstance(sysid, bool) or not isinstance(sysid, int) or not 1 <= sysid <= 254:
            raise r.fail(f"aircraft[{k}].system_id", f"an integer in 1..254, got {sysid!r}")
        if sysid in seen_sys:
            raise r.fail(f"aircraft[{k}].system_id", f"a unique system id, {sysid} appears twice")
        url = m.get("url")
        if not isinstance(url, str):
            raise r.fail(f"aircraft[{k}].url", f"a URL string, got {url!r}")
        sim_url = parse_sim_url(url, source, f"aircraft[{k}].url")
        ap = m.get("autopilot", "auto")
        if ap not in ("px4", "ardupilot", "auto"):
            raise r.fail(f"aircraft[{k}].autopilot", f"px4, ardupilot or auto, got {ap!r}")
        flav: Flavour = flavour_for_auto if ap == "auto" else ap
        seen_ids.add(aid)
        seen_sys.add(sysid)
        aircraft.append(AircraftSpec(aid, sysid, sim_url, flav, auto=ap == "auto"))

    obstacles = r.obstacles(top.get("obstacles"), "obstacles")
    lm = r.mapping(top.get("limits"), "limits")
    d = LimitsSpec()
    w_max = lm.get("w_max_rad_s")
    limits = LimitsSpec(
        r_min_m=r.number(lm, "r_min_m", "limits", d.r_min_m, positive=True),
        n_max_g=r.number(lm, "n_max_g", "limits", d.n_max_g, positive=True),
        v_min_m_s=r.number(lm, "v_min_m_s", "limits", d.v_min_m_s, positive=True),
        v_max_m_s=r.number(lm, "v_max_m_s", "limits", d.v_max_m_s, positive=True),
        a_t_max_m_s2=r.number(lm, "a_t_max_m_s2", "limits", d.a_t_max_m_s2, positive=True),
        w_max_rad_s=None if w_max is None else r.number(lm, "w_max_rad_s", "limits", positive=True),
        heading_tau_s=r.number(lm, "heading_tau_s", "limits", d.heading_tau_s, positive=True),
        speed_tau_s=r.number(lm, "speed_tau_s", "limits", d.speed_tau_s, positive=True),
    )
    if not limits.v_min_m_s < limits.v_max_m_s:
        raise r.fail("limits.v_min_m_s", "a value below limits.v_max_m_s")
    altitude = r.number(top, "altitude_m", "", default=50.0)

    sm = r.mapping(top.get("sim"), "sim")
    ds = SimSection()
    start_raw = r.mapping(sm.get("start"), "sim.start")
    starts: dict[str, StartSpec] = {}
    for aid, sv in start_raw.items():
        if aid not in seen_ids:
            raise r.fail(
                f"sim.start.{aid}", f"an aircraft id of the mission, one of {sorted(seen_ids)}"
            )
        s = r.mapping(sv, f"sim.start.{aid}")
        alt_v = s.get("alt_m")
        starts[aid] = StartSpec(
            x=r.number(s, "x", f"sim.start.{aid}"),
            y=r.number(s, "y", f"sim.start.{aid}"),
            heading_deg=r.number(s, "heading_deg", f"sim.start.{aid}", default=0.0),
            speed_m_s=r.number(s, "speed_m_s", f"sim.start.{aid}", default=limits.v_min_m_s),
            alt_m=None if alt_v is None else r.number(s, "alt_m", f"sim.start.{aid}"),
        )
    rs = r.mapping(sm.get("range_sensor"), "sim.range_sensor")
    seed = sm.get("seed", ds.seed)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise r.fail("sim.seed", f"a non-negative integer, got {seed!r}")
    sim = SimSection(
        physics_dt_s=r.number(sm, "physics_dt_s", "sim", ds.physics_dt_s, positive=True),
        speed=r.number(sm, "speed", "sim", ds.speed, positive=True),
        seed=seed,
        start=starts,
        start_frozen=r.boolean(sm, "start_frozen", "sim", ds.start_frozen),
        start_on_ground=r.boolean(sm, "start_on_ground", "sim", ds.start_on_ground),
        extra_obstacles=r.obstacles(sm.get("extra_obstacles"), "sim.extra_obstacles"),
        telemetry_rate_hz=r.number(
            sm, "telemetry_rate_hz", "sim", ds.telemetry_rate_hz, positive=True
        ),
        range_sensor=RangeSensorSpec(
            enabled=r.boolean(rs, "enabled", "sim.range_sensor", False),
            range_m=r.number(rs, "range_m", "sim.range_sensor", 5.0, positive=True),
            rate_hz=r.number(rs, "rate_hz", "sim.range_sensor", 10.0, positive=True),
        ),
        position_noise_m=r.number(sm, "position_noise_m", "sim", 0.0, nonneg=True),
    )
    if sim.physics_dt_s > 0.1:
        raise r.fail("sim.physics_dt_s", f"a step of at most 0.1 s, got {sim.physics_dt_s}")

    signing: SigningSpec | None = None
    link = r.mapping(top.get("link"), "link")
    sg = link.get("signing")
    if sg is not None:
        sgm = r.mapping(sg, "link.signing")
        ke, kf = sgm.get("key_env"), sgm.get("key_file")
        if ke is None and kf is None:
            raise r.fail("link.signing", "key_env or key_file (or signing: null)")
        if ke is not None and not isinstance(ke, str):
            raise r.fail("link.signing.key_env", f"an environment variable name, got {ke!r}")
        if kf is not None and not isinstance(kf, str):
            raise r.fail("link.signing.key_file", f"a file path, got {kf!r}")
        signing = SigningSpec(ke, kf)
    return SimMission(
        source=source,
        origin_lat_deg=lat,
        origin_lon_deg=lon,
        origin_alt_m=alt0,
        aircraft=tuple(aircraft),
        obstacles=obstacles,
        limits=limits,
        altitude_m=altitude,
        sim=sim,
        signing=signing,
    )


def load_sim_mission(path: str | os.PathLike[str], flavour_for_auto: Flavour = "px4") -> SimMission:
    """Read a mission YAML file for the simulator."""
    p = Path(path)
    source = str(p)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise SimConfigError(source, "", f"a readable file ({exc.strerror or exc})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise SimConfigError(source, "", f"valid YAML{where}") from None
    return parse_sim_mission(data, source, flavour_for_auto)


def load_signing_key(spec: SigningSpec, source: str = "<mission>") -> bytes:
    """The 32-byte MAVLink 2 secret key: 64 hex digits, or a passphrase hashed with SHA-256.

    The passphrase form is MAVProxy's (`signing setup PASSPHRASE` uses sha256 of the text).
    """
    import hashlib

    if spec.key_env is not None:
        text = os.environ.get(spec.key_env)
        if text is None:
            raise SimConfigError(source, "link.signing.key_env", f"${spec.key_env} to be set")
    else:
        assert spec.key_file is not None
        try:
            text = Path(spec.key_file).read_text(encoding="utf-8")
        except OSError as exc:
            raise SimConfigError(
                source, "link.signing.key_file", f"a readable key file ({exc.strerror or exc})"
            ) from None
    text = text.strip()
    if not text:
        raise SimConfigError(source, "link.signing", "a non-empty key")
    if re.fullmatch(r"[0-9a-fA-F]{64}", text):
        return bytes.fromhex(text)
    return hashlib.sha256(text.encode("utf-8")).digest()
