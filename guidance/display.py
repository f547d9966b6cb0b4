"""The terminal's live view of a flight (rich): phase per aircraft, distance to target,
formation error, recent events. A `FleetObserver`: it only stores what it is given; the
redraw runs on rich's own refresh thread at a few Hz, so it never slows a control tick.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from typing import Any

from rich.console import Console, Group
from rich.live import Live
from rich.table import Table
from rich.text import Text

from guidance.events import FleetSnapshot, OperatorCommand, Phase, ServiceEvent

_PHASE_STYLE = {
    Phase.CONNECTING: "yellow",
    Phase.TAKEOFF: "cyan",
    Phase.ENTERING: "cyan",
    Phase.FORMATION: "green",
    Phase.PAUSED: "magenta",
    Phase.ARRIVED: "bold green",
    Phase.LOST: "bold red",
    Phase.HANDED_BACK: "blue",
    Phase.EXTERNAL: "bold yellow",
}


def _num(x: float, fmt: str = ".2f", unit: str = "") -> str:
    return "-" if not math.isfinite(x) else f"{x:{fmt}}{unit}"


def render(snapshot: FleetSnapshot | None, events: list[str], title: str = "") -> Group:
    """The view of one snapshot (pure: a rich renderable)."""
    table = Table(title=title or None, expand=False)
    for col in ("aircraft", "sys", "phase", "x m", "y m", "hdg deg", "v m/s", "to slot m", "link"):
        table.add_column(col, justify="right" if col not in ("aircraft", "phase") else "left")
    head = Text("waiting for the first tick", style="dim")
    if snapshot is not None:
        for a in snapshot.aircraft:
            compass = (90.0 - math.degrees(a.heading_rad)) % 360.0
            link = Text("ok", style="green") if a.link_ok else Text("lost", style="bold red")
            table.add_row(
                a.id,
                str(a.system_id),
                Text(a.phase.value, style=_PHASE_STYLE.get(a.phase, "")),
                _num(a.x_m),
                _num(a.y_m),
                _num(compass, ".0f"),
                _num(a.speed_m_s),
                _num(a.distance_to_target_m),
                link,
            )
        head = Text(
            f"t = {snapshot.t_s:6.2f} s   tick {snapshot.tick}   formation error "
            f"{_num(snapshot.formation_error_m, '.3f', ' m')}"
        )
    log = Text("\n".join(events[-6:]), style="dim")
    return Group(head, table, log)


class LiveView:
    """`with LiveView(console) as view: service.add_observer(view)`."""

    def __init__(self, console: Console | None = None, title: str = "", refresh_hz: float = 4.0):
        self.console = console or Console(stderr=True)
        self.title = title
        self._snapshot: FleetSnapshot | None = None
        self._events: deque[str] = deque(maxlen=50)
        self._lock = threading.Lock()
        self._live = Live(
            console=self.console,
            refresh_per_second=refresh_hz,
            get_renderable=self._renderable,
            transient=False,
        )

    def _renderable(self) -> Group:
        with self._lock:
            return render(self._snapshot, list(self._events), self.title)

    def __enter__(self) -> LiveView:
        self._live.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self._live.stop()

    # FleetObserver
    def on_state(self, snapshot: FleetSnapshot) -> None:
        with self._lock:
            self._snapshot = snapshot

    def on_event(self, event: ServiceEvent) -> None:
        who = event.aircraft or "fleet"
        with self._lock:
            self._events.append(f"{event.t_s:7.2f}  {who:<8} {event.kind.value:<13} {event.detail}")

    def on_metrics(self, metrics: dict[str, object]) -> None:
        with self._lock:
            self._events.append(f"metrics: {len(metrics)} values")

    def on_command_result(self, command: OperatorCommand, accepted: bool, reason: str) -> None:
        verdict = "accepted" if accepted else "refused"
        with self._lock:
            self._events.append(f"command {command.kind} {verdict}: {reason}")
