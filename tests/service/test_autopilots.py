"""The adapters' messages, checked field by field after a wire round trip."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as mavlink

from guidance.geo import LocalFrame, wgs84_radii_m
from guidance.mavlink.autopilots import (
    PLANE_GUIDED,
    PLANE_LOITER,
    PLANE_RTL,
    PX4_MAIN_AUTO,
    PX4_MAIN_OFFBOARD,
    ArduPlaneAdapter,
    AutopilotKind,
    Px4Adapter,
    UnsupportedAutopilot,
    Where,
    _offset_latlon,
    detect_autopilot,
    enu_heading_to_compass_deg,
)


def roundtrip(msg: mavlink.MAVLink_message) -> mavlink.MAVLink_message:
    """Encode as system 255 and decode again with pymavlink's own codec."""
    enc = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    buf = msg.pack(enc)
    dec = mavlink.MAVLink(None)
    out = dec.parse_buffer(buf)
    assert out is not None and len(out) == 1
    return out[0]


WHERE = Where(47.397742, 8.545594, 50.0, 12_000)


def test_detect_autopilot_from_heartbeat_fields() -> None:
    assert detect_autopilot(1, mavlink.MAV_AUTOPILOT_PX4, 1) is AutopilotKind.PX4
    assert detect_autopilot(1, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 1) is AutopilotKind.ARDUPILOT
    with pytest.raises(UnsupportedAutopilot, match="MAV_AUTOPILOT_GENERIC"):
        detect_autopilot(7, mavlink.MAV_AUTOPILOT_GENERIC, 1)


@pytest.mark.parametrize(
    ("psi", "compass"), [(0.0, 90.0), (math.pi / 2, 0.0), (math.pi, 270.0), (-math.pi / 2, 180.0)]
)
def test_enu_to_compass(psi: float, compass: float) -> None:
    assert enu_heading_to_compass_deg(psi) == pytest.approx(compass % 360.0)


def test_ardupilot_modes() -> None:
    ad = ArduPlaneAdapter(3)
    spec = ad.guided_mode()
    assert spec.command == mavlink.MAV_CMD_DO_SET_MODE
    assert spec.params[0] == mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert spec.params[1] == PLANE_GUIDED == 15
    assert ad.loiter_mode().params[1] == PLANE_LOITER == 12
    assert ad.return_mode().params[1] == PLANE_RTL == 11
    assert ad.is_guided(15) and not ad.is_guided(12)
    assert ad.is_handed_back(12) and ad.is_handed_back(11) and not ad.is_handed_back(15)
    assert ad.mode_name(15) == "GUIDED"
    # a heartbeat confirms the switch it shows (vehicle.switch_mode), and only that one
    assert ad.shows_mode(spec, 15) and not ad.shows_mode(spec, 12)
    assert ad.shows_mode(ad.loiter_mode(), 12) and not ad.shows_mode(ad.return_mode(), 12)


def test_ardupilot_setpoint_messages() -> None:
    ad = ArduPlaneAdapter(3, 1)
    msgs = [roundtrip(m) for m in ad.setpoint(WHERE, math.pi / 4, 2.5, 50.0)]
    by_cmd = {m.command: m for m in msgs}
    assert set(by_cmd) == {43000, 43001, 43002}
    for m in msgs:
        assert m.get_type() == "COMMAND_INT"
        assert (m.target_system, m.target_component) == (3, 1)
    hdg = by_cmd[43002]
    assert hdg.param1 == mavlink.HEADING_TYPE_COURSE_OVER_GROUND
    assert hdg.param2 == pytest.approx(45.0)  # ENU 45 deg = compass 45 deg (north-east)
    spd = by_cmd[43000]
    assert spd.param1 == mavlink.SPEED_TYPE_AIRSPEED and spd.param2 == pytest.approx(2.5)
    alt = by_cmd[43001]
    assert alt.z == pytest.approx(50.0) and alt.frame == mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    # next tick, same speed and altitude, 50 ms later: heading only
    later = Where(WHERE.lat_deg, WHERE.lon_deg, 50.0, WHERE.time_boot_ms + 50)
    again = ad.setpoint(later, 0.0, 2.5, 50.0)
    assert [m.command for m in again] == [43002]
    assert roundtrip(again[0]).param2 == pytest.approx(90.0)
    # a new speed is sent at once; a second later everything is refreshed
    assert {m.command for m in ad.setpoint(later, 0.0, 3.0, 50.0)} == {43002, 43000}
    refresh = Where(WHERE.lat_deg, WHERE.lon_deg, 50.0, WHERE.time_boot_ms + 1000)
    assert {m.command for m in ad.setpoint(refresh, 0.0, 3.0, 50.0)} == {43000, 43001, 43002}


def test_px4_modes() -> None:
    ad = Px4Adapter(5)
    off = ad.guided_mode()
    assert off.params[:3] == (1.0, float(PX4_MAIN_OFFBOARD), 0.0)
    assert ad.loiter_mode().params[:3] == (1.0, float(PX4_MAIN_AUTO), 3.0)
    assert ad.return_mode().params[:3] == (1.0, float(PX4_MAIN_AUTO), 5.0)
    assert ad.is_guided(6 << 16)
    loiter = (4 << 16) | (3 << 24)
    assert ad.is_handed_back(loiter) and not ad.is_guided(loiter)
    assert ad.mode_name(loiter) == "AUTO.LOITER"
    assert ad.stream_before_mode
    # a heartbeat confirms the switch it shows: main and, in AUTO, sub mode
    assert ad.shows_mode(off, 6 << 16) and not ad.shows_mode(off, loiter)
    assert ad.shows_mode(ad.loiter_mode(), loiter)
    assert not ad.shows_mode(ad.return_mode(), loiter)  # AUTO, but not RTL
    assert ad.shows_mode(ad.return_mode(), (4 << 16) | (5 << 24))


