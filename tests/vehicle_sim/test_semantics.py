"""Each flavour's command semantics over real UDP with a real pymavlink codec."""

from __future__ import annotations

import asyncio
import itertools
import math
import time

from pymavlink.dialects.v20 import common as c

from tests.vehicle_sim.conftest import sim_and_gcs
from vehicle_sim.autopilot import (
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_FAILED,
    MAV_RESULT_TEMPORARILY_REJECTED,
    MAV_RESULT_UNSUPPORTED,
)

POS_ONLY = 0b110111111000


async def until_sim(sim, t: float) -> None:  # type: ignore[no-untyped-def]
    """Wait until the simulator's clock reaches t (robust to a loaded machine)."""
    while sim.sim_time() < t:
        await asyncio.sleep(0.002)  # x, y, z used; velocity, acceleration, yaw ignored


async def stream_setpoints(
    gcs, seconds_sim: float, speed: float, x: float, y: float, hz: float = 20.0
):
    n = int(seconds_sim * hz)
    for _ in range(n):
        gcs.send(
            c.MAVLink_set_position_target_local_ned_message(
                0, 1, 1, c.MAV_FRAME_LOCAL_NED, POS_ONLY, x, y, -50.0, 0, 0, 0, 0, 0, 0, 0, 0
            )
        )
        await asyncio.sleep(1.0 / hz / speed)


async def test_px4_offboard_needs_a_setpoint_stream_then_turns_toward_the_point() -> None:
    # speed 2, not 10: the "shorter than 1 s" stream must stay shorter than 1 s of simulated
    # time across the command's round trip; at 10x a 50 ms stall of the test's loop was enough
    # to make it 1 s old and the simulator then (rightly) accepted OFFBOARD
    speed = 2.0
    async with sim_and_gcs("px4", speed=speed) as (sim, gcs):
        assert (
            await gcs.command_long(c.MAV_CMD_DO_SET_MODE, 1, 6, 0)
            == MAV_RESULT_TEMPORARILY_REJECTED
        )
        # a stream shorter than PX4's 1 s is not yet a valid offboard signal
        await stream_setpoints(gcs, 0.5, speed, 0.0, 0.0)
        assert (
            await gcs.command_long(c.MAV_CMD_DO_SET_MODE, 1, 6, 0)
            == MAV_RESULT_TEMPORARILY_REJECTED
        )
        # the aircraft starts at (0, 0) heading north; the setpoint is due east (north=0, east=30)
        await stream_setpoints(gcs, 1.0, speed, 0.0, 30.0)
        assert await gcs.command_long(c.MAV_CMD_DO_SET_MODE, 1, 6, 0) == MAV_RESULT_ACCEPTED
        hb = await gcs.wait("HEARTBEAT", pred=lambda m: (m.custom_mode >> 16) & 0xFF == 6)
        assert hb.custom_mode == 6 << 16
        await stream_setpoints(gcs, 2.0, speed, 0.0, 30.0)
        tr = sim.truth()
        assert abs(tr.heading_deg[0] - 90.0) < 10.0  # now flying east, toward the point
        assert tr.modes[0] == "OFFBOARD"


async def test_px4_offboard_loss_failsafe_fires_at_com_of_loss_t_not_before() -> None:
    async with sim_and_gcs("px4", speed=10.0) as (sim, gcs):
        gcs.send(c.MAVLink_param_set_message(1, 1, b"COM_OBL_RC_ACT", 3.0, c.MAV_PARAM_TYPE_REAL32))
        pv = await gcs.wait("PARAM_VALUE", pred=lambda m: m.param_id == "COM_OBL_RC_ACT")
        assert pv.param_value == 3.0
        await stream_setpoints(gcs, 1.5, 10.0, 50.0, 0.0)
        assert await gcs.command_long(c.MAV_CMD_DO_SET_MODE, 1, 6, 0) == MAV_RESULT_ACCEPTED
        await stream_setpoints(gcs, 0.5, 10.0, 50.0, 0.0)
        gcs.send(
            c.MAVLink_set_position_target_local_ned_message(
                0, 1, 1, 1, POS_ONLY, 50.0, 0.0, -50.0, 0, 0, 0, 0, 0, 0, 0, 0
            )
        )
        await asyncio.sleep(0.002)
        last = sim.autopilot("uav1").last_sp  # type: ignore[attr-defined]
        await until_sim(sim, last + 0.9)  # < COM_OF_LOSS_T = 1.0 s
        assert sim.truth().modes[0] == "OFFBOARD"
        await until_sim(sim, last + 1.2)
        assert sim.truth().modes[0] == "RTL"
        fs = [e for e in sim.events if e.kind == "failsafe"]
        assert len(fs) == 1
        assert 1.0 <= fs[0].t - sim.autopilot("uav1").last_sp <= 1.0 + 0.1  # type: ignore[attr-defined]
        txt = await gcs.wait("STATUSTEXT", pred=lambda m: "offboard lost" in m.text)
        assert txt.severity == 2


