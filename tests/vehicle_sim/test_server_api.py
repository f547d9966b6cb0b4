"""The in-process API and the rest of the wire protocol, over real UDP."""

from __future__ import annotations

import asyncio
import json
import socket
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as apm
from pymavlink.dialects.v20 import common as c

from tests.vehicle_sim.conftest import Gcs, free_udp_port, sim_and_gcs
from vehicle_sim.autopilot import MAV_RESULT_ACCEPTED, MAV_RESULT_UNSUPPORTED
from vehicle_sim.mission_file import parse_sim_mission
from vehicle_sim.server import JITTER_WALL_S, SimServer


def mission(port: int, flavour: str = "ardupilot", **sim: Any) -> dict[str, Any]:
    return {
        "origin": {"lat_deg": 47.0, "lon_deg": 8.0, "alt_m": 400.0},
        "aircraft": [
            {"id": "a", "system_id": 3, "url": f"udpin://127.0.0.1:{port}", "autopilot": flavour}
        ],
        "obstacles": [{"id": "o1", "centre": [0.0, 4.0], "radius": 1.0}],
        "altitude_m": 30.0,
        "sim": {"start": {"a": {"x": 0.0, "y": 0.0, "heading_deg": 0.0, "speed_m_s": 2.5}}, **sim},
    }


async def open_gcs(port: int, dialect: Any = apm) -> tuple[Gcs, Any]:
    gcs = Gcs(dialect)
    tr, _ = await asyncio.get_running_loop().create_datagram_endpoint(
        lambda: gcs, local_addr=("127.0.0.1", port)
    )
    return gcs, tr


async def test_collision_is_an_event_a_statustext_and_in_the_truth_log(tmp_path: Path) -> None:
    port = free_udp_port()
    log = tmp_path / "truth.jsonl"
    gcs, tr = await open_gcs(port)
    m = parse_sim_mission(mission(port), "test")
    async with SimServer(m, speed=10.0, truth_log=log) as sim:
        await gcs.wait("HEARTBEAT")
        assert sim.endpoints == {"a": f"udpin://127.0.0.1:{port}"}
        gcs.send(c.MAVLink_command_long_message(3, 1, 176, 0, 1, 15, 0, 0, 0, 0, 0))
        await gcs.wait("COMMAND_ACK")
        gcs.send(c.MAVLink_command_int_message(3, 1, 0, 43002, 0, 0, 0, 0.0, 0, 0, 0, 0, 0.0))
        txt = await gcs.wait("STATUSTEXT", timeout=3.0, pred=lambda x: "COLLISION" in x.text)
        assert "o1" in txt.text and txt.severity == 2
        assert [e.text for e in sim.collisions()] == ["COLLISION with obstacle o1"]
        t_go = next(e.t for e in sim.events if e.kind == "unfrozen")
        assert 1.1 < sim.collisions()[0].t - t_go < 1.4  # 3 m to the edge at 2.5 m/s
    tr.close()
    lines = [json.loads(x) for x in log.read_text().splitlines()]
    assert any(x["kind"] == "event" and x["event"] == "collision" for x in lines)
    states = [x for x in lines if x["kind"] == "state"]
    assert len(states) > 10 and {"x", "y", "alt", "heading_deg", "speed", "mode"} <= set(states[0])
    assert states[-1]["mode"] == "GUIDED"


