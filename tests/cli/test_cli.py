"""The `guidance` command line: exit statuses, messages, files, and the subcommand registry."""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from guidance.cli import COMMANDS, EXIT_BAD_INPUT, EXIT_FAILED, EXIT_OK, Command, main

REPO = Path(__file__).resolve().parents[2]
S1 = REPO / "missions" / "paper-fig8-obstacles.yaml"
GUIDANCE = Path(sys.executable).parent / "guidance"


def run_cli(*args: str | Path, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    """The installed console script, as a user runs it."""
    env = dict(os.environ)
    env.pop("MPLBACKEND", None)  # the plots must not depend on a display or a backend setting
    return subprocess.run(
        [str(GUIDANCE), *map(str, args)],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=cwd,
        env=env,
        check=False,
    )


def variant(tmp_path: Path, old: str, new: str) -> Path:
    text = S1.read_text(encoding="utf-8")
    assert old in text
    path = tmp_path / "bad-mission.yaml"
    path.write_text(text.replace(old, new, 1), encoding="utf-8")
    return path


# --- end to end, as a subprocess ------------------------------------------------------------


def test_simulate_s1_writes_the_four_files_and_succeeds(tmp_path: Path) -> None:
    out = tmp_path / "run"
    proc = run_cli("simulate", S1, "--out", out)
    assert proc.returncode == EXIT_OK, proc.stderr
    assert proc.stderr == ""
    for name in ("metrics.json", "trajectories.png", "formation_error.png", "trajectories.csv"):
        assert (out / name).stat().st_size > 0
        assert str(out / name) in proc.stdout
    m = json.loads((out / "metrics.json").read_text(encoding="utf-8"))
    assert m["mission"] == "paper-fig8-obstacles" and m["method"] == "ltm-apf"
    assert m["reached"] is True and m["collisions"] == 0 and m["succeeded"] is True
    assert m["seed"] == 0
    assert "reached" in proc.stdout and "SUCCESS" in proc.stdout
    assert f"{m['min_clearance_m']:.3f} m" in proc.stdout
    with (out / "trajectories.csv").open(newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == m["samples"] * 5
    assert {r["aircraft"] for r in rows} == {"uav1", "uav2", "uav3", "uav4", "uav5"}


def test_default_out_dir_is_out_slash_mission_name(tmp_path: Path) -> None:
    short = variant(tmp_path, "duration_s: 40.0", "duration_s: 0.5")
    proc = run_cli("simulate", short, cwd=tmp_path)
    assert (tmp_path / "out" / "paper-fig8-obstacles" / "metrics.json").is_file(), proc.stderr


def test_ran_but_failed_exits_1(tmp_path: Path) -> None:
    # half a second is far too short to reach the target 21 m away: not reached
    short = variant(tmp_path, "duration_s: 40.0", "duration_s: 0.5")
    proc = run_cli("simulate", short, "--out", tmp_path / "o")
    assert proc.returncode == EXIT_FAILED, proc.stderr
    assert "FAILED" in proc.stdout
    m = json.loads((tmp_path / "o" / "metrics.json").read_text(encoding="utf-8"))
    assert m["reached"] is False and m["succeeded"] is False and m["time_to_target_s"] is None


BAD_FILES = [
    ("syntax", "target: [15.0, 15.0]", "target: [15.0, 15.0", "valid YAML"),
    ("unknown key", "  leader: uav5\n", "  leader: uav5\n  colour: red\n", "formation.colour"),
    ("wrong type", "radius: 1.2}", "radius: big}", "obstacles[2].radius"),
    ("out of range", "system_id: 5,", "system_id: 300,", "aircraft[4].system_id"),
    (
        "offsets for a non-existent aircraft",
        "    uav4: [-3.0, -1.5]\n",
        "    uav4: [-3.0, -1.5]\n    uav7: [1.0, 1.0]\n",
        "formation.offsets.uav7",
    ),
    (
        "disconnected graph",
        "    uav2: [uav5]\n    uav3: [uav2, uav5]\n    uav4: [uav5]\n",
        "    uav2: [uav4]\n    uav3: [uav2, uav5]\n    uav4: [uav2]\n",
        "formation.neighbours",
    ),
]


@pytest.mark.parametrize(("case", "old", "new", "field"), BAD_FILES, ids=[b[0] for b in BAD_FILES])
def test_bad_file_exits_2_with_one_message(
    tmp_path: Path, case: str, old: str, new: str, field: str
) -> None:
    bad = variant(tmp_path, old, new)
    for command in ("simulate", "validate"):
        proc = (
            run_cli(command, bad, "--out", tmp_path / "o")
            if command == "simulate"
            else (run_cli(command, bad))
        )
        assert proc.returncode == EXIT_BAD_INPUT, (case, proc.stdout, proc.stderr)
        assert "Traceback" not in proc.stderr
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1, proc.stderr
        assert str(bad) in lines[0] and field in lines[0]
        assert proc.stdout == ""
    assert not (tmp_path / "o" / "metrics.json").exists()


def test_bad_flag_exits_2(tmp_path: Path) -> None:
    proc = run_cli("simulate", S1, "--method", "magic", "--out", tmp_path)
    assert proc.returncode == EXIT_BAD_INPUT
    assert "Traceback" not in proc.stderr and "--method" in proc.stderr and "magic" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


# --- in process -------------------------------------------------------------------------------


def test_validate_prints_a_summary(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["validate", str(S1)]) == EXIT_OK
    out = capsys.readouterr().out
    assert "valid mission 'paper-fig8-obstacles'" in out
    assert "uav5" in out and "leader" in out and "udpin://127.0.0.1:14544" in out
    assert "3 obstacle(s)" in out


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["simulate", "nope.yaml"], "readable"),
        (["simulate", "{S1}", "--seed", "-1"], "--seed"),
        (["simulate", "{S1}", "--seed", "x"], "--seed"),
        (["simulate", "{S1}", "--plant", "heli"], "--plant"),
        (["simulate", "{S1}", "--out", "{FILE}"], "--out"),
        (["fly-to-the-moon"], "invalid choice"),
        ([], "COMMAND"),
    ],
)
def test_bad_input_exits_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str], words: str
) -> None:
    a_file = tmp_path / "a-file"
    a_file.write_text("x", encoding="utf-8")
    argv = [a.replace("{S1}", str(S1)).replace("{FILE}", str(a_file)) for a in argv]
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's own usage errors
        code = int(exc.code or 0)
    assert code == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert words in err and "Traceback" not in err


