"""The MQTT payloads, as versioned pydantic models, and their fast encoders.

Every message is one JSON object with `schema_version` and `type`. Outgoing payloads are
encoded by hand-written dict builders and pydantic-core's serializer (a state for 100
aircraft costs about 0.12 ms, not a pydantic validation per aircraft); the tests hold every
encoder to its model (`extra="forbid"`, all fields required). Incoming commands are
validated by the models. `python -m guidance.bridge` prints the JSON Schema (kept in
docs/mqtt-schema.json).
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Mapping, Sequence
from enum import StrEnum
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, JsonValue, TypeAdapter, ValidationError
from pydantic_core import to_json

from guidance.events import (
    AircraftStatus,
    EventKind,
    FleetSnapshot,
    OperatorCommand,
    Phase,
    ServiceEvent,
)

SCHEMA_VERSION = 1
_ID = Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.:\-]+$")]
_FINITE = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)
Num = float | None  # null: not known yet (e.g. no position before the first fix)


class BridgeEventKind(StrEnum):
    """The service's event kinds, plus the bridge's own overflow report."""

    PHASE = EventKind.PHASE.value
    LINK_LOST = EventKind.LINK_LOST.value
    LINK_BACK = EventKind.LINK_BACK.value
    STALL = EventKind.STALL.value
    ESCAPE_START = EventKind.ESCAPE_START.value
    ESCAPE_END = EventKind.ESCAPE_END.value
    NEAR_MISS = EventKind.NEAR_MISS.value
    COLLISION = EventKind.COLLISION.value
    LEADER_CHANGE = EventKind.LEADER_CHANGE.value
    COMMAND = EventKind.COMMAND.value
    MISSION_END = EventKind.MISSION_END.value
    EVENTS_DROPPED = "events_dropped"  # the bridge's buffer overflowed while the broker was away


# ---------------------------------------------------------------------------- outgoing


class AircraftState(BaseModel):
    """One aircraft in a state message. Local frame: ENU metres around the mission origin."""

    model_config = _FINITE
    id: str
    system_id: int
    phase: Phase
    lat_deg: Num
    lon_deg: Num
    alt_m: Num
    x_m: Num
    y_m: Num
    heading_rad: Num = Field(description="ENU, counter-clockwise from east")
    heading_deg: Num = Field(description="compass: 0 north, 90 east, [0, 360)")
    speed_m_s: Num
    link_ok: bool
    last_seen_s: Num = Field(description="age of the freshest telemetry, vehicle time")
    distance_to_target_m: Num


class StateMessage(BaseModel):
    """`{prefix}/state`, QoS 0, not retained: the latest fleet snapshot at the bridge's rate."""

    model_config = _FINITE
    schema_version: Literal[1]
    type: Literal["state"]
    t_s: float = Field(description="mission time from the vehicles' clocks")
    tick: int
    wall_time_s: float = Field(description="Unix time the bridge encoded this message")
    formation_error_m: Num
    aircraft: list[AircraftState]


class EventMessage(BaseModel):
    """`{prefix}/events`, QoS 1, in order; `seq` counts up by one per service event."""

    model_config = _FINITE
    schema_version: Literal[1]
    type: Literal["event"]
    seq: int | None = Field(description="null only for events_dropped")
    t_s: Num
    kind: BridgeEventKind
    aircraft: str | None = Field(description="null: the whole fleet")
    detail: str
    dropped: int = Field(description="events_dropped: how many (their seqs are missing)")


class MetricsMessage(BaseModel):
    """`{prefix}/metrics`, QoS 1, retained: the final metrics of the flight."""

    model_config = _FINITE
    schema_version: Literal[1]
    type: Literal["metrics"]
    mission: str | None
    metrics: dict[str, JsonValue]


