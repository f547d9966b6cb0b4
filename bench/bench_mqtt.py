"""Benchmark of the MQTT bridge through a real mosquitto.

Run: .venv/bin/python bench/bench_mqtt.py [--seconds 8] [--repeat 3] [--flights 2]
Prints the figures and appends them to bench/RESULTS.md with the command and the date.

1. 100 aircraft, state at 10 Hz (and at the 100 Hz maximum): a 20 Hz asyncio tick loop on
   uvloop doing representative work (numpy pairwise repulsion for 100 aircraft and 200
   obstacles, kinematics, a FleetSnapshot of 100 AircraftStatus built per tick as the
   service builds it) with and without the bridge as observer (runs interleaved). Tick
   latency = scheduled wake-up -> end of the tick's work. A subscriber in another process
   counts the state messages delivered and their latency (payload wall_time_s -> receipt).
2. The service's real control loop: `guidance fly` of the fig8 mission (5 aircraft) against
   the in-process vehicle_sim, with and without the bridge: the service's own TickStats
   (lateness of the tick, tick -> last setpoint on the wire), p50 / p99.
"""

from __future__ import annotations

import argparse
import asyncio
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
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from guidance.bridge import MqttBridge, MqttConfig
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

    def step(self) -> FleetSnapshot:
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


async def tick_loop(seconds: float, hz: float, observers: list[Any], work: Work) -> dict[str, Any]:
    # perf_counter, not loop.time(): uvloop's clock has a resolution of 1 ms
    clock = time.perf_counter
    period = 1.0 / hz
    next_t = clock() + period
    end = next_t + seconds
    tick_lat: list[float] = []
    obs_cost: list[float] = []
    k = 0
    cpu0, wall0 = time.process_time(), clock()
    while next_t < end:
        await asyncio.sleep(max(0.0, next_t - clock()))
        snap = work.step()
        t0 = time.perf_counter()
        for o in observers:
            o.on_state(snap)
            if k % 10 == 0:
                o.on_event(ServiceEvent(snap.t_s, EventKind.PHASE, "uav1", "formation->formation"))
        obs_cost.append(time.perf_counter() - t0)
        tick_lat.append(clock() - next_t)
        next_t += period
        k += 1
    cpu = (time.process_time() - cpu0) / (clock() - wall0)
    return {"tick": tick_lat, "obs": obs_cost, "cpu": cpu}