async def test_px4_answers_guided_change_heading_unsupported_and_speed_via_trim_param() -> None:
    async with sim_and_gcs("px4", speed=10.0) as (sim, gcs):
        assert await gcs.command_int(43002, 0, 90.0) == MAV_RESULT_UNSUPPORTED
        await stream_setpoints(gcs, 1.5, 10.0, 100.0, 0.0)
        assert await gcs.command_long(c.MAV_CMD_DO_SET_MODE, 1, 6, 0) == MAV_RESULT_ACCEPTED
        gcs.send(c.MAVLink_param_set_message(1, 1, b"FW_AIRSPD_TRIM", 5.0, c.MAV_PARAM_TYPE_REAL32))
        await gcs.wait("PARAM_VALUE", pred=lambda m: m.param_id == "FW_AIRSPD_TRIM")
        await stream_setpoints(gcs, 2.0, 10.0, 100.0, 0.0)
        assert abs(sim.truth().v[0] - 5.0) < 0.05


async def test_ardupilot_guided_slew_commands_failed_denied_accepted() -> None:
    async with sim_and_gcs("ardupilot", speed=10.0) as (sim, gcs):
        assert await gcs.command_int(43002, 0, 90.0) == MAV_RESULT_FAILED  # not in GUIDED
        assert await gcs.command_long(c.MAV_CMD_DO_SET_MODE, 1, 15) == MAV_RESULT_ACCEPTED
        hb = await gcs.wait("HEARTBEAT", pred=lambda m: m.custom_mode == 15)
        assert hb.autopilot == c.MAV_AUTOPILOT_ARDUPILOTMEGA
        assert await gcs.command_long(43002, 0, 90.0) == MAV_RESULT_UNSUPPORTED  # COMMAND_LONG
        assert await gcs.command_int(43002, 0, 400.0) == MAV_RESULT_DENIED
        assert await gcs.command_int(43002, 5, 90.0) == MAV_RESULT_DENIED
        assert await gcs.command_int(43000, 0, 50.0) == MAV_RESULT_DENIED  # above AIRSPEED_MAX
        assert await gcs.command_int(43000, 0, 0.5) == MAV_RESULT_DENIED  # below AIRSPEED_MIN
        assert await gcs.command_int(43000, 1, 3.0) == MAV_RESULT_DENIED  # groundspeed type
        assert await gcs.command_int(43001, frame=3, z=0.0) == MAV_RESULT_DENIED
        assert await gcs.command_int(43001, frame=3, z=60.0) == MAV_RESULT_ACCEPTED
        assert await gcs.command_int(43000, 0, 4.0) == MAV_RESULT_ACCEPTED
        assert await gcs.command_int(43002, 0, 90.0) == MAV_RESULT_ACCEPTED
        assert await gcs.command_long(c.MAV_CMD_DO_SET_MODE, 1, 9) == MAV_RESULT_FAILED
        await asyncio.sleep(0.3)
        tr = sim.truth()
        assert abs(tr.heading_deg[0] - 90.0) < 2.0
        assert abs(tr.v[0] - 4.0) < 0.05
        assert tr.alt[0] > 50.5
        assert tr.modes[0] == "GUIDED"


