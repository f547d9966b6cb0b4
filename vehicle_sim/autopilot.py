"""PX4-like and ArduPlane-like autopilots: modes, commands, parameters, failsafes (no I/O).

Each simulated aircraft has one `Autopilot` (`Px4Autopilot` or `ArduPlaneAutopilot`). It turns
inbound MAVLink messages into replies (COMMAND_ACK, PARAM_VALUE, ...) and into a *guidance
row* of the shared `GuidanceTable`; `guidance_commands()` turns the whole table into heading,
speed and altitude commands for `world.fw_step`, vectorised over all aircraft. Frames: world
ENU metres around the mission origin, psi CCW from east; MAVLink NED / compass degrees are
converted here and in `endpoint.py` only.

PX4 flavour (what the sim does, and the PX4 source it follows)
-------------------------------------------------------------
* HEARTBEAT: type MAV_TYPE_FIXED_WING (1), autopilot MAV_AUTOPILOT_PX4 (12), custom_mode packs
  PX4's union: ``custom_mode = (main_mode << 16) | (sub_mode << 24)``. Main modes: MANUAL 1,
  ALTCTL 2, POSCTL 3, AUTO 4, ACRO 5, OFFBOARD 6, STABILIZED 7; AUTO sub modes: READY 1,
  TAKEOFF 2, LOITER 3 ("Hold"), MISSION 4, RTL 5, LAND 6. base_mode has CUSTOM_MODE_ENABLED,
  the stabilise/guided/auto flags pymavlink's px4_map uses, and SAFETY_ARMED when armed.
* Mode change: COMMAND_LONG/INT MAV_CMD_DO_SET_MODE with param1 = base mode (bit 0
  CUSTOM_MODE_ENABLED), param2 = main mode, param3 = sub mode, *as separate small integers*
  (Commander.cpp casts each to uint8). Refusals answer MAV_RESULT_TEMPORARILY_REJECTED, as
  Commander does; an unknown main mode is ACCEPTED and changes nothing (also as Commander).
  Manual modes (MANUAL, ALTCTL, POSCTL, STABILIZED, ACRO) are refused: the sim has no RC.
* OFFBOARD (main mode 6): refused (TEMPORARILY_REJECTED) unless the offboard signal is
  present: PX4 requires a stream of setpoints "at > 2 Hz" that has been active for more than
  1 s ("PX4 only accepts the signal once it has been received for more than a second", PX4
  user guide, flight_modes/offboard). The sim's rule: at least 3 setpoints in the last 1.0 s
  AND the first of the current uninterrupted stream more than 1.0 s ago AND the last one
  younger than COM_OF_LOSS_T. Any SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT addressed to the
  aircraft counts as proof of life, valid or not (PX4's mavlink receiver publishes the
  offboard_control_mode heartbeat for every setpoint message).
* Fixed-wing offboard setpoints, as FixedwingPositionControl.cpp (v1.15) / FixedWingModeManager
  (main) read them:
  - SET_POSITION_TARGET_LOCAL_NED in MAV_FRAME_LOCAL_NED (1) (origin = home = the mission
    origin; z down, so altitude = -z) or SET_POSITION_TARGET_GLOBAL_INT in
    MAV_FRAME_GLOBAL_INT (5, AMSL), GLOBAL_RELATIVE_ALT_INT (6) or GLOBAL_TERRAIN_ALT_INT (11,
    treated as relative: flat terrain at home). Other frames are ignored.
  - Position only (x, y, z valid; velocity bits of type_mask set): fly straight at the point
    (NPFG navigateWaypoint: course = bearing to the point). Place the point well ahead of the
    aircraft; if it is reached the aircraft overflies it and turns back (the "flower" pattern).
  - Position + velocity (x, y, z and vx, vy, vz all valid): follow the line through the point
    along the velocity's direction (navigatePathTangent): course = velocity bearing minus a
    cross-track correction atan(e / L), L = max(2 v, 4 R_min). ONLY THE DIRECTION of the
    velocity is used; its magnitude is NOT a speed command (PX4 sets cruising_speed = NaN for
    every offboard setpoint).
  - Velocity only (position ignored by type_mask): NOT supported for fixed-wing (PX4 docs:
    "Position setpoint (x, y, z only; velocity and acceleration setpoints are ignored)"); the
    message counts as proof of life but does not change the target.
  - Type-mask setpoint types 12288 (LOITER: circle the point at NAV_LOITER_RAD) are honoured;
    4096 (takeoff), 8192 (land), 16384 (idle) are treated as a plain position setpoint.
  - SPEED: the airspeed target in OFFBOARD is FW_AIRSPD_TRIM. MAV_CMD_DO_CHANGE_SPEED (param1
    SPEED_TYPE_AIRSPEED = 0, param2 > 0) is ACCEPTED and sets the cruising speed, but, as in
    PX4, the next offboard setpoint resets it to NaN (=> trim). So with a setpoint stream the
    only speed command that lasts is PARAM_SET FW_AIRSPD_TRIM (clamped to
    [FW_AIRSPD_MIN, FW_AIRSPD_MAX]; it takes effect immediately, like PX4's parameters_update).
    A PX4 adapter should therefore: stream position(+velocity direction) setpoints ahead on
    the commanded heading, and send PARAM_SET FW_AIRSPD_TRIM when the commanded speed changes.
  - Altitude: z (LOCAL_NED) or alt (GLOBAL_INT), climb-rate limited.
* MAV_CMD_GUIDED_CHANGE_HEADING (43002): released PX4 (<= v1.16) has no handler: answered
  MAV_RESULT_UNSUPPORTED. (PX4 main has a new navigator "Course" mode accepting it; its custom
  mode number is not settled, so the sim does not offer it.)
* Offboard loss: setpoint stream older than COM_OF_LOSS_T (default 1.0 s) while in OFFBOARD
  -> COM_OBL_RC_ACT: 0 Position, 1 Altitude, 2 Manual, 3 Return, 4 Land, 5 Hold, 6 Terminate,
  7 Disarm (PX4 values). The sim maps 0/1/2/5 (position, altitude, manual, hold: no RC here,
  all fly a circle) -> AUTO.LOITER (Hold), 3 -> AUTO.RTL, 4 (land) -> AUTO.LOITER (the sim does
  not land), 6/7 -> AUTO.LOITER (the sim never drops an aircraft). Default 5 (Hold).
* DO_REPOSITION (192): param2 bit 0 -> AUTO.LOITER around lat/lon (param5/6, or current) at
  param7 (AMSL, or current). ACCEPTED.
* NAV_TAKEOFF (22): armed and on the ground -> AUTO.TAKEOFF, climbs to param7 (AMSL) then
  AUTO.LOITER. In the air: TEMPORARILY_REJECTED.
* ARM/DISARM (400): arm ACCEPTED; disarm in the air without the force magic 21196 ->
  TEMPORARILY_REJECTED (Commander's answer for a denied arming transition).
* SET_MODE message: handled like DO_SET_MODE (custom_mode split into main / sub mode).
* Data-link loss: with NAV_DLL_ACT != 0 (default 0, disabled, as PX4), once a HEARTBEAT of
  type MAV_TYPE_GCS has been seen, none for COM_DL_LOSS_T s (default 10) -> 1 Hold
  (AUTO.LOITER), 2 Return (AUTO.RTL), 3 Land / 5 Terminate / 6 Disarm -> AUTO.LOITER.
* Parameters (PARAM_REQUEST_LIST/READ/SET, all sent as REAL32, PX4's names): FW_AIRSPD_MIN,
  FW_AIRSPD_MAX, FW_AIRSPD_TRIM (m/s), COM_OF_LOSS_T (s), COM_OBL_RC_ACT, NAV_DLL_ACT,
  COM_DL_LOSS_T (s), NAV_LOITER_RAD (m), MAV_SYS_ID. A PARAM_SET out of range or for an
  unknown name changes nothing; the value in force is echoed in PARAM_VALUE.

ArduPlane flavour (ArduPlane/GCS_Mavlink.cpp, mode.h)
-----------------------------------------------------
* HEARTBEAT autopilot MAV_AUTOPILOT_ARDUPILOTMEGA (3), custom_mode = Plane mode number:
  MANUAL 0, CIRCLE 1, STABILIZE 2, TRAINING 3, ACRO 4, FBWA 5, FBWB 6, CRUISE 7, AUTOTUNE 8,
  AUTO 10, RTL 11, LOITER 12, TAKEOFF 13, GUIDED 15, INITIALISING 16. (pymavlink's
  mode_mapping_apm names them.) The sim models GUIDED, LOITER, CIRCLE, RTL, TAKEOFF, AUTO
  (empty mission: loiters like LOITER) and MANUAL/FBWA/... as "hold current heading".
* Mode change: MAV_CMD_DO_SET_MODE (param1 custom flag, param2 mode number) or the SET_MODE
  message. Unknown mode number -> MAV_RESULT_FAILED (GCS_MAVLINK::handle_command_do_set_mode
  answers FAILED when set_mode() refuses).
* GUIDED (15): on entry the aircraft loiters around its current position (as ArduPlane's
  guided_WP_loc). COMMAND_INT only (ArduPlane handles these in handle_command_int_packet;
  via COMMAND_LONG they are UNSUPPORTED):
  - MAV_CMD_GUIDED_CHANGE_SPEED (43000): FAILED outside GUIDED; DENIED unless param1 ==
    SPEED_TYPE_AIRSPEED (0); DENIED if param2 > AIRSPEED_MAX or < AIRSPEED_MIN; else ACCEPTED.
  - MAV_CMD_GUIDED_CHANGE_ALTITUDE (43001): FAILED outside GUIDED; DENIED for z == 0 or
    z == -1, or a frame other than GLOBAL_RELATIVE_ALT(3)/GLOBAL(0) (and their _INT forms);
    ACCEPTED otherwise (frame GLOBAL: z is AMSL).
  - MAV_CMD_GUIDED_CHANGE_HEADING (43002): FAILED outside GUIDED; DENIED if param2 (compass
    deg) is outside [0, 360) or param1 is not HEADING_TYPE_COURSE_OVER_GROUND (0) /
    HEADING_TYPE_HEADING (1); ACCEPTED: the aircraft holds that course.
  Speed/altitude without a heading keep loitering at that speed/altitude.
* DO_REPOSITION (192), COMMAND_INT or LONG: switches to GUIDED and loiters at the point.
* DO_CHANGE_SPEED (178), airspeed type: (0, AIRSPEED_MAX) accepted (clamped up to
  AIRSPEED_MIN), -2 restores AIRSPEED_CRUISE, otherwise FAILED (Plane::do_change_speed).
* GCS failsafe: with FS_GCS_ENABL != 0, once a HEARTBEAT from SYSID_MYGCS (default 255) has
  been seen, no such heartbeat for FS_LONG_TIMEOUT s (default 5) -> long failsafe action
  FS_LONG_ACTN: 0 Continue (GUIDED/AUTO/LOITER continue; other modes RTL), 1 RTL, 2 Glide
  (sim: LOITER), 3 Parachute (sim: LOITER). The failsafe clears when heartbeats return (the
  mode stays, as ArduPlane).
* ARM/DISARM: arm ACCEPTED; disarm in flight without force (21196) -> FAILED.
* NAV_TAKEOFF: armed on the ground -> TAKEOFF mode (13), climbs to param7 (relative) then
  LOITER. Otherwise FAILED.
* Parameters (ArduPlane 4.5+ names): AIRSPEED_MIN, AIRSPEED_MAX, AIRSPEED_CRUISE (m/s),
  FS_GCS_ENABL, FS_LONG_TIMEOUT (s), FS_LONG_ACTN, SYSID_MYGCS, SYSID_THISMAV, WP_LOITER_RAD.

Both flavours
-------------
* Hold / Loiter / RTL / GUIDED-without-heading: the aircraft circles (clockwise, as both
  autopilots by default) at radius max(loiter radius parameter, 1.5 R_min) around the
  relevant centre (current position, the reposition point, or home for RTL). The sim scale
  (metres, 2.5 m/s) makes small radii fine; the parameter default is 2 m.
* `sim.start_frozen` (a SIM-ONLY convenience, default true): an aircraft airborne at start holds
  its start state exactly (position, heading, speed) until it is first commanded inside
  GUIDED (a GUIDED_CHANGE_* / DO_REPOSITION) or OFFBOARD (first setpoint in OFFBOARD), so a
  flight over MAVLink starts from the paper's initial conditions. It reports mode LOITER
  (PX4 AUTO.LOITER / Plane LOITER), armed.
* `sim.start_on_ground`: disarmed on the ground (speed 0, altitude 0) until armed + takeoff.
* MAV_CMD_REQUEST_MESSAGE (512) and SET_MESSAGE_INTERVAL (511) are handled by the endpoint.
* Commands for an unknown id -> MAV_RESULT_UNSUPPORTED.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pymavlink.dialects.v20 import common as mav_common

from vehicle_sim.world import AirframeLimits, FloatArray, PlantState, wrap

MAV_RESULT_ACCEPTED = 0
MAV_RESULT_TEMPORARILY_REJECTED = 1
MAV_RESULT_DENIED = 2
MAV_RESULT_UNSUPPORTED = 3
MAV_RESULT_FAILED = 4

FORCE_MAGIC = 21196
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128

CMD_GUIDED_CHANGE_SPEED = 43000
CMD_GUIDED_CHANGE_ALTITUDE = 43001
CMD_GUIDED_CHANGE_HEADING = 43002


class Kind(IntEnum):
    """What the simulated inner loop tracks for one aircraft (one row of the GuidanceTable)."""

    GROUND = 0  # on the ground, not moving
    FROZEN = 1  # sim.start_frozen: hold the start state
    HEADING = 2  # hold a course
    POINT = 3  # fly straight at a point
    PATH = 4  # follow the line through a point along a direction
    LOITER = 5  # circle a centre clockwise


@dataclass
class GuidanceTable:
    """Per-aircraft guidance targets, shared by all autopilots (rows) and read vectorised."""

    kind: NDArray[np.int64]
    heading: FloatArray  # ENU rad
    speed: FloatArray  # m/s
    alt: FloatArray  # m above home
    point: FloatArray  # (N, 2) ENU m: target point / loiter centre / path point
    direction: FloatArray  # (N, 2) unit vector for PATH
    radius: FloatArray  # loiter radius m

    @staticmethod
    def create(n: int) -> GuidanceTable:
        return GuidanceTable(
            kind=np.full(n, int(Kind.FROZEN), dtype=np.int64),
            heading=np.zeros(n),
            speed=np.ones(n),
            alt=np.zeros(n),
            point=np.zeros((n, 2)),
            direction=np.tile(np.array([1.0, 0.0]), (n, 1)),
            radius=np.full(n, 2.0),
        )


def guidance_commands(
    table: GuidanceTable, state: PlantState, limits: AirframeLimits
) -> tuple[FloatArray, FloatArray, FloatArray, NDArray[np.bool_]]:
    """The simulated navigation loop: (heading_cmd, speed_cmd, alt_cmd, active) for all aircraft."""
    kind = table.kind
    q = state.q
    heading = table.heading.copy()
    # POINT: bearing to the point
    d = table.point - q
    dist = np.sqrt(np.sum(d * d, axis=1))
    bearing = np.where(dist > 1e-9, np.arctan2(d[:, 1], d[:, 0]), state.psi)
    # PATH: direction with a cross-track correction toward the line
    u = table.direction
    rel = q - table.point
    cross = u[:, 0] * rel[:, 1] - u[:, 1] * rel[:, 0]  # > 0: left of the line
    look = np.maximum(2.0 * state.v, 4.0 * limits.r_min_m)
    path_heading = np.arctan2(u[:, 1], u[:, 0]) - np.arctan(cross / look)
    # LOITER: clockwise circle; far away the field points at the centre
    phi = np.arctan2(rel[:, 1], rel[:, 0])
    r = np.maximum(table.radius, 1.5 * limits.r_min_m)
    rd = np.sqrt(np.sum(rel * rel, axis=1))
    loiter_heading = phi - 0.5 * np.pi - np.arctan(2.0 * (rd - r) / r)
    heading = np.where(kind == Kind.POINT, bearing, heading)
    heading = np.where(kind == Kind.PATH, path_heading, heading)
    heading = np.where(kind == Kind.LOITER, loiter_heading, heading)
    frozen = (kind == Kind.FROZEN) | (kind == Kind.GROUND)
    heading = np.where(frozen, state.psi, wrap(heading))
    speed = np.where(frozen, state.v, table.speed)
    alt = np.where(frozen, state.alt, table.alt)
    return heading, speed, alt, ~frozen


# ---------------------------------------------------------------------------------------------
# Parameters


@dataclass
class Param:
    value: float
    lo: float = -math.inf
    hi: float = math.inf
    integer: bool = False


class ParamTable:
    """An ordered set of named REAL32 parameters with bounds (PARAM protocol's view)."""

    def __init__(self, params: dict[str, Param]) -> None:
        self._p = dict(params)
        self.names = list(self._p)

    def __getitem__(self, name: str) -> float:
        return self._p[name].value

    def __contains__(self, name: object) -> bool:
        return name in self._p

    def set(self, name: str, value: float) -> bool:
        """Set if the name exists and the value is finite and in range; return success."""
        p = self._p.get(name)
        if p is None or not math.isfinite(value) or not p.lo <= value <= p.hi:
            return False
        p.value = float(round(value)) if p.integer else float(value)
        return True

    def force(self, name: str, value: float) -> None:
        self._p[name].value = float(value)

    def index(self, name: str) -> int:
        return self.names.index(name)

    def is_int(self, name: str) -> bool:
        return self._p[name].integer


# ---------------------------------------------------------------------------------------------
# Autopilot base


EventSink = Callable[[str, str], None]  # (kind, text)


_WGS84_A_M = 6378137.0
_WGS84_E2 = (1.0 / 298.257223563) * (2.0 - 1.0 / 298.257223563)


PX4_EARTH_RADIUS_M = 6_371_000.0  # CONSTANTS_RADIUS_OF_EARTH: PX4's MapProjection sphere


@dataclass
class AircraftGeo:
    """Local ENU <-> geodetic around the mission origin: equirectangular with WGS84 radii.

    The simulator's lat/lon is what a real GNSS receiver would report, so it uses the WGS84
    meridian and prime-vertical radii at the origin (not PX4's spherical R_earth, which is
    0.3 % off in the east scale at mid latitudes): a ground station that converts correctly
    (guidance.geo.LocalFrame, the same map) then recovers the truth to float precision.
    """

    lat0_deg: float
    lon0_deg: float
    alt0_m: float
    _m_lat: float = field(init=False)  # metres per radian of latitude
    _m_lon: float = field(init=False)  # metres per radian of longitude

    def __post_init__(self) -> None:
        s = math.sin(math.radians(self.lat0_deg))
        w = math.sqrt(1.0 - _WGS84_E2 * s * s)
        self._m_lat = _WGS84_A_M * (1.0 - _WGS84_E2) / (w * w * w) + self.alt0_m
        self._m_lon = (_WGS84_A_M / w + self.alt0_m) * math.cos(math.radians(self.lat0_deg))

    @property
    def m_per_rad_lat(self) -> float:
        """Metres per radian of latitude (M + h at the origin)."""
        return self._m_lat

    @property
    def m_per_rad_lon(self) -> float:
        """Metres per radian of longitude ((N + h) cos lat at the origin)."""
        return self._m_lon

    @property
    def cos_lat0(self) -> float:
        return math.cos(math.radians(self.lat0_deg))

    def to_local(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        x = math.radians(lon_deg - self.lon0_deg) * self._m_lon
        y = math.radians(lat_deg - self.lat0_deg) * self._m_lat
        return x, y

    def to_geo_scalar(self, x: float, y: float) -> tuple[float, float]:
        lat = self.lat0_deg + math.degrees(y / self._m_lat)
        lon = self.lon0_deg + math.degrees(x / self._m_lon)
        return lat, lon

    def to_geo(self, x: FloatArray, y: FloatArray) -> tuple[FloatArray, FloatArray]:
        lat = self.lat0_deg + np.degrees(y / self._m_lat)
        lon = self.lon0_deg + np.degrees(x / self._m_lon)
        return lat, lon


def compass_to_enu(heading_deg: float) -> float:
    """Compass degrees (0 north, clockwise) -> ENU radians (CCW from east)."""
    return float(wrap(np.array(math.radians(90.0 - heading_deg))))


def enu_to_compass_deg(psi: FloatArray) -> FloatArray:
    return np.mod(90.0 - np.degrees(psi), 360.0)


class Autopilot:
    """Common state machine of one aircraft; flavours override the mode table and commands."""

    flavour: str = ""
    autopilot_enum: int = 0

    def __init__(
        self,
        index: int,
        system_id: int,
        table: GuidanceTable,
        limits: AirframeLimits,
        geo: AircraftGeo,
        events: EventSink,
        airborne: bool,
        frozen: bool,
        altitude_m: float,
    ) -> None:
        self.i = index
        self.system_id = system_id
        self.table = table
        self.limits = limits
        self.geo = geo
        self._emit = events
        self.armed = airborne
        self.on_ground = not airborne
        self.frozen = frozen and airborne
        self.cruise_alt_m = altitude_m
        self.mode = ""
        self.params = self._make_params()
        self.q = np.zeros(2)
        self.psi = 0.0
        self.v = 0.0
        self.alt = 0.0
        self.takeoff_alt_m = altitude_m
        table.speed[index] = self.trim_speed()
        table.radius[index] = self.loiter_radius()
        if not airborne:
            table.kind[index] = Kind.GROUND
        elif self.frozen:
            table.kind[index] = Kind.FROZEN
        else:
            table.kind[index] = Kind.LOITER

    # -- flavour hooks
    def _make_params(self) -> ParamTable:
        raise NotImplementedError

    def trim_speed(self) -> float:
        raise NotImplementedError

    def loiter_radius(self) -> float:
        raise NotImplementedError

    def heartbeat_modes(self) -> tuple[int, int]:
        """(base_mode, custom_mode) for the HEARTBEAT."""
        raise NotImplementedError

    def handle_command(self, cmd: int, p: list[float], frame: int, is_int: bool, now: float) -> int:
        raise NotImplementedError

    def handle_message(self, msg: Any, now: float) -> None:
        """Non-command messages the flavour cares about (setpoints, SET_MODE, heartbeats)."""

    def update(self, now: float) -> None:
        """Failsafes and mode progress, called a few times per simulated second."""

    # -- shared helpers
    def observe(self, q: FloatArray, psi: float, v: float, alt: float) -> None:
        self.q = q
        self.psi = psi
        self.v = v
        self.alt = alt

    def set_mode(self, name: str, reason: str = "command") -> None:
        if name != self.mode:
            old = self.mode
            self.mode = name
            if old:
                self._emit("mode", f"{old} -> {name} ({reason})")

    def _unfreeze(self) -> None:
        if self.frozen:
            self.frozen = False
            self._emit("unfrozen", "first guided command: start state released")

    def loiter_here(self, centre: tuple[float, float] | None = None) -> None:
        t = self.table
        t.kind[self.i] = Kind.GROUND if self.on_ground else Kind.LOITER
        if self.frozen:
            t.kind[self.i] = Kind.FROZEN
        t.point[self.i] = self.q if centre is None else np.asarray(centre)
        t.radius[self.i] = self.loiter_radius()
        t.speed[self.i] = self.trim_speed()

    def go_home(self) -> None:
        self._unfreeze()
        t = self.table
        t.kind[self.i] = Kind.LOITER
        t.point[self.i] = (0.0, 0.0)
        t.radius[self.i] = self.loiter_radius()
        t.speed[self.i] = self.trim_speed()

    def arm(self, p: list[float]) -> int:
        if p[0] >= 0.5:
            self.armed = True
            self._emit("armed", "armed")
            return MAV_RESULT_ACCEPTED
        if not self.on_ground and round(p[1]) != FORCE_MAGIC:
            return self.refused_disarm()
        self.armed = False
        self._emit("disarmed", "disarmed")
        return MAV_RESULT_ACCEPTED

    def refused_disarm(self) -> int:
        return MAV_RESULT_DENIED

    def start_takeoff(self, alt_rel_m: float) -> None:
        self.on_ground = False
        self.frozen = False
        t = self.table
        t.kind[self.i] = Kind.HEADING
        t.heading[self.i] = self.psi
        t.speed[self.i] = self.trim_speed()
        self.takeoff_alt_m = alt_rel_m if alt_rel_m > 0 else self.cruise_alt_m
        t.alt[self.i] = self.takeoff_alt_m

    def takeoff_done(self) -> bool:
        return self.alt >= self.takeoff_alt_m - 0.5


def _param_index_name(msg: Any) -> str:
    pid = msg.param_id
    if isinstance(pid, bytes):
        pid = pid.decode("ascii", "replace")
    return str(pid).rstrip("\x00")


# ---------------------------------------------------------------------------------------------
# PX4


PX4_MAIN_MANUAL, PX4_MAIN_ALTCTL, PX4_MAIN_POSCTL, PX4_MAIN_AUTO = 1, 2, 3, 4
PX4_MAIN_ACRO, PX4_MAIN_OFFBOARD, PX4_MAIN_STABILIZED = 5, 6, 7
PX4_SUB_READY, PX4_SUB_TAKEOFF, PX4_SUB_LOITER, PX4_SUB_MISSION = 1, 2, 3, 4
PX4_SUB_RTL, PX4_SUB_LAND = 5, 6

# name -> (base flags without armed, main, sub); base flags as pymavlink's px4_map
PX4_MODES: dict[str, tuple[int, int, int]] = {
    "MANUAL": (81, PX4_MAIN_MANUAL, 0),
    "ALTCTL": (81, PX4_MAIN_ALTCTL, 0),
    "POSCTL": (81, PX4_MAIN_POSCTL, 0),
    "STABILIZED": (81, PX4_MAIN_STABILIZED, 0),
    "ACRO": (65, PX4_MAIN_ACRO, 0),
    "READY": (29, PX4_MAIN_AUTO, PX4_SUB_READY),
    "TAKEOFF": (29, PX4_MAIN_AUTO, PX4_SUB_TAKEOFF),
    "LOITER": (29, PX4_MAIN_AUTO, PX4_SUB_LOITER),
    "MISSION": (29, PX4_MAIN_AUTO, PX4_SUB_MISSION),
    "RTL": (29, PX4_MAIN_AUTO, PX4_SUB_RTL),
    "LAND": (29, PX4_MAIN_AUTO, PX4_SUB_LAND),
    "OFFBOARD": (29, PX4_MAIN_OFFBOARD, 0),
}


def px4_custom_mode(main: int, sub: int) -> int:
    """PX4's px4_custom_mode union: main mode in byte 2, sub mode in byte 3."""
    return (main << 16) | (sub << 24)


POSITION_IGNORE = 0b111  # type_mask bits 0-2: x, y, z ignored
VELOCITY_IGNORE = 0b111000  # bits 3-5
PX4_SETPOINT_LOITER = 12288


class Px4Autopilot(Autopilot):
    flavour = "px4"
    autopilot_enum = mav_common.MAV_AUTOPILOT_PX4

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self.last_gcs_hb = -math.inf
        self.dl_lost = False
        self.sp_times: list[float] = []
        self.stream_start = -math.inf
        self.last_sp = -math.inf
        self.in_offboard_since = -math.inf
        super().__init__(*args, **kwargs)
        self.set_mode("LOITER" if not self.on_ground else "READY")

    def _make_params(self) -> ParamTable:
        lim = self.limits
        trim = min(max(2.5, lim.v_min_m_s), lim.v_max_m_s)
        return ParamTable(
            {
                "FW_AIRSPD_MIN": Param(lim.v_min_m_s, lim.v_min_m_s, lim.v_max_m_s),
                "FW_AIRSPD_MAX": Param(lim.v_max_m_s, lim.v_min_m_s, lim.v_max_m_s),
                "FW_AIRSPD_TRIM": Param(trim, lim.v_min_m_s, lim.v_max_m_s),
                "COM_OF_LOSS_T": Param(1.0, 0.0, 60.0),
                "COM_OBL_RC_ACT": Param(5.0, 0.0, 7.0, integer=True),
                "NAV_DLL_ACT": Param(0.0, 0.0, 6.0, integer=True),
                "COM_DL_LOSS_T": Param(10.0, 5.0, 300.0),
                "NAV_LOITER_RAD": Param(2.0, 0.1, 1000.0),
                "MAV_SYS_ID": Param(float(self.system_id), 1.0, 254.0, integer=True),
            }
        )

    def trim_speed(self) -> float:
        p = self.params
        return min(max(p["FW_AIRSPD_TRIM"], p["FW_AIRSPD_MIN"]), p["FW_AIRSPD_MAX"])

    def loiter_radius(self) -> float:
        return self.params["NAV_LOITER_RAD"]

    def heartbeat_modes(self) -> tuple[int, int]:
        base, main, sub = PX4_MODES[self.mode]
        if self.armed:
            base |= MAV_MODE_FLAG_SAFETY_ARMED
        return base, px4_custom_mode(main, sub)

    def offboard_signal_ok(self, now: float) -> bool:
        recent = [t for t in self.sp_times if now - t <= 1.0]
        return (
            len(recent) >= 3
            and now - self.stream_start > 1.0
            and now - self.last_sp < self.params["COM_OF_LOSS_T"]
        )

    def param_changed(self, name: str) -> None:
        if name in ("FW_AIRSPD_TRIM", "FW_AIRSPD_MIN", "FW_AIRSPD_MAX") and self.mode != "":
            # PX4 re-reads parameters at once; the cruise target is the trim airspeed
            self.table.speed[self.i] = self.trim_speed()
        if name == "NAV_LOITER_RAD":
            self.table.radius[self.i] = self.loiter_radius()

    def _enter(self, name: str, reason: str = "command") -> None:
        self.set_mode(name, reason)
        if name == "LOITER":
            self.loiter_here()
        elif name == "RTL":
            self.go_home()

    def handle_command(self, cmd: int, p: list[float], frame: int, is_int: bool, now: float) -> int:
        if cmd == mav_common.MAV_CMD_COMPONENT_ARM_DISARM:
            return self.arm(p)
        if cmd == mav_common.MAV_CMD_DO_SET_MODE:
            return self._set_mode_cmd(int(p[0]) & 0xFF, int(p[1]) & 0xFF, int(p[2]) & 0xFF, now)
        if cmd == mav_common.MAV_CMD_NAV_TAKEOFF:
            if not self.armed or not self.on_ground:
                return MAV_RESULT_TEMPORARILY_REJECTED
            alt = p[6] - self.geo.alt0_m if math.isfinite(p[6]) else self.cruise_alt_m
            self.start_takeoff(alt)
            self.set_mode("TAKEOFF")
            return MAV_RESULT_ACCEPTED
        if cmd == mav_common.MAV_CMD_DO_CHANGE_SPEED:
            if round(p[0]) == 0 and p[1] > 1e-6 and not self.on_ground:
                # FixedwingPositionControl: cruising_speed until the next offboard setpoint
                sp = min(max(p[1], self.params["FW_AIRSPD_MIN"]), self.params["FW_AIRSPD_MAX"])
                self.table.speed[self.i] = sp
            return MAV_RESULT_ACCEPTED
        if cmd == mav_common.MAV_CMD_DO_REPOSITION:
            if self.on_ground:
                return MAV_RESULT_TEMPORARILY_REJECTED
            if int(p[1]) & 1:
                self._unfreeze()
                self.set_mode("LOITER")
                centre = self._lat_lon_param(p, is_int)
                self.loiter_here(centre)
                if math.isfinite(p[6]):
                    self.table.alt[self.i] = p[6] - self.geo.alt0_m
                if p[0] > 0:
                    self.table.speed[self.i] = min(
                        max(p[0], self.limits.v_min_m_s), self.limits.v_max_m_s
                    )
            return MAV_RESULT_ACCEPTED
        if cmd == mav_common.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            if self.on_ground:
                return MAV_RESULT_TEMPORARILY_REJECTED
            self._enter("RTL")
            return MAV_RESULT_ACCEPTED
        if cmd == mav_common.MAV_CMD_NAV_LOITER_UNLIM:
            if self.on_ground:
                return MAV_RESULT_TEMPORARILY_REJECTED
            self._enter("LOITER")
            return MAV_RESULT_ACCEPTED
        return MAV_RESULT_UNSUPPORTED

    def _lat_lon_param(self, p: list[float], is_int: bool) -> tuple[float, float] | None:
        lat, lon = p[4], p[5]
        if not (math.isfinite(lat) and math.isfinite(lon)) or (lat == 0 and lon == 0):
            return None
        if is_int:
            lat, lon = lat / 1e7, lon / 1e7
        return self.geo.to_local(lat, lon)

    def refused_disarm(self) -> int:
        return MAV_RESULT_TEMPORARILY_REJECTED

    def _set_mode_cmd(self, base: int, main: int, sub: int, now: float) -> int:
        if not base & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return MAV_RESULT_ACCEPTED  # Commander: nothing requested
        if main == PX4_MAIN_OFFBOARD:
            if self.on_ground and not self.armed:
                pass  # PX4 allows selecting offboard before arming if the signal is there
            if not self.offboard_signal_ok(now):
                self._emit("refused", "OFFBOARD refused: no offboard setpoint stream")
                return MAV_RESULT_TEMPORARILY_REJECTED
            self.set_mode("OFFBOARD")
            self.in_offboard_since = now
            return MAV_RESULT_ACCEPTED
        if main in (
            PX4_MAIN_MANUAL,
            PX4_MAIN_ALTCTL,
            PX4_MAIN_POSCTL,
            PX4_MAIN_STABILIZED,
            PX4_MAIN_ACRO,
        ):
            return MAV_RESULT_TEMPORARILY_REJECTED  # no manual control input in the sim
        if main == PX4_MAIN_AUTO:
            if sub == PX4_SUB_LOITER:
                if self.on_ground:
                    return MAV_RESULT_TEMPORARILY_REJECTED
                self._enter("LOITER")
                return MAV_RESULT_ACCEPTED
            if sub == PX4_SUB_RTL:
                if self.on_ground:
                    return MAV_RESULT_TEMPORARILY_REJECTED
                self._enter("RTL")
                return MAV_RESULT_ACCEPTED
            if sub == PX4_SUB_TAKEOFF:
                if not (self.armed and self.on_ground):
                    return MAV_RESULT_TEMPORARILY_REJECTED
                self.start_takeoff(self.cruise_alt_m)
                self.set_mode("TAKEOFF")
                return MAV_RESULT_ACCEPTED
            if sub in (PX4_SUB_MISSION, PX4_SUB_LAND, PX4_SUB_READY):
                return MAV_RESULT_TEMPORARILY_REJECTED  # no mission; the sim does not land
            return MAV_RESULT_ACCEPTED
        return MAV_RESULT_ACCEPTED  # unknown main mode: Commander acks without a change

    def handle_message(self, msg: Any, now: float) -> None:
        mid = msg.get_msgId()
        if mid in (
            mav_common.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED,
            mav_common.MAVLINK_MSG_ID_SET_POSITION_TARGET_GLOBAL_INT,
        ):
            self._setpoint(msg, now)
        elif mid == mav_common.MAVLINK_MSG_ID_HEARTBEAT:
            if msg.type == mav_common.MAV_TYPE_GCS:
                self.last_gcs_hb = now
                if self.dl_lost:
                    self.dl_lost = False
                    self._emit("failsafe", "data link regained")
        elif mid == mav_common.MAVLINK_MSG_ID_SET_MODE and msg.target_system == self.system_id:
            # mavlink_receiver turns SET_MODE into DO_SET_MODE with the packed custom mode split
            cm = int(msg.custom_mode)
            self._set_mode_cmd(int(msg.base_mode), (cm >> 16) & 0xFF, (cm >> 24) & 0xFF, now)

    def _setpoint(self, msg: Any, now: float) -> None:
        if now - self.last_sp > self.params["COM_OF_LOSS_T"]:
            self.stream_start = now
        self.last_sp = now
        self.sp_times = [t for t in self.sp_times if now - t <= 1.0]
        self.sp_times.append(now)
        if self.mode != "OFFBOARD":
            return
        mask = int(msg.type_mask)
        if mask & POSITION_IGNORE:
            return  # velocity-only (or acceleration) setpoints: unsupported for fixed-wing
        if msg.get_msgId() == mav_common.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED:
            if msg.coordinate_frame != mav_common.MAV_FRAME_LOCAL_NED:
                return
            x, y, alt = float(msg.y), float(msg.x), -float(msg.z)  # NED -> ENU
        else:
            frame = msg.coordinate_frame
            if frame not in (
                mav_common.MAV_FRAME_GLOBAL_INT,
                mav_common.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                mav_common.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
                mav_common.MAV_FRAME_GLOBAL,
                mav_common.MAV_FRAME_GLOBAL_RELATIVE_ALT,
            ):
                return
            x, y = self.geo.to_local(msg.lat_int / 1e7, msg.lon_int / 1e7)
            alt = float(msg.alt)
            if frame in (mav_common.MAV_FRAME_GLOBAL_INT, mav_common.MAV_FRAME_GLOBAL):
                alt -= self.geo.alt0_m
        vals = (x, y, alt, float(msg.vx), float(msg.vy))
        if not all(math.isfinite(v) for v in vals):
            return
        self._unfreeze()
        t = self.table
        i = self.i
        t.point[i] = (x, y)
        t.alt[i] = alt
        t.speed[i] = self.trim_speed()  # PX4: cruising_speed = NaN for every offboard setpoint
        vxy = math.hypot(msg.vx, msg.vy)
        if (mask & 0xF000) == PX4_SETPOINT_LOITER:
            t.kind[i] = Kind.LOITER
            t.radius[i] = self.loiter_radius()
        elif not (mask & VELOCITY_IGNORE) and vxy > 1e-6:
            t.kind[i] = Kind.PATH
            # PX4 follows the line in its own local frame, the azimuthal projection of lat/lon
            # on a sphere of CONSTANTS_RADIUS_OF_EARTH (MapProjection); the GNSS map (this
            # world's frame) has WGS84 radii. A direction given in PX4's frame is, in the
            # world, scaled per axis by the ratio of the two maps' metres per radian (~0.3 %
            # east at mid latitudes: 0.09 deg at 45 deg, enough to crab off the course)
            ve = msg.vy * self.geo.m_per_rad_lon / (PX4_EARTH_RADIUS_M * self.geo.cos_lat0)
            vn = msg.vx * self.geo.m_per_rad_lat / PX4_EARTH_RADIUS_M
            vw = math.hypot(ve, vn)
            t.direction[i] = (ve / vw, vn / vw)  # NED -> ENU
        else:
            t.kind[i] = Kind.POINT

    def update(self, now: float) -> None:
        if self.mode == "TAKEOFF" and self.takeoff_done():
            self._enter("LOITER", "takeoff complete")
        if self.mode == "OFFBOARD" and now - self.last_sp > self.params["COM_OF_LOSS_T"]:
            act = int(self.params["COM_OBL_RC_ACT"])
            target = "RTL" if act == 3 else "LOITER"
            self._emit("failsafe", f"offboard lost: COM_OBL_RC_ACT={act} -> {target}")
            self._enter(target, "offboard loss failsafe")
        act = int(self.params["NAV_DLL_ACT"])
        if (
            act != 0
            and not self.dl_lost
            and math.isfinite(self.last_gcs_hb)
            and now - self.last_gcs_hb > self.params["COM_DL_LOSS_T"]
        ):
            self.dl_lost = True
            target = "RTL" if act == 2 else "LOITER"
            self._emit("failsafe", f"data link lost: NAV_DLL_ACT={act} -> {target}")
            if not self.on_ground:
                self._enter(target, "data link loss failsafe")


# ---------------------------------------------------------------------------------------------
# ArduPlane


PLANE_MODES: dict[int, str] = {
    0: "MANUAL",
    1: "CIRCLE",
    2: "STABILIZE",
    3: "TRAINING",
    4: "ACRO",
    5: "FBWA",
    6: "FBWB",
    7: "CRUISE",
    8: "AUTOTUNE",
    10: "AUTO",
    11: "RTL",
    12: "LOITER",
    13: "TAKEOFF",
    15: "GUIDED",
    16: "INITIALISING",
}
PLANE_MODE_NUMBERS = {v: k for k, v in PLANE_MODES.items()}


class ArduPlaneAutopilot(Autopilot):
    flavour = "ardupilot"
    autopilot_enum = mav_common.MAV_AUTOPILOT_ARDUPILOTMEGA

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self.last_gcs_hb = -math.inf
        self.gcs_seen = False
        self.gcs_failsafe = False
        super().__init__(*args, **kwargs)
        self.set_mode("LOITER" if not self.on_ground else "MANUAL")

    def _make_params(self) -> ParamTable:
        lim = self.limits
        cruise = min(max(2.5, lim.v_min_m_s), lim.v_max_m_s)
        return ParamTable(
            {
                "AIRSPEED_MIN": Param(lim.v_min_m_s, lim.v_min_m_s, lim.v_max_m_s),
                "AIRSPEED_MAX": Param(lim.v_max_m_s, lim.v_min_m_s, lim.v_max_m_s),
                "AIRSPEED_CRUISE": Param(cruise, lim.v_min_m_s, lim.v_max_m_s),
                "FS_GCS_ENABL": Param(1.0, 0.0, 3.0, integer=True),
                "FS_LONG_TIMEOUT": Param(5.0, 1.0, 300.0),
                "FS_LONG_ACTN": Param(0.0, 0.0, 5.0, integer=True),
                "SYSID_MYGCS": Param(255.0, 1.0, 255.0, integer=True),
                "SYSID_THISMAV": Param(float(self.system_id), 1.0, 255.0, integer=True),
                "WP_LOITER_RAD": Param(2.0, -1000.0, 1000.0),
            }
        )

    def trim_speed(self) -> float:
        p = self.params
        return min(max(p["AIRSPEED_CRUISE"], p["AIRSPEED_MIN"]), p["AIRSPEED_MAX"])

    def loiter_radius(self) -> float:
        return abs(self.params["WP_LOITER_RAD"])

    def param_changed(self, name: str) -> None:
        if name == "WP_LOITER_RAD":
            self.table.radius[self.i] = self.loiter_radius()

    def heartbeat_modes(self) -> tuple[int, int]:
        # GCS_MAVLINK_Plane::base_mode: navigation modes GUIDED|STABILIZE, others STABILIZE,
        # MANUAL none; MANUAL_INPUT with the default stick mixing; never AUTO_ENABLED (APM's
        # "does not match what APM does in any mode"); CUSTOM_MODE always
        base = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | 64
        if self.mode in ("AUTO", "GUIDED", "RTL", "LOITER", "TAKEOFF", "CIRCLE"):
            base |= 8 | 16
        elif self.mode != "MANUAL":
            base |= 16
        if self.armed:
            base |= MAV_MODE_FLAG_SAFETY_ARMED
        return base, PLANE_MODE_NUMBERS[self.mode]

    def refused_disarm(self) -> int:
        return MAV_RESULT_FAILED  # GCS_MAVLINK::handle_command_component_arm_disarm

    def change_mode(self, number: int, reason: str = "command") -> int:
        name = PLANE_MODES.get(number)
        if name is None or name == "INITIALISING":
            return MAV_RESULT_FAILED
        if self.on_ground and name in ("GUIDED", "LOITER", "RTL", "CIRCLE", "AUTO"):
            # ArduPlane accepts these on the ground; the aircraft just stays where it is
            self.set_mode(name, reason)
            return MAV_RESULT_ACCEPTED
        self.set_mode(name, reason)
        t = self.table
        if name in ("LOITER", "CIRCLE", "AUTO", "GUIDED"):
            self.loiter_here()
        elif name == "RTL":
            self.go_home()
        elif name == "TAKEOFF":
            if self.on_ground and self.armed:
                self.start_takeoff(self.cruise_alt_m)
        elif not self.on_ground and not self.frozen:
            t.kind[self.i] = Kind.HEADING
            t.heading[self.i] = self.psi
            t.speed[self.i] = self.trim_speed()
        return MAV_RESULT_ACCEPTED

    def handle_message(self, msg: Any, now: float) -> None:
        mid = msg.get_msgId()
        if mid == mav_common.MAVLINK_MSG_ID_HEARTBEAT:
            if msg.get_srcSystem() == int(self.params["SYSID_MYGCS"]):
                self.last_gcs_hb = now
                self.gcs_seen = True
                if self.gcs_failsafe:
                    self.gcs_failsafe = False
                    self._emit("failsafe", "GCS heartbeat back: failsafe cleared")
        elif (
            mid == mav_common.MAVLINK_MSG_ID_SET_MODE
            and msg.target_system == self.system_id
            and msg.base_mode & 1
        ):
            self.change_mode(int(msg.custom_mode))

    def handle_command(self, cmd: int, p: list[float], frame: int, is_int: bool, now: float) -> int:
        if cmd == mav_common.MAV_CMD_COMPONENT_ARM_DISARM:
            return self.arm(p)
        if cmd == mav_common.MAV_CMD_DO_SET_MODE:
            if not int(p[0]) & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return MAV_RESULT_FAILED
            return self.change_mode(int(p[1]))
        if cmd in (CMD_GUIDED_CHANGE_SPEED, CMD_GUIDED_CHANGE_ALTITUDE, CMD_GUIDED_CHANGE_HEADING):
            if not is_int:
                return MAV_RESULT_UNSUPPORTED  # ArduPlane handles these only in COMMAND_INT
            return self._guided_slew(cmd, p, frame)
        if cmd == mav_common.MAV_CMD_DO_REPOSITION:
            if self.on_ground:
                return MAV_RESULT_FAILED
            centre = self._lat_lon(p, is_int)
            if centre is None:
                return MAV_RESULT_DENIED
            self._unfreeze()
            self.set_mode("GUIDED")
            self.loiter_here(centre)
            if math.isfinite(p[6]) and p[6] != 0:
                rel = frame in (
                    mav_common.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                    mav_common.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                )
                self.table.alt[self.i] = p[6] if rel else p[6] - self.geo.alt0_m
            return MAV_RESULT_ACCEPTED
        if cmd == mav_common.MAV_CMD_DO_CHANGE_SPEED:
            # Plane::do_change_speed: airspeed in (0, AIRSPEED_MAX) is clamped up to
            # AIRSPEED_MIN and accepted, -2 restores the cruise speed, anything else FAILED
            if int(p[0]) != 0:
                return MAV_RESULT_FAILED  # the sim models airspeed only
            if p[1] == -2.0:
                self.table.speed[self.i] = self.trim_speed()
                return MAV_RESULT_ACCEPTED
            if not 0.0 < p[1] < self.params["AIRSPEED_MAX"]:
                return MAV_RESULT_FAILED
            if not self.on_ground:
                self.table.speed[self.i] = max(p[1], self.params["AIRSPEED_MIN"])
            return MAV_RESULT_ACCEPTED
        if cmd == mav_common.MAV_CMD_NAV_TAKEOFF:
            if not (self.armed and self.on_ground):
                return MAV_RESULT_FAILED
            self.set_mode("TAKEOFF")
            self.start_takeoff(p[6] if math.isfinite(p[6]) and p[6] > 0 else self.cruise_alt_m)
            return MAV_RESULT_ACCEPTED
        if cmd == mav_common.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return self.change_mode(11)
        if cmd == mav_common.MAV_CMD_NAV_LOITER_UNLIM:
            return self.change_mode(12)
        return MAV_RESULT_UNSUPPORTED

    def _lat_lon(self, p: list[float], is_int: bool) -> tuple[float, float] | None:
        lat, lon = p[4], p[5]
        if not (math.isfinite(lat) and math.isfinite(lon)):
            return None
        if is_int:
            lat, lon = lat / 1e7, lon / 1e7
        if not (-90 <= lat <= 90 and -180 <= lon <= 180) or (lat == 0 and lon == 0):
            return None
        return self.geo.to_local(lat, lon)

    def _guided_slew(self, cmd: int, p: list[float], frame: int) -> int:
        """ArduPlane's handle_command_int_guided_slew_commands."""
        if self.mode != "GUIDED":
            return MAV_RESULT_FAILED
        t, i = self.table, self.i
        if cmd == CMD_GUIDED_CHANGE_SPEED:
            if int(p[0]) != 0:  # only SPEED_TYPE_AIRSPEED
                return MAV_RESULT_DENIED
            if p[1] > self.params["AIRSPEED_MAX"] or p[1] < self.params["AIRSPEED_MIN"]:
                return MAV_RESULT_DENIED
            self._unfreeze_keep()
            t.speed[i] = p[1]
            return MAV_RESULT_ACCEPTED
        if cmd == CMD_GUIDED_CHANGE_ALTITUDE:
            z = p[6]
            if z == -1.0 or z == 0.0 or not math.isfinite(z):
                return MAV_RESULT_DENIED
            if frame in (
                mav_common.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                mav_common.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            ):
                alt = z
            elif frame in (mav_common.MAV_FRAME_GLOBAL, mav_common.MAV_FRAME_GLOBAL_INT):
                alt = z - self.geo.alt0_m
            else:
                return MAV_RESULT_DENIED
            self._unfreeze_keep()
            t.alt[i] = alt
            return MAV_RESULT_ACCEPTED
        # heading
        if not 0.0 <= p[1] < 360.0 or int(p[0]) not in (0, 1):
            return MAV_RESULT_DENIED
        self._unfreeze_keep()
        t.kind[i] = Kind.HEADING
        t.heading[i] = compass_to_enu(p[1])
        return MAV_RESULT_ACCEPTED

    def _unfreeze_keep(self) -> None:
        """Release a frozen start: continue from the start state (straight on, then as told)."""
        if self.frozen:
            self._unfreeze()
            t, i = self.table, self.i
            t.kind[i] = Kind.HEADING
            t.heading[i] = self.psi
            t.speed[i] = self.v
            t.alt[i] = self.alt

    def update(self, now: float) -> None:
        if self.mode == "TAKEOFF" and not self.on_ground and self.takeoff_done():
            self.change_mode(12, "takeoff complete")
        p = self.params
        if (
            p["FS_GCS_ENABL"] >= 1
            and self.gcs_seen
            and not self.gcs_failsafe
            and now - self.last_gcs_hb > p["FS_LONG_TIMEOUT"]
        ):
            self.gcs_failsafe = True
            act = int(p["FS_LONG_ACTN"])
            self._emit("failsafe", f"GCS failsafe: FS_LONG_ACTN={act}")
            if self.on_ground:
                return
            if act == 1 or (act == 0 and self.mode not in ("GUIDED", "AUTO", "LOITER", "CIRCLE")):
                self.change_mode(11, "GCS failsafe")
            elif act in (2, 3):
                self.change_mode(12, "GCS failsafe")
