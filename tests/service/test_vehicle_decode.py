"""VehicleProxy decoding: scaled integers to SI once, freshness, heartbeat and mode tracking.

Messages are encoded and decoded by pymavlink's codec (as the link does) and handed to the
proxy's dispatch; the end-to-end tests exercise the same proxy over real UDP.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mavlink

from guidance.mavlink.autopilots import AutopilotKind
from guidance.mavlink.errors import CommandRejected, CommandTimeout, LinkTimeout
from guidance.mavlink.vehicle import VehicleClock, VehicleProxy, VehicleStateError


class Registry:
    """Holds the proxy's handler, as the link does; sends nothing (decoding only)."""

    def __init__(self) -> None:
        self.handlers: dict[int, Callable[[Any], None]] = {}
        self.sent: list[Any] = []

    def add_handler(self, system_id: int, handler: Callable[[Any], None]) -> None:
        self.handlers[system_id] = handler

    def send(self, msg: Any, system_id: int | None = None) -> None:
        self.sent.append((msg, system_id))

    async def command_long(self, *args: Any, **kwargs: Any) -> int:
        raise AssertionError("not used here")


def wire(msg: Any, sysid: int = 1, comp: int = 1) -> Any:
    buf = msg.pack(mavlink.MAVLink(None, srcSystem=sysid, srcComponent=comp))
    (out,) = mavlink.MAVLink(None).parse_buffer(buf)
    return out


def heartbeat(autopilot: int, custom_mode: int, armed: bool = True, sysid: int = 1) -> Any:
    base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (
        mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0
    )
    return wire(
        mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_FIXED_WING, autopilot, base, custom_mode, mavlink.MAV_STATE_ACTIVE, 3
        ),
        sysid,
    )


def gpi(tb: int, lat: float, lon: float, vn: float, ve: float, hdg_deg: float | None) -> Any:
    return wire(
        mavlink.MAVLink_global_position_int_message(
            tb,
            round(lat * 1e7),
            round(lon * 1e7),
            538_000,
            50_000,
            round(vn * 100),
            round(ve * 100),
            -30,
            65535 if hdg_deg is None else round(hdg_deg * 100),
        )
    )


def make() -> tuple[Registry, VehicleProxy]:
    reg = Registry()
    return reg, VehicleProxy(reg, 1, name="uav1", url="udpin://127.0.0.1:1")


def test_global_position_int_decoded_once_to_si() -> None:
    reg, v = make()
    reg.handlers[1](gpi(1500, 47.3977421, 8.5455943, vn=1.0, ve=2.0, hdg_deg=60.0))
    s = v.state
    assert s is not None
    assert s.time_boot_ms == 1500 and s.t_s == 1.5
    assert s.lat_deg == pytest.approx(47.3977421, abs=1e-9)
    assert s.lon_deg == pytest.approx(8.5455943, abs=1e-9)
    assert s.alt_amsl_m == pytest.approx(538.0) and s.alt_rel_m == pytest.approx(50.0)
    assert (s.v_north_m_s, s.v_east_m_s, s.v_up_m_s) == pytest.approx((1.0, 2.0, 0.3))
    assert s.ground_speed_m_s == pytest.approx(math.sqrt(5.0))
    assert s.course_rad == pytest.approx(math.atan2(1.0, 2.0))  # ENU, CCW from east
    assert s.yaw_rad == pytest.approx(math.radians(30.0))  # compass 60 -> ENU 30


def test_still_aircraft_takes_yaw_as_course_and_unknown_hdg_falls_back_to_attitude() -> None:
    reg, v = make()
    reg.handlers[1](wire(mavlink.MAVLink_attitude_message(10, 0, 0, math.radians(180.0), 0, 0, 0)))
    reg.handlers[1](gpi(100, 47.0, 8.0, vn=0.0, ve=0.0, hdg_deg=None))
    assert v.state is not None
    assert v.state.course_rad == pytest.approx(-math.pi / 2)  # south in ENU


def test_old_or_duplicate_sample_is_never_taken_as_new() -> None:
    reg, v = make()
    reg.handlers[1](gpi(2000, 47.0, 8.0, 1.0, 0.0, 0.0))
    assert v.state is not None
    first = v.state.seq
    reg.handlers[1](gpi(2000, 47.1, 8.0, 1.0, 0.0, 0.0))  # duplicate timestamp
    reg.handlers[1](gpi(1950, 47.2, 8.0, 1.0, 0.0, 0.0))  # reordered, older
    assert v.state.seq == first and v.state.lat_deg == pytest.approx(47.0)
    reg.handlers[1](gpi(2050, 47.3, 8.0, 1.0, 0.0, 0.0))
    assert v.state.seq == first + 1 and v.state.lat_deg == pytest.approx(47.3)
    # a reboot (clock back by more than a second) is accepted as new
    reg.handlers[1](gpi(10, 47.4, 8.0, 1.0, 0.0, 0.0))
    assert v.state.seq == first + 2 and v.state.time_boot_ms == 10


