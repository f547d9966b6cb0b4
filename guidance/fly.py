"""`guidance fly MISSION.yaml [--sim] [--out DIR] [--speed K] [--mqtt URL]`: the glue.

Loads the mission, optionally starts the bundled simulator in-process from its `sim:`
section (on free loopback ports: each simulated aircraft listens on a port the system
chooses and the service dials it as `udpout://127.0.0.1:PORT`), runs the `FormationService`
with the live view and the MQTT bridge as observers, turns SIGINT / SIGTERM into an orderly
hand-back, and writes the same records as `guidance simulate` (trajectories.csv,
metrics.json, trajectories.png, formation_error.png) plus a .tlog per aircraft.

With --sim the recorded trajectory is the simulator's ground truth sampled at each control
tick; without it, the service's own telemetry.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import logging
import signal
import sys
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from guidance.errors import GuidanceError

if TYPE_CHECKING:  # the heavy modules load only when a flight is run (fast `--help`)
    from guidance.events import FleetObserver, OperatorCommand
    from guidance.service import FlightResult, FormationService, ServiceConfig

log = logging.getLogger(__name__)


@dataclass
class FlyOutcome:
    """What a flight left behind."""

    result: FlightResult
    metrics: dict[str, Any] | None
    out_dir: Path | None
    files: list[Path] = field(default_factory=list)
    sim: Any = None  # the SimServer, when --sim (stopped)


def install_uvloop() -> None:
    """Run on uvloop where installed (architecture.md: 8x the datagram throughput here)."""
    with contextlib.suppress(ImportError):
        import uvloop

        asyncio.set_event_loop_policy(uvloop.EventLoopPolicy())


async def start_sim(
    mission_path: str | Path,
    *,
    speed: float | None = None,
    flavour: str | None = None,
    truth_log: Path | None = None,
    signing_key: bytes | None = None,
) -> Any:
    """Start `vehicle_sim.SimServer` from the mission, each aircraft on a free loopback port."""
    from vehicle_sim.mission_file import SimUrl, load_sim_mission
    from vehicle_sim.server import SimServer

    sm = load_sim_mission(mission_path, "px4" if flavour is None else flavour)  # type: ignore[arg-type]
    aircraft = tuple(
        dataclasses.replace(
            a,
            url=SimUrl("sim_listens", "127.0.0.1", 0),
            flavour=flavour if flavour is not None else a.flavour,  # type: ignore[arg-type]
        )
        for a in sm.aircraft
    )
    sm = dataclasses.replace(sm, aircraft=aircraft)
    sim = SimServer(sm, speed=speed, truth_log=truth_log, signing_key=signing_key)
    await sim.start()
    return sim


def config_for_sim(
    mission: Any, sim: Any, *, adopt_sim_flavour: bool = True, **overrides: Any
) -> ServiceConfig:
    """The service's configuration to fly the in-process simulator `sim`.

    adopt_sim_flavour: the service expects the autopilot the simulator runs (True), or the
    one the mission names (False: a mismatch is then detected from the heartbeat)."""
    from guidance.mavlink.autopilots import AutopilotKind
    from guidance.mavlink.urls import ConnectionUrl
    from guidance.service import ServiceConfig

    cfg = ServiceConfig.from_mission(mission)
    by_id = {a.id: a for a in cfg.aircraft}
    flavours = {a.id: a.flavour for a in sim.specs}
    aircraft = []
    for ac in mission.aircraft:
        a = by_id[ac.id]
        kind = a.autopilot
        if ac.autopilot == "auto" or adopt_sim_flavour:
            kind = AutopilotKind(flavours[ac.id])
        aircraft.append(
            dataclasses.replace(a, url=ConnectionUrl.parse(sim.endpoints[ac.id]), autopilot=kind)
        )
    cfg = dataclasses.replace(
        cfg,
        aircraft=tuple(aircraft),
        time_scale=sim.speed,
        # the paper's metre-scale slots: hand back into the tightest circle the airframe flies
        loiter_radius_m=1.5 * cfg.scenario.limits.r_min_m,
    )
    return dataclasses.replace(cfg, **overrides) if overrides else cfg


def truth_source(sim: Any) -> Callable[[], tuple[Any, Any, Any, float]]:
    """Ground truth (q, psi, v, t) of the simulator at the moment of a control tick; t is
    the simulator's clock (its aircraft's time_boot_ms / 1000), so the records place each
    sample at the time it was true."""

    def read() -> tuple[Any, Any, Any, float]:
        t = sim.truth()
        return t.q, t.psi, t.v, float(t.t)

    return read


def flight_metrics(config: ServiceConfig, result: FlightResult) -> dict[str, Any]:
    """`guidance simulate`'s metrics of the flown trajectory, plus how the service ended."""
    from guidance.metrics import compute_metrics

    metrics = dict(compute_metrics(config.scenario, result.trajectory))
    metrics["service"] = {
        "end_reason": result.reason,
        "ticks": result.stats.ticks,
        "missed_ticks": result.stats.missed,
        "stale_samples": result.stats.stale_samples,
        "clock_fallbacks": result.stats.clock_fallbacks,
        "final_phases": {k: v.value for k, v in result.phases.items()},
    }
    return metrics