async def test_request_message_intervals_timesync_params_and_mission_protocol() -> None:
    async with sim_and_gcs("px4", speed=10.0) as (sim, gcs):
        gcs.send(
            c.MAVLink_command_long_message(
                1, 1, c.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0
            )
        )
        av = await gcs.wait("AUTOPILOT_VERSION")  # sent before its COMMAND_ACK
        assert av.capabilities & c.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        assert av.capabilities & c.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
        assert av.flight_sw_version >> 24 == 1
        assert await gcs.command_long(c.MAV_CMD_REQUEST_MESSAGE, 9999) == MAV_RESULT_UNSUPPORTED
        # VFR_HUD at 20 Hz simulated instead of 4 Hz
        assert (
            await gcs.command_long(c.MAV_CMD_SET_MESSAGE_INTERVAL, 74, 50000) == MAV_RESULT_ACCEPTED
        )
        await asyncio.sleep(0.05)
        gcs.counts.clear()
        t0 = sim.sim_time()
        await asyncio.sleep(0.5)
        rate = gcs.counts.get("VFR_HUD", 0) / (sim.sim_time() - t0)
        assert 17.0 < rate < 23.0
        assert await gcs.command_long(c.MAV_CMD_SET_MESSAGE_INTERVAL, 33, -1) == MAV_RESULT_ACCEPTED
        await asyncio.sleep(0.05)
        gcs.counts.clear()
        await asyncio.sleep(0.2)
        assert gcs.counts.get("GLOBAL_POSITION_INT", 0) == 0
        gcs.send(c.MAVLink_timesync_message(0, 123456))
        ts = await gcs.wait("TIMESYNC", pred=lambda m: m.ts1 == 123456)
        assert abs(ts.tc1 / 1e9 - sim.sim_time()) < 0.5
        gcs.send(c.MAVLink_param_request_list_message(1, 1))
        names = set()
        for _ in range(8):
            pv = await gcs.wait("PARAM_VALUE")
            names.add(pv.param_id)
        assert {
            "FW_AIRSPD_MIN",
            "FW_AIRSPD_MAX",
            "FW_AIRSPD_TRIM",
            "COM_OF_LOSS_T",
            "COM_OBL_RC_ACT",
        } <= names
        gcs.send(c.MAVLink_param_set_message(1, 1, b"FW_AIRSPD_TRIM", 99.0, 9))  # out of range
        pv = await gcs.wait("PARAM_VALUE", pred=lambda m: m.param_id == "FW_AIRSPD_TRIM")
        assert pv.param_value == 2.5  # refused: the value in force is echoed
        gcs.send(c.MAVLink_mission_request_list_message(1, 1, 0))
        assert (await gcs.wait("MISSION_COUNT")).count == 0
        gcs.send(c.MAVLink_mission_count_message(1, 1, 2, 0))
        req = await gcs.wait("MISSION_REQUEST_INT")
        assert req.seq == 0
        for seq in (0, 1):
            gcs.send(
                c.MAVLink_mission_item_int_message(1, 1, seq, 6, 16, 0, 1, 0, 0, 0, 0, 0, 0, 30.0)
            )
        ack = await gcs.wait("MISSION_ACK")
        assert ack.type == c.MAV_MISSION_ACCEPTED