class StatusMessage(BaseModel):
    """`{prefix}/status`, QoS 1, retained; the broker publishes `offline` as our last will."""

    model_config = _FINITE
    schema_version: Literal[1]
    type: Literal["status"]
    status: Literal["online", "offline"]
    client_id: str
    mission: str | None


class AckMessage(BaseModel):
    """`{prefix}/cmd/ack`, QoS 1: the outcome of one command, carrying its id.

    stage "validation": refused by the bridge (never reached the service);
    stage "service": the service's answer.
    """

    model_config = _FINITE
    schema_version: Literal[1]
    type: Literal["ack"]
    command_id: str | None = Field(description="null when the payload had no readable id")
    command: str | None
    accepted: bool
    reason: str
    stage: Literal["validation", "service"]


# ---------------------------------------------------------------------------- incoming


class _Command(BaseModel):
    # strict: "1.5" is not a number and true is not 1 on this topic
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False, strict=True)
    schema_version: Literal[1]
    command_id: _ID


class PauseCommand(_Command):
    """Every aircraft loiters where it is until `resume`."""

    command: Literal["pause"]


class ResumeCommand(_Command):
    command: Literal["resume"]


class AbortCommand(_Command):
    """End the mission now with its final action (loiter or return)."""

    command: Literal["abort"]


class SetTargetCommand(_Command):
    """New formation target, local ENU metres."""

    command: Literal["set_target"]
    x_m: float
    y_m: float


class SetFormationCommand(_Command):
    """New formation offsets {aircraft id: [x_m, y_m]} relative to the leader."""

    command: Literal["set_formation"]
    offsets: Annotated[dict[_ID, tuple[float, float]], Field(min_length=1, max_length=1000)]


class AddObstacleCommand(_Command):
    command: Literal["add_obstacle"]
    id: _ID
    x_m: float
    y_m: float
    radius_m: Annotated[float, Field(gt=0.0)]


class RemoveObstacleCommand(_Command):
    command: Literal["remove_obstacle"]
    id: _ID


CommandMessage = Annotated[
    PauseCommand
    | ResumeCommand
    | AbortCommand
    | SetTargetCommand
    | SetFormationCommand
    | AddObstacleCommand
    | RemoveObstacleCommand,
    Field(discriminator="command"),
]
COMMAND_ADAPTER: TypeAdapter[CommandMessage] = TypeAdapter(CommandMessage)
COMMANDS = (
    "pause",
    "resume",
    "abort",
    "set_target",
    "set_formation",
    "add_obstacle",
    "remove_obstacle",
)


class CommandRefused(ValueError):
    """A command payload that must not reach the service; `reason` goes on the ack topic."""

    def __init__(self, reason: str, command_id: str | None, command: str | None) -> None:
        self.reason = reason
        self.command_id = command_id
        self.command = command
        super().__init__(reason)


def _short(text: str, limit: int = 300) -> str:
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _readable_id(obj: object) -> str | None:
    if isinstance(obj, Mapping):
        cid = obj.get("command_id")
        if isinstance(cid, str) and 0 < len(cid) <= 64:
            return cid
    return None


def parse_command(payload: bytes, max_bytes: int) -> OperatorCommand:
    """Validate one command payload into an OperatorCommand, or raise CommandRefused."""
    if len(payload) > max_bytes:
        raise CommandRefused(f"payload too large: {len(payload)} bytes > {max_bytes}", None, None)
    try:
        obj = json.loads(payload)
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CommandRefused(_short(f"not JSON: {exc}"), None, None) from None
    if not isinstance(obj, dict):
        raise CommandRefused(f"expected a JSON object, got {type(obj).__name__}", None, None)
    cid = _readable_id(obj)
    kind = obj.get("command")
    name = kind if isinstance(kind, str) else None
    version = obj.get("schema_version")
    if type(version) is not int or version != SCHEMA_VERSION:
        raise CommandRefused(
            f"schema_version: expected {SCHEMA_VERSION}, got {version!r}",
            cid,
            name,
        )
    if kind not in COMMANDS:
        raise CommandRefused(
            _short(f"unknown command {kind!r}; expected one of {', '.join(COMMANDS)}"), cid, name
        )
    try:
        msg = COMMAND_ADAPTER.validate_json(payload)
    except ValidationError as exc:
        errs = "; ".join(
            f"{'.'.join(str(p) for p in e['loc'][1:]) or '(root)'}: {e['msg']}"
            for e in exc.errors(include_url=False)[:5]
        )
        raise CommandRefused(_short(f"invalid {kind}: {errs}"), cid, name) from None
    return to_operator_command(msg)


