"""`vehicle-sim`: run simulated PX4 / ArduPlane fixed-wing aircraft until SIGINT / SIGTERM.

    vehicle-sim --mission missions/X.yaml [--speed K] [--flavour px4|ardupilot] [--truth-log P]
    vehicle-sim --count N --flavour px4 --base-port 14540 [--speed K]

Prints each aircraft's endpoint URL as the service should dial it. Exit status 2 for bad input.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import signal
import sys

from vehicle_sim.mission_file import SimConfigError
from vehicle_sim.server import SimServer, new_event_loop


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="vehicle-sim", description=__doc__.splitlines()[0])
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--mission", help="mission YAML file (its aircraft and sim: section)")
    src.add_argument("--count", type=int, help="N aircraft uav1..uavN, no mission file")
    p.add_argument(
        "--flavour",
        choices=("px4", "ardupilot"),
        default=None,
        help="autopilot for `autopilot: auto` aircraft (and for --count; default px4)",
    )
    p.add_argument(
        "--base-port",
        type=int,
        default=14540,
        help="with --count: aircraft k sends to 127.0.0.1:(base-port + k - 1)",
    )
    p.add_argument("--speed", type=float, default=None, help="time factor (default: mission's)")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--truth-log", default=None, help="ground-truth JSON lines file")
    return p


async def _serve(server: SimServer) -> None:
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError):
            loop.add_signal_handler(sig, stop.set)
    await server.start()
    for aid, url in server.endpoints.items():
        ap = server.autopilot(aid)
        print(f"{aid}: {url}  (system {ap.system_id}, {ap.flavour})", flush=True)
    print(
        f"vehicle-sim: {len(server.ids)} aircraft, speed x{server.speed:g}; Ctrl-C to stop",
        flush=True,
    )
    try:
        await stop.wait()
    finally:
        await server.stop()
        print("vehicle-sim: stopped", flush=True)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.mission is not None:
            server = SimServer.from_mission(
                args.mission,
                flavour=args.flavour,
                speed=args.speed,
                seed=args.seed,
                truth_log=args.truth_log,
            )
        else:
            server = SimServer.from_count(
                args.count,
                args.flavour or "px4",
                args.base_port,
                speed=args.speed,
                seed=args.seed,
                truth_log=args.truth_log,
            )
    except (SimConfigError, ValueError) as exc:
        print(f"vehicle-sim: {exc}", file=sys.stderr)
        return 2
    loop = new_event_loop()
    try:
        loop.run_until_complete(_serve(server))
    except OSError as exc:
        print(f"vehicle-sim: cannot open a socket: {exc}", file=sys.stderr)
        return 2
    finally:
        loop.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
