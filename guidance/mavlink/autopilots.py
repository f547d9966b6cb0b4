"""Per-autopilot adapters: pure builders of the MAVLink messages each autopilot accepts.

Commands are data: every function here returns `MAVLink_message` objects (or the
`CommandSpec` of a command that must be acknowledged); sending is the link's job.

Sources relied on (looked up, not guessed):
- ArduPlane custom modes (`ArduPlane/mode.h`, pymavlink `PLANE_MODE_*`): MANUAL 0, CIRCLE 1,
  AUTO 10, RTL 11, LOITER 12, TAKEOFF 13, GUIDED 15. Mode change: MAV_CMD_DO_SET_MODE with
  param1 = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and param2 = the mode number.
- ArduPlane GUIDED heading/speed/altitude (ArduPilot wiki "Plane Commands in Guided Mode",
  `ArduPlane/GCS_Mavlink.cpp`): COMMAND_INT MAV_CMD_GUIDED_CHANGE_HEADING (43002: param1
  HEADING_TYPE, param2 compass degrees, param3 max centripetal accel m/s^2), _SPEED (43000:
  param1 SPEED_TYPE, param2 m/s, param3 accel), _ALTITUDE (43001: param3 rate, z = alt m);
  FAILED outside GUIDED.
- PX4 custom mode = main_mode << 16 | sub_mode << 24 (`px4_custom_mode.h`): OFFBOARD is main 6;
  AUTO (4) sub LOITER 3, RTL 5, TAKEOFF 2. DO_SET_MODE: param1 = CUSTOM_MODE_ENABLED, param2 =
  main, param3 = sub.
- PX4 offboard (docs.px4.io "Offboard Mode"): setpoints must stream at > 2 Hz for more than
  a second before the switch and while in the mode; fixed-wing takes position setpoints, not
  velocity-only ones. PX4 fixed-wing "Guided Course" (v1.15+): MAV_CMD_GUIDED_CHANGE_HEADING
  with DO_CHANGE_SPEED / GUIDED_CHANGE_ALTITUDE.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

from pymavlink.dialects.v20 import common as mavlink

from guidance.geo import wgs84_radii_m
from guidance.mavlink.errors import LinkError

MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
MAV_MODE_FLAG_SAFETY_ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED

# ArduPlane mode numbers (ArduPlane/mode.h)
PLANE_MANUAL = 0
PLANE_CIRCLE = 1
PLANE_AUTO = 10
PLANE_RTL = 11
PLANE_LOITER = 12
PLANE_TAKEOFF = 13
PLANE_GUIDED = 15
_PLANE_NAMES = {
    0: "MANUAL",
    1: "CIRCLE",
    2: "STABILIZE",
    5: "FBWA",
    6: "FBWB",
    7: "CRUISE",
    10: "AUTO",
    11: "RTL",
    12: "LOITER",
    13: "TAKEOFF",
    15: "GUIDED",
    16: "INITIALISING",
}

# PX4 main / sub modes (src/modules/commander/px4_custom_mode.h)
PX4_MAIN_MANUAL = 1
PX4_MAIN_ALTCTL = 2
PX4_MAIN_POSCTL = 3
PX4_MAIN_AUTO = 4
PX4_MAIN_OFFBOARD = 6
PX4_AUTO_READY = 1
PX4_AUTO_TAKEOFF = 2
PX4_AUTO_LOITER = 3
PX4_AUTO_MISSION = 4
PX4_AUTO_RTL = 5
PX4_AUTO_LAND = 6
_PX4_MAIN_NAMES = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 4: "AUTO", 5: "ACRO", 6: "OFFBOARD"}
_PX4_AUTO_NAMES = {1: "READY", 2: "TAKEOFF", 3: "LOITER", 4: "MISSION", 5: "RTL", 6: "LAND"}

# PX4 offboard: stream above the 2 Hz minimum, for > 1 s before asking for OFFBOARD.
PX4_MIN_SETPOINT_RATE_HZ = 2.0
PX4_PRE_OFFBOARD_STREAM_S = 1.2

# SET_POSITION_TARGET_GLOBAL_INT type_mask: use position and velocity, ignore acceleration,
# yaw and yaw rate (POSITION_TARGET_TYPEMASK bits 6-8 accel, 10 yaw, 11 yaw rate).
_TYPEMASK_POS_VEL = (
    mavlink.POSITION_TARGET_TYPEMASK_AX_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_AY_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_AZ_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
)


class AutopilotKind(StrEnum):
    PX4 = "px4"
    ARDUPILOT = "ardupilot"


class UnsupportedAutopilot(LinkError):
    """The HEARTBEAT names an autopilot (or vehicle type) this service has no adapter for."""

    def __init__(self, system_id: int, autopilot: int, mav_type: int) -> None:
        self.system_id = system_id
        self.autopilot = autopilot
        self.mav_type = mav_type
        ap = mavlink.enums["MAV_AUTOPILOT"].get(autopilot)
        ty = mavlink.enums["MAV_TYPE"].get(mav_type)
        super().__init__(
            f"system {system_id}: HEARTBEAT says autopilot "
            f"{ap.name if ap else autopilot}, type {ty.name if ty else mav_type}; "
            "only MAV_AUTOPILOT_PX4 and MAV_AUTOPILOT_ARDUPILOTMEGA fixed-wing aircraft "
            "are supported"
        )


def detect_autopilot(system_id: int, autopilot: int, mav_type: int) -> AutopilotKind:
    """The adapter for a HEARTBEAT's autopilot field; UnsupportedAutopilot otherwise."""
    if autopilot == mavlink.MAV_AUTOPILOT_PX4:
        return AutopilotKind.PX4
    if autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA:
        return AutopilotKind.ARDUPILOT
    raise UnsupportedAutopilot(system_id, autopilot, mav_type)