async def test_ardupilot_set_mode_message_and_disarm_in_flight_refused() -> None:
    async with sim_and_gcs("ardupilot", speed=10.0) as (_sim, gcs):
        gcs.send(c.MAVLink_set_mode_message(1, 1, 11))
        await gcs.wait("HEARTBEAT", pred=lambda m: m.custom_mode == 11)
        assert await gcs.command_long(c.MAV_CMD_COMPONENT_ARM_DISARM, 0) == MAV_RESULT_FAILED
        assert (
            await gcs.command_long(c.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196) == MAV_RESULT_ACCEPTED
        )
        hb = await gcs.wait("HEARTBEAT")
        assert not hb.base_mode & c.MAV_MODE_FLAG_SAFETY_ARMED


async def test_ardupilot_gcs_failsafe_at_fs_long_timeout_not_before() -> None:
    # at 2x the 0.1 s window below is 50 ms of wall time: at 10x a loaded machine's 10 ms
    # stall of the event loop put the (per-step) failsafe check 0.18 s late once
    async with sim_and_gcs("ardupilot", speed=2.0) as (sim, gcs):
        for name, val in ((b"FS_LONG_TIMEOUT", 2.0), (b"FS_LONG_ACTN", 1.0)):
            gcs.send(c.MAVLink_param_set_message(1, 1, name, val, c.MAV_PARAM_TYPE_REAL32))
            await gcs.wait("PARAM_VALUE", pred=lambda m, n=name: m.param_id == n.decode())
        assert await gcs.command_long(c.MAV_CMD_DO_SET_MODE, 1, 15) == MAV_RESULT_ACCEPTED
        for _ in range(5):
            await asyncio.sleep(0.05)
            gcs.send(c.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
        await asyncio.sleep(0.002)
        last = sim.autopilot("uav1").last_gcs_hb  # type: ignore[attr-defined]
        await until_sim(sim, last + 1.9)
        assert sim.truth().modes[0] == "GUIDED"
        await until_sim(sim, last + 2.2)
        assert sim.truth().modes[0] == "RTL"
        fs = [e for e in sim.events if e.kind == "failsafe"]
        assert 2.0 <= fs[0].t - sim.autopilot("uav1").last_gcs_hb <= 2.1  # type: ignore[attr-defined]


async def test_signing_rejects_unsigned_and_wrongly_signed_commands() -> None:
    key = bytes(range(32))
    async with sim_and_gcs("px4", speed=10.0, key=key, gcs_key=key) as (sim, gcs):
        hb = await gcs.wait("HEARTBEAT")
        assert hb.get_signed()  # telemetry is signed
        assert await gcs.command_long(c.MAV_CMD_COMPONENT_ARM_DISARM, 1) == MAV_RESULT_ACCEPTED
        gcs.mav.signing.secret_key = None
        gcs.mav.signing.sign_outgoing = False
        gcs.send(
            c.MAVLink_command_long_message(
                1, 1, c.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0, 0, 0, 0, 0, 0, 0, 0
            )
        )
        gcs.mav.signing.secret_key = bytes(32)  # a wrong key
        gcs.mav.signing.sign_outgoing = True
        gcs.send(
            c.MAVLink_command_long_message(
                1, 1, c.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0, 0, 0, 0, 0, 0, 0, 0
            )
        )
        await asyncio.sleep(0.2)
        st = sim.stats("uav1")
        assert st["bad_signature"] == 2
        assert sim.truth().modes[0] != "RTL"


async def test_bad_bytes_are_dropped_and_counted() -> None:
    async with sim_and_gcs("px4", speed=10.0) as (sim, gcs):
        good = c.MAVLink_command_long_message(
            1, 1, c.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0
        ).pack(gcs.mav)
        gcs.send_raw(b"\x00\x01garbage\xff" * 5)
        gcs.send_raw(good[:-5])  # truncated
        bad_crc = bytearray(good)
        bad_crc[-1] ^= 0xFF
        gcs.send_raw(bytes(bad_crc))
        unknown = bytearray(good)  # an unknown message id (with a matching-length payload)
        unknown[7:10] = (60000).to_bytes(3, "little")
        gcs.send_raw(bytes(unknown))
        gcs.send(
            c.MAVLink_command_long_message(
                42, 1, c.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0, 0, 0, 0, 0, 0, 0, 0
            )
        )
        await asyncio.sleep(0.1)
        st = sim.stats("uav1")
        assert st["bad_data"] >= 4
        assert st["wrong_target"] == 1
        assert sim.truth().modes[0] != "RTL"
        assert await gcs.command_long(c.MAV_CMD_COMPONENT_ARM_DISARM, 1) == MAV_RESULT_ACCEPTED


async def test_accelerated_rates_scale_with_speed() -> None:
    loop = asyncio.get_running_loop()
    async with sim_and_gcs("px4", speed=10.0) as (sim, gcs):
        gcs.counts.clear()
        gcs.drain()
        t0, w0, s0 = sim.sim_time(), loop.time(), sim.slipped_s
        await asyncio.sleep(1.0)
        t1, w1, s1 = sim.sim_time(), loop.time(), sim.slipped_s
        hb = gcs.counts.get("HEARTBEAT", 0)
        # the position samples stamped within (t0, t1]: read until one stamped after t1 (the
        # link keeps order), so none still in the socket is missed (counted at t1, 38 of 285
        # were, on a host loaded beyond its cores)
        stamps: list[float] = []

        async def read_past_t1() -> None:
            while True:
                m = await gcs.queue.get()
                if m.get_type() == "GLOBAL_POSITION_INT":
                    if m.time_boot_ms / 1e3 > t1:
                        return
                    stamps.append(m.time_boot_ms / 1e3)

        await asyncio.wait_for(read_past_t1(), 3.0)
        n = sum(t0 < tb <= t1 for tb in stamps)
        expected = 50.0 * (t1 - t0)  # 50 Hz simulated
        # 10 simulated seconds per wall second, less what the clock slipped in host stalls
        # (by design, as a lockstep SITL's: judged against wall time alone, a full-suite run's
        # pauses failed this test); within 0.2 s of flight (the steps of the last wake-ups)
        assert abs((t1 - t0) + (s1 - s0) - 10.0 * (w1 - w0)) < 0.2, (t1 - t0, s1 - s0, w1 - w0)
        assert t1 - t0 > 5.0  # and it did run accelerated
        # (a host that cannot keep up gets fewer: one sample per wake-up of catch-up steps;
        # 2.7-3.7 % fewer on 2 cores with 3 busy loops beside it)
        assert abs(n - expected) < 0.1 * expected, (n, expected)
        assert abs(hb - (t1 - t0)) <= 2


async def test_loss_fault_matches_the_configured_rate() -> None:
    async with sim_and_gcs("px4", speed=10.0) as (sim, gcs):
        sim.inject_fault("uav1", loss=0.3, direction="out")
        gcs.counts.clear()
        before = sim.stats("uav1")["tx_messages"]
        await asyncio.sleep(1.0)
        after = sim.stats("uav1")["tx_messages"]
        offered = after - before
        received = sum(gcs.counts.values())
        p = 1.0 - received / offered
        sigma = math.sqrt(0.3 * 0.7 / offered)
        assert abs(p - 0.3) < 4 * sigma + 0.01
        sim.cut_link("uav1")
        await asyncio.sleep(0.05)
        gcs.counts.clear()
        await asyncio.sleep(0.2)
        assert sum(gcs.counts.values()) == 0
        sim.restore_link("uav1")
        await gcs.wait("GLOBAL_POSITION_INT", timeout=1.0)


async def test_latency_and_duplication_faults() -> None:
    async with sim_and_gcs("px4", speed=10.0) as (sim, gcs):
        sim.inject_fault("uav1", duplicate=1.0, direction="out")
        gcs.counts.clear()
        gcs.drain()
        await asyncio.sleep(0.3)
        seqs = []
        while not gcs.queue.empty():
            m = gcs.queue.get_nowait()
            if m.get_type() == "GLOBAL_POSITION_INT":
                seqs.append(m.time_boot_ms)
        counts = [seqs.count(t) for t in set(seqs)]
        assert len(seqs) > 20 and max(counts) == 2
        assert sum(k == 2 for k in counts) >= len(counts) - 2  # all but the window's edges
        sim.inject_fault("uav1", latency_s=1.0, direction="out")  # 1 s simulated = 0.1 s wall
        t_change = sim.sim_time()
        # judged on a sample sent after the change: one sent before it could still arrive
        # after any fixed wait (a host pause held one 0.5 s of flight past a 20 ms settle)
        m = await gcs.wait("GLOBAL_POSITION_INT", pred=lambda m: m.time_boot_ms / 1e3 > t_change)
        assert sim.sim_time() - m.time_boot_ms / 1000.0 >= 0.95


async def test_link_latency_is_flight_time_across_a_host_stall() -> None:
    """A message in transit ages by the latency set in simulated time, host stall or not: the
    clock slips in a stall, and what is in transit waits with it (a wall-time timer let
    the samples sent just before a stall arrive 0.1-0.4 s of flight early)."""
    async with sim_and_gcs("px4", speed=10.0) as (sim, gcs):
        sim.inject_fault("uav1", latency_s=0.5, direction="out")
        t_change = sim.sim_time()
        ages: list[float] = []
        parser = c.MAVLink(None)
        received = gcs.datagram_received

        def stamp(data: bytes, addr: tuple[str, int]) -> None:
            now = sim.sim_time()
            for m in parser.parse_buffer(data) or []:
                if m.get_type() == "GLOBAL_POSITION_INT" and m.time_boot_ms / 1e3 > t_change:
                    ages.append(now - m.time_boot_ms / 1e3)
            received(data, addr)

        gcs.datagram_received = stamp  # type: ignore[method-assign]
        await gcs.wait("GLOBAL_POSITION_INT", pred=lambda m: m.time_boot_ms / 1e3 > t_change)
        slipped = sim.slipped_s
        time.sleep(0.3)  # a host stall: 3 s of flight at 10x, all but 0.1 s of it slipped
        await asyncio.sleep(0.2)
        assert sim.slipped_s - slipped > 2.0
        assert len(ages) > 10
        assert min(ages) >= 0.5 - 1e-6, sorted(ages)[:5]


async def test_px4_velocity_only_is_ignored_and_velocity_gives_the_path_direction() -> None:
    async with sim_and_gcs("px4", speed=10.0) as (sim, gcs):
        await stream_setpoints(gcs, 1.5, 10.0, 0.0, 0.0)
        assert await gcs.command_long(c.MAV_CMD_DO_SET_MODE, 1, 6, 0) == MAV_RESULT_ACCEPTED
        vel_only = 0b110111000111  # position ignored
        for _ in range(20):
            gcs.send(
                c.MAVLink_set_position_target_local_ned_message(
                    0, 1, 1, 1, vel_only, 0, 0, 0, 0.0, 5.0, 0, 0, 0, 0, 0, 0
                )
            )
            await asyncio.sleep(0.005)
        assert sim.autopilot("uav1").frozen  # type: ignore[attr-defined]  # not a setpoint
        assert sim.truth().modes[0] == "OFFBOARD"  # but proof of life
        # position + velocity: the line through (north 0, east 0) heading west (vy = -3)
        pos_vel = 0b110111000000
        for _ in range(60):
            gcs.send(
                c.MAVLink_set_position_target_local_ned_message(
                    0, 1, 1, 1, pos_vel, 0.0, 0.0, -50.0, 0.0, -3.0, 0, 0, 0, 0, 0, 0
                )
            )
            await asyncio.sleep(0.005)
        tr = sim.truth()
        assert abs(tr.heading_deg[0] - 270.0) < 15.0
        assert abs(tr.v[0] - 2.5) < 0.05  # |v| is not a speed command: FW_AIRSPD_TRIM


async def test_px4_global_int_setpoint_and_refusals() -> None:
    async with sim_and_gcs("px4", speed=10.0) as (sim, gcs):
        assert (
            await gcs.command_long(c.MAV_CMD_DO_SET_MODE, 1, 3, 0)
            == MAV_RESULT_TEMPORARILY_REJECTED
        )
        assert (
            await gcs.command_long(c.MAV_CMD_COMPONENT_ARM_DISARM, 0)
            == MAV_RESULT_TEMPORARILY_REJECTED
        )
        # 0.0005 deg of longitude east of the origin, relative altitude 50 m
        lat, lon = int(47.397742e7), int((8.545594 + 0.0005) * 1e7)
        for _ in range(40):
            gcs.send(
                c.MAVLink_set_position_target_global_int_message(
                    0,
                    1,
                    1,
                    c.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                    POS_ONLY,
                    lat,
                    lon,
                    50.0,
                    0,
                    0,
                    0,
                    0,
                    0,
                    0,
                    0,
                    0,
                )
            )
            await asyncio.sleep(0.005)
        assert await gcs.command_long(c.MAV_CMD_DO_SET_MODE, 1, 6, 0) == MAV_RESULT_ACCEPTED
        for _ in range(30):
            gcs.send(
                c.MAVLink_set_position_target_global_int_message(
                    0,
                    1,
                    1,
                    c.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                    POS_ONLY,
                    lat,
                    lon,
                    50.0,
                    0,
                    0,
                    0,
                    0,
                    0,
                    0,
                    0,
                    0,
                )
            )
            await asyncio.sleep(0.005)
        assert abs(sim.truth().heading_deg[0] - 90.0) < 15.0


async def test_ardupilot_do_reposition_enters_guided_and_circles_the_point() -> None:
    async with sim_and_gcs("ardupilot", speed=20.0) as (sim, gcs):
        lat, lon = int((47.397742 + 0.0001) * 1e7), int(8.545594 * 1e7)  # about 11 m north
        r = await gcs.command_int(
            c.MAV_CMD_DO_REPOSITION,
            -1,
            1,
            0,
            0,
            frame=c.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            x=lat,
            y=lon,
            z=50.0,
        )
        assert r == MAV_RESULT_ACCEPTED
        await asyncio.sleep(1.5)  # 30 s simulated
        tr = sim.truth()
        assert tr.modes[0] == "GUIDED"
        d = math.hypot(tr.q[0, 0] - 0.0, tr.q[0, 1] - 11.12)
        assert 1.5 < d < 2.6  # on the 2 m WP_LOITER_RAD circle


async def test_px4_set_mode_message_and_data_link_loss_failsafe() -> None:
    async with sim_and_gcs("px4", speed=10.0) as (sim, gcs):
        gcs.send(c.MAVLink_set_mode_message(1, 1, 4 << 16 | 5 << 24))  # AUTO.RTL
        await gcs.wait("HEARTBEAT", pred=lambda m: m.custom_mode == 4 << 16 | 5 << 24)
        gcs.send(c.MAVLink_set_mode_message(1, 1, 4 << 16 | 3 << 24))  # AUTO.LOITER
        await gcs.wait("HEARTBEAT", pred=lambda m: m.custom_mode == 4 << 16 | 3 << 24)
        for name, val in ((b"NAV_DLL_ACT", 2.0), (b"COM_DL_LOSS_T", 5.0)):
            gcs.send(c.MAVLink_param_set_message(1, 1, name, val, c.MAV_PARAM_TYPE_REAL32))
            await gcs.wait("PARAM_VALUE", pred=lambda m, n=name: m.param_id == n.decode())
        gcs.send(c.MAVLink_heartbeat_message(c.MAV_TYPE_GCS, 8, 0, 0, 0, 3))
        await asyncio.sleep(0.01)
        last = sim.autopilot("uav1").last_gcs_hb  # type: ignore[attr-defined]
        await until_sim(sim, last + 4.8)
        assert sim.truth().modes[0] == "LOITER"
        await until_sim(sim, last + 5.2)
        assert sim.truth().modes[0] == "RTL"


async def test_reorder_fault_delivers_out_of_order() -> None:
    async with sim_and_gcs("px4", speed=10.0) as (sim, gcs):
        sim.inject_fault("uav1", reorder=0.3, latency_s=0.001, direction="out")
        await asyncio.sleep(0.02)
        gcs.drain()
        await asyncio.sleep(0.3)
        stamps = []
        while not gcs.queue.empty():
            m = gcs.queue.get_nowait()
            if m.get_type() == "ATTITUDE":
                stamps.append(m.time_boot_ms)
        inversions = sum(b < a for a, b in itertools.pairwise(stamps))
        assert len(stamps) > 50 and inversions >= 5
        assert sim.stats("uav1")["out_reordered"] > 0
