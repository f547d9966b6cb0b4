"""`vehicle-sim` as a process: URLs printed, SIGTERM exits cleanly, truth log flushed."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

from pymavlink import mavutil

from tests.vehicle_sim.conftest import free_udp_port

CLI = [sys.executable, "-m", "vehicle_sim.cli"]


def test_cli_count_serves_prints_urls_and_stops_on_sigterm(tmp_path: Path) -> None:
    base = free_udp_port()
    log = tmp_path / "truth.jsonl"
    p = subprocess.Popen(
        [
            *CLI,
            "--count",
            "2",
            "--flavour",
            "ardupilot",
            "--base-port",
            str(base),
            "--speed",
            "5",
            "--truth-log",
            str(log),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert p.stdout is not None
        lines = [p.stdout.readline() for _ in range(3)]
        assert lines[0].startswith(f"uav1: udpin://127.0.0.1:{base}")
        assert lines[1].startswith(f"uav2: udpin://127.0.0.1:{base + 1}")
        m = mavutil.mavlink_connection(f"udpin:127.0.0.1:{base + 1}", source_system=255)
        hb = m.wait_heartbeat(timeout=5)
        m.close()
        assert hb is not None and hb.get_srcSystem() == 2
        assert hb.autopilot == mavutil.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
        time.sleep(0.5)
    finally:
        p.send_signal(signal.SIGTERM)
        out, err = p.communicate(timeout=10)
    assert p.returncode == 0, err
    assert "stopped" in out
    rows = [json.loads(x) for x in log.read_text().splitlines()]
    assert {r["aircraft"] for r in rows} == {"uav1", "uav2"}
    assert rows[-1]["kind"] == "state"  # the final state is written on the way out


def test_cli_bad_mission_exits_2_naming_the_file(tmp_path: Path) -> None:
    bad = tmp_path / "m.yaml"
    bad.write_text("origin: {lat_deg: 99, lon_deg: 0}\naircraft: []\n")
    r = subprocess.run([*CLI, "--mission", str(bad)], capture_output=True, text=True, timeout=30)
    assert r.returncode == 2
    assert str(bad) in r.stderr and "origin.lat_deg" in r.stderr
    assert "Traceback" not in r.stderr