def to_operator_command(msg: CommandMessage) -> OperatorCommand:
    """The validated wire command as the service's OperatorCommand (args per events.py)."""
    args: dict[str, object]
    match msg:
        case SetTargetCommand():
            args = {"x_m": msg.x_m, "y_m": msg.y_m}
        case SetFormationCommand():
            args = {"offsets": {k: (v[0], v[1]) for k, v in msg.offsets.items()}}
        case AddObstacleCommand():
            args = {"id": msg.id, "x_m": msg.x_m, "y_m": msg.y_m, "radius_m": msg.radius_m}
        case RemoveObstacleCommand():
            args = {"id": msg.id}
        case _:
            args = {}
    return OperatorCommand(command_id=msg.command_id, kind=msg.command, args=args)


# ---------------------------------------------------------------------------- encoders


def _num(x: float) -> float | None:
    return x if math.isfinite(x) else None


# value of each phase, looked up: `Phase.x.value` is a descriptor call, and an enum member
# left to the serializer takes its slow path (about 40 us more per 100 aircraft)
_PHASE_VALUE = {p: p.value for p in Phase}


def _aircraft(a: AircraftStatus) -> dict[str, Any]:
    # NaN and inf are left to _dumps (inf_nan_mode="null"): one Python call per field fewer
    h = a.heading_rad
    return {
        "id": a.id,
        "system_id": a.system_id,
        "phase": _PHASE_VALUE[a.phase],
        "lat_deg": a.lat_deg,
        "lon_deg": a.lon_deg,
        "alt_m": a.alt_m,
        "x_m": a.x_m,
        "y_m": a.y_m,
        "heading_rad": h,
        "heading_deg": (90.0 - math.degrees(h)) % 360.0,  # compass; NaN if h is not finite
        "speed_m_s": a.speed_m_s,
        "link_ok": a.link_ok,
        "last_seen_s": a.last_seen_s,
        "distance_to_target_m": a.distance_to_target_m,
    }


def _dumps(obj: dict[str, Any] | list[Any]) -> bytes:
    # pydantic-core's serializer: 5x json.dumps for a 100-aircraft state (100 us against 580)
    return to_json(obj, inf_nan_mode="null")


def encode_aircraft(aircraft: Sequence[AircraftStatus]) -> bytes:
    """AircraftState objects, comma-separated: a slice of a StateMessage's `aircraft` array.

    The bridge encodes a large fleet in slices, one per loop callback (see
    `MqttBridge._send_state`); `encode_state_from` joins them.
    """
    return _dumps([_aircraft(a) for a in aircraft])[1:-1]


def encode_state_from(snapshot: FleetSnapshot, wall_time_s: float, aircraft_json: bytes) -> bytes:
    """StateMessage for one snapshot whose aircraft `encode_aircraft` has encoded."""
    head = _dumps(
        {
            "schema_version": SCHEMA_VERSION,
            "type": "state",
            "t_s": snapshot.t_s if math.isfinite(snapshot.t_s) else 0.0,
            "tick": snapshot.tick,
            "wall_time_s": wall_time_s,
            "formation_error_m": _num(snapshot.formation_error_m),
        }
    )
    return b"".join((head[:-1], b',"aircraft":[', aircraft_json, b"]}"))


