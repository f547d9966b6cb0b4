"""Payload schema: every encoder matches its model; commands are validated strictly."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from guidance.bridge import schema
from guidance.bridge.schema import (
    AckMessage,
    CommandRefused,
    EventMessage,
    MetricsMessage,
    StateMessage,
    StatusMessage,
    parse_command,
)
from guidance.events import (
    AircraftStatus,
    EventKind,
    FleetSnapshot,
    OperatorCommand,
    Phase,
    ServiceEvent,
)

ROOT = Path(__file__).parents[2]


def _status(**kw: object) -> AircraftStatus:
    base: dict[str, object] = dict(
        id="u1",
        system_id=1,
        phase=Phase.FORMATION,
        lat_deg=47.397742,
        lon_deg=8.545594,
        alt_m=50.0,
        x_m=12.5,
        y_m=-3.0,
        heading_rad=0.0,
        speed_m_s=15.0,
        link_ok=True,
        last_seen_s=0.04,
        distance_to_target_m=250.0,
    )
    base.update(kw)
    return AircraftStatus(**base)  # type: ignore[arg-type]


def test_state_encoder_matches_the_model_and_converts_headings() -> None:
    snap = FleetSnapshot(
        12.3,
        246,
        (
            _status(),
            _status(id="u2", system_id=2, heading_rad=math.pi / 2, phase=Phase.LOST),
            _status(id="u3", system_id=3, heading_rad=-math.pi / 2, lat_deg=float("nan")),
        ),
        0.75,
    )
    msg = StateMessage.model_validate_json(schema.encode_state(snap, 1.7e9))
    assert (msg.t_s, msg.tick, msg.formation_error_m, msg.wall_time_s) == (12.3, 246, 0.75, 1.7e9)
    assert [a.id for a in msg.aircraft] == ["u1", "u2", "u3"]
    # ENU east = compass 90; ENU north = compass 0; ENU south = compass 180
    assert [a.heading_deg for a in msg.aircraft] == [90.0, 0.0, 180.0]
    assert msg.aircraft[1].phase is Phase.LOST
    assert msg.aircraft[2].lat_deg is None  # unknown, not NaN (NaN is not JSON)
    assert msg.aircraft[0].model_dump(exclude={"heading_deg"}) == {
        **{
            k: getattr(snap.aircraft[0], k)
            for k in msg.aircraft[0].model_dump()
            if k != "heading_deg"
        },
    }


def test_state_encoded_in_slices_is_the_state_encoded_whole() -> None:
    """The bridge encodes a fleet in slices (encode_aircraft) joined by encode_state_from."""
    fleet = tuple(
        _status(
            id=f"u{k}",
            system_id=k,
            heading_rad=[0.0, math.inf, -math.inf, math.nan][k % 4],
            speed_m_s=math.inf if k == 7 else 15.0,
            phase=list(Phase)[k % len(Phase)],
        )
        for k in range(1, 61)
    )
    for n in (0, 1, 25, 60):
        snap = FleetSnapshot(1.5, 30, fleet[:n], math.nan)
        whole = schema.encode_state(snap, 1.7e9)
        part = fleet[:n]
        sliced = b",".join(schema.encode_aircraft(part[i : i + 25]) for i in range(0, n, 25))
        assert schema.encode_state_from(snap, 1.7e9, sliced) == whole
        msg = StateMessage.model_validate_json(whole)
        assert [a.id for a in msg.aircraft] == [a.id for a in fleet[:n]]
        assert msg.formation_error_m is None
        for a, src in zip(msg.aircraft, fleet, strict=False):
            assert a.phase is src.phase
            # a heading that is not finite is unknown on the wire, in both units
            finite = math.isfinite(src.heading_rad)
            assert (a.heading_rad is None, a.heading_deg is None) == (not finite, not finite)
            assert a.speed_m_s == (None if src.speed_m_s == math.inf else 15.0)


def test_event_ack_status_metrics_encoders_match_their_models() -> None:
    ev = ServiceEvent(3.5, EventKind.NEAR_MISS, "u2", "0.2 m from obstacle o1")
    e = EventMessage.model_validate_json(schema.encode_event(ev, 7))
    assert (e.seq, e.t_s, e.kind, e.aircraft, e.detail, e.dropped) == (
        7,
        3.5,
        "near_miss",
        "u2",
        "0.2 m from obstacle o1",
        0,
    )
    d = EventMessage.model_validate_json(schema.encode_dropped(4, 10, 13, None))
    assert (d.seq, d.kind, d.dropped) == (None, "events_dropped", 4)
    a = AckMessage.model_validate_json(schema.encode_ack("c1", "pause", True, "ok", "service"))
    assert (a.command_id, a.command, a.accepted, a.reason, a.stage) == (
        "c1",
        "pause",
        True,
        "ok",
        "service",
    )
    s = StatusMessage.model_validate_json(schema.encode_status("offline", "gcs", "fig8"))
    assert (s.status, s.client_id, s.mission) == ("offline", "gcs", "fig8")
    np = pytest.importorskip("numpy")
    m = MetricsMessage.model_validate_json(
        schema.encode_metrics(
            {"arrival": np.float64(41.0), "per": np.array([1.0, np.nan]), "ok": True, "n": None},
            "fig8",
        )
    )
    assert m.metrics == {"arrival": 41.0, "per": [1.0, None], "ok": True, "n": None}


def test_every_event_kind_of_the_service_has_a_wire_kind() -> None:
    assert {k.value for k in EventKind} <= {k.value for k in schema.BridgeEventKind}


def _cmd(**kw: object) -> bytes:
    return json.dumps({"schema_version": 1, "command_id": "c1", **kw}).encode()


@pytest.mark.parametrize(
    ("payload", "expected"),
    [
        (_cmd(command="pause"), OperatorCommand("c1", "pause")),
        (_cmd(command="resume"), OperatorCommand("c1", "resume")),
        (_cmd(command="abort"), OperatorCommand("c1", "abort")),
        (
            _cmd(command="set_target", x_m=1, y_m=-2.5),
            OperatorCommand("c1", "set_target", {"x_m": 1.0, "y_m": -2.5}),
        ),
        (
            _cmd(command="set_formation", offsets={"u2": [-10, 5], "u3": [-10, -5]}),
            OperatorCommand(
                "c1", "set_formation", {"offsets": {"u2": (-10.0, 5.0), "u3": (-10.0, -5.0)}}
            ),
        ),
        (
            _cmd(command="add_obstacle", id="o7", x_m=5, y_m=6, radius_m=2),
            OperatorCommand(
                "c1", "add_obstacle", {"id": "o7", "x_m": 5.0, "y_m": 6.0, "radius_m": 2.0}
            ),
        ),
        (
            _cmd(command="remove_obstacle", id="o7"),
            OperatorCommand("c1", "remove_obstacle", {"id": "o7"}),
        ),
    ],
)
def test_valid_commands_become_operator_commands(payload: bytes, expected: OperatorCommand) -> None:
    assert parse_command(payload, 16384) == expected


@pytest.mark.parametrize(
    ("payload", "reason", "command_id"),
    [
        (b"\x00\x01garbage", "not JSON", None),
        (b"42", "JSON object", None),
        (b'{"command_id": "c1", "command": "pause"}', "schema_version", "c1"),
        (_cmd(command="pause", schema_version=True), "schema_version", "c1"),
        (_cmd(command="loop_the_loop"), "unknown command 'loop_the_loop'", "c1"),
        (_cmd(), "unknown command None", "c1"),
        (_cmd(command="set_target", x_m="1", y_m=2), "x_m", "c1"),
        (_cmd(command="set_target", x_m=1), "y_m", "c1"),
        (
            b'{"schema_version":1,"command_id":"c1","command":"set_target","x_m":NaN,"y_m":0}',
            "finite",
            "c1",
        ),
        (_cmd(command="set_formation", offsets={}), "offsets", "c1"),
        (_cmd(command="set_formation", offsets={"u2": [1, 2, 3]}), "offsets", "c1"),
        (_cmd(command="add_obstacle", id="o", x_m=0, y_m=0, radius_m=0), "radius_m", "c1"),
        (_cmd(command="pause", extra=1), "extra", "c1"),
        (
            json.dumps({"schema_version": 1, "command_id": "bad id!", "command": "pause"}).encode(),
            "command_id",
            "bad id!",
        ),
        (
            json.dumps({"schema_version": 1, "command_id": "x" * 65, "command": "pause"}).encode(),
            "command_id",
            None,
        ),
        (_cmd(command="pause", pad="x" * 5000), "payload too large: 5", None),
    ],
)
def test_malformed_commands_are_refused(
    payload: bytes, reason: str, command_id: str | None
) -> None:
    with pytest.raises(CommandRefused) as err:
        parse_command(payload, 4096)
    assert reason in err.value.reason
    assert err.value.command_id == command_id
    assert len(err.value.reason) <= 300


def test_committed_json_schema_is_the_generated_one() -> None:
    committed = json.loads((ROOT / "docs" / "mqtt-schema.json").read_text())
    assert committed == json.loads(json.dumps(schema.json_schema()))
    assert set(committed["topics"]) == {"state", "events", "metrics", "status", "cmd", "cmd/ack"}
    assert committed["schema_version"] == schema.SCHEMA_VERSION