@dataclass(frozen=True, slots=True)
class CommandSpec:
    """A command that must be acknowledged: sent by the link with ack, timeout and retry."""

    command: int
    params: tuple[float, float, float, float, float, float, float]
    name: str


@dataclass(frozen=True, slots=True)
class IntCommandSpec:
    """A COMMAND_INT that must be acknowledged (x, y: lat/lon in degE7; z: altitude, m)."""

    frame: int
    command: int
    params: tuple[float, float, float, float]
    x: int
    y: int
    z: float
    name: str


def reposition_command(lat_deg: float, lon_deg: float, alt_amsl_m: float) -> IntCommandSpec:
    """MAV_CMD_DO_REPOSITION as COMMAND_INT (lat/lon to 1e-7 deg, ~1 cm; COMMAND_LONG's
    float32 would round them to about half a metre): loiter at the point, mode change
    allowed (param2 bit 0, MAV_DO_REPOSITION_FLAGS_CHANGE_MODE), default speed and radius.
    PX4 enters AUTO.LOITER there; ArduPlane loiters there in GUIDED."""
    return IntCommandSpec(
        mavlink.MAV_FRAME_GLOBAL,
        mavlink.MAV_CMD_DO_REPOSITION,
        (-1.0, float(mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE), 0.0, math.nan),
        round(lat_deg * 1e7),
        round(lon_deg * 1e7),
        float(alt_amsl_m),
        "DO_REPOSITION",
    )


@dataclass(frozen=True, slots=True)
class Where:
    """Where the aircraft is now, as far as a setpoint builder needs (decoded, SI)."""

    lat_deg: float
    lon_deg: float
    alt_rel_m: float
    time_boot_ms: int
    alt_amsl_m: float = math.nan


PX4_EARTH_RADIUS_M = 6_371_000.0  # CONSTANTS_RADIUS_OF_EARTH of PX4's MapProjection


