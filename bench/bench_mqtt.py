"""Benchmark of the MQTT bridge through a real mosquitto.

Run: .venv/bin/python bench/bench_mqtt.py [--seconds 5] [--repeat 6] [--flights 2]  (~2.5 min)
Prints the figures and appends them to bench/RESULTS.md with the command and the date.

1. 100 aircraft, state at 10 Hz (and at the 100 Hz maximum): a 20 Hz asyncio tick loop on
   uvloop doing representative work (numpy pairwise repulsion for 100 aircraft and 200
   obstacles, kinematics; then, with observers only, as the service does, a FleetSnapshot
   of 100 AircraftStatus and the observer calls) in blocks with and without the bridge,
   alternating. Per tick: lateness (wake-up - scheduled), tick-to-wire (wake-up -> end of
   the law's work, where the service sends its setpoints) and the whole tick. The loop
   (TimedLoop) times every callback of the bridge (its tasks' steps and aiomqtt's socket
   callbacks, told apart by guidance.bridge.mqtt.ON_BRIDGE), so the report gives the
   bridge's on-loop time per callback and, per tick, how long a bridge callback held the
   loop after the tick fell due: the bridge's share of that tick's lateness, measured on the
   same ticks (host stalls of 20-64 ms, ~1.6/s on the build VM, decide p99 lateness of any
   block, with or without the bridge). A subscriber in another process counts the state
   messages delivered and their latency (payload wall_time_s -> receipt).
2. The service's real control loop: `guidance fly` of the fig8 mission (5 aircraft) against
   the in-process vehicle_sim, with and without the bridge: the service's own TickStats
   (lateness of the tick, tick -> end of `_tick`), p50 / p99, and the bridge's callbacks.
"""

from __future__ import annotations

import argparse
import asyncio
import collections.abc
import datetime as dt
import json
import math
import os
import platform
import shutil
import socket
import statistics
import subprocess
import sys
import tempfile
import time
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import uvloop
import yaml

from guidance.bridge import MqttBridge, MqttConfig
from guidance.bridge.mqtt import ON_BRIDGE
from guidance.bridge.schema import encode_state
from guidance.events import AircraftStatus, EventKind, FleetSnapshot, Phase, ServiceEvent

ROOT = Path(__file__).parents[1]
RESULTS = Path(__file__).with_name("RESULTS.md")
FIG8 = ROOT / "missions" / "paper-fig8-obstacles.yaml"

SUBSCRIBER = r"""
import asyncio, json, sys, time
import aiomqtt

async def main(port, prefix):
    recv = []
    async with aiomqtt.Client("127.0.0.1", port, max_queued_incoming_messages=0) as c:
        await c.subscribe(prefix + "/state", qos=0)
        await c.subscribe(prefix + "/bench/stop", qos=1)
        print("ready", flush=True)
        async for m in c.messages:
            now = time.time()
            if str(m.topic).endswith("/bench/stop"):
                w = json.loads(m.payload)
                inside = [(t, sent) for t, sent in recv if w["t0"] <= t <= w["t1"]]
                lat = sorted(t - sent for t, sent in inside)
                out = {"n": len(inside), "seconds": w["t1"] - w["t0"], "lat": lat}
                print(json.dumps(out), flush=True)
                recv.clear()
                if w.get("last"):
                    return
                continue
            # the payload's wall_time_s without parsing 25 kB of JSON per message
            p = m.payload
            i = p.find(b'"wall_time_s":') + 14
            recv.append((now, float(p[i:p.find(b",", i)])))

asyncio.run(main(int(sys.argv[1]), sys.argv[2]))
"""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def start_mosquitto(tmp: Path) -> tuple[subprocess.Popen[bytes], int]:
    exe = shutil.which("mosquitto") or "/usr/sbin/mosquitto"
    port = free_port()
    conf = tmp / "mosquitto.conf"
    lines = [f"listener {port} 127.0.0.1", "allow_anonymous true", "log_type error"]
    if os.geteuid() == 0:
        lines.append("user root")
    conf.write_text("\n".join(lines) + "\n")
    proc = subprocess.Popen([exe, "-c", str(conf)], stderr=subprocess.DEVNULL)
    for _ in range(200):
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.2):
                return proc, port
        except OSError:
            time.sleep(0.02)
    raise RuntimeError("mosquitto did not start")


