"""The `guidance` command line: `guidance simulate | validate | ...`.

Exit status: 0 the mission succeeded (or the file is valid), 1 it ran but failed (a collision,
or an aircraft did not reach its slot), 2 bad input (a bad mission file, flag or output
directory), always with one message on stderr and no traceback.

Subcommands are `Command` records in `COMMANDS`. To add one (e.g. `fly`), write its
`add_arguments(parser)` and `run(args) -> int` (import heavy modules inside `run`, so the
other subcommands stay fast to start) and append a `Command` to the `COMMANDS` tuple; raise
`GuidanceError` (or return EXIT_BAD_INPUT) for bad input, and the dispatcher here turns it
into the one-line message and exit status 2.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

from guidance.core.params import Method, NavMode, Plant
from guidance.errors import GuidanceError

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_BAD_INPUT = 2
EXIT_INTERRUPTED = 130

PROG = "guidance"


class BadInput(GuidanceError):
    """Bad input found by the CLI itself (an output directory it cannot write, ...)."""


@dataclass(frozen=True)
class Command:
    """One subcommand: its name, one-line help, its arguments and what it runs."""

    name: str
    help: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]


def _out(text: str = "") -> None:
    sys.stdout.write(text + "\n")


def _fmt(value: Any, unit: str, digits: int = 3) -> str:
    return "n/a" if value is None else f"{value:.{digits}f} {unit}"


# --- simulate -------------------------------------------------------------------------------


def _add_simulate(p: argparse.ArgumentParser) -> None:
    p.add_argument("mission", type=Path, metavar="MISSION.yaml", help="the mission file")
    p.add_argument(
        "--method",
        choices=[m.value for m in Method],
        help="guidance law (default: the mission's): ltm-apf = LTM with the spec's extensions "
        "E1-E3, ltm-literal = the paper as printed, apf = conventional baseline",
    )
    p.add_argument(
        "--plant",
        choices=[m.value for m in Plant],
        help="fw = fixed-wing (eqs 12-19), di = double integrator (eq 17); default: the mission's",
    )
    p.add_argument(
        "--navigation",
        choices=[m.value for m in NavMode],
        help="moving = the virtual point flies to the target, static = it is the target from "
        "t = 0 (spec D5); default: the mission's",
    )
    p.add_argument(
        "--out",
        type=Path,
        metavar="DIR",
        help="where to write metrics.json, trajectories.png, formation_error.png, "
        "trajectories.csv (default: out/<mission name>)",
    )
    p.add_argument(
        "--seed",
        type=int,
        metavar="N",
        help="seed of the position noise (default: the mission's sim.seed)",
    )


def _check_out_dir(out: Path) -> None:
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise BadInput(
            f"--out {out}: cannot create the directory ({exc.strerror or exc})"
        ) from None
    if not out.is_dir():
        raise BadInput(f"--out {out}: not a directory")


def _run_simulate(args: argparse.Namespace) -> int:
    from guidance.metrics import compute_metrics, succeeded
    from guidance.mission import load_mission
    from guidance.record import write_metrics_json, write_trajectories_csv
    from guidance.report import plot_formation_error, plot_trajectories
    from guidance.simulate import simulate

    mission = load_mission(args.mission)
    seed = mission.sim.seed if args.seed is None else args.seed
    if seed < 0:
        raise BadInput(f"--seed {seed}: expected an integer >= 0")
    out: Path = args.out if args.out is not None else Path("out") / mission.name
    _check_out_dir(out)
    scenario = mission.to_scenario(
        method=Method(args.method) if args.method else None,
        plant=Plant(args.plant) if args.plant else None,
        navigation=NavMode(args.navigation) if args.navigation else None,
    )
    try:
        trajectory = simulate(scenario, seed=seed, position_noise_m=mission.sim.position_noise_m)
    except ValueError as exc:  # the core refuses an impossible scenario with a ValueError
        raise BadInput(f"{args.mission}: the scenario cannot be flown: {exc}") from None

    metrics = compute_metrics(scenario, trajectory, obstacle_ids=mission.obstacle_ids())
    ok = succeeded(metrics)
    record: dict[str, Any] = {
        "mission": mission.name,
        "mission_file": str(args.mission),
        "seed": seed,
        "succeeded": ok,
        **metrics,
    }
    title = mission.description or mission.name
    try:
        files = [
            write_metrics_json(out / "metrics.json", record),
            plot_trajectories(
                scenario,
                trajectory,
                out / "trajectories.png",
                title=title,
                metrics=metrics,
                obstacle_ids=mission.obstacle_ids(),
            ),
            plot_formation_error(scenario, trajectory, out / "formation_error.png", title=title),
            write_trajectories_csv(out / "trajectories.csv", trajectory),
        ]
    except OSError as exc:
        raise BadInput(f"--out {out}: cannot write ({exc.strerror or exc})") from None

    _print_summary(record)
    _out("wrote:")
    for f in files:
        _out(f"  {f}")
    return EXIT_OK if ok else EXIT_FAILED


def _print_summary(m: dict[str, Any]) -> None:
    n = len(m["ids"])
    _out(
        f"{m['mission']}: method {m['method']}, plant {m['plant']}, "
        f"navigation {m['navigation']}, seed {m['seed']}"
    )
    if m["reached"]:
        reached = f"yes, all {n} aircraft by {_fmt(m['time_to_target_s'], 's', 2)}"
    else:
        missing = [k for k, v in m["arrival_s"].items() if v is None]
        reached = f"no: {m['arrived_count']}/{n} arrived; not {', '.join(missing)}"
    fe = m["formation_error_m"]
    rows = [
        ("reached", reached),
        (
            "collisions",
            f"{m['collisions']} ({m['collisions_obstacle']} with obstacles, "
            f"{m['collisions_aircraft']} between aircraft)",
        ),
        (
            "min clearance",
            f"{_fmt(m['min_clearance_m'], 'm')} from an obstacle's edge "
            f"(safety margin {m['safety_margin_m']:g} m)",
        ),
        (
            "safety margin",
            f"{m['safety_violations']} violation(s) (approaches closer than "
            f"{m['safety_margin_m']:g} m to an obstacle's edge)",
        ),
        (
            "min separation",
            f"{_fmt(m['min_separation_m'], 'm')} between aircraft "
            f"(collision below {m['collision_distance_m']:g} m)",
        ),
        (
            "formation error",
            f"final {_fmt(fe['final'], 'm')}, max {_fmt(fe['max'], 'm')} (eq 23)",
        ),
        ("stalls/escapes", f"{sum(m['stalls'].values())} / {sum(m['escapes'].values())}"),
        ("result", "SUCCESS" if m["succeeded"] else "FAILED"),
    ]
    for label, text in rows:
        _out(f"  {label:<16}{text}")


# --- validate -------------------------------------------------------------------------------


def _add_validate(p: argparse.ArgumentParser) -> None:
    p.add_argument("mission", type=Path, metavar="MISSION.yaml", help="the mission file")


def _run_validate(args: argparse.Namespace) -> int:
    from guidance.mission import load_mission

    m = load_mission(args.mission)
    _out(f"{args.mission}: valid mission {m.name!r}")
    if m.description:
        _out(f"  {m.description}")
    _out(
        f"  method {m.method}, plant {m.plant}, navigation {m.navigation}, "
        f"control {m.control_rate_hz:g} Hz, duration {m.duration_s:g} s, "
        f"altitude {m.altitude_m:g} m"
    )
    _out(
        f"  target {list(m.target)}, {len(m.obstacles)} obstacle(s)",
    )
    if m.sim.extra_obstacles:
        _out(f"  + {len(m.sim.extra_obstacles)} obstacle(s) only the simulator knows")
    for a in m.aircraft:
        role = "leader" if a.role == "leader" else f"offset {list(m.formation.offsets[a.id])}"
        listens = m.formation.neighbours.get(a.id, [])
        _out(
            f"  {a.id:<8} sysid {a.system_id:<3} {a.autopilot:<9} {a.url:<26} {role}"
            + (f", listens to {', '.join(listens)}" if listens else "")
        )
    if m.sim.start:
        m.to_scenario()  # every conversion the simulator needs works
        _out("  sim: start states for every aircraft; `guidance simulate` can fly it")
    else:
        _out("  sim: no start states (fine for a flight; `guidance simulate` needs sim.start)")
    return EXIT_OK


COMMANDS: tuple[Command, ...] = (
    Command(
        "simulate",
        "fly a mission in fast time offline (core + fixed-wing model, no network) and write "
        "metrics.json, trajectories.png, formation_error.png, trajectories.csv",
        _add_simulate,
        _run_simulate,
    ),
    Command("validate", "check a mission file and print a summary", _add_validate, _run_validate),
    Command(
        "fly",
        "fly a mission over MAVLink (--sim: against the bundled simulator started in-process) "
        "and write the same records as simulate plus a .tlog per aircraft",
        lambda p: _fly_module().add_arguments(p),
        lambda args: _fly_module().run(args),
    ),
)


def _fly_module() -> Any:
    """guidance.fly, imported on use (owned by the service; keeps other commands light)."""
    import guidance.fly

    return guidance.fly


def _version() -> str:
    try:
        return metadata.version("ltm-guidance")
    except metadata.PackageNotFoundError:
        return "unknown"


class _Parser(argparse.ArgumentParser):
    """argparse, with its usage errors as one line and exit status 2 (argparse's own)."""

    def error(self, message: str) -> Any:
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser(commands: Sequence[Command] = COMMANDS) -> argparse.ArgumentParser:
    """The argument parser with one subparser per command."""
    parser = _Parser(
        prog=PROG,
        description="LTM-APF formation guidance for fixed-wing UAVs (MAVLink offboard)",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for cmd in commands:
        p = sub.add_parser(cmd.name, help=cmd.help, description=cmd.help)
        cmd.add_arguments(p)
        p.set_defaults(_run=cmd.run)
    return parser


def main(argv: Sequence[str] | None = None, commands: Sequence[Command] = COMMANDS) -> int:
    """Entry point of the `guidance` console script; returns the exit status."""
    args = build_parser(commands).parse_args(argv)
    run: Callable[[argparse.Namespace], int] = args._run
    try:
        return run(args)
    except GuidanceError as exc:
        sys.stderr.write(f"{PROG} {args.command}: error: {exc}\n")
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        sys.stderr.write(f"{PROG} {args.command}: interrupted\n")
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        # the reader went away (`guidance validate ... | head`): not an error of ours; stdout
        # is pointed at devnull so the interpreter's final flush does not raise again
        with contextlib.suppress(OSError):
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
        return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