def encode_state(snapshot: FleetSnapshot, wall_time_s: float) -> bytes:
    """StateMessage for one snapshot."""
    return encode_state_from(snapshot, wall_time_s, encode_aircraft(snapshot.aircraft))


def encode_event(event: ServiceEvent, seq: int) -> bytes:
    """EventMessage for one service event."""
    return _dumps(
        {
            "schema_version": SCHEMA_VERSION,
            "type": "event",
            "seq": seq,
            "t_s": _num(event.t_s),
            "kind": event.kind.value,
            "aircraft": event.aircraft,
            "detail": event.detail,
            "dropped": 0,
        }
    )


def encode_dropped(count: int, first_seq: int | None, last_seq: int | None, t_s: Num) -> bytes:
    """EventMessage reporting `count` QoS 1 messages lost to outbox overflow."""
    seqs = f" (event seq {first_seq}..{last_seq} among them)" if first_seq is not None else ""
    return _dumps(
        {
            "schema_version": SCHEMA_VERSION,
            "type": "event",
            "seq": None,
            "t_s": t_s,
            "kind": BridgeEventKind.EVENTS_DROPPED.value,
            "aircraft": None,
            "detail": f"{count} messages dropped while the broker was away{seqs}",
            "dropped": count,
        }
    )


def _jsonable(value: object) -> JsonValue:
    """Metrics values as JSON: numpy scalars/arrays, tuples and non-finite floats handled."""
    if value is None or isinstance(value, bool | str | int):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    tolist = getattr(value, "tolist", None)  # numpy scalars and arrays
    if callable(tolist):
        return _jsonable(tolist())
    return str(value)


def encode_metrics(metrics: Mapping[str, object], mission: str | None) -> bytes:
    """MetricsMessage (retained)."""
    body = {str(k): _jsonable(v) for k, v in metrics.items()}
    return _dumps(
        {
            "schema_version": SCHEMA_VERSION,
            "type": "metrics",
            "mission": mission,
            "metrics": body,
        }
    )


def encode_status(
    status: Literal["online", "offline"], client_id: str, mission: str | None
) -> bytes:
    """StatusMessage; the `offline` one is also the last will."""
    return _dumps(
        {
            "schema_version": SCHEMA_VERSION,
            "type": "status",
            "status": status,
            "client_id": client_id,
            "mission": mission,
        }
    )


def encode_ack(
    command_id: str | None,
    command: str | None,
    accepted: bool,
    reason: str,
    stage: Literal["validation", "service"],
) -> bytes:
    """AckMessage."""
    return _dumps(
        {
            "schema_version": SCHEMA_VERSION,
            "type": "ack",
            "command_id": command_id,
            "command": command,
            "accepted": accepted,
            "reason": _short(reason),
            "stage": stage,
        }
    )


# ---------------------------------------------------------------------------- JSON Schema

MESSAGES: dict[str, type[BaseModel] | TypeAdapter[Any]] = {
    "state": StateMessage,
    "events": EventMessage,
    "metrics": MetricsMessage,
    "status": StatusMessage,
    "cmd": COMMAND_ADAPTER,
    "cmd/ack": AckMessage,
}


def json_schema() -> dict[str, Any]:
    """One JSON Schema document: the payload of each topic under the prefix."""
    topics: dict[str, Any] = {}
    for topic, model in MESSAGES.items():
        if isinstance(model, TypeAdapter):
            topics[topic] = model.json_schema()
        else:
            topics[topic] = model.model_json_schema()
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "ltm-guidance MQTT payloads",
        "description": "Payload of each topic {prefix}/<key>; every message carries "
        "schema_version and type. Generated by `python -m guidance.bridge`.",
        "schema_version": SCHEMA_VERSION,
        "topics": topics,
    }


def main() -> None:
    """Print the JSON Schema of every topic's payload."""
    sys.stdout.write(json.dumps(json_schema(), indent=2, sort_keys=True) + "\n")
