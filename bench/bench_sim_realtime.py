"""100 aircraft in one vehicle_sim process, real time: 50 Hz telemetry out, 20 Hz setpoints in.

The load generator (a separate process, so its CPU is not counted) listens on 100 ports and
streams SET_POSITION_TARGET_LOCAL_NED at 20 Hz to every aircraft. Reports the simulator
process's CPU share of one core and its real-time factor (simulated s / wall s).
"""

from __future__ import annotations

import asyncio
import datetime
import multiprocessing as mp
import os
import socket
import sys
import time

N = 100
DURATION_S = 10.0


def free_ports(n: int) -> list[int]:
    socks = []
    for _ in range(n):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        socks.append(s)
    ports = [s.getsockname()[1] for s in socks]
    for s in socks:
        s.close()
    return ports


def load_generator(ports: list[int], duration: float, out: mp.Queue) -> None:  # type: ignore[type-arg]
    from pymavlink.dialects.v20 import common as c

    async def run() -> None:
        loop = asyncio.get_running_loop()
        received = [0]
        peers: dict[int, tuple[str, int]] = {}

        class P(asyncio.DatagramProtocol):
            def __init__(self, k: int) -> None:
                self.k = k

            def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
                received[0] += 1
                peers[self.k] = addr

        transports = []
        for k, port in enumerate(ports):
            t, _ = await loop.create_datagram_endpoint(
                lambda k=k: P(k), local_addr=("127.0.0.1", port)
            )
            transports.append(t)
        mav = c.MAVLink(None, 255, 190)
        t0 = time.perf_counter()
        sent = 0
        while time.perf_counter() - t0 < duration:
            for k, t in enumerate(transports):
                if k in peers:
                    msg = c.MAVLink_set_position_target_local_ned_message(
                        0, k + 1, 1, 1, 0b110111111000, 30.0, 30.0, -50.0, 0, 0, 0, 0, 0, 0, 0, 0
                    )
                    t.sendto(msg.pack(mav), peers[k])
                    sent += 1
            await asyncio.sleep(0.05)
        out.put((received[0], sent))

    import uvloop

    uvloop.run(run())


def main() -> None:
    from vehicle_sim.mission_file import SimSection
    from vehicle_sim.server import SimServer, mission_for_count, new_event_loop

    load = os.getloadavg()[0]
    ports = free_ports(N)
    mission = mission_for_count(N, "px4", 0, SimSection(speed=1.0, telemetry_rate_hz=50.0))
    q: mp.Queue = mp.Queue()  # type: ignore[type-arg]
    gen = mp.Process(target=load_generator, args=(ports, DURATION_S + 2.0, q))
    gen.start()
    time.sleep(1.0)
    server = SimServer(mission, ports={f"uav{k + 1}": p for k, p in enumerate(ports)})

    async def run() -> tuple[float, float, float]:
        await server.start()
        await asyncio.sleep(1.0)  # warm-up
        c0, w0, s0 = time.process_time(), time.perf_counter(), server.sim_time()
        await asyncio.sleep(DURATION_S)
        c1, w1, s1 = time.process_time(), time.perf_counter(), server.sim_time()
        await server.stop()
        return (c1 - c0) / (w1 - w0), (s1 - s0) / (w1 - w0), w1 - w0

    loop = new_event_loop()
    cpu, rtf, wall = loop.run_until_complete(run())
    gen_received, gen_sent = q.get(timeout=30)
    gen.join()
    rx = sum(server.stats(a)["rx_messages"] for a in server.ids)
    tx = sum(server.stats(a)["tx_messages"] for a in server.ids)
    print(
        f"{N} aircraft, real time, {wall:.1f} s: CPU {cpu * 100:.1f} % of one core, "
        f"real-time factor {rtf:.3f}, sim tx {tx} msgs, rx {rx} setpoints, "
        f"overruns {server.overruns}; load process: {gen_sent} sent, {gen_received} received"
    )
    stamp = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    with open("bench/RESULTS.md", "a", encoding="utf-8") as f:
        f.write(f"\n## vehicle_sim: {N} aircraft in one process, real time ({stamp})\n\n")
        f.write(
            "`.venv/bin/python bench/bench_sim_realtime.py` - 50 Hz GLOBAL_POSITION_INT"
            " and ATTITUDE per aircraft, LOCAL_POSITION_NED at 10 Hz, plus the 1-4 Hz streams;"
            " 20 Hz position setpoints into every aircraft from a separate load process (uvloop);"
            f" {wall:.0f} s measured after 1 s warm-up. Load average"
            f" {load:.1f}.\n\n"
        )
        f.write(f"- CPU of the simulator process: {cpu * 100:.1f} % of one core (target < 50 %)\n")
        f.write(f"- real-time factor: {rtf:.3f}; messages sent {tx:,}, setpoints handled {rx:,}\n")


if __name__ == "__main__":
    sys.exit(main())
