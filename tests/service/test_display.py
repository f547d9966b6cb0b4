"""The live view renders what it is given (phases, distances, formation error, events)."""

from __future__ import annotations

import math

from rich.console import Console

from guidance.display import LiveView, render
from guidance.events import AircraftStatus, EventKind, FleetSnapshot, Phase, ServiceEvent


def status(name: str, phase: Phase, dist: float, link_ok: bool = True) -> AircraftStatus:
    return AircraftStatus(
        name, 1, phase, 47.0, 8.0, 50.0, 1.0, 2.0, math.pi / 2, 2.5, link_ok, 0.01, dist
    )


def text_of(renderable: object) -> str:
    console = Console(width=140, record=True, color_system=None)
    console.print(renderable)
    return console.export_text()


def test_render_shows_phase_distance_and_formation_error() -> None:
    snap = FleetSnapshot(
        3.25,
        65,
        (status("uav1", Phase.FORMATION, 4.321), status("uav2", Phase.LOST, 7.0, False)),
        0.123,
    )
    out = text_of(render(snap, ["  3.00  uav2     link_lost"]))
    assert "t =   3.25 s" in out and "0.123 m" in out
    assert "formation" in out and "lost" in out and "4.32" in out
    assert "uav2" in out and "link_lost" in out
    assert " 0 " in out  # heading north, compass 0


def test_live_view_observer_keeps_latest_state_and_events() -> None:
    view = LiveView(Console(file=open("/dev/null", "w"), width=100), refresh_hz=1.0)  # noqa: SIM115
    view.on_event(ServiceEvent(1.0, EventKind.LINK_LOST, "uav3", "nothing heard for 3.0 s"))
    view.on_state(FleetSnapshot(1.0, 20, (status("uav3", Phase.LOST, 1.0, False),), math.nan))
    out = text_of(view._renderable())
    assert "uav3" in out and "nothing heard" in out and "formation error -" in out
    view.console.file.close()