async def test_start_on_ground_needs_arm_and_takeoff() -> None:
    port = free_udp_port()
    gcs, tr = await open_gcs(port, c)
    m = parse_sim_mission(mission(port, "px4", start_on_ground=True), "test")
    async with SimServer(m, speed=10.0) as sim:
        hb = await gcs.wait("HEARTBEAT")
        assert not hb.base_mode & c.MAV_MODE_FLAG_SAFETY_ARMED
        ess = await gcs.wait("EXTENDED_SYS_STATE")
        assert ess.landed_state == c.MAV_LANDED_STATE_ON_GROUND
        gcs.send(c.MAVLink_command_long_message(3, 1, 22, 0, 0, 0, 0, 0, 0, 0, 430.0))
        assert (await gcs.wait("COMMAND_ACK")).result == 1  # TEMPORARILY_REJECTED: not armed
        gcs.send(c.MAVLink_command_long_message(3, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
        await gcs.wait("COMMAND_ACK")
        gcs.send(c.MAVLink_command_long_message(3, 1, 22, 0, 0, 0, 0, 0, 0, 0, 410.0))
        assert (await gcs.wait("COMMAND_ACK")).result == 0
        await gcs.wait(
            "HEARTBEAT", timeout=5.0, pred=lambda h: h.custom_mode == (4 << 16) | (3 << 24)
        )
        assert sim.truth().alt[0] >= 9.4
    tr.close()


async def test_range_sensor_reports_the_obstacle_ahead() -> None:
    port = free_udp_port()
    gcs, tr = await open_gcs(port)
    m = parse_sim_mission(mission(port, range_sensor={"enabled": True, "range_m": 5.0}), "test")
    async with SimServer(m, speed=5.0):
        od = await gcs.wait("OBSTACLE_DISTANCE")
        assert len(od.distances) == 72 and od.frame == 12 and od.max_distance == 500
        assert abs(od.distances[0] - 300) <= 2  # frozen at (0, 0) facing north: 3 m to o1
        assert od.distances[36] == 501
    tr.close()


async def test_udpout_url_binds_and_answers_the_caller() -> None:
    spec = {"id": "a", "system_id": 3, "url": "udpout://127.0.0.1:0", "autopilot": "px4"}
    m2 = parse_sim_mission({**mission(0), "aircraft": [spec]}, "t")
    async with SimServer(m2, speed=5.0) as sim:
        url = sim.endpoints["a"]
        port = int(url.rsplit(":", 1)[1])
        assert url.startswith("udpout://") and port > 0
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.settimeout(2.0)
        mav = c.MAVLink(None, 255, 190)
        s.sendto(c.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(mav), ("127.0.0.1", port))
        got = None
        for _ in range(2000):
            data = await asyncio.to_thread(s.recv, 2048)
            for msg in mav.parse_buffer(data) or []:
                if msg.get_type() == "HEARTBEAT":
                    got = msg
            if got:
                break
        s.close()
        assert got is not None and got.get_srcSystem() == 3


def test_thread_api_and_determinism() -> None:
    def run() -> np.ndarray:
        port = free_udp_port()
        m = parse_sim_mission(mission(port, start_frozen=False), "test")
        sim = SimServer(m, speed=20.0)
        h = sim.run_in_thread()
        try:
            import time

            time.sleep(0.3)
            tr = h.call(sim.truth)
            assert tr.modes == ("LOITER",)
            return np.array([tr.t])
        finally:
            h.stop()
            assert not h._thread.is_alive()

    run()
    # determinism: same commands at the same simulated times -> the same trajectory
    from vehicle_sim.autopilot import GuidanceTable, Kind, guidance_commands
    from vehicle_sim.world import AirframeLimits, PlantState, fw_step

    def traj(seed: int) -> np.ndarray:
        rng = np.random.default_rng(seed)
        lim = AirframeLimits()
        st = PlantState.initial(rng.uniform(-5, 5, (4, 2)), rng.uniform(-3, 3, 4), np.full(4, 2.0))
        t = GuidanceTable.create(4)
        t.kind[:] = Kind.POINT
        t.point[:] = rng.uniform(-10, 10, (4, 2))
        for _ in range(500):
            h, s, a, act = guidance_commands(t, st, lim)
            st = fw_step(st, h, s, a, lim, 0.01, act)
        return st.q

    assert np.array_equal(traj(3), traj(3))


async def test_a_host_stall_slips_the_simulated_clock_instead_of_flying_through_it() -> None:
    import time

    port = free_udp_port()
    m = parse_sim_mission(mission(port), "test")
    async with SimServer(m, speed=4.0, max_catchup_s=0.03) as sim:
        await asyncio.sleep(0.2)
        t0, overruns = sim.state.t, sim.overruns
        time.sleep(0.5)  # the whole process stalls (as a VM pause does), the sim included
        await asyncio.sleep(0.05)
        t1 = sim.state.t
    # caught up: at most 30 ms of flight, or the 10 ms of wall time of ordinary jitter if that
    # is more (40 ms of flight at 4x), plus the 50 ms of normal running (0.2 s of flight);
    # flying through it would have been 2.2 s, and a cap of 30 ms of wall time 0.12 s
    cap = max(0.03, JITTER_WALL_S * 4.0)
    assert t1 - t0 < cap + 4.0 * 0.05 + 0.05, t1 - t0
    assert sim.overruns > overruns


async def test_without_a_stall_the_clock_keeps_pace_with_the_wall() -> None:
    port = free_udp_port()
    m = parse_sim_mission(mission(port), "test")
    async with SimServer(m, speed=4.0) as sim:
        loop = asyncio.get_running_loop()
        w0, t0 = loop.time(), sim.state.t
        await asyncio.sleep(1.0)
        ratio = (sim.state.t - t0) / (loop.time() - w0)
    # 4x; a host stall on the way may slip it a little (the build VM: ~1.6 per second)
    assert 3.0 < ratio <= 4.05, ratio
