"""Ground truth: a JSON-lines log written as the run goes, and edge-triggered collision events.

Each line is one JSON object: {"t": s, "kind": "state", "aircraft": id, "x", "y", "alt",
"heading_deg" (compass), "speed", "mode", "armed"} or {"t", "kind": "event", "aircraft",
"event", "text"}. Lines are flushed as written so a killed run keeps what it had.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from typing import IO

import numpy as np

from vehicle_sim.world import Contacts


@dataclass(frozen=True, slots=True)
class SimEvent:
    t: float  # simulated seconds
    aircraft: str
    kind: str  # collision, mode, failsafe, armed, ...
    text: str


class TruthLog:
    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = os.fspath(path)
        self._f: IO[str] | None = open(self.path, "w", encoding="utf-8")  # noqa: SIM115

    def state(
        self,
        t: float,
        ids: list[str],
        q: np.ndarray,
        heading_deg: np.ndarray,
        v: np.ndarray,
        alt: np.ndarray,
        modes: list[str],
        armed: list[bool],
    ) -> None:
        if self._f is None:
            return
        lines = []
        for i, aid in enumerate(ids):
            lines.append(
                json.dumps(
                    {
                        "t": round(t, 4),
                        "kind": "state",
                        "aircraft": aid,
                        "x": round(float(q[i, 0]), 4),
                        "y": round(float(q[i, 1]), 4),
                        "alt": round(float(alt[i]), 3),
                        "heading_deg": round(float(heading_deg[i]), 2),
                        "speed": round(float(v[i]), 4),
                        "mode": modes[i],
                        "armed": armed[i],
                    }
                )
            )
        self._f.write("\n".join(lines) + "\n")
        self._f.flush()

    def event(self, ev: SimEvent) -> None:
        if self._f is None:
            return
        self._f.write(
            json.dumps(
                {
                    "t": round(ev.t, 4),
                    "kind": "event",
                    "aircraft": ev.aircraft,
                    "event": ev.kind,
                    "text": ev.text,
                }
            )
            + "\n"
        )
        self._f.flush()

    def close(self) -> None:
        if self._f is not None:
            self._f.flush()
            self._f.close()
            self._f = None


class CollisionMonitor:
    """Reports a contact once when it starts (not on every step while it lasts)."""

    def __init__(self) -> None:
        self._obs: set[tuple[int, int]] = set()
        self._ac: set[tuple[int, int]] = set()

    @property
    def in_contact(self) -> bool:
        return bool(self._obs or self._ac)

    def new_contacts(self, c: Contacts) -> tuple[list[tuple[int, int]], list[tuple[int, int]]]:
        obs = {(int(a), int(b)) for a, b in c.obstacle}
        ac = {(int(a), int(b)) for a, b in c.aircraft}
        new_o = sorted(obs - self._obs)
        new_a = sorted(ac - self._ac)
        self._obs, self._ac = obs, ac
        return new_o, new_a