def test_malformed_values_are_dropped_not_raised() -> None:
    reg, v = make()
    bad = gpi(100, 47.0, 8.0, 0, 0, 0)
    bad.lat = 2_000_000_000  # 200 deg: out of range
    reg.handlers[1](bad)
    assert v.state is None


def test_heartbeat_detects_autopilot_and_modes() -> None:
    reg, v = make()
    reg.handlers[1](heartbeat(mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 12))
    assert v.kind is AutopilotKind.ARDUPILOT and v.mode_name == "LOITER"
    assert v.handed_back() and not v.in_guided()
    assert v.heartbeat is not None and v.heartbeat.armed
    reg.handlers[1](heartbeat(mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 15))
    assert v.in_guided()


def test_gcs_heartbeat_on_same_system_is_not_the_autopilot() -> None:
    reg, v = make()
    gcs = wire(
        mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3
        )
    )
    reg.handlers[1](gcs)
    assert v.heartbeat is None and v.kind is None


def test_px4_heartbeat_and_offboard() -> None:
    reg, v = make()
    reg.handlers[1](heartbeat(mavlink.MAV_AUTOPILOT_PX4, 6 << 16))
    assert v.kind is AutopilotKind.PX4 and v.in_guided() and v.mode_name == "OFFBOARD"


def test_obstacle_distance_decoded_to_bearings_and_ranges() -> None:
    reg, v = make()
    reg.handlers[1](gpi(100, 47.0, 8.0, vn=1.0, ve=0.0, hdg_deg=0.0))  # facing north
    dist = [65535] * 72
    dist[0] = 300  # 3 m dead ahead
    dist[18] = 501  # max_distance + 1: nothing seen at 90 deg right
    msg = mavlink.MAVLink_obstacle_distance_message(
        5_000_000, 0, dist, 5, 20, 500, 5.0, 0.0, mavlink.MAV_FRAME_BODY_FRD
    )
    reg.handlers[1](wire(msg))
    scan = v.scan
    assert scan is not None and len(scan.range_m) == 2
    assert scan.range_m[0] == pytest.approx(3.0) and scan.bearing_rad[0] == pytest.approx(
        math.pi / 2
    )
    assert math.isinf(scan.range_m[1]) and scan.bearing_rad[1] == pytest.approx(0.0, abs=1e-9)


def test_clock_estimates_scale_and_projects() -> None:
    c = VehicleClock()
    c.observe(100.0, 5.0)
    c.observe(100.5, 10.0)  # 10x faster than the wall
    assert c.scale == pytest.approx(10.0)
    assert c.now_s(100.6) == pytest.approx(11.0)
    assert VehicleClock(time_scale=3.0).scale == 3.0


async def test_wait_heartbeat_times_out_naming_the_url() -> None:
    _, v = make()
    with pytest.raises(LinkTimeout, match=r"udpin://127\.0\.0\.1:1"):
        await v.wait_heartbeat(0.05)


async def test_states_iterator_yields_each_new_sample() -> None:
    reg, v = make()
    got: list[int] = []

    async def consume() -> None:
        async for s in v.states():
            got.append(s.time_boot_ms)
            if len(got) == 2:
                return

    task = asyncio.create_task(consume())
    await asyncio.sleep(0)
    reg.handlers[1](gpi(100, 47.0, 8.0, 1, 0, 0))
    await asyncio.sleep(0)
    reg.handlers[1](gpi(150, 47.0, 8.0, 1, 0, 0))
    await asyncio.wait_for(task, 1.0)
    assert got == [100, 150]


def test_setpoint_needs_heartbeat_and_position() -> None:
    reg, v = make()
    with pytest.raises(VehicleStateError, match="heartbeat"):
        v.send_setpoint(0.0, 2.0, 50.0)
    reg.handlers[1](heartbeat(mavlink.MAV_AUTOPILOT_PX4, 6 << 16))
    with pytest.raises(VehicleStateError, match="position"):
        v.send_setpoint(0.0, 2.0, 50.0)
    reg.handlers[1](gpi(100, 47.0, 8.0, 1, 0, 0))
    assert v.send_setpoint(0.0, 2.0, 50.0) == 2  # the setpoint and the PX4 speed parameter
    (msg, sysid), (speed, _) = reg.sent
    assert sysid == 1 and msg.get_type() == "SET_POSITION_TARGET_GLOBAL_INT"
    assert speed.get_type() == "PARAM_SET"
    with pytest.raises(ValueError, match="not finite"):
        v.send_setpoint(math.nan, 2.0, 50.0)