def _offset_latlon(
    lat_deg: float, lon_deg: float, east_m: float, north_m: float, alt_m: float = 0.0
) -> tuple[float, float]:
    """Small-offset placement (a few hundred metres at most) with the WGS84 radii at the
    point, the map a GNSS receiver and guidance.geo.LocalFrame use (see `setpoint` for how
    PX4's own spherical frame is met)."""
    m_lat, m_lon = wgs84_radii_m(lat_deg, alt_m)
    return lat_deg + math.degrees(north_m / m_lat), lon_deg + math.degrees(east_m / m_lon)


def enu_heading_to_compass_deg(heading_rad: float) -> float:
    """ENU heading (CCW from east) -> compass degrees in [0, 360) (clockwise from north)."""
    return (90.0 - math.degrees(heading_rad)) % 360.0


def set_mode_params(custom_main: int, custom_sub: int = 0) -> CommandSpec:
    """MAV_CMD_DO_SET_MODE with the custom-mode flag (both autopilots' form)."""
    return CommandSpec(
        mavlink.MAV_CMD_DO_SET_MODE,
        (
            float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED),
            float(custom_main),
            float(custom_sub),
            0,
            0,
            0,
            0,
        ),
        "DO_SET_MODE",
    )


def arm_command(arm: bool = True) -> CommandSpec:
    """MAV_CMD_COMPONENT_ARM_DISARM."""
    return CommandSpec(
        mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1.0 if arm else 0.0, 0, 0, 0, 0, 0, 0), "ARM"
    )


def message_interval_command(message_id: int, rate_hz: float) -> CommandSpec:
    """MAV_CMD_SET_MESSAGE_INTERVAL (param2 in microseconds)."""
    return CommandSpec(
        mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
        (float(message_id), 1e6 / rate_hz, 0, 0, 0, 0, 0),
        "SET_MESSAGE_INTERVAL",
    )


class Adapter:
    """What the service asks of an autopilot; one subclass per autopilot."""

    kind: AutopilotKind
    # True: the guided interface must see a setpoint stream before the mode switch (PX4).
    stream_before_mode = False

    def __init__(self, target_system: int, target_component: int = 1) -> None:
        self.target_system = target_system
        self.target_component = target_component

    def guided_mode(self) -> CommandSpec:
        raise NotImplementedError

    def loiter_mode(self) -> CommandSpec:
        raise NotImplementedError

    def return_mode(self) -> CommandSpec:
        raise NotImplementedError

    def takeoff(self, where: Where, alt_rel_m: float) -> list[CommandSpec]:
        raise NotImplementedError

    def is_guided(self, custom_mode: int) -> bool:
        raise NotImplementedError

    def is_handed_back(self, custom_mode: int) -> bool:
        """In a mode the autopilot flies by itself safely (loiter / hold / return)."""
        raise NotImplementedError

    def shows_mode(self, spec: CommandSpec, custom_mode: int) -> bool:
        """A heartbeat's custom_mode is the mode this DO_SET_MODE asks for."""
        raise NotImplementedError

    # DO_REPOSITION puts the aircraft in `loiter_mode()`'s mode, which a heartbeat then shows;
    # False where it is flown in the mode it was in (ArduPlane: GUIDED)
    reposition_is_loiter_mode = False

    def mode_name(self, custom_mode: int) -> str:
        raise NotImplementedError

    loiter_radius_param = b""

    def param_set(self, name: bytes, value: float) -> mavlink.MAVLink_message:
        """PARAM_SET of a REAL32 parameter (both autopilots' parameters here are REAL32)."""
        return mavlink.MAVLink_param_set_message(
            self.target_system,
            self.target_component,
            name,
            float(value),
            mavlink.MAV_PARAM_TYPE_REAL32,
        )

    def param_read(self, name: bytes) -> mavlink.MAVLink_message:
        """PARAM_REQUEST_READ by name (param_index -1): answered by PARAM_VALUE."""
        return mavlink.MAVLink_param_request_read_message(
            self.target_system, self.target_component, name, -1
        )

    def loiter_radius(self, radius_m: float) -> mavlink.MAVLink_message:
        """The radius the autopilot loiters (holds) at: NAV_LOITER_RAD / WP_LOITER_RAD."""
        return self.param_set(self.loiter_radius_param, radius_m)

    def setpoint(
        self, where: Where, heading_rad: float, speed_m_s: float, alt_rel_m: float
    ) -> list[mavlink.MAVLink_message]:
        """The messages that ask for this heading (ENU rad), speed and altitude, this tick."""
        raise NotImplementedError


