"""`vehicle-sim` and `guidance fly` (no --sim) as two processes at speed 5, as a user runs them.

The simulator does not wait for the service here (in-process --sim shares one event loop, so
any stall of the service stalls the simulated time with it): a gap in the setpoint stream
longer than PX4's COM_OF_LOSS_T (1 s of vehicle time, 0.2 s wall at speed 5) after the
switch to OFFBOARD makes the aircraft fall back to Hold. Judged from the simulator's own
truth log.
"""

from __future__ import annotations

import json
import random
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from guidance.mission import load_mission

ROOT = Path(__file__).resolve().parents[2]
SPEED = "5"


def ephemeral_low() -> int:
    """The lowest port the OS hands out for a bind to port 0 (Linux's default 32768)."""
    try:
        return int(Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return 32768


def free_udp_ports(n: int) -> list[int]:
    """n UDP ports free now, below the OS's ephemeral range. A port taken from that range
    and let go is the OS's to hand out again to any bind to port 0 (the simulator's own
    sending sockets among them): in one full run the service found its port taken
    (`cannot open: Address already in use`)."""
    rng = random.Random()
    low = ephemeral_low()
    out: list[int] = []
    while len(out) < n:
        port = rng.randrange(max(1024, low - 12000), low)
        if port in out:
            continue
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                continue  # in use: another
        out.append(port)
    return out


def stop(proc: subprocess.Popen[str]) -> tuple[str, str]:
    if proc.poll() is None:
        proc.terminate()
    try:
        return proc.communicate(timeout=10.0)
    except subprocess.TimeoutExpired:
        proc.kill()
        return proc.communicate()


@pytest.mark.slow
def test_separate_sim_and_service_processes_at_speed_5_arrive(tmp_path: Path) -> None:
    data = yaml.safe_load((ROOT / "missions/paper-fig8-obstacles.yaml").read_text())
    ports = free_udp_ports(len(data["aircraft"]))
    for a, port in zip(data["aircraft"], ports, strict=True):
        a["url"] = f"udpin://127.0.0.1:{port}"  # the service listens, the sim sends to it
    mission = tmp_path / "fig8.yaml"
    mission.write_text(yaml.safe_dump(data))
    truth_log = tmp_path / "truth.jsonl"
    out = tmp_path / "out"
    sim = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "vehicle_sim.cli",
            "--mission",
            str(mission),
            "--speed",
            SPEED,
            "--truth-log",
            str(truth_log),
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    fly_out: tuple[str, str] = ("", "")
    try:
        time.sleep(0.3)
        assert sim.poll() is None, sim.communicate()
        fly = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "guidance.cli",
                "fly",
                str(mission),
                "--speed",
                SPEED,
                "--no-live",
                "--out",
                str(out),
            ],
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            fly_out = fly.communicate(timeout=90.0)
        finally:
            if fly.poll() is None:
                stop(fly)
        time.sleep(2.0)  # 10 s of the autopilots' own loiters after the hand-back
    finally:
        stop(sim)
    assert fly.returncode == 0, fly_out
    assert "flight ended: arrived" in fly_out[0], fly_out
    events: list[dict[str, Any]] = []
    states: dict[str, list[dict[str, Any]]] = {}
    for line in truth_log.read_text().splitlines():
        rec = json.loads(line)
        if rec.get("kind") == "state":
            states.setdefault(rec["aircraft"], []).append(rec)
        else:
            events.append(rec)
    # never a failsafe: the setpoint stream had no gap
    failsafes = [e for e in events if e.get("event") == "failsafe"]
    assert failsafes == [], failsafes
    # no contact while the service flew them, nor in the 10 s of loitering after its
    # hand-back commands: the autopilots' own radius (the simulator's default 2 m, wider
    # than the 1.5 m slot spacing) is read at start-up and the loiter circles, and the ways
    # to them, are placed clear of each other and of the obstacles (issue 4: before, the
    # rear aircraft flew through o3 on its way to its circle in two of three runs)
    handed_t = min(
        e["t"]
        for e in events
        if e.get("event") == "mode"
        and e["text"].endswith("(command)")
        and e["text"].startswith("OFFBOARD ->")
    )
    contacts = [e for e in events if e.get("event") == "collision"]
    assert contacts == [], (handed_t, contacts)
    assert max(s["t"] for s in states["uav1"]) > handed_t + 8.0  # the loiters were watched
    # ground truth: every aircraft came within r_goal (+ 5 cm of wire rounding) of its slot
    # while in OFFBOARD, then was handed back to a loiter by command
    sc = load_mission(mission).to_scenario()
    r = sc.params.r_goal_m + 0.05
    for k, aid in enumerate(sc.ids):
        goal = sc.formation.goals[k]
        offboard = [s for s in states[aid] if s["mode"] == "OFFBOARD"]
        assert offboard, aid
        d = np.hypot([s["x"] - goal[0] for s in offboard], [s["y"] - goal[1] for s in offboard])
        assert float(np.min(d)) <= r, (aid, float(np.min(d)))
        assert states[aid][-1]["mode"] == "LOITER", states[aid][-1]
        handed = [e for e in events if e.get("aircraft") == aid and e.get("event") == "mode"]
        assert handed and handed[-1]["text"] == "OFFBOARD -> LOITER (command)", handed