def test_px4_point_placement_is_the_local_frame_map() -> None:
    frame = LocalFrame(WHERE.lat_deg, WHERE.lon_deg)
    for k in range(16):
        psi = -math.pi + k * math.pi / 8
        east, north = 5 * math.cos(psi), 5 * math.sin(psi)
        lat, lon = _offset_latlon(WHERE.lat_deg, WHERE.lon_deg, east, north)
        x, y = frame.to_enu(lat, lon)
        assert math.hypot(float(x) - east, float(y) - north) < 1e-6


@pytest.mark.parametrize("psi", [0.0, 0.7, math.pi / 4, 2.0, -2.5])
def test_px4_setpoint_ahead_on_heading(psi: float) -> None:
    ad = Px4Adapter(5, lookahead_s=2.0, min_lookahead_m=2.0)
    msg, speed = ad.setpoint(WHERE, psi, 3.0, 50.0)
    m = roundtrip(msg)
    sp = roundtrip(speed)
    assert sp.get_type() == "PARAM_SET" and sp.param_id == "FW_AIRSPD_TRIM"
    assert sp.param_value == pytest.approx(3.0) and sp.param_type == mavlink.MAV_PARAM_TYPE_REAL32
    assert m.get_type() == "SET_POSITION_TARGET_GLOBAL_INT"
    assert m.coordinate_frame == mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    assert m.type_mask & mavlink.POSITION_TARGET_TYPEMASK_X_IGNORE == 0
    assert m.type_mask & mavlink.POSITION_TARGET_TYPEMASK_VX_IGNORE == 0
    assert m.type_mask & mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE
    # the point: 6 m (2 s at 3 m/s) ahead along psi (ENU) in the WGS84 map of a GNSS receiver
    # (guidance.geo.LocalFrame), exactly to the 1e-7 deg quantum: a sphere's east scale is
    # 0.3 % off here, a centimetre at 4 m, which PX4 turns into a steady crab off the course
    frame = LocalFrame(WHERE.lat_deg, WHERE.lon_deg)
    lat, lon = frame.to_geodetic(6.0 * math.cos(psi), 6.0 * math.sin(psi))
    assert (m.lat_int, m.lon_int) == (round(float(lat) * 1e7), round(float(lon) * 1e7))
    # the velocity: the commanded course as PX4's own frame sees it (lat/lon projected on its
    # 6,371,000 m sphere), where the point above lies along it from the aircraft
    m_lat, m_lon = wgs84_radii_m(WHERE.lat_deg)
    k_e = 6_371_000.0 * math.cos(math.radians(WHERE.lat_deg)) / m_lon
    k_n = 6_371_000.0 / m_lat
    assert abs(k_e - 1.0) > 1e-3  # the two maps differ at this latitude (else nothing tested)
    d_e, d_n = math.cos(psi) * k_e, math.sin(psi) * k_n
    norm = math.hypot(d_e, d_n)
    assert (m.vx, m.vy) == pytest.approx((3.0 * d_n / norm, 3.0 * d_e / norm), abs=1e-6)
    assert m.alt == pytest.approx(50.0)
    assert m.time_boot_ms == WHERE.time_boot_ms


def test_px4_short_lookahead_is_bounded_below() -> None:
    msg, _ = Px4Adapter(5, lookahead_s=2.0, min_lookahead_m=2.0).setpoint(WHERE, 0.0, 0.1, 50.0)
    m = roundtrip(msg)
    east = (
        math.radians(m.lon_int / 1e7 - WHERE.lon_deg)
        * 6_378_137.0
        * math.cos(math.radians(WHERE.lat_deg))
    )
    assert east == pytest.approx(2.0, abs=0.02)


def test_px4_speed_sent_only_when_it_changes_or_each_second() -> None:
    ad = Px4Adapter(5)
    assert len(ad.setpoint(WHERE, 0.0, 3.0, 50.0)) == 2
    t1 = Where(WHERE.lat_deg, WHERE.lon_deg, 50.0, WHERE.time_boot_ms + 50)
    assert [m.get_type() for m in ad.setpoint(t1, 0.3, 3.0, 50.0)] == [
        "SET_POSITION_TARGET_GLOBAL_INT"
    ]
    assert len(ad.setpoint(t1, 0.3, 3.5, 50.0)) == 2
    t2 = Where(WHERE.lat_deg, WHERE.lon_deg, 50.0, WHERE.time_boot_ms + 1000)
    assert len(ad.setpoint(t2, 0.3, 3.5, 50.0)) == 2


def test_px4_takeoff_altitude_is_amsl() -> None:
    where = Where(47.0, 8.0, 0.0, 0, alt_amsl_m=488.0)
    arm, takeoff = Px4Adapter(5).takeoff(where, 50.0)
    assert arm.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM and arm.params[0] == 1.0
    assert takeoff.command == mavlink.MAV_CMD_NAV_TAKEOFF and takeoff.params[6] == 538.0
