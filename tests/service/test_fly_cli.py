"""`guidance fly` as a process: SIGTERM mid-flight, and bad input (exit status 2, one message)."""

from __future__ import annotations

import asyncio
import csv
import json
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
import yaml
from pymavlink import mavutil

from guidance.mavlink.errors import LinkTimeout
from guidance.service import ServiceError

ROOT = Path(__file__).resolve().parents[2]
GUIDANCE = [sys.executable, "-m", "guidance.cli"]


def run_cli(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [*GUIDANCE, *args], capture_output=True, text=True, timeout=timeout, cwd=ROOT
    )


def last_t(csv_path: Path) -> float:
    if not csv_path.exists():
        return -1.0
    with csv_path.open() as fh:
        rows = list(csv.reader(fh))
    return float(rows[-1][0]) if len(rows) > 1 and rows[-1] and rows[-1][0] else -1.0


@pytest.mark.slow
def test_sigterm_mid_flight_hands_every_aircraft_back_and_keeps_readable_logs(
    tmp_path: Path,
) -> None:
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [
            *GUIDANCE,
            "fly",
            "missions/paper-fig8-obstacles.yaml",
            "--sim",
            "--speed",
            "3",
            "--out",
            str(out),
            "--no-live",
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 60.0
        while last_t(out / "trajectories.csv") < 3.0:  # 3 s into formation flight
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "the flight did not start"
            time.sleep(0.05)
        t_signal = time.time()
        proc.send_signal(signal.SIGTERM)
        # (issue 4: once in about five runs it never exited: the TIMESYNC task swallowed its
        # cancel, Python 3.11's wait_for racing the answer, and the hand-back waited on it)
        stdout, stderr = proc.communicate(timeout=30.0)
        exited_after = time.time() - t_signal
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()  # reap it and close its pipes
    assert proc.returncode == 1, (stdout, stderr)  # flown, but not to the target
    # bounded: the hand-back is one acknowledged command per aircraft; the rest of the exit
    # is writing the records and the two plots (seconds on a loaded machine)
    assert exited_after < 20.0, exited_after
    assert "flight ended: signal SIGTERM" in stdout, stdout
    # ground truth (the simulator's own log): every aircraft ends flying by itself
    last: dict[str, dict[str, Any]] = {}
    for line in (out / "sim_truth.jsonl").read_text().splitlines():
        rec = json.loads(line)
        if rec.get("kind") == "state":
            last[rec["aircraft"]] = rec
    assert set(last) == {f"uav{k}" for k in range(1, 6)}
    assert {r["mode"] for r in last.values()} <= {"LOITER", "RTL"}, last
    # records: partial metrics and every tlog complete and readable by pymavlink
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["service"]["end_reason"] == "signal SIGTERM"
    for k in range(1, 6):
        log = mavutil.mavlink_connection(str(out / f"uav{k}.tlog"))
        types: dict[str, int] = {}
        last_cmd = None
        while (m := log.recv_match()) is not None:
            types[m.get_type()] = types.get(m.get_type(), 0) + 1
            if m.get_type() == "COMMAND_INT" and m.command == 192:  # DO_REPOSITION
                last_cmd = m
            if m.get_type() == "COMMAND_LONG" and m.command == 176:  # DO_SET_MODE
                last_cmd = m
        log.close()
        # the hand-back command went out within seconds of the signal (tlog time: unix us)
        assert last_cmd is not None
        assert 0.0 <= last_cmd._timestamp - t_signal < 5.0, (k, last_cmd._timestamp - t_signal)
        assert types.get("HEARTBEAT", 0) > 2 and types.get("GLOBAL_POSITION_INT", 0) > 50
        assert types.get("SET_POSITION_TARGET_GLOBAL_INT", 0) > 20
        assert last_cmd is not None  # the hand-back command is in the log
        assert types.get("COMMAND_ACK", 0) >= 2


def test_malformed_mission_exit_2_names_file_and_field(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    data = yaml.safe_load((ROOT / "missions/paper-fig7-formation.yaml").read_text())
    data["aircraft"][1]["system_id"] = 300
    bad.write_text(yaml.safe_dump(data))
    r = run_cli("fly", str(bad), "--sim", "--no-live")
    assert r.returncode == 2
    assert "bad.yaml" in r.stderr and "system_id" in r.stderr
    assert "Traceback" not in r.stderr


def test_two_aircraft_with_one_system_id_refused(tmp_path: Path) -> None:
    bad = tmp_path / "dup.yaml"
    data = yaml.safe_load((ROOT / "missions/paper-fig7-formation.yaml").read_text())
    data["aircraft"][1]["system_id"] = data["aircraft"][0]["system_id"]
    bad.write_text(yaml.safe_dump(data))
    r = run_cli("fly", str(bad), "--sim", "--no-live")
    assert r.returncode == 2 and "system" in r.stderr and "Traceback" not in r.stderr


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_unreachable_endpoint_times_out_naming_the_url(tmp_path: Path) -> None:
    data = yaml.safe_load((ROOT / "missions/paper-fig7-formation.yaml").read_text())
    port = free_udp_port()  # nothing listens there
    data["aircraft"] = data["aircraft"][:]
    for k, a in enumerate(data["aircraft"]):
        a["url"] = f"udpout://127.0.0.1:{port + 0 if k == 0 else port}"
    path = tmp_path / "nobody.yaml"
    path.write_text(yaml.safe_dump(data))
    t0 = time.monotonic()
    r = run_cli("fly", str(path), "--no-live", "--connect-timeout", "1.5")
    assert r.returncode == 2, r.stderr
    assert f"udpout://127.0.0.1:{port}" in r.stderr and "1.5 s" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr
    assert time.monotonic() - t0 < 20.0


async def test_aircraft_answering_with_another_system_id_is_named(
    fly: Any, tmp_path: Path, missions_dir: Path
) -> None:
    """The mission says uav2 is system 7; the aircraft at that URL is system 2."""
    data = yaml.safe_load((missions_dir / "paper-fig7-formation.yaml").read_text())
    sim_file = tmp_path / "sim.yaml"
    sim_file.write_text(yaml.safe_dump(data))
    data["aircraft"][1]["system_id"] = 7
    svc_file = tmp_path / "svc.yaml"
    svc_file.write_text(yaml.safe_dump(data))
    from guidance.fly import config_for_sim, start_sim
    from guidance.mission import load_mission
    from guidance.service import FormationService

    sim = await start_sim(sim_file, speed=3.0)
    try:
        cfg = config_for_sim(load_mission(svc_file), sim, connect_timeout_s=1.5)
        with pytest.raises((ServiceError, LinkTimeout)) as err:
            await asyncio.wait_for(FormationService(cfg).run(), 30.0)
        text = str(err.value)
        assert "uav2" in text and "system 7" in text and "2" in text, text
        # the others, which had connected, were handed back before the error surfaced
        truth = sim.truth()
        assert "OFFBOARD" not in truth.modes
    finally:
        await sim.stop()


@pytest.mark.slow
async def test_px4_mission_against_ardupilot_aircraft_is_detected_and_adapted(fly: Any) -> None:
    flight = await fly("paper-fig7-formation.yaml", "ardupilot", adopt_sim_flavour=False)
    assert all(
        a.autopilot is not None and a.autopilot.value == "px4" for a in flight.config.aircraft
    )
    notes = [e.detail for e in flight.service._events if "autopilot mismatch" in e.detail]
    assert len(notes) == 5 and "heartbeat says ardupilot" in notes[0]
    assert all(
        s.proxy.kind is not None and s.proxy.kind.value == "ardupilot" for s in flight.service.slots
    )
    assert flight.result.reason == "arrived"
    assert flight.metrics is not None and flight.metrics["collisions"] == 0