def pct(xs: list[float], q: float) -> float:
    if not xs:
        return math.nan
    s = sorted(xs)
    return s[min(len(s) - 1, int(q * len(s)))]


class Work:
    """Representative per-tick work of the service for N aircraft (numpy, vectorised)."""

    def __init__(self, n: int, m: int = 200) -> None:
        rng = np.random.default_rng(0)
        self.n = n
        self.q = rng.uniform(0, 500, (n, 2))
        self.psi = rng.uniform(-np.pi, np.pi, n)
        self.v = np.full(n, 15.0)
        self.obs = rng.uniform(0, 500, (m, 2))
        self.r = np.full(m, 5.0)
        self.ids = [f"uav{i + 1}" for i in range(n)]
        self.tick = 0

    def step(self) -> None:
        self.tick += 1
        d = self.q[:, None, :] - self.obs[None, :, :]
        dist = np.sqrt((d * d).sum(-1))
        near = dist < 30.0
        rep = np.where(near, 1.0 / np.maximum(dist - self.r, 0.1) ** 2, 0.0)
        u = (d * (rep / np.maximum(dist, 1e-9))[..., None]).sum(1)
        dq = self.q[:, None, :] - self.q[None, :, :]
        dd = np.sqrt((dq * dq).sum(-1)) + np.eye(self.n)
        u += (dq / dd[..., None] ** 3).sum(1)
        heading = np.arctan2(u[:, 1] + np.sin(self.psi), u[:, 0] + np.cos(self.psi))
        self.psi = heading
        self.q += 0.05 * self.v[:, None] * np.stack([np.cos(heading), np.sin(heading)], 1)

    def snapshot(self) -> FleetSnapshot:
        """The FleetSnapshot the service builds after the setpoints, for its observers."""
        t = self.tick * 0.05
        lat = 47.39 + self.q[:, 1] / 111_000.0
        lon = 8.54 + self.q[:, 0] / 75_000.0
        aircraft = tuple(
            AircraftStatus(
                self.ids[i],
                i + 1,
                Phase.FORMATION,
                float(lat[i]),
                float(lon[i]),
                50.0,
                float(self.q[i, 0]),
                float(self.q[i, 1]),
                float(self.psi[i]),
                float(self.v[i]),
                True,
                0.02,
                100.0,
            )
            for i in range(self.n)
        )
        return FleetSnapshot(t, self.tick, aircraft, 1.0)


SPANS: list[tuple[float, float]] = []  # (start, end) perf_counter of each bridge callback


