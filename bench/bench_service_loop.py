"""Benchmark of the guidance service's control loop against vehicle_sim in another process.

Run: .venv/bin/python bench/bench_service_loop.py [--seconds 8] [--fleet 5,25,50,100,150]
Prints the figures and appends them to bench/RESULTS.md with the command and the date.

1. 5 aircraft at 20 Hz and at 50 Hz: tick lateness (wake-up vs the tick's scheduled time on
   the vehicles' clock: the loop's jitter) and tick-to-wire latency (wake-up to the last
   setpoint handed to the socket: freshest state, geo, the core, the adapters, the sends),
   p50 / p99; CPU share of one core of the service process (the simulator runs in its own
   process, `vehicle-sim --count N`, real time). Targets: p99 < 5 ms, < 15 % of a core.
2. Fleet size at 20 Hz: missed ticks (a tick later than one period) per fleet size; the
   largest fleet with none. Target >= 100.

The fleet: uav1 leads a column (each follower 3 m behind the one ahead, listening to it),
PX4 flavour, OFFBOARD, flying north toward a target 10 km away; the measured window starts
once every aircraft is under the law.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import datetime as dt
import os
import platform
import random
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from guidance.core.params import LawParams, Limits
from guidance.core.scenario import Formation, Obstacles, Scenario, StartState
from guidance.events import Phase
from guidance.fly import install_uvloop
from guidance.mavlink.autopilots import AutopilotKind
from guidance.mavlink.urls import ConnectionUrl
from guidance.service import AircraftConfig, FormationService, ServiceConfig

RESULTS = Path(__file__).with_name("RESULTS.md")
ROOT = Path(__file__).resolve().parents[1]


def free_base_port(n: int) -> int:
    """A base port with n consecutive free UDP ports on loopback."""
    for _ in range(200):
        base = random.randint(20000, 60000 - n)
        socks = []
        try:
            for k in range(n):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind(("127.0.0.1", base + k))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError("no free port range")


def column_scenario(n: int, rate_hz: float, duration_s: float) -> Scenario:
    ids = tuple(f"uav{k}" for k in range(1, n + 1))
    adj = np.zeros((n, n))
    for i in range(1, n):
        adj[i, i - 1] = 1.0
    eps = np.array([(0.0, -3.0 * i) for i in range(n)])
    return Scenario(
        ids=ids,
        formation=Formation(adj, eps, 0, np.array([0.0, 10_000.0])),
        obstacles=Obstacles.none(),
        start=StartState(eps.copy(), np.full(n, np.pi / 2), np.full(n, 2.5)),
        params=LawParams(),
        limits=Limits(),
        control_rate_hz=rate_hz,
        physics_dt_s=min(0.01, 1.0 / rate_hz),
        duration_s=duration_s,
        altitude_m=50.0,
    )


async def run_fleet(n: int, rate_hz: float, seconds: float) -> dict[str, Any]:
    base = free_base_port(n)
    sim = subprocess.Popen(
        [sys.executable, "-m", "vehicle_sim.cli", "--count", str(n), "--flavour", "px4",
         "--base-port", str(base), "--speed", "1"],
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        sc = column_scenario(n, rate_hz, 600.0)
        cfg = ServiceConfig(
            scenario=sc,
            aircraft=tuple(
                AircraftConfig(
                    f"uav{k}",
                    k,
                    ConnectionUrl.parse(f"udpin://127.0.0.1:{base + k - 1}"),
                    AutopilotKind.PX4,
                )
                for k in range(1, n + 1)
            ),
            origin_lat_deg=47.397742,
            origin_lon_deg=8.545594,
            origin_alt_m=488.0,
            connect_timeout_s=30.0,
            time_scale=1.0,
        )
        service = FormationService(cfg)
        task = asyncio.create_task(service.run())
        t_connect = time.monotonic()
        while not (
            service.law is not None
            and service.slots
            and all(s.phase is Phase.FORMATION for s in service.slots)
        ):
            if task.done():
                task.result()
            if time.monotonic() - t_connect > 60.0:
                raise RuntimeError(f"fleet of {n} not all in formation after 60 s")
            await asyncio.sleep(0.05)
        t_connect = time.monotonic() - t_connect
        await asyncio.sleep(1.0)  # settle
        st = service.stats
        k0, missed0 = len(st.lateness_s), st.missed
        cpu0, wall0 = time.process_time(), time.monotonic()
        await asyncio.sleep(seconds)
        cpu1, wall1 = time.process_time(), time.monotonic()
        k1, missed1 = len(st.lateness_s), st.missed
        lost = sum(1 for s in service.slots if s.phase is Phase.LOST)
        service.request_stop("benchmark done")
        await asyncio.wait_for(task, 60.0)
        late = np.array(st.lateness_s[k0:k1]) * 1e3
        wire = np.array(st.tick_to_wire_s[k0:k1]) * 1e3
        return {
            "n": n,
            "rate_hz": rate_hz,
            "ticks": k1 - k0,
            "expected_ticks": round(seconds * rate_hz),
            "missed": missed1 - missed0,
            "late_p50_ms": float(np.percentile(late, 50)),
            "late_p99_ms": float(np.percentile(late, 99)),
            "wire_p50_ms": float(np.percentile(wire, 50)),
            "wire_p99_ms": float(np.percentile(wire, 99)),
            "cpu_share": (cpu1 - cpu0) / (wall1 - wall0),
            "connect_s": t_connect,
            "lost": lost,
        }
    finally:
        sim.terminate()
        with contextlib.suppress(subprocess.TimeoutExpired):
            sim.wait(10.0)
        if sim.poll() is None:
            sim.kill()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=8.0)
    ap.add_argument("--fleet", default="5,25,50,100,150")
    args = ap.parse_args()
    install_uvloop()
    load0 = os.getloadavg()[0]
    rows = []
    for rate in (20.0, 50.0):
        r = asyncio.run(run_fleet(5, rate, args.seconds))
        rows.append(r)
        print(r, flush=True)
    fleet = []
    for n in (int(x) for x in args.fleet.split(",")):
        try:
            r = asyncio.run(run_fleet(n, 20.0, args.seconds))
        except Exception as exc:  # a fleet too large to bring up: record and stop growing
            print(f"fleet {n}: {exc}", flush=True)
            fleet.append({"n": n, "error": str(exc)})
            break
        fleet.append(r)
        print(r, flush=True)
    now = dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    cmd = " ".join([".venv/bin/python", *sys.argv])
    lines = [
        f"## bench_service_loop.py — {now}",
        "",
        f"Command: `{cmd}`; Python {platform.python_version()}, {os.cpu_count()} CPUs, load "
        f"average {load0:.2f} at start ({'other work was loading the machine' if load0 > 0.5 else 'idle'}); "  # noqa: E501
        "uvloop; simulator in its own process (`vehicle-sim --count N`, real time, 50 Hz "
        "telemetry per aircraft); window of "
        f"{args.seconds:g} s after every aircraft is under the law.",
        "",
        "| aircraft | rate | ticks | missed | lateness p50 / p99 ms | tick-to-wire p50 / p99 ms "
        "| CPU (one core) |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        lines.append(
            f"| {r['n']} | {r['rate_hz']:g} Hz | {r['ticks']} / {r['expected_ticks']} | "
            f"{r['missed']} | {r['late_p50_ms']:.2f} / {r['late_p99_ms']:.2f} | "
            f"{r['wire_p50_ms']:.2f} / {r['wire_p99_ms']:.2f} | {100 * r['cpu_share']:.1f} % |"
        )
    lines += [
        "",
        "Fleet size at 20 Hz (missed = ticks later than one period):",
        "",
        "| aircraft | ticks | missed | lateness p99 ms | tick-to-wire p50 / p99 ms | CPU "
        "| connect s | lost |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    best = 0
    for r in fleet:
        if "error" in r:
            lines.append(f"| {r['n']} | - | - | - | - | - | - | {r['error']} |")
            continue
        if r["missed"] == 0 and r["lost"] == 0:
            best = max(best, r["n"])
        lines.append(
            f"| {r['n']} | {r['ticks']} / {r['expected_ticks']} | {r['missed']} | "
            f"{r['late_p99_ms']:.2f} | {r['wire_p50_ms']:.2f} / {r['wire_p99_ms']:.2f} | "
            f"{100 * r['cpu_share']:.1f} % | {r['connect_s']:.1f} | {r['lost']} |"
        )
    lines += ["", f"Largest fleet with no missed tick at 20 Hz: {best}.", "", ""]
    text = "\n".join(lines)
    print(text)
    with RESULTS.open("a", encoding="utf-8") as fh:
        fh.write(text + "\n")


if __name__ == "__main__":
    main()
