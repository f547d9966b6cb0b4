"""Benchmark of the MAVLink link: codec rates and receive + decode + dispatch over loopback UDP.

Run: .venv/bin/python bench/bench_link.py [--repeat 5] [--count 50000]
Prints the figures and appends them to bench/RESULTS.md with the command and the date.

1. Codec.encode and Decoder.feed (one GLOBAL_POSITION_INT frame per call), plain and signed.
2. End to end: a sender process blasts pre-encoded datagrams at a udpin MavlinkLink (a
   handler counts them), on the default asyncio loop and on uvloop; messages/s delivered to
   the handler and the share lost, at a paced rate and flat out.
"""

from __future__ import annotations

import argparse
import asyncio
import datetime as dt
import os
import platform
import socket
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mav2

from guidance.mavlink.link import MavlinkLink
from guidance.mavlink.signing import SigningConfig
from guidance.mavlink.transport import Codec, RxCounters

KEY = bytes(range(32))
RESULTS = Path(__file__).with_name("RESULTS.md")


def gpi() -> Any:
    return mav2.MAVLink_global_position_int_message(
        123456, 473977420, 85455940, 538000, 50000, 150, -120, 3, 9000
    )


def rate(fn: Callable[[], None], n: int) -> float:
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return n / (time.perf_counter() - t0)


def codec_rates(n: int, repeat: int) -> dict[str, float]:
    out: dict[str, float] = {}
    for label, signing in (("plain", None), ("signed", SigningConfig(KEY))):
        enc = Codec(1, 1, signing)
        msg = gpi()
        out[f"encode {label}"] = statistics.median(
            rate(lambda enc=enc, msg=msg: enc.encode(msg), n) for _ in range(repeat)
        )
        frames = [enc.encode(msg) for _ in range(n)]
        rs = []
        for _ in range(repeat):
            dec = Codec(255, 190, signing).decoder(RxCounters())
            it = iter(frames)
            rs.append(rate(lambda dec=dec, it=it: dec.feed(next(it), datagram=True), n))
        out[f"decode {label}"] = statistics.median(rs)
    return out


SENDER = r"""
import socket, sys, time
port, n, pps = int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3])
frames = [bytes.fromhex(line) for line in sys.stdin.read().split()]
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
t0 = time.perf_counter()
for i in range(n):
    s.sendto(frames[i % len(frames)], ("127.0.0.1", port))
    if pps > 0 and i % 100 == 99:
        ahead = (i + 1) / pps - (time.perf_counter() - t0)
        if ahead > 0:
            time.sleep(ahead)
print(n / (time.perf_counter() - t0))
"""


async def end_to_end(n: int, pps: float) -> tuple[float, float, float]:
    """(sender datagrams/s, delivered messages/s, lost share)."""
    async with MavlinkLink.open("udpin://127.0.0.1:0", heartbeat_hz=0) as link:
        port = link.local_address[1]
        got = 0
        first = last = 0.0

        def handler(_m: Any) -> None:
            nonlocal got, first, last
            if got == 0:
                first = time.perf_counter()
            got += 1
            last = time.perf_counter()

        link.add_handler(1, handler)
        enc = Codec(1, 1)
        frames = "\n".join(enc.encode(gpi()).hex() for _ in range(256))
        proc = await asyncio.create_subprocess_exec(
            sys.executable,
            "-c",
            SENDER,
            str(port),
            str(n),
            str(pps),
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
        )
        out, _ = await proc.communicate(frames.encode())
        await asyncio.sleep(0.3)  # drain
        sent_rate = float(out.decode().strip())
        delivered = got / (last - first) if got > 1 else 0.0
        return sent_rate, delivered, 1.0 - got / n


def run_loop(use_uvloop: bool, coro_fn: Callable[[], Any]) -> Any:
    if use_uvloop:
        import uvloop

        factory: Callable[[], asyncio.AbstractEventLoop] = uvloop.new_event_loop
    else:
        factory = asyncio.new_event_loop
    with asyncio.Runner(loop_factory=factory) as r:
        return r.run(coro_fn())


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--count", type=int, default=50000)
    args = ap.parse_args()
    load = os.getloadavg()[0]
    lines = [
        f"## bench_link.py — {dt.datetime.now(dt.UTC):%Y-%m-%d %H:%M} UTC",
        "",
        f"Command: `.venv/bin/python bench/bench_link.py --repeat {args.repeat} "
        f"--count {args.count}`; Python {platform.python_version()}, "
        f"{os.cpu_count()} CPUs, load average {load:.2f} at start"
        + (" (other work was loading the machine)" if load > 0.5 else ""),
        "",
        "| codec (GLOBAL_POSITION_INT, one frame per call) | msgs/s (median) |",
        "| --- | --- |",
    ]
    for k, v in codec_rates(args.count, args.repeat).items():
        lines.append(f"| {k} | {v:,.0f} |")
    lines += [
        "",
        "| loop | sender paced at | sent datagrams/s | delivered to handler msgs/s | lost |",
        "| --- | --- | --- | --- | --- |",
    ]
    for use_uv in (False, True):
        name = "uvloop" if use_uv else "asyncio"
        for pps in (20000.0, 0.0):
            rs = [
                run_loop(use_uv, lambda pps=pps: end_to_end(args.count, pps))
                for _ in range(max(1, args.repeat // 2))
            ]
            sent = statistics.median(r[0] for r in rs)
            got = statistics.median(r[1] for r in rs)
            lost = statistics.median(r[2] for r in rs)
            paced = f"{pps:,.0f}/s" if pps else "flat out"
            lines.append(f"| {name} | {paced} | {sent:,.0f} | {got:,.0f} | {lost:.1%} |")
    lines.append("")
    text = "\n".join(lines)
    print(text)
    with RESULTS.open("a") as f:
        f.write(text + "\n")


if __name__ == "__main__":
    socket.setdefaulttimeout(None)
    main()