def test_course_rate_from_successive_samples_smoothed_and_bounded() -> None:
    reg, v = make()
    speed = 3.0
    for k in range(8):  # turning left (CCW in ENU) at 0.5 rad/s, one sample per 20 ms
        chi = 0.5 * 0.02 * k
        reg.handlers[1](
            gpi(
                1000 + 20 * k,
                47.0,
                8.0,
                vn=speed * math.sin(chi),
                ve=speed * math.cos(chi),
                hdg_deg=None,
            )
        )
    assert v.state is not None
    assert v.state.turn_rate_rad_s == pytest.approx(0.5, rel=0.05)
    # a reversal of the velocity within one sample is noise, not a turn: bounded
    reg.handlers[1](gpi(1200, 47.0, 8.0, vn=0.0, ve=-speed, hdg_deg=None))
    assert abs(v.state.turn_rate_rad_s) <= 0.5 * 0.5 + 0.5 * 3.0 + 1e-9
    # still: no rate
    reg.handlers[1](gpi(1220, 47.0, 8.0, vn=0.0, ve=0.0, hdg_deg=10.0))
    assert v.state.turn_rate_rad_s == 0.0


def test_held_aircraft_not_taken_as_moving_and_its_release_timed() -> None:
    """The simulator's frozen start: the same position sample after sample while reporting
    2.5 m/s north. Held (so not dead-reckoned); then it moves off: the release is placed
    (distance moved) / (speed) before the first moving sample (issue 4: the law's t = 0)."""
    reg, v = make()
    h = reg.handlers[1]
    lat, lon = 47.3977421, 8.5455943
    h(gpi(1000, lat, lon, vn=2.5, ve=0.0, hdg_deg=0.0))
    assert v.state is not None and not v.state.held  # one sample: nothing to compare yet
    h(gpi(1025, lat, lon, vn=2.5, ve=0.0, hdg_deg=0.0))
    h(gpi(1050, lat, lon, vn=2.5, ve=0.0, hdg_deg=0.0))
    assert v.state.held and v.release is None
    # 2.5 cm north of the held point at 2.5 m/s: it left 10 ms before this sample
    dlat = math.degrees(0.025 / 6_378_137.0)
    h(gpi(1075, lat + dlat, lon, vn=2.5, ve=0.0, hdg_deg=0.0))
    assert not v.state.held and v.release is not None
    t_rel, held = v.release
    assert t_rel == pytest.approx(1.065, abs=0.002)
    assert held.time_boot_ms == 1050 and held.lat_deg == lat
    # flying on: never held again while it moves
    h(gpi(1100, lat + 2 * dlat, lon, vn=2.5, ve=0.0, hdg_deg=0.0))
    assert not v.state.held and v.release[0] == t_rel
    # an aircraft at rest (speed 0) is not "held": nothing to dead-reckon anyway
    reg2, w = make()
    reg2.handlers[1](gpi(1000, lat, lon, vn=0.0, ve=0.0, hdg_deg=0.0))
    reg2.handlers[1](gpi(1025, lat, lon, vn=0.0, ve=0.0, hdg_deg=0.0))
    assert w.state is not None and not w.state.held


class AckLink(Registry):
    """A link whose COMMAND_ACK is decided by the test: `answer` is awaited for the result
    (CommandTimeout after `timeout_s` when it never resolves)."""

    def __init__(self) -> None:
        super().__init__()
        self.answer: asyncio.Future[int] | None = None
        self.commands: list[int] = []
        self.first_waits: list[float | None] = []  # each command's first_timeout_s

    async def command_long(self, system_id: int, comp: int, command: int, *a: Any, **k: Any) -> int:
        self.commands.append(command)
        self.first_waits.append(k.get("first_timeout_s"))
        assert self.answer is not None
        try:
            async with asyncio.timeout(k["timeout_s"] * (1 + k["retries"])):
                return await asyncio.shield(self.answer)
        except TimeoutError:
            raise CommandTimeout(
                command, system_id, "udpin://127.0.0.1:1", 1 + k["retries"]
            ) from None

    async def command_int(
        self, system_id: int, comp: int, frame: int, command: int, *a: Any, **k: Any
    ) -> int:
        return await self.command_long(system_id, comp, command, **k)