def write_records(
    config: ServiceConfig, result: FlightResult, out_dir: Path, name: str = ""
) -> tuple[dict[str, Any] | None, list[Path]]:
    """metrics.json, trajectories.csv and the plots, as `guidance simulate` writes them."""
    from guidance.record import write_metrics_json, write_trajectories_csv

    traj = result.trajectory
    if traj is None or traj.t.shape[0] < 2:
        return None, []
    files: list[Path] = []
    metrics = flight_metrics(config, result)
    files.append(write_trajectories_csv(out_dir / "trajectories.csv", traj))
    files.append(write_metrics_json(out_dir / "metrics.json", metrics))
    try:
        from guidance.report import plot_formation_error, plot_trajectories

        files.append(
            plot_trajectories(
                config.scenario,
                traj,
                out_dir / "trajectories.png",
                title=name or None,
                metrics=metrics,
            )
        )
        files.append(plot_formation_error(config.scenario, traj, out_dir / "formation_error.png"))
    except Exception:  # plots are a convenience: never lose the flight's data over them
        log.exception("plots not written")
    return metrics, files


async def fly(
    mission_path: str | Path,
    *,
    sim: bool = False,
    out_dir: Path | None = None,
    speed: float | None = None,
    mqtt_url: str | None = None,
    flavour: str | None = None,
    live: bool = True,
    observers: list[FleetObserver] | None = None,
    commands: asyncio.Queue[OperatorCommand] | None = None,
    connect_timeout_s: float = 10.0,
    on_started: Callable[[FormationService, Any], Awaitable[None] | None] | None = None,
    handle_signals: bool = True,
    **config_overrides: Any,
) -> FlyOutcome:
    """Fly one mission (see the module docstring); raises GuidanceError subclasses on bad input."""
    from guidance.mission import load_mission
    from guidance.service import FlightResult, FormationService, ServiceConfig

    mission = load_mission(mission_path)
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
    commands = commands if commands is not None else asyncio.Queue()
    obs: list[FleetObserver] = list(observers or [])
    simserver = None
    async with contextlib.AsyncExitStack() as stack:
        if sim:
            key = None
            if mission.link.signing is not None:
                from guidance.mavlink.signing import load_key

                key = load_key(mission.link.signing.key_env, mission.link.signing.key_file)
            simserver = await start_sim(
                mission_path,
                speed=speed,
                flavour=flavour,
                truth_log=(out_dir / "sim_truth.jsonl") if out_dir is not None else None,
                signing_key=key,
            )
            stack.push_async_callback(simserver.stop)
            cfg = config_for_sim(
                mission,
                simserver,
                out_dir=out_dir,
                connect_timeout_s=connect_timeout_s,
                **config_overrides,
            )
        else:
            cfg = ServiceConfig.from_mission(
                mission,
                out_dir=out_dir,
                connect_timeout_s=connect_timeout_s,
                **({"time_scale": speed} if speed else {}),
                **config_overrides,
            )
        mqtt_section = mission.bridge.mqtt
        if mqtt_url is not None or mqtt_section is not None:
            from guidance.bridge.config import MqttConfig
            from guidance.bridge.mqtt import MqttBridge

            if mqtt_section is not None:
                mcfg = MqttConfig.from_mission(
                    mqtt_section,
                    url_override=mqtt_url,
                    mission_name=mission.name,
                    base_dir=Path(mission_path).parent,  # a relative tls.ca_file
                )
            else:
                assert mqtt_url is not None
                mcfg = MqttConfig.from_fields(mqtt_url, mission_name=mission.name)
            bridge = MqttBridge(mcfg, commands)
            await bridge.start(require_broker=False)
            stack.push_async_callback(bridge.stop)
            obs.append(bridge)
        if live:
            from guidance.display import LiveView

            view = stack.enter_context(LiveView(title=f"guidance fly {mission.name}"))
            obs.append(view)
        service = FormationService(
            cfg,
            observers=obs,
            commands=commands,
            truth=truth_source(simserver) if simserver is not None else None,
        )
        loop = asyncio.get_running_loop()
        if handle_signals:
            main_task = asyncio.current_task()

            def on_signal(name: str) -> None:
                # the first signal: an orderly hand-back; a second one while that is under
                # way (or stuck): give up waiting, as a user pressing Ctrl-C twice expects
                if service.stop_requested and main_task is not None:
                    main_task.cancel()
                else:
                    service.request_stop(f"signal {name}")

            for sig in (signal.SIGINT, signal.SIGTERM):
                with contextlib.suppress(NotImplementedError, RuntimeError):
                    loop.add_signal_handler(sig, on_signal, sig.name)
                    stack.callback(loop.remove_signal_handler, sig)
        if on_started is not None:
            r = on_started(service, simserver)
            if r is not None:
                await r
        try:
            result = await service.run()
        except BaseException:
            if out_dir is not None and service.trajectory() is not None:
                with contextlib.suppress(Exception):
                    partial = FlightResult(
                        "error", service.t_s, {}, service.stats, service.trajectory()
                    )
                    write_records(cfg, partial, out_dir, mission.name)
            raise
        metrics = None
        files: list[Path] = []
        if out_dir is not None:
            metrics, files = write_records(cfg, result, out_dir, mission.name)
            files.extend(sorted(out_dir.glob("*.tlog")))
        elif result.trajectory is not None and result.trajectory.t.shape[0] >= 2:
            # no --out: the metrics are still computed, printed and published
            metrics = flight_metrics(cfg, result)
        if metrics is not None:
            for o in obs:
                with contextlib.suppress(Exception):
                    o.on_metrics(metrics)
        return FlyOutcome(result, metrics, out_dir, files, simserver)