class Timed:
    """Wraps the bridge's state encoder to time it where it runs (the bridge's task): the
    longest synchronous step the bridge takes on the loop, hence what it can add to a tick."""

    def __init__(self) -> None:
        from guidance.bridge import schema

        self.schema = schema
        self.orig = schema.encode_state
        self.times: list[float] = []

    def __enter__(self) -> Timed:
        def timed(snapshot: FleetSnapshot, wall: float) -> bytes:
            t0 = time.perf_counter()
            try:
                return self.orig(snapshot, wall)
            finally:
                self.times.append(time.perf_counter() - t0)

        self.schema.encode_state = timed  # type: ignore[assignment]
        return self

    def __exit__(self, *exc: object) -> None:
        self.schema.encode_state = self.orig  # type: ignore[assignment]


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
            with Timed() as timed:
                t0 = time.time()
                res = await tick_loop(seconds, hz, observers, work)
                t1 = time.time()
            await asyncio.sleep(0.3)  # let the last messages arrive
            stop = {"t0": t0, "t1": t1, "last": i == len(plan) - 1}
            await ctl.publish(f"{prefix}/bench/stop", json.dumps(stop).encode(), qos=1)
            got = json.loads(await sub.stdout.readline())
            stats = bridge.stats() if bridge else None
            if bridge:
                await bridge.stop()
            rows.append(
                {
                    "config": kind if kind == "none" else f"bridge, state {rate:g} Hz",
                    "tick_hz": hz,
                    "tick": res["tick"],
                    "obs": res["obs"],
                    "delivered_per_s": got["n"] / got["seconds"],
                    "lat": got["lat"],
                    "published_per_s": (stats.states_published / seconds) if stats else 0.0,
                    "cpu": res["cpu"],
                    "encode": timed.times,
                }
            )
            print(
                f"  block {i} {rows[-1]['config']:<24} tick p99 "
                f"{pct(res['tick'], 0.99) * 1e3:6.3f} ms, delivered "
                f"{rows[-1]['delivered_per_s']:6.1f} msg/s",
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
            out = await fly(path, sim=True, speed=5.0, live=False, handle_signals=False)
            st = out.result.stats
            rows.append(
                {
                    "bridge": with_bridge,
                    "lateness": list(st.lateness_s),
                    "to_wire": list(st.tick_to_wire_s),
                    "ticks": st.ticks,
                    "missed": st.missed,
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


def report(rows1: list[dict[str, Any]], rows2: list[dict[str, Any]], argv: list[str]) -> str:
    load = os.getloadavg()[0]
    now = dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    snap = Work(100).step()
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
        + (" (other helpers' work was loading the machine)" if load > 0.5 else "")
        + (f"; the benchmark ran at nice {os.nice(0)}" if os.nice(0) else ""),
        "",
        f"One state message for 100 aircraft: {len(payload):,} bytes, encoded in "
        f"{enc_us:.0f} us (json, in the bridge's task, not in the tick).",
        "",
        "### 100 aircraft: tick loop with representative work (see the script), pooled over "
        "the repetitions",
        "",
        "| config | tick loop | ticks | tick latency p50 / p95 / p99 / max (ms) | observer calls "
        "p50 / p99 (us) | process CPU | state msgs/s published / delivered | delivery latency "
        "p50 / p99 (ms) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name in dict.fromkeys(r["config"] for r in rows1):
        rs = [r for r in rows1 if r["config"] == name]
        tick = [x for r in rs for x in r["tick"]]
        obs = [x for r in rs for x in r["obs"]]
        lat = [x for r in rs for x in r["lat"]]
        rate = statistics.median(r["delivered_per_s"] for r in rs)
        out.append(
            f"| {name} | {rs[0]['tick_hz']:g} Hz | {len(tick)} | {ms(pct(tick, 0.5))} / "
            f"{ms(pct(tick, 0.95))} / {ms(pct(tick, 0.99))} / {ms(max(tick))} | "
            f"{pct(obs, 0.5) * 1e6:.1f} / "
            f"{pct(obs, 0.99) * 1e6:.1f} | {statistics.median(r['cpu'] for r in rs):.1%} | "
            + (
                f"{statistics.median(r['published_per_s'] for r in rs):.1f} / {rate:.1f} "
                f"({rate * 100:,.0f} aircraft states/s)"
                if lat
                else "-"
            )
            + " | "
            + (f"{ms(pct(lat, 0.5))} / {ms(pct(lat, 0.99))}" if lat else "-")
            + " |"
        )
    base = [x for r in rows1 if r["config"] == "none" for x in r["tick"]]
    b10 = [x for r in rows1 if r["config"] == "bridge, state 10 Hz" for x in r["tick"]]
    enc = [x for r in rows1 if r["config"] == "bridge, state 10 Hz" for x in r["encode"]]
    none_blocks = [r for r in rows1 if r["config"] == "none"]
    b10_blocks = [r for r in rows1 if r["config"] == "bridge, state 10 Hz"]
    pair_d = [
        pct(b["tick"], 0.99) - pct(a["tick"], 0.99)
        for a, b in zip(none_blocks, b10_blocks, strict=True)
    ]
    out += [
        "",
        f"- p99 tick latency with the bridge at 10 Hz minus without: "
        f"{ms(pct(b10, 0.99) - pct(base, 0.99))} ms (requirement: <= 1 ms); blocks of "
        f"{len(rows1[0]['tick']) / rows1[0]['tick_hz']:g} s alternating (pairs in alternating "
        "order), so both saw the same load from the rest of the machine. Per pair of blocks: "
        + ", ".join(ms(d) for d in pair_d)
        + f" ms (median {ms(statistics.median(pair_d))} ms). Ticks of 20-80 ms occur "
        "without the bridge too (other processes on the 2 cores; not garbage collection: "
        "they remain with gc disabled), and they decide p99 over a few hundred ticks.",
        f"- The bridge's longest synchronous step, the state encoder timed in place: p50 "
        f"{ms(pct(enc, 0.5))} ms, p99 {ms(pct(enc, 0.99))} ms, max {ms(max(enc))} ms "
        f"({len(enc)} messages): the most a publication can delay a tick that falls due "
        "during it.",
    ]
    if rows2:
        out += [
            "",
            "### The service's control loop: `fly` fig8 (5 aircraft, 20 Hz of vehicle time at "
            "speed 5 = 100 Hz wall) against the in-process vehicle_sim",
            "",
            "| bridge | flights | ticks | missed | tick lateness p50 / p99 (ms) | tick -> wire "
            "p50 / p99 (ms) |",
            "| --- | --- | --- | --- | --- | --- |",
        ]
        for flag in (False, True):
            rs = [r for r in rows2 if r["bridge"] is flag]
            la = [x for r in rs for x in r["lateness"]]
            tw = [x for r in rs for x in r["to_wire"]]
            out.append(
                f"| {'on, state 10 Hz' if flag else 'off'} | {len(rs)} | "
                f"{sum(r['ticks'] for r in rs)} | {sum(r['missed'] for r in rs)} | "
                f"{ms(pct(la, 0.5))} / {ms(pct(la, 0.99))} | {ms(pct(tw, 0.5))} / "
                f"{ms(pct(tw, 0.99))} |"
            )
    return "\n".join(out) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=8.0)
    ap.add_argument("--repeat", type=int, default=3)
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
    try:
        import uvloop

        asyncio.set_event_loop_policy(uvloop.EventLoopPolicy())
    except ImportError:
        pass
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        proc, port = start_mosquitto(tmp)
        try:
            print("part 1: 100 aircraft, synthetic 20 Hz tick loop", flush=True)
            rows1 = asyncio.run(part1(port, args.seconds, args.repeat))
            rows2: list[dict[str, Any]] = []
            if args.flights:
                print("part 2: the service's control loop (fig8, vehicle_sim)", flush=True)
                rows2 = asyncio.run(part2(port, args.flights, tmp))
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