def ack_proxy(
    autopilot: int = mavlink.MAV_AUTOPILOT_PX4, mode: int = (4 << 16) | (3 << 24)
) -> tuple[AckLink, VehicleProxy]:
    """An AckLink's proxy that has heard one heartbeat (default PX4 in AUTO.LOITER)."""
    link = AckLink()
    v = VehicleProxy(link, 1, name="uav1", url="udpin://127.0.0.1:1", command_timeout_s=0.1)
    link.answer = asyncio.get_running_loop().create_future()
    link.handlers[1](heartbeat(autopilot, mode))
    return link, v


async def test_switch_confirmed_by_a_heartbeat_showing_the_mode_when_its_ack_is_lost() -> None:
    link, v = ack_proxy()
    task = asyncio.create_task(v.set_guided())
    await asyncio.sleep(0.01)
    assert link.commands == [mavlink.MAV_CMD_DO_SET_MODE] and not task.done()
    link.handlers[1](heartbeat(mavlink.MAV_AUTOPILOT_PX4, 6 << 16))  # OFFBOARD, no ACK
    await asyncio.wait_for(task, 0.05)  # done at the heartbeat, long before the ACK's timeout
    assert v.in_guided()


async def test_switch_not_confirmed_by_another_mode_nor_by_an_old_heartbeat() -> None:
    link, v = ack_proxy()
    link.handlers[1](heartbeat(mavlink.MAV_AUTOPILOT_PX4, 6 << 16))  # OFFBOARD already
    task = asyncio.create_task(v.loiter())  # asks AUTO.LOITER
    await asyncio.sleep(0.01)
    link.handlers[1](heartbeat(mavlink.MAV_AUTOPILOT_PX4, (4 << 16) | (5 << 24)))  # RTL
    with pytest.raises(CommandTimeout):
        await task  # neither the heartbeat heard before it nor RTL is the loiter it asked
    # an accepted ACK still completes a switch the heartbeats do not (yet) show
    link.answer = asyncio.get_running_loop().create_future()
    task = asyncio.create_task(v.set_guided())
    await asyncio.sleep(0.01)
    link.answer.set_result(mavlink.MAV_RESULT_ACCEPTED)
    await asyncio.wait_for(task, 0.05)


async def test_switch_refused_raises_even_with_heartbeats_flowing() -> None:
    link, v = ack_proxy()
    task = asyncio.create_task(v.set_guided())
    await asyncio.sleep(0.01)
    link.handlers[1](heartbeat(mavlink.MAV_AUTOPILOT_PX4, (4 << 16) | (3 << 24)))  # still LOITER
    link.answer.set_exception(
        CommandRejected(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_RESULT_TEMPORARILY_REJECTED, 1)
    )
    with pytest.raises(CommandRejected, match="TEMPORARILY_REJECTED"):
        await task


async def test_px4_reposition_confirmed_by_auto_loiter_ardupilot_only_by_its_ack() -> None:
    link, v = ack_proxy()
    link.handlers[1](heartbeat(mavlink.MAV_AUTOPILOT_PX4, 6 << 16))  # OFFBOARD
    task = asyncio.create_task(v.loiter_at(47.0, 8.0, 500.0))
    await asyncio.sleep(0.01)
    assert link.commands == [mavlink.MAV_CMD_DO_REPOSITION]
    link.handlers[1](heartbeat(mavlink.MAV_AUTOPILOT_PX4, (4 << 16) | (3 << 24)))  # Hold
    await asyncio.wait_for(task, 0.05)
    # ArduPlane flies DO_REPOSITION in GUIDED: no heartbeat can tell, the ACK must
    link, v = ack_proxy(mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 15)  # GUIDED
    task = asyncio.create_task(v.loiter_at(47.0, 8.0, 500.0))
    await asyncio.sleep(0.01)
    link.handlers[1](heartbeat(mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 15))
    with pytest.raises(CommandTimeout):
        await task


async def test_final_actions_and_the_guided_switch_are_first_resent_early() -> None:
    # a lost final action leaves a PX4 aircraft flying on to its last setpoint while the
    # others turn onto their circles: it is resent after 0.3 of the timeout, as the switch
    # into the guided interface is; an arming command waits the full timeout
    link, v = ack_proxy()
    link.answer.set_result(mavlink.MAV_RESULT_ACCEPTED)  # type: ignore[union-attr]
    await v.loiter_at(47.0, 8.0, 500.0)
    await v.loiter()
    await v.return_home()
    await v.set_guided()
    await v.arm()
    assert link.commands == [
        mavlink.MAV_CMD_DO_REPOSITION, mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_CMD_DO_SET_MODE,
        mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
    ]  # fmt: skip
    assert link.first_waits == [pytest.approx(0.03)] * 4 + [None]