class _TimedCoro(collections.abc.Coroutine[Any, Any, Any]):
    """A bridge task's coroutine: each step (send / throw) is one loop callback, timed."""

    def __init__(self, coro: Any) -> None:
        self._coro = coro

    def send(self, value: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return self._coro.send(value)
        finally:
            SPANS.append((t0, time.perf_counter()))

    def throw(self, *exc: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return self._coro.throw(*exc)
        finally:
            SPANS.append((t0, time.perf_counter()))

    def close(self) -> None:
        self._coro.close()

    def __await__(self) -> Any:
        return self

    def __iter__(self) -> Any:
        return self

    def __next__(self) -> Any:
        return self.send(None)


def _timed(cb: Callable[..., Any]) -> Callable[..., Any]:
    def run(*args: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return cb(*args)
        finally:
            SPANS.append((t0, time.perf_counter()))

    return run


class TimedLoop(uvloop.Loop):
    """uvloop, timing every loop callback of the bridge: its tasks' steps and the socket
    readers / writers they register (aiomqtt's paho I/O), told apart by ON_BRIDGE."""

    def __init__(self) -> None:
        super().__init__()

        def factory(loop: Any, coro: Any, context: Any = None) -> asyncio.Task[Any]:
            mine = context.get(ON_BRIDGE, False) if context is not None else ON_BRIDGE.get()
            return asyncio.Task(_TimedCoro(coro) if mine else coro, loop=loop, context=context)

        self.set_task_factory(factory)

    def add_reader(self, fd: Any, cb: Callable[..., Any], *args: Any) -> None:  # type: ignore[override]
        super().add_reader(fd, _timed(cb) if ON_BRIDGE.get() else cb, *args)

    def add_writer(self, fd: Any, cb: Callable[..., Any], *args: Any) -> None:  # type: ignore[override]
        super().add_writer(fd, _timed(cb) if ON_BRIDGE.get() else cb, *args)


async def tick_loop(seconds: float, hz: float, observers: list[Any], work: Work) -> dict[str, Any]:
    """Ticks as the service makes them: wake-up, the law's work, the setpoints (here: the
    end of the numpy work), then, only with observers, the snapshot and the observer calls."""
    # perf_counter, not loop.time(): uvloop's clock has a resolution of 1 ms
    clock = time.perf_counter
    period = 1.0 / hz
    next_t = clock() + period
    end = next_t + seconds
    due: list[float] = []
    wake: list[float] = []
    wire: list[float] = []
    done: list[float] = []
    k = 0
    cpu0, wall0 = time.process_time(), clock()
    while next_t < end:
        await asyncio.sleep(max(0.0, next_t - clock()))
        t_wake = clock()
        work.step()
        t_wire = clock()
        if observers:
            snap = work.snapshot()
            for o in observers:
                o.on_state(snap)
                if k % 10 == 0:
                    o.on_event(ServiceEvent(snap.t_s, EventKind.PHASE, "uav1", "f->f"))
        due.append(next_t)
        wake.append(t_wake)
        wire.append(t_wire)
        done.append(clock())
        next_t += period
        k += 1
    cpu = (time.process_time() - cpu0) / (clock() - wall0)
    return {"due": due, "wake": wake, "wire": wire, "done": done, "cpu": cpu}


def bridge_delay(
    due: list[float], wake: list[float], spans: list[tuple[float, float]]
) -> list[float]:
    """Per tick: the time the bridge held the loop between the tick's due time and its
    wake-up (what the bridge added to this tick's lateness; a host stall that struck while a
    bridge callback ran counts as the bridge's)."""
    out = []
    j = 0
    for d, w in zip(due, wake, strict=True):
        while j < len(spans) and spans[j][1] <= d:
            j += 1
        held = 0.0
        i = j
        while i < len(spans) and spans[i][0] < w:
            held += max(0.0, min(spans[i][1], w) - max(spans[i][0], d))
            i += 1
        out.append(held)
    return out


async def part1(port: int, seconds: float, repeat: int) -> list[dict[str, Any]]:
    """Blocks of `seconds` with and without the bridge, alternating, so both see the same
    load from the rest of the machine; then the 100 Hz maximum for throughput."""
    prefix = f"bench/{uuid.uuid4().hex[:6]}"
    sub = await asyncio.create_subprocess_exec(
        sys.executable, "-c", SUBSCRIBER, str(port), prefix, stdout=asyncio.subprocess.PIPE
    )
    assert sub.stdout is not None
    assert (await sub.stdout.readline()).strip() == b"ready"
    import aiomqtt

    rows: list[dict[str, Any]] = []
    # pairs in alternating order (none first, then bridge first) so that neither condition
    # always follows the other
    pair = [("none", 0.0), ("bridge", 10.0)]
    plan = [c for r in range(repeat) for c in (pair if r % 2 == 0 else pair[::-1])]
    plan.append(("bridge", 100.0))
    async with aiomqtt.Client("127.0.0.1", port) as ctl:
        for i, (kind, rate) in enumerate(plan):
            work = Work(100)
            bridge = None
            observers: list[Any] = []
            if kind == "bridge":
                cfg = MqttConfig.from_fields(
                    f"mqtt://127.0.0.1:{port}", topic_prefix=prefix, state_rate_hz=rate
                )
                bridge = MqttBridge(cfg)
                await bridge.start()
                observers.append(bridge)
            hz = 20.0 if rate <= 20.0 else rate  # 100 Hz of state needs 100 Hz of snapshots
            await tick_loop(0.5, hz, observers, work)  # warm-up
            SPANS.clear()
            published0 = bridge.stats().states_published if bridge else 0
            t0 = time.time()
            res = await tick_loop(seconds, hz, observers, work)
            published = (bridge.stats().states_published - published0) if bridge else 0
            t1 = time.time()
            spans = list(SPANS)
            await asyncio.sleep(0.3)  # let the last messages arrive
            stop = {"t0": t0, "t1": t1, "last": i == len(plan) - 1}
            await ctl.publish(f"{prefix}/bench/stop", json.dumps(stop).encode(), qos=1)
            got = json.loads(await sub.stdout.readline())
            if bridge:
                await bridge.stop()
            t_lo, t_hi = res["due"][0], res["done"][-1]
            spans = [s for s in spans if t_lo <= s[0] <= t_hi]
            rows.append(
                {
                    "config": kind if kind == "none" else f"bridge, state {rate:g} Hz",
                    "tick_hz": hz,
                    "late": [w - d for d, w in zip(res["due"], res["wake"], strict=True)],
                    "to_wire": [x - w for w, x in zip(res["wake"], res["wire"], strict=True)],
                    "tick": [x - w for w, x in zip(res["wake"], res["done"], strict=True)],
                    "held": bridge_delay(res["due"], res["wake"], spans),
                    "spans": [e - s for s, e in spans],
                    "seconds": t_hi - t_lo,
                    "delivered_per_s": got["n"] / got["seconds"],
                    "lat": got["lat"],
                    "published_per_s": published / seconds,
                    "cpu": res["cpu"],
                }
            )
            r = rows[-1]
            print(
                f"  block {i} {r['config']:<24} lateness p99 {pct(r['late'], 0.99) * 1e3:6.3f} "
                f"ms, tick-to-wire p99 {pct(r['to_wire'], 0.99) * 1e3:6.3f} ms, delivered "
                f"{r['delivered_per_s']:6.1f} msg/s",
                flush=True,
            )
    await sub.wait()
    return rows


async def part2(port: int, flights: int, tmp: Path) -> list[dict[str, Any]]:
    from guidance.fly import fly

    rows = []
    for rep in range(flights):
        for with_bridge in (False, True):
            data = yaml.safe_load(FIG8.read_text())
            if with_bridge:
                data["bridge"] = {
                    "mqtt": {
                        "url": f"mqtt://127.0.0.1:{port}",
                        "topic_prefix": f"bench/fly{rep}",
                        "state_rate_hz": 10.0,
                    }
                }
            path = tmp / f"m{rep}{int(with_bridge)}.yaml"
            path.write_text(yaml.safe_dump(data, sort_keys=False))
            SPANS.clear()
            out = await fly(path, sim=True, speed=5.0, live=False, handle_signals=False)
            st = out.result.stats
            rows.append(
                {
                    "bridge": with_bridge,
                    "lateness": list(st.lateness_s),
                    "to_wire": list(st.tick_to_wire_s),
                    "ticks": st.ticks,
                    "missed": st.missed,
                    "spans": [e - b for b, e in SPANS],
                }
            )
            print(
                f"  flight {rep} bridge={with_bridge}: {st.ticks} ticks, lateness p99 "
                f"{pct(st.lateness_s, 0.99) * 1e3:.3f} ms",
                flush=True,
            )
    return rows


def ms(x: float) -> str:
    return f"{x * 1e3:.3f}"


def dist(xs: list[float], scale: float = 1e3, fmt: str = ".3f") -> str:
    return (
        " / ".join(format(pct(xs, q) * scale, fmt) for q in (0.5, 0.99))
        + " / "
        + (format(max(xs) * scale, fmt) if xs else "-")
    )


def report(rows1: list[dict[str, Any]], rows2: list[dict[str, Any]], argv: list[str]) -> str:
    load = os.getloadavg()[0]
    now = dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    w = Work(100)
    w.step()
    snap = w.snapshot()
    t0 = time.perf_counter()
    for _ in range(200):
        payload = encode_state(snap, time.time())
    enc_us = (time.perf_counter() - t0) / 200 * 1e6
    out = [
        f"## bench_mqtt.py — {now}",
        "",
        f"Command: `.venv/bin/python bench/bench_mqtt.py {' '.join(argv)}`; Python "
        f"{platform.python_version()}, {os.cpu_count()} CPUs, uvloop, mosquitto "
        f"(Debian package), load average {load:.2f} at the end"
        + (" (other work was loading the machine)" if load > 0.5 else "")
        + (f"; the benchmark ran at nice {os.nice(0)}" if os.nice(0) else ""),
        "",
        f"One state message for 100 aircraft: {len(payload):,} bytes, {enc_us:.0f} us to "
        "encode whole (the bridge encodes it in slices of 25 aircraft, one loop callback "
        "each, right after the tick whose snapshot made it due).",
        "",
        "### 100 aircraft: tick loop with representative work (see the script), pooled over "
        "the repetitions",
        "",
        "Lateness = wake-up minus the scheduled time; tick-to-wire = wake-up to the end of the "
        "law's work (where the service sends the setpoints); tick = wake-up to the end of the "
        "tick (with observers: the snapshot of 100 aircraft, built only then as the service "
        "does, and the observer calls). p50 / p99 / max, ms.",
        "",
        "| config | ticks | lateness | tick-to-wire | tick | state msgs/s published / "
        "delivered | delivery latency p50 / p99 (ms) | process CPU |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name in dict.fromkeys(r["config"] for r in rows1):
        rs = [r for r in rows1 if r["config"] == name]
        late = [x for r in rs for x in r["late"]]
        wire = [x for r in rs for x in r["to_wire"]]
        tick = [x for r in rs for x in r["tick"]]
        lat = [x for r in rs for x in r["lat"]]
        rate = statistics.median(r["delivered_per_s"] for r in rs)
        out.append(
            f"| {name} ({rs[0]['tick_hz']:g} Hz ticks) | {len(late)} | {dist(late)} | "
            f"{dist(wire)} | {dist(tick)} | "
            + (
                f"{statistics.median(r['published_per_s'] for r in rs):.1f} / {rate:.1f} "
                f"({rate * 100:,.0f} aircraft states/s)"
                if lat
                else "-"
            )
            + " | "
            + (f"{ms(pct(lat, 0.5))} / {ms(pct(lat, 0.99))}" if lat else "-")
            + f" | {statistics.median(r['cpu'] for r in rs):.1%} |"
        )
    none = [r for r in rows1 if r["config"] == "none"]
    b10 = [r for r in rows1 if r["config"] == "bridge, state 10 Hz"]

    def pooled(rs: list[dict[str, Any]], key: str) -> list[float]:
        return [x for r in rs for x in r[key]]

    late_n, late_b = pooled(none, "late"), pooled(b10, "late")
    wire_n, wire_b = pooled(none, "to_wire"), pooled(b10, "to_wire")
    tick_n, tick_b = pooled(none, "tick"), pooled(b10, "tick")
    held = pooled(b10, "held")
    spans = pooled(b10, "spans")
    secs = sum(r["seconds"] for r in b10)
    # the same ticks without what the bridge held the loop for between due time and wake-up
    late_cf = [x - h for x, h in zip(late_b, held, strict=True)]
    hit = [h for h in held if h > 0.0]
    stalls = sum(1 for x in late_n if x > 0.005) / max(1, len(late_n))
    slow = sum(1 for x in wire_n if x > 2 * pct(wire_n, 0.5)) / max(1, len(wire_n))
    pair_late = [
        pct(b["late"], 0.99) - pct(a["late"], 0.99) for a, b in zip(none, b10, strict=True)
    ]
    out += [
        "",
        f"The bridge on the loop (state 10 Hz): {len(spans)} callbacks in {secs:.0f} s "
        f"({len(spans) / secs:.0f}/s: its task steps, one per slice, and aiomqtt's socket "
        f"reads/writes), each p50 / p99 / max {dist(spans, 1e6, '.0f')} us, "
        f"{sum(spans) / secs:.2%} of the wall time.",
        "",
        "| p99, ms | without | with | with minus without | requirement |",
        "| --- | --- | --- | --- | --- |",
        f"| tick-to-wire | {ms(pct(wire_n, 0.99))} | {ms(pct(wire_b, 0.99))} | "
        f"{ms(pct(wire_b, 0.99) - pct(wire_n, 0.99))} | <= 1 ms |",
        f"| tick (incl. the snapshot for observers) | {ms(pct(tick_n, 0.99))} | "
        f"{ms(pct(tick_b, 0.99))} | {ms(pct(tick_b, 0.99) - pct(tick_n, 0.99))} | |",
        f"| lateness | {ms(pct(late_n, 0.99))} | {ms(pct(late_b, 0.99))} | "
        f"{ms(pct(late_b, 0.99) - pct(late_n, 0.99))} (per pair of blocks: "
        + ", ".join(ms(d) for d in pair_late)
        + ") | <= 1 ms |",
        f"| lateness, same ticks, the bridge's hold removed | - | {ms(pct(late_cf, 0.99))} | "
        f"{ms(pct(late_b, 0.99) - pct(late_cf, 0.99))} | <= 1 ms |",
        "",
        f"- A tick fell due while a bridge callback held the loop in {len(hit)} of "
        f"{len(held)} ticks ({len(hit) / max(1, len(held)):.2%}); the hold delayed those by "
        + (f"p50 / max {ms(pct(hit, 0.5))} / {ms(max(hit))} ms" if hit else "nothing")
        + ". Counting a host stall that struck inside a bridge callback as the bridge's, "
        "removing the hold from those ticks moves the p99 lateness by the figure in the "
        "last row: the bridge's effect on the p99, measured on the same ticks.",
        f"- What dominates: host stalls. Without the bridge {stalls:.1%} of ticks woke more "
        "than 5 ms late (the VM's 20-64 ms stalls, ~1.6/s), and those decide p99 lateness; "
        "the difference of two blocks' p99 lateness is the difference of their stalls "
        "(per-pair figures above), not the bridge. No bridge code runs between a tick's "
        "wake-up and its setpoints (the loop is single-threaded and the tick synchronous); "
        f"without the bridge {slow:.1%} of ticks took more than twice the median to the "
        "wire (stalls, other processes on the 2 cores), so the p99 tick-to-wire of a few "
        "hundred ticks moves by a few ms between blocks either way; its p50 "
        f"({ms(pct(wire_n, 0.5))} without, {ms(pct(wire_b, 0.5))} ms with) is what "
        "compares.",
    ]
    if rows2:
        out += [
            "",
            "### The service's control loop: `fly` fig8 (5 aircraft, 20 Hz of vehicle time at "
            "speed 5 = 100 Hz wall) against the in-process vehicle_sim",
            "",
            "TickStats: lateness = wake-up vs scheduled; tick -> wire = wake-up to the tick's "
            "last setpoint sent (since 449ad00; before, to the end of `_tick`, which included "
            "the snapshot for observers).",
            "",
            "| bridge | flights | ticks | missed | tick lateness p50 / p99 (ms) | tick -> wire "
            "p50 / p99 (ms) | bridge callbacks p50 / p99 / max (us) |",
            "| --- | --- | --- | --- | --- | --- | --- |",
        ]
        for flag in (False, True):
            rs = [r for r in rows2 if r["bridge"] is flag]
            la = [x for r in rs for x in r["lateness"]]
            tw = [x for r in rs for x in r["to_wire"]]
            sp = [x for r in rs for x in r["spans"]]
            out.append(
                f"| {'on, state 10 Hz' if flag else 'off'} | {len(rs)} | "
                f"{sum(r['ticks'] for r in rs)} | {sum(r['missed'] for r in rs)} | "
                f"{ms(pct(la, 0.5))} / {ms(pct(la, 0.99))} | {ms(pct(tw, 0.5))} / "
                f"{ms(pct(tw, 0.99))} | "
                + (f"{dist(sp, 1e6, '.0f')} ({len(sp)})" if sp else "-")
                + " |"
            )
    return "\n".join(out) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--repeat", type=int, default=6)
    ap.add_argument("--flights", type=int, default=2)
    ap.add_argument("--no-write", action="store_true")
    ap.add_argument(
        "--nice",
        type=int,
        default=0,
        help="os.nice() increment (negative needs root): keeps other work on a shared "
        "machine from dominating the p99 figures",
    )
    args = ap.parse_args()
    if args.nice:
        os.nice(args.nice)
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        proc, port = start_mosquitto(tmp)
        try:
            print("part 1: 100 aircraft, synthetic 20 Hz tick loop", flush=True)
            with asyncio.Runner(loop_factory=TimedLoop) as runner:
                rows1 = runner.run(part1(port, args.seconds, args.repeat))
            rows2: list[dict[str, Any]] = []
            if args.flights:
                print("part 2: the service's control loop (fig8, vehicle_sim)", flush=True)
                with asyncio.Runner(loop_factory=TimedLoop) as runner:
                    rows2 = runner.run(part2(port, args.flights, tmp))
        finally:
            proc.terminate()
            proc.wait()
    text = report(rows1, rows2, sys.argv[1:])
    print(text)
    if not args.no_write:
        with RESULTS.open("a") as f:
            f.write("\n" + text)


if __name__ == "__main__":
    main()
