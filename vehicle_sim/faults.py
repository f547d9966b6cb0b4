"""Seeded link faults per aircraft: loss, latency with jitter, duplication, reordering.

Latency and jitter are in SIMULATED seconds (the link belongs to the simulated flight), so
under `--speed K` the wall-clock delay is latency / K and every rate stays consistent.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True)
class LinkFaults:
    loss: float = 0.0  # probability a datagram is dropped
    latency_s: float = 0.0  # added one-way delay, simulated seconds
    jitter_s: float = 0.0  # uniform +- jitter on the delay, simulated seconds
    duplicate: float = 0.0  # probability a datagram is delivered twice
    reorder: float = 0.0  # probability a datagram is held back behind later ones

    def __post_init__(self) -> None:
        for name in ("loss", "duplicate", "reorder"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 <= v <= 1.0):
                raise ValueError(f"LinkFaults.{name} must be a probability in [0, 1], got {v!r}")
        for name in ("latency_s", "jitter_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"LinkFaults.{name} must be finite and >= 0, got {v!r}")

    @property
    def active(self) -> bool:
        return any((self.loss, self.latency_s, self.jitter_s, self.duplicate, self.reorder))


@dataclass
class FaultStats:
    offered: int = 0
    dropped: int = 0
    duplicated: int = 0
    reordered: int = 0
    cut: int = 0


class FaultInjector:
    """Decides, per datagram, whether and after what (simulated) delay each copy is delivered."""

    def __init__(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)
        self.faults = LinkFaults()
        self.is_cut = False
        self.stats = FaultStats()

    def plan(self) -> list[float]:
        """Delays in simulated seconds, one per delivered copy (empty: dropped)."""
        st = self.stats
        st.offered += 1
        if self.is_cut:
            st.cut += 1
            return []
        f = self.faults
        if not f.active:
            return [0.0]
        rng = self.rng
        if f.loss and rng.random() < f.loss:
            st.dropped += 1
            return []
        copies = 1
        if f.duplicate and rng.random() < f.duplicate:
            copies = 2
            st.duplicated += 1
        out = []
        for _ in range(copies):
            d = f.latency_s
            if f.jitter_s:
                d += rng.uniform(-f.jitter_s, f.jitter_s)
            if f.reorder and rng.random() < f.reorder:
                # held back long enough for the following datagrams to overtake it
                d += max(f.latency_s, f.jitter_s, 0.005) * 2.0 + 0.01
                st.reordered += 1
            out.append(max(d, 0.0))
        return out
