"""The link against the bundled simulator (vehicle_sim), in process, over real UDP."""

from __future__ import annotations

from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav2

from guidance.mavlink import CommandRejected, CommandTimeout
from guidance.mavlink.link import MavlinkLink
from guidance.mavlink.signing import SigningConfig
from vehicle_sim.server import SimServer

MISSION = Path(__file__).resolve().parents[2] / "missions" / "paper-fig8-obstacles.yaml"
KEY = bytes(range(100, 132))


async def test_five_simulated_aircraft_on_one_udpin_port() -> None:
    async with MavlinkLink.open("udpin://127.0.0.1:0", heartbeat_hz=5) as link:
        port = link.local_address[1]
        ports = {f"uav{i}": port for i in range(1, 6)}
        heartbeats: dict[int, object] = {}
        link.on_new_system(
            lambda sid, m: heartbeats.setdefault(sid, m) if m.get_type() == "HEARTBEAT" else None
        )
        async with SimServer.from_mission(MISSION, speed=10.0, ports=ports):
            for sid in range(1, 6):
                await link.wait_for_system(sid, timeout_s=5)
            hb = heartbeats[1]
            assert hb.type == mav2.MAV_TYPE_FIXED_WING  # type: ignore[attr-defined]
            assert hb.autopilot == mav2.MAV_AUTOPILOT_PX4  # type: ignore[attr-defined]
            r = await link.request_message_interval(
                3, mav2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 20.0, timeout_s=0.5, retries=2
            )
            assert r == mav2.MAV_RESULT_ACCEPTED
            with pytest.raises(CommandRejected) as info:
                await link.command_long(
                    4, 1, mav2.MAV_CMD_USER_1, [], timeout_s=0.5, retries=2
                )  # fmt: skip
            assert info.value.result == mav2.MAV_RESULT_UNSUPPORTED
            assert "MAV_CMD_USER_1" in str(info.value)
            pos = await link.wait_message(5, "GLOBAL_POSITION_INT", timeout_s=2)
            assert abs(pos.lat * 1e-7 - 47.397742) < 1e-3
            sample = await link.measure_timesync(2, timeout_s=1.0)
            assert sample.rtt_ns > 0
        assert link.stats.bad_frames == 0 and link.stats.truncated == 0
        assert sorted(link.systems()) == [1, 2, 3, 4, 5]


async def test_signed_link_with_a_signing_simulator() -> None:
    async with MavlinkLink.open(
        "udpin://127.0.0.1:0", signing=SigningConfig(KEY), heartbeat_hz=5
    ) as link:
        port = link.local_address[1]
        ports = {f"uav{i}": port for i in range(1, 6)}
        async with SimServer.from_mission(MISSION, speed=10.0, ports=ports, signing_key=KEY):
            await link.wait_for_system(1, timeout_s=5)
            r = await link.request_message_interval(
                1, mav2.MAVLINK_MSG_ID_ATTITUDE, 10.0, timeout_s=0.5, retries=2
            )
            assert r == mav2.MAV_RESULT_ACCEPTED
        assert link.stats.signature_failures == 0 and link.stats.unsigned_rejected == 0

    # an unsigned GCS: the signing simulator ignores its commands; ours drops its telemetry
    async with MavlinkLink.open("udpin://127.0.0.1:0", heartbeat_hz=5) as plain:
        port = plain.local_address[1]
        ports = {f"uav{i}": port for i in range(1, 6)}
        async with SimServer.from_mission(MISSION, speed=10.0, ports=ports, signing_key=KEY):
            await plain.wait_for_system(1, timeout_s=5)  # signed frames are readable
            with pytest.raises(CommandTimeout) as info:
                await plain.command_long(
                    1, 1, mav2.MAV_CMD_SET_MESSAGE_INTERVAL, [33, 1e5], timeout_s=0.2, retries=1
                )
            assert info.value.attempts == 2
