"""One MAVLink 2 endpoint per simulated aircraft: UDP socket, codec, signing, streams, dispatch.

Each aircraft is its own MAVLink system (component 1, MAV_COMP_ID_AUTOPILOT1) with its own
pymavlink codec object of an explicit dialect (common for px4, ardupilotmega for ardupilot);
no mavutil global state. Whole datagrams go to `parse_buffer`. Anything undecodable
(garbage, truncated frames, wrong CRC, unknown ids, bad signatures) and any message addressed
to another system is dropped and counted in `LinkStats`, never raised.
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from dataclasses import dataclass
from typing import Any, cast

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mav_apm
from pymavlink.dialects.v20 import common as mav_common

from vehicle_sim.autopilot import (
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_UNSUPPORTED,
    Autopilot,
)
from vehicle_sim.faults import FaultInjector

log = logging.getLogger(__name__)

MAV_TYPE_FIXED_WING = 1
COMP_ID = 1

# streams: message id -> default rate (Hz, simulated time): GLOBAL_POSITION_INT and ATTITUDE
# at sim.telemetry_rate_hz, LOCAL_POSITION_NED at up to 10 Hz (its origin is the autopilot's;
# clients raise it with SET_MESSAGE_INTERVAL if they want it)
STREAM_IDS = (
    mav_common.MAVLINK_MSG_ID_HEARTBEAT,
    mav_common.MAVLINK_MSG_ID_SYS_STATUS,
    mav_common.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    mav_common.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    mav_common.MAVLINK_MSG_ID_ATTITUDE,
    mav_common.MAVLINK_MSG_ID_VFR_HUD,
    mav_common.MAVLINK_MSG_ID_HOME_POSITION,
    mav_common.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
    mav_common.MAVLINK_MSG_ID_SYSTEM_TIME,
    mav_common.MAVLINK_MSG_ID_OBSTACLE_DISTANCE,
)


def default_rates(telemetry_rate_hz: float, range_rate_hz: float | None) -> dict[int, float]:
    return {
        mav_common.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
        mav_common.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
        mav_common.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: telemetry_rate_hz,
        mav_common.MAVLINK_MSG_ID_LOCAL_POSITION_NED: min(telemetry_rate_hz, 10.0),
        mav_common.MAVLINK_MSG_ID_ATTITUDE: telemetry_rate_hz,
        mav_common.MAVLINK_MSG_ID_VFR_HUD: 4.0,
        mav_common.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
        mav_common.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
        mav_common.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
        mav_common.MAVLINK_MSG_ID_OBSTACLE_DISTANCE: range_rate_hz or 0.0,
    }


@dataclass
class LinkStats:
    rx_datagrams: int = 0
    rx_messages: int = 0
    bad_data: int = 0  # garbage, wrong CRC, unknown id, truncated
    bad_signature: int = 0  # unsigned or wrongly signed while signing is required
    wrong_target: int = 0  # addressed to another system id
    tx_messages: int = 0
    commands: int = 0


# messages we answer directly (the rest go to the autopilot or are ignored)
_IGNORED = {
    mav_common.MAVLINK_MSG_ID_RADIO_STATUS,
    mav_common.MAVLINK_MSG_ID_PING,
}


class AircraftLink(asyncio.DatagramProtocol):
    """UDP endpoint + codec of one aircraft; the server calls `send_*` and reads `stats`."""

    def __init__(
        self,
        server: Any,
        index: int,
        autopilot: Autopilot,
        remote: tuple[str, int] | None,
        signing_key: bytes | None,
        fault_in: FaultInjector,
        fault_out: FaultInjector,
    ) -> None:
        self.server = server
        self.i = index
        self.ap = autopilot
        self.remote = remote  # where telemetry goes; updated to whoever talks to us
        self.transport: asyncio.DatagramTransport | None = None
        dialect = mav_apm if autopilot.flavour == "ardupilot" else mav_common
        self.dialect = dialect
        self.mav = dialect.MAVLink(None, srcSystem=autopilot.system_id, srcComponent=COMP_ID)
        self.mav.robust_parsing = True
        if signing_key is not None:
            self.mav.signing.secret_key = signing_key
            self.mav.signing.link_id = 0
            self.mav.signing.sign_outgoing = True
            self.mav.signing.timestamp = int((time.time() - 1420070400) * 100000)
            self.mav.signing.allow_unsigned_callback = None
        self.fault_in = fault_in
        self.fault_out = fault_out
        # outbound message types lost every time (a GCS's handling of, say, every
        # COMMAND_ACK lost on the way back while the command itself took effect)
        self.drop_out_types: frozenset[str] = frozenset()
        self.stats = LinkStats()
        self.mission_upload: int | None = None  # items still expected in an upload
        self.mission_upload_n = 0

    # -- asyncio protocol
    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = cast(asyncio.DatagramTransport, transport)

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        delays = self.fault_in.plan()
        for d in delays:
            if d <= 0.0:
                self._process(data, addr)
            else:
                self.server.call_later_sim(d, self._process, data, addr)

    def error_received(self, exc: Exception) -> None:  # e.g. ICMP port unreachable
        log.debug("aircraft %d: socket error %s", self.ap.system_id, exc)

    # -- inbound
    def _reset_parser(self) -> None:
        m = self.mav
        m.buf = bytearray()
        m.buf_index = 0
        m.expected_length = mav_common.HEADER_LEN_V1 + 2
        m.have_prefix_error = False

    def _process(self, data: bytes, addr: tuple[str, int]) -> None:
        st = self.stats
        st.rx_datagrams += 1
        try:
            msgs = self.mav.parse_buffer(data) or []
        except Exception:  # never let a bad datagram escape into the event loop
            msgs = []
            st.bad_data += 1
        if self.mav.buf_index < len(self.mav.buf):
            st.bad_data += 1  # a truncated frame left in the buffer
        elif not msgs:
            st.bad_data += 1  # nothing but garbage: no frame start at all
        self._reset_parser()
        now = self.server.sim_time()
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                reason = str(getattr(m, "reason", ""))
                if "signature" in reason:
                    st.bad_signature += 1
                else:
                    st.bad_data += 1
                continue
            if m.get_type().startswith("UNKNOWN_"):
                st.bad_data += 1  # a message id this dialect does not know
                continue
            st.rx_messages += 1
            try:
                self._dispatch(m, addr, now)
            except Exception:
                log.exception("aircraft %d: error handling %s", self.ap.system_id, m.get_type())
                st.bad_data += 1

    def _dispatch(self, m: Any, addr: tuple[str, int], now: float) -> None:
        tgt = getattr(m, "target_system", None)
        if tgt is not None and tgt not in (0, self.ap.system_id):
            self.stats.wrong_target += 1
            return
        self.remote = addr  # answer whoever talks to us (PX4 SITL behaviour)
        mid = m.get_msgId()
        if mid in _IGNORED:
            return
        if mid == mav_common.MAVLINK_MSG_ID_COMMAND_LONG:
            self._command(m, is_int=False, now=now)
        elif mid == mav_common.MAVLINK_MSG_ID_COMMAND_INT:
            self._command(m, is_int=True, now=now)
        elif mid == mav_common.MAVLINK_MSG_ID_TIMESYNC:
            if m.tc1 == 0:
                self.send(self.dialect.MAVLink_timesync_message(int(now * 1e9), m.ts1))
        elif mid == mav_common.MAVLINK_MSG_ID_PARAM_REQUEST_LIST:
            for k in range(len(self.ap.params.names)):
                self._param_value(k)
        elif mid == mav_common.MAVLINK_MSG_ID_PARAM_REQUEST_READ:
            name = _text(m.param_id)
            if m.param_index >= 0 and m.param_index < len(self.ap.params.names):
                self._param_value(m.param_index)
            elif name in self.ap.params:
                self._param_value(self.ap.params.index(name))
        elif mid == mav_common.MAVLINK_MSG_ID_PARAM_SET:
            name = _text(m.param_id)
            if name in self.ap.params:
                if self.ap.params.set(name, float(m.param_value)):
                    self.ap.param_changed(name)  # type: ignore[attr-defined]
                self._param_value(self.ap.params.index(name))  # the value now in force
        elif mid == mav_common.MAVLINK_MSG_ID_MISSION_REQUEST_LIST:
            self.send(
                self.dialect.MAVLink_mission_count_message(
                    m.get_srcSystem(), m.get_srcComponent(), 0, m.mission_type
                )
            )
        elif mid == mav_common.MAVLINK_MSG_ID_MISSION_COUNT:
            self._mission_count(m)
        elif mid in (
            mav_common.MAVLINK_MSG_ID_MISSION_ITEM_INT,
            mav_common.MAVLINK_MSG_ID_MISSION_ITEM,
        ):
            self._mission_item(m)
        elif mid == mav_common.MAVLINK_MSG_ID_MISSION_CLEAR_ALL:
            self.send(
                self.dialect.MAVLink_mission_ack_message(
                    m.get_srcSystem(), m.get_srcComponent(), 0, m.mission_type
                )
            )
        else:
            self.ap.handle_message(m, now)

    def _mission_count(self, m: Any) -> None:
        src, comp = m.get_srcSystem(), m.get_srcComponent()
        if m.count == 0:
            self.send(self.dialect.MAVLink_mission_ack_message(src, comp, 0, m.mission_type))
            return
        self.mission_upload = 0
        self.mission_upload_n = int(m.count)
        self.send(self.dialect.MAVLink_mission_request_int_message(src, comp, 0, m.mission_type))

    def _mission_item(self, m: Any) -> None:
        if self.mission_upload is None or m.seq != self.mission_upload:
            return
        src, comp = m.get_srcSystem(), m.get_srcComponent()
        self.mission_upload += 1
        if self.mission_upload >= self.mission_upload_n:
            self.mission_upload = None
            self.send(self.dialect.MAVLink_mission_ack_message(src, comp, 0, m.mission_type))
        else:
            self.send(
                self.dialect.MAVLink_mission_request_int_message(
                    src, comp, self.mission_upload, m.mission_type
                )
            )

    def _command(self, m: Any, is_int: bool, now: float) -> None:
        st = self.stats
        st.commands += 1
        cmd = int(m.command)
        if is_int:
            p = [m.param1, m.param2, m.param3, m.param4, float(m.x), float(m.y), m.z]
            frame = int(m.frame)
        else:
            p = [m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7]
            frame = mav_common.MAV_FRAME_GLOBAL
        p = [float(v) for v in p]
        src, comp = m.get_srcSystem(), m.get_srcComponent()
        if cmd == mav_common.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = self.server.set_interval(self.i, int(p[0]), p[1])
        elif cmd == mav_common.MAV_CMD_REQUEST_MESSAGE:
            result = self._request_message(int(p[0]))
        elif cmd == mav_common.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            result = self._request_message(mav_common.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        else:
            result = self.ap.handle_command(cmd, p, frame, is_int, now)
        self.send(self.dialect.MAVLink_command_ack_message(cmd, result, 0, 0, src, comp))

    def _request_message(self, msg_id: int) -> int:
        if msg_id == mav_common.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            self.send(self.autopilot_version())
            return MAV_RESULT_ACCEPTED
        if msg_id in STREAM_IDS:
            self.server.send_stream_now(self.i, msg_id)
            return MAV_RESULT_ACCEPTED
        return MAV_RESULT_UNSUPPORTED

    def _param_value(self, k: int) -> None:
        pt = self.ap.params
        name = pt.names[k]
        self.send(
            self.dialect.MAVLink_param_value_message(
                name.encode("ascii"), pt[name], mav_common.MAV_PARAM_TYPE_REAL32, len(pt.names), k
            )
        )

    def autopilot_version(self) -> Any:
        c = mav_common
        caps = (
            c.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
            | c.MAV_PROTOCOL_CAPABILITY_MISSION_INT
            | c.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
            | c.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
            | c.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        )
        if self.ap.flavour == "px4":
            # PX4 (mavlink_main.cpp): float params, local-NED setpoints too
            caps |= (
                c.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | c.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
            )
            version = (1 << 24) | (15 << 16) | (0 << 8) | 255  # v1.15.0 official
        else:
            caps |= (
                c.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT | c.MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION
            )
            version = (4 << 24) | (5 << 16) | (0 << 8) | 255  # ArduPlane 4.5.0 official
        if self.mav.signing.secret_key is not None:
            caps |= c.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        return self.dialect.MAVLink_autopilot_version_message(
            caps, version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, self.ap.system_id
        )

    # -- outbound
    def send(self, msg: Any) -> None:
        if self.transport is None or self.remote is None:
            return
        try:
            data = msg.pack(self.mav)
        except Exception:
            log.exception("aircraft %d: cannot pack %s", self.ap.system_id, msg.get_type())
            return
        self.stats.tx_messages += 1
        if self.drop_out_types and msg.get_type() in self.drop_out_types:
            self.fault_out.stats.offered += 1
            self.fault_out.stats.dropped += 1
            return
        for d in self.fault_out.plan():
            if d <= 0.0:
                self._sendto(data, self.remote)
            else:
                self.server.call_later_sim(d, self._sendto, data, self.remote)

    def _sendto(self, data: bytes, addr: tuple[str, int]) -> None:
        if self.transport is not None and not self.transport.is_closing():
            self.transport.sendto(data, addr)

    def statustext(self, severity: int, text: str) -> None:
        self.send(
            self.dialect.MAVLink_statustext_message(severity, text.encode("ascii", "replace")[:50])
        )


def _compass_deg(psi: float) -> float:
    """ENU radians (CCW from east) -> compass degrees in [0, 360), scalar."""
    return (90.0 - math.degrees(psi)) % 360.0


def _text(v: Any) -> str:
    if isinstance(v, bytes):
        v = v.decode("ascii", "replace")
    return str(v).rstrip("\x00")


def build_stream(
    link: AircraftLink,
    msg_id: int,
    t: float,
    q: np.ndarray,
    psi: float,
    v: float,
    alt: float,
    yaw_rate: float,
    climb: float,
    geo_lat: float,
    geo_lon: float,
    geo: Any,
    range_cm: Any,
    range_max_cm: int,
) -> Any:
    """One telemetry message from the truth of one aircraft (NED / compass / scaled ints here)."""
    d = link.dialect
    ap = link.ap
    ms = int(t * 1000.0) & 0xFFFFFFFF
    vn, ve = v * math.sin(psi), v * math.cos(psi)
    yaw_ned = math.atan2(math.cos(psi), math.sin(psi))  # compass radians in (-pi, pi]
    if msg_id == mav_common.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
        hdg = round(_compass_deg(psi) * 100.0) % 36000
        return d.MAVLink_global_position_int_message(
            ms,
            round(geo_lat * 1e7),
            round(geo_lon * 1e7),
            round((geo.alt0_m + alt) * 1000.0),
            round(alt * 1000.0),
            round(vn * 100.0),
            round(ve * 100.0),
            round(-climb * 100.0),
            hdg,
        )
    if msg_id == mav_common.MAVLINK_MSG_ID_ATTITUDE:
        roll = math.atan2(v * yaw_rate, 9.80665)  # coordinated turn
        return d.MAVLink_attitude_message(ms, roll, 0.0, yaw_ned, 0.0, 0.0, yaw_rate)
    if msg_id == mav_common.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
        return d.MAVLink_local_position_ned_message(
            ms, float(q[1]), float(q[0]), -alt, vn, ve, -climb
        )
    if msg_id == mav_common.MAVLINK_MSG_ID_HEARTBEAT:
        base, custom = ap.heartbeat_modes()
        status = mav_common.MAV_STATE_ACTIVE if ap.armed else mav_common.MAV_STATE_STANDBY
        return d.MAVLink_heartbeat_message(
            MAV_TYPE_FIXED_WING, ap.autopilot_enum, base, custom, status, 3
        )
    if msg_id == mav_common.MAVLINK_MSG_ID_VFR_HUD:
        hdg_i = round(_compass_deg(psi)) % 360
        thr = 0 if ap.on_ground else 50
        return d.MAVLink_vfr_hud_message(v, v, hdg_i, thr, geo.alt0_m + alt, climb)
    if msg_id == mav_common.MAVLINK_MSG_ID_SYS_STATUS:
        sensors = 0b1111111
        return d.MAVLink_sys_status_message(
            sensors, sensors, sensors, 100, 12600, -1, 100, 0, 0, 0, 0, 0, 0
        )
    if msg_id == mav_common.MAVLINK_MSG_ID_HOME_POSITION:
        lat0 = round(geo.lat0_deg * 1e7)
        lon0 = round(geo.lon0_deg * 1e7)
        return d.MAVLink_home_position_message(
            lat0,
            lon0,
            round(geo.alt0_m * 1000),
            0.0,
            0.0,
            0.0,
            [1.0, 0.0, 0.0, 0.0],
            0.0,
            0.0,
            0.0,
            int(t * 1e6),
        )
    if msg_id == mav_common.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
        landed = (
            mav_common.MAV_LANDED_STATE_ON_GROUND
            if ap.on_ground
            else mav_common.MAV_LANDED_STATE_IN_AIR
        )
        if ap.mode == "TAKEOFF":
            landed = mav_common.MAV_LANDED_STATE_TAKEOFF
        return d.MAVLink_extended_sys_state_message(mav_common.MAV_VTOL_STATE_UNDEFINED, landed)
    if msg_id == mav_common.MAVLINK_MSG_ID_SYSTEM_TIME:
        return d.MAVLink_system_time_message(int(link.server.unix_time_us()), ms)
    if msg_id == mav_common.MAVLINK_MSG_ID_OBSTACLE_DISTANCE:
        if range_cm is None:
            return None
        return d.MAVLink_obstacle_distance_message(
            int(t * 1e6),
            0,
            [int(c) for c in range_cm],
            5,
            0,
            range_max_cm,
            5.0,
            0.0,
            12,
        )
    return None