class ArduPlaneAdapter(Adapter):
    """ArduPlane: GUIDED (15) + COMMAND_INT GUIDED_CHANGE_HEADING / _SPEED / _ALTITUDE.

    The three are sent as a stream (newest supersedes, so they are not retried; a FAILED or
    DENIED ack is still seen by the vehicle proxy). Speed and altitude only when they change
    or once a second, heading every tick.
    """

    kind = AutopilotKind.ARDUPILOT
    loiter_radius_param = b"WP_LOITER_RAD"

    def __init__(self, target_system: int, target_component: int = 1) -> None:
        super().__init__(target_system, target_component)
        self._last_speed: float | None = None
        self._last_alt: float | None = None
        self._last_refresh_ms = -(10**9)

    def guided_mode(self) -> CommandSpec:
        return set_mode_params(PLANE_GUIDED)

    def loiter_mode(self) -> CommandSpec:
        return set_mode_params(PLANE_LOITER)

    def return_mode(self) -> CommandSpec:
        return set_mode_params(PLANE_RTL)

    def takeoff(self, where: Where, alt_rel_m: float) -> list[CommandSpec]:
        # ArduPlane: TAKEOFF mode climbs to TKOFF_ALT; NAV_TAKEOFF param1 pitch, param7 alt.
        return [
            arm_command(True),
            CommandSpec(mavlink.MAV_CMD_NAV_TAKEOFF, (10.0, 0, 0, 0, 0, 0, alt_rel_m), "TAKEOFF"),
        ]

    def is_guided(self, custom_mode: int) -> bool:
        return custom_mode == PLANE_GUIDED

    def is_handed_back(self, custom_mode: int) -> bool:
        return custom_mode in (PLANE_LOITER, PLANE_RTL, PLANE_CIRCLE, PLANE_AUTO)

    def shows_mode(self, spec: CommandSpec, custom_mode: int) -> bool:
        # ArduPlane's custom_mode is the mode number DO_SET_MODE's param2 names
        return spec.command == mavlink.MAV_CMD_DO_SET_MODE and custom_mode == int(spec.params[1])

    def mode_name(self, custom_mode: int) -> str:
        return _PLANE_NAMES.get(custom_mode, f"MODE{custom_mode}")

    def _command_int(
        self, command: int, p1: float, p2: float, p3: float, z: float = 0.0
    ) -> mavlink.MAVLink_message:
        return mavlink.MAVLink_command_int_message(
            self.target_system,
            self.target_component,
            mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            command,
            0,
            0,
            p1,
            p2,
            p3,
            0.0,
            0,
            0,
            z,
        )

    def heading_message(self, heading_rad: float) -> mavlink.MAVLink_message:
        """GUIDED_CHANGE_HEADING: course over ground, compass deg, max lateral accel (0: max)."""
        return self._command_int(
            mavlink.MAV_CMD_GUIDED_CHANGE_HEADING,
            float(mavlink.HEADING_TYPE_COURSE_OVER_GROUND),
            enu_heading_to_compass_deg(heading_rad),
            0.0,
        )

    def speed_message(self, speed_m_s: float) -> mavlink.MAVLink_message:
        """GUIDED_CHANGE_SPEED: airspeed in m/s, acceleration 0 = at once."""
        return self._command_int(
            mavlink.MAV_CMD_GUIDED_CHANGE_SPEED,
            float(mavlink.SPEED_TYPE_AIRSPEED),
            float(speed_m_s),
            0.0,
        )

    def altitude_message(self, alt_rel_m: float) -> mavlink.MAVLink_message:
        """GUIDED_CHANGE_ALTITUDE: z = altitude above home (relative-alt frame), rate 0 = max."""
        return self._command_int(mavlink.MAV_CMD_GUIDED_CHANGE_ALTITUDE, 0.0, 0.0, 0.0, alt_rel_m)

    def setpoint(
        self, where: Where, heading_rad: float, speed_m_s: float, alt_rel_m: float
    ) -> list[mavlink.MAVLink_message]:
        out = [self.heading_message(heading_rad)]
        refresh = where.time_boot_ms - self._last_refresh_ms >= 1000
        if refresh or self._last_speed is None or abs(speed_m_s - self._last_speed) > 0.01:
            out.append(self.speed_message(speed_m_s))
            self._last_speed = speed_m_s
        if refresh or self._last_alt is None or abs(alt_rel_m - self._last_alt) > 0.05:
            out.append(self.altitude_message(alt_rel_m))
            self._last_alt = alt_rel_m
        if refresh:
            self._last_refresh_ms = where.time_boot_ms
        return out