def summary(outcome: FlyOutcome) -> str:
    """A few lines for the terminal: how it ended, the metrics, where the files are."""
    r = outcome.result
    lines = [f"flight ended: {r.reason} at t = {r.t_s:.2f} s ({r.stats.ticks} ticks)"]
    lines.append(
        "final phases: " + ", ".join(f"{k} {v.value}" for k, v in sorted(r.phases.items()))
    )
    m = outcome.metrics
    if m is not None:

        def fmt(v: Any) -> str:
            return f"{v:.3f}" if isinstance(v, float) else str(v)

        keys = ("reached", "time_to_target_s", "collisions", "min_clearance_m", "min_separation_m")
        parts = [f"{k} {fmt(m.get(k))}" for k in keys if k in m]
        lines.append("metrics: " + ", ".join(parts))
    if outcome.out_dir is not None:
        lines.append(f"records in {outcome.out_dir}/: " + ", ".join(p.name for p in outcome.files))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Stand-alone entry (`python -m guidance.fly`); `guidance fly` calls `run`."""
    import argparse

    parser = argparse.ArgumentParser(prog="guidance fly")
    add_arguments(parser)
    try:
        return run(parser.parse_args(argv))
    except GuidanceError as exc:
        print(f"guidance fly: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


def add_arguments(parser: Any) -> None:
    parser.add_argument("mission", type=Path, help="mission YAML file")
    parser.add_argument(
        "--sim", action="store_true", help="start the bundled simulator from the mission's sim:"
    )
    parser.add_argument("--out", type=Path, default=None, help="directory for records")
    parser.add_argument("--speed", type=float, default=None, help="simulator time factor")
    parser.add_argument("--mqtt", default=None, help="MQTT broker URL (overrides the mission's)")
    parser.add_argument(
        "--flavour", choices=("px4", "ardupilot"), default=None, help="with --sim: autopilot"
    )
    parser.add_argument("--no-live", action="store_true", help="no live terminal view")
    parser.add_argument(
        "--connect-timeout", type=float, default=10.0, help="seconds to hear every aircraft"
    )


def run(args: Any) -> int:
    """Exit status: 0 every aircraft arrived, 1 the flight ended otherwise (a signal, a
    timeout, a lost leader, a collision); GuidanceError (exit 2 in the CLI) on bad input."""
    install_uvloop()
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    try:
        outcome = asyncio.run(
            fly(
                args.mission,
                sim=args.sim,
                out_dir=args.out,
                speed=args.speed,
                mqtt_url=args.mqtt,
                flavour=args.flavour,
                live=not args.no_live and sys.stderr.isatty(),
                connect_timeout_s=args.connect_timeout,
            )
        )
    except asyncio.CancelledError:  # a second signal during the hand-back
        print("guidance fly: interrupted during the hand-back", file=sys.stderr)
        return 130
    print(summary(outcome))
    m = outcome.metrics or {}
    ok = outcome.result.reason == "arrived" and not m.get("collisions")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
