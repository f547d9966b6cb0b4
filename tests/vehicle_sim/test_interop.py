"""Interop with third-party MAVLink software: pymavlink's mavutil and MAVSDK (native binding)."""

from __future__ import annotations

import asyncio
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from pymavlink import mavutil

from tests.vehicle_sim.conftest import free_udp_port
from vehicle_sim.server import SimServer

pytestmark = pytest.mark.interop


@pytest.mark.parametrize(("flavour", "mode"), [("px4", "LOITER"), ("ardupilot", "LOITER")])
async def test_mavutil_sees_heartbeat_mode_and_position(flavour: str, mode: str) -> None:
    port = free_udp_port()
    async with SimServer.from_count(1, flavour, port, speed=5.0) as sim:  # type: ignore[arg-type]

        def client() -> tuple[str, object, str]:
            m = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255)
            try:
                hb = m.wait_heartbeat(timeout=5)
                pos = m.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=3)
                # mavutil's own mode mapping for the autopilot it detected
                m.set_mode("RTL")
                t0 = time.time()
                while time.time() - t0 < 3 and m.flightmode != "RTL":
                    m.recv_match(type="HEARTBEAT", blocking=True, timeout=1)
                return m.flightmode, (hb, pos), str(mode)
            finally:
                m.close()

        first_mode_after, (hb, pos), _ = await asyncio.to_thread(client)
        assert hb is not None and pos is not None
        assert hb.type == mavutil.mavlink.MAV_TYPE_FIXED_WING
        want = (
            mavutil.mavlink.MAV_AUTOPILOT_PX4
            if flavour == "px4"
            else mavutil.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
        )
        assert hb.autopilot == want
        assert mavutil.mode_string_v10(hb) == mode
        assert abs(pos.lat / 1e7 - 47.397742) < 1e-3 and abs(pos.relative_alt - 50000) < 100
        assert first_mode_after == "RTL"
        assert sim.truth().modes[0] == "RTL"


async def test_mavsdk_discovers_arms_and_flies_px4_offboard() -> None:
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.offboard import OffboardAsync, PositionNedYaw
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    port = free_udp_port()
    async with SimServer.from_count(1, "px4", port, speed=2.0) as sim:
        config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(config) as mav:
            await mav.add_any_connection(f"udpin://127.0.0.1:{port}")
            system = await mav.first_autopilot(timeout_s=10.0)
            assert system is not None
            assert await system.has_autopilot()
            tel = TelemetryAsync(system)
            p = await tel.position()  # the latest position MAVSDK decoded
            for _ in range(50):
                if p.latitude_deg == p.latitude_deg:  # not NaN: a position arrived
                    break
                await asyncio.sleep(0.1)
                p = await tel.position()
            assert abs(p.latitude_deg - 47.397742) < 1e-3
            assert abs(p.relative_altitude_m - 50.0) < 0.5
            await ActionAsync(system).arm()
            off = OffboardAsync(system)
            # aircraft at (0, 0) heading north; setpoint 40 m east
            await off.set_position_ned(PositionNedYaw(0.0, 40.0, -50.0, 0.0))
            await asyncio.sleep(1.0)  # MAVSDK streams the setpoint at 20 Hz (wall)
            await off.start()
            await asyncio.sleep(1.5)
            tr = sim.truth()
            assert tr.modes[0] == "OFFBOARD"
            assert abs(tr.heading_deg[0] - 90.0) < 15.0
            await off.stop()


@pytest.mark.parametrize("flavour", ["px4", "ardupilot"])
def test_mavproxy_connects_arms_and_changes_mode(flavour: str, tmp_path: Path) -> None:
    port = free_udp_port()
    sim = SimServer.from_count(1, flavour, port, speed=2.0)  # type: ignore[arg-type]
    h = sim.run_in_thread()
    mavproxy = Path(sys.executable).parent / "mavproxy.py"
    p = subprocess.Popen(
        [
            str(mavproxy),
            f"--master=udpin:127.0.0.1:{port}",
            "--source-system=255",
            "--default-modules=arm,mode,cmdlong",
        ],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        cwd=tmp_path,
    )
    assert p.stdin is not None

    def do(cmd: str, until: Callable[[], bool], timeout: float = 8.0) -> bool:
        assert p.stdin is not None
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            p.stdin.write(cmd + "\n")
            p.stdin.flush()
            t_next = time.monotonic() + 1.0
            while time.monotonic() < t_next:
                if until():
                    return True
                time.sleep(0.05)
        return False

    try:
        assert do("disarm force", lambda: not h.call(lambda: sim.truth().armed[0]))
        assert do("arm throttle", lambda: h.call(lambda: sim.truth().armed[0]))
        # MAVProxy's `mode NAME` is broken for PX4 (it passes pymavlink's px4_map tuple as a
        # float: "required argument is not a float"), so for PX4 send DO_SET_MODE with its
        # cmdlong module: base mode CUSTOM, main mode AUTO (4), sub mode RTL (5)
        cmd = "mode RTL" if flavour == "ardupilot" else "long DO_SET_MODE 1 4 5"
        assert do(cmd, lambda: h.call(lambda: sim.truth().modes[0]) == "RTL")
    finally:
        p.stdin.write("exit\n")
        p.stdin.flush()
        try:
            out, _ = p.communicate(timeout=5)
        except subprocess.TimeoutExpired:
            p.kill()
            out, _ = p.communicate()
        h.stop()
    assert "COMPONENT_ARM_DISARM: ACCEPTED" in out  # MAVProxy decoded our acks