class Px4Adapter(Adapter):
    """PX4 fixed-wing: OFFBOARD with a position setpoint placed ahead on the commanded heading.

    The point lies `lookahead_s` seconds of flight ahead at the commanded speed (at least
    `min_lookahead_m`), carried with the velocity vector of the commanded course and speed,
    as SET_POSITION_TARGET_GLOBAL_INT in the relative-altitude frame (so no assumption about
    PX4's local-frame origin is needed). With position + velocity PX4's fixed-wing
    controller follows the line through the point along the velocity (navigatePathTangent);
    the line passes through the aircraft, so the course flown is the commanded heading.
    PX4 takes no speed from an offboard setpoint (it resets the cruise speed to trim on each
    one, FixedwingPositionControl.cpp), so the speed goes as PARAM_SET FW_AIRSPD_TRIM when it
    changes (and once a second), which PX4 applies at once.
    """

    kind = AutopilotKind.PX4
    stream_before_mode = True
    loiter_radius_param = b"NAV_LOITER_RAD"

    def __init__(
        self,
        target_system: int,
        target_component: int = 1,
        lookahead_s: float = 2.0,
        min_lookahead_m: float = 2.0,
    ) -> None:
        super().__init__(target_system, target_component)
        self.lookahead_s = lookahead_s
        self.min_lookahead_m = min_lookahead_m
        self._last_speed: float | None = None
        self._last_refresh_ms = -(10**9)

    def speed_message(self, speed_m_s: float) -> mavlink.MAVLink_message:
        """PARAM_SET FW_AIRSPD_TRIM (REAL32): PX4's cruise airspeed in offboard."""
        return self.param_set(b"FW_AIRSPD_TRIM", speed_m_s)

    def guided_mode(self) -> CommandSpec:
        return set_mode_params(PX4_MAIN_OFFBOARD)

    def loiter_mode(self) -> CommandSpec:
        return set_mode_params(PX4_MAIN_AUTO, PX4_AUTO_LOITER)

    def return_mode(self) -> CommandSpec:
        return set_mode_params(PX4_MAIN_AUTO, PX4_AUTO_RTL)

    def takeoff(self, where: Where, alt_rel_m: float) -> list[CommandSpec]:
        # PX4: arm, then MAV_CMD_NAV_TAKEOFF; param7 is AMSL (NaN lat/lon: here).
        home_amsl = where.alt_amsl_m - where.alt_rel_m
        if not math.isfinite(home_amsl):
            raise ValueError("PX4 takeoff needs the aircraft's AMSL altitude")
        return [
            arm_command(True),
            CommandSpec(
                mavlink.MAV_CMD_NAV_TAKEOFF,
                (0, 0, 0, math.nan, math.nan, math.nan, home_amsl + alt_rel_m),
                "TAKEOFF",
            ),
        ]

    @staticmethod
    def main_sub(custom_mode: int) -> tuple[int, int]:
        return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF

    def is_guided(self, custom_mode: int) -> bool:
        return self.main_sub(custom_mode)[0] == PX4_MAIN_OFFBOARD

    def is_handed_back(self, custom_mode: int) -> bool:
        main, sub = self.main_sub(custom_mode)
        return main == PX4_MAIN_AUTO and sub in (PX4_AUTO_LOITER, PX4_AUTO_RTL, PX4_AUTO_MISSION)

    reposition_is_loiter_mode = True  # AUTO.LOITER (navigator's reposition)

    def shows_mode(self, spec: CommandSpec, custom_mode: int) -> bool:
        # PX4 packs (main, sub) into custom_mode; a main mode without sub modes reports 0
        if spec.command != mavlink.MAV_CMD_DO_SET_MODE:
            return False
        main, sub = self.main_sub(custom_mode)
        want_main, want_sub = int(spec.params[1]), int(spec.params[2])
        return main == want_main and (sub == want_sub or main != PX4_MAIN_AUTO)

    def mode_name(self, custom_mode: int) -> str:
        main, sub = self.main_sub(custom_mode)
        name = _PX4_MAIN_NAMES.get(main, f"MAIN{main}")
        if main == PX4_MAIN_AUTO:
            return f"{name}.{_PX4_AUTO_NAMES.get(sub, f'SUB{sub}')}"
        return name

    def setpoint(
        self, where: Where, heading_rad: float, speed_m_s: float, alt_rel_m: float
    ) -> list[mavlink.MAVLink_message]:
        dist = max(self.min_lookahead_m, speed_m_s * self.lookahead_s)
        c, s = math.cos(heading_rad), math.sin(heading_rad)
        alt = where.alt_amsl_m if math.isfinite(where.alt_amsl_m) else 0.0
        lat, lon = _offset_latlon(where.lat_deg, where.lon_deg, dist * c, dist * s, alt)
        # PX4 follows the line through the point along the velocity in its own local frame,
        # the projection of lat/lon on a sphere of 6,371,000 m (MapProjection); the point,
        # placed in metres of the GNSS map, lands there along the commanded course scaled per
        # axis by the two maps' metres per radian, so the velocity is given that same scaling:
        # the line then passes through the aircraft and PX4's course is the commanded one
        m_lat, m_lon = wgs84_radii_m(where.lat_deg, alt)
        cos_lat = math.cos(math.radians(where.lat_deg))
        c, s = c * PX4_EARTH_RADIUS_M * cos_lat / m_lon, s * PX4_EARTH_RADIUS_M / m_lat
        norm = math.hypot(c, s)
        c, s = c / norm, s / norm
        # NED velocity of the commanded course: north = speed sin(psi), east = speed cos(psi)
        msg = mavlink.MAVLink_set_position_target_global_int_message(
            where.time_boot_ms & 0xFFFFFFFF,
            self.target_system,
            self.target_component,
            mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            _TYPEMASK_POS_VEL,
            round(lat * 1e7),
            round(lon * 1e7),
            alt_rel_m,
            speed_m_s * s,
            speed_m_s * c,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
        )
        out = [msg]
        refresh = where.time_boot_ms - self._last_refresh_ms >= 1000
        if refresh or self._last_speed is None or abs(speed_m_s - self._last_speed) > 0.01:
            out.append(self.speed_message(speed_m_s))
            self._last_speed = speed_m_s
            if refresh:
                self._last_refresh_ms = where.time_boot_ms
        return out


def make_adapter(kind: AutopilotKind, target_system: int, target_component: int = 1) -> Adapter:
    """The adapter for one aircraft."""
    if kind is AutopilotKind.PX4:
        return Px4Adapter(target_system, target_component)
    return ArduPlaneAdapter(target_system, target_component)