def test_a_new_subcommand_is_one_more_command_record(capsys: pytest.CaptureFixture[str]) -> None:
    seen: list[str] = []

    def add(p: argparse.ArgumentParser) -> None:
        p.add_argument("mission")
        p.add_argument("--speed", type=float, default=1.0)

    def run(args: argparse.Namespace) -> int:
        seen.append(f"{args.mission} x{args.speed}")
        return 7

    replay = Command("replay", "replay it", add, run)
    assert main(["replay", "m.yaml", "--speed", "3"], commands=(*COMMANDS, replay)) == 7
    assert seen == ["m.yaml x3.0"]
    # the existing commands keep working beside it
    assert main(["validate", str(S1)], commands=(*COMMANDS, replay)) == EXIT_OK
    capsys.readouterr()


@pytest.mark.parametrize(
    "mission", sorted((REPO / "missions").glob("*.yaml")), ids=lambda p: p.stem
)
def test_every_shipped_mission_validates(mission: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["validate", str(mission)]) == EXIT_OK
    assert "`guidance simulate` can fly it" in capsys.readouterr().out


def test_a_reader_that_goes_away_is_not_an_error() -> None:
    """`guidance validate M | head -1`: the pipe closes under the writer; no traceback."""
    read_end, write_end = os.pipe()
    os.close(read_end)  # the reader is gone before the first line is written
    try:
        proc = subprocess.run(
            [str(Path(sys.executable).parent / "guidance"), "validate",
             "missions/paper-fig8-obstacles.yaml"],
            stdout=write_end, stderr=subprocess.PIPE, text=True, timeout=60,
            cwd=Path(__file__).resolve().parents[2],
        )  # fmt: skip
    finally:
        os.close(write_end)
    assert "Traceback" not in proc.stderr, proc.stderr
    assert proc.returncode == 0
