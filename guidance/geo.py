"""Geodesy at mission scale: lat/lon <-> local ENU metres, heading and frame conventions,
MAVLink's scaled integers. Pure numpy, vectorised, no I/O.

Conventions: ENU is x east, y north, z up, metres; the core's heading `psi` is radians
counter-clockwise from east (paper eq. 12). Compass headings are degrees clockwise from north.
MAVLink carries lat/lon as degE7, altitudes in mm, headings in cdeg, velocities in cm/s, in NED.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

# WGS84 (NIMA TR8350.2)
WGS84_A_M = 6378137.0
WGS84_F = 1.0 / 298.257223563
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)

# Beyond this the equirectangular map degenerates (cos(lat) -> 0); no mission flies there.
MAX_ORIGIN_LAT_DEG = 85.0

__all__ = [
    "LocalFrame",
    "cdeg_to_deg",
    "cm_s_to_m_s",
    "compass_deg_to_enu_rad",
    "deg_to_cdeg",
    "deg_to_e7",
    "e7_to_deg",
    "enu_rad_to_compass_deg",
    "enu_to_ned",
    "m_s_to_cm_s",
    "m_to_mm",
    "mm_to_m",
    "ned_to_enu",
    "wrap_pi",
]


def _finite(name: str, value: ArrayLike) -> FloatArray:
    a = np.asarray(value, dtype=np.float64)
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return a


def wrap_pi(angle_rad: ArrayLike) -> FloatArray:
    """Map angles to (-pi, pi]."""
    a = _finite("angle_rad", angle_rad)
    return np.asarray(np.pi - np.mod(np.pi - a, 2.0 * np.pi), dtype=np.float64)


def _wrap_180(deg: FloatArray) -> FloatArray:
    """Map degrees to [-180, 180)."""
    w = np.mod(deg + 180.0, 360.0) - 180.0
    return np.asarray(np.where(w >= 180.0, -180.0, w), dtype=np.float64)


def wgs84_radii_m(lat_deg: float, alt_m: float = 0.0) -> tuple[float, float]:
    """(metres per radian of latitude, metres per radian of longitude) at lat_deg, alt_m:
    the WGS84 meridional radius M + h and (prime-vertical radius N + h) cos(lat)."""
    s = math.sin(math.radians(lat_deg))
    w = math.sqrt(1.0 - WGS84_E2 * s * s)
    n = WGS84_A_M / w
    m = WGS84_A_M * (1.0 - WGS84_E2) / (w * w * w)
    return m + alt_m, (n + alt_m) * math.cos(math.radians(lat_deg))


@dataclass(frozen=True, slots=True)
class LocalFrame:
    """A local ENU frame at a mission origin, by an equirectangular map with WGS84 radii.

    x = (lon - lon0) * (N0 + h0) cos(lat0),  y = (lat - lat0) * (M0 + h0), with M0, N0 the WGS84
    meridional and prime-vertical radii at lat0 and h0 the origin's altitude. Both directions
    are closed-form, so to_geodetic(to_enu(p)) == p to float precision.

    Error bound against the exact tangent-plane ENU (WGS84 -> ECEF -> ENU at the origin),
    horizontal, for points at the origin's altitude within d metres of the origin and
    |lat0| <= 85 deg:  |err| <= d^2 (0.65 |tan lat0| + 0.01) / 6.3e6 m. The error is the
    second-order curvature the flat map leaves out (meridian convergence x*y*tan(lat0)/R, the
    tangent plane's x^2 tan(lat0)/(2R)); measured, it is 0.58 d^2 |tan lat0| / R.
    At lat0 = 47.4 deg the bound is 0.3 mm at 50 m, 0.26 m at 1.5 km, 2.8 m at 5 km; the
    paper's missions span tens of metres, far below MAVLink's 1e-7 deg (~1 cm) quantisation.
    tests/geo/test_geo.py checks the bound against an ECEF computation out to 5 km.
    """

    lat_deg: float
    lon_deg: float
    alt_m: float = 0.0
    # None: WGS84 radii at the origin (the default, with the bound above). A number: a sphere
    # of that radius and no altitude term, e.g. 6371000.0 = PX4's R_earth, the map that
    # vehicle_sim uses; its scale then differs from WGS84's by up to ~0.3 % (east, mid
    # latitudes), on top of the bound above.
    radius_m: float | None = None

    def __post_init__(self) -> None:
        if self.radius_m is not None and not (
            isinstance(self.radius_m, int | float)
            and math.isfinite(self.radius_m)
            and self.radius_m > 0
        ):
            raise ValueError(
                f"LocalFrame radius_m must be a positive number, got {self.radius_m!r}"
            )
        for name in ("lat_deg", "lon_deg", "alt_m"):
            v = getattr(self, name)
            if not isinstance(v, int | float) or not math.isfinite(v):
                raise ValueError(f"LocalFrame origin {name} must be a finite number, got {v!r}")
        if abs(self.lat_deg) > MAX_ORIGIN_LAT_DEG:
            raise ValueError(
                f"LocalFrame origin lat_deg must be within +-{MAX_ORIGIN_LAT_DEG}, "
                f"got {self.lat_deg}"
            )
        if not -180.0 <= self.lon_deg <= 180.0:
            raise ValueError(f"LocalFrame origin lon_deg must be within +-180, got {self.lon_deg}")

    @property
    def _radii_m(self) -> tuple[float, float]:
        """(metres per radian of latitude, metres per radian of longitude) at the origin."""
        if self.radius_m is not None:
            return self.radius_m, self.radius_m * math.cos(math.radians(self.lat_deg))
        return wgs84_radii_m(self.lat_deg, self.alt_m)

    def to_enu(self, lat_deg: ArrayLike, lon_deg: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """(lat, lon) degrees -> (x east, y north) metres; broadcasts like numpy."""
        lat = _finite("lat_deg", lat_deg)
        lon = _finite("lon_deg", lon_deg)
        if np.any(np.abs(lat) > 90.0):
            raise ValueError(f"lat_deg must be within +-90, got {lat_deg!r}")
        m_lat, m_lon = self._radii_m
        x = np.radians(_wrap_180(lon - self.lon_deg)) * m_lon
        y = np.radians(lat - self.lat_deg) * m_lat
        return np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)

    def to_geodetic(self, x_m: ArrayLike, y_m: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """(x east, y north) metres -> (lat, lon) degrees, lon in [-180, 180)."""
        x = _finite("x_m", x_m)
        y = _finite("y_m", y_m)
        m_lat, m_lon = self._radii_m
        lat = self.lat_deg + np.degrees(y / m_lat)
        if np.any(np.abs(lat) > 90.0):
            raise ValueError(f"y_m {y_m!r} lies beyond a pole of this frame")
        lon = _wrap_180(self.lon_deg + np.degrees(x / m_lon))
        return np.asarray(lat, dtype=np.float64), lon

    def alt_to_up(self, alt_m: ArrayLike) -> FloatArray:
        """Altitude (AMSL, same datum as the origin) -> z up above the origin, metres."""
        return _finite("alt_m", alt_m) - self.alt_m

    def up_to_alt(self, z_m: ArrayLike) -> FloatArray:
        """z up above the origin -> altitude (AMSL), metres."""
        return _finite("z_m", z_m) + self.alt_m


def geodetic_to_ecef(
    lat_deg: ArrayLike, lon_deg: ArrayLike, alt_m: ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Exact WGS84 geodetic -> ECEF metres (the reference the approximation is tested against)."""
    lat = np.radians(_finite("lat_deg", lat_deg))
    lon = np.radians(_finite("lon_deg", lon_deg))
    h = _finite("alt_m", alt_m)
    n = WGS84_A_M / np.sqrt(1.0 - WGS84_E2 * np.sin(lat) ** 2)
    x = (n + h) * np.cos(lat) * np.cos(lon)
    y = (n + h) * np.cos(lat) * np.sin(lon)
    z = (n * (1.0 - WGS84_E2) + h) * np.sin(lat)
    return x, y, z


def compass_deg_to_enu_rad(heading_deg: ArrayLike) -> FloatArray:
    """Compass degrees (0 north, 90 east, clockwise) -> ENU radians CCW from east in (-pi, pi]."""
    return wrap_pi(np.radians(90.0 - _finite("heading_deg", heading_deg)))


def enu_rad_to_compass_deg(psi_rad: ArrayLike) -> FloatArray:
    """ENU radians CCW from east -> compass degrees in [0, 360)."""
    deg = np.mod(90.0 - np.degrees(_finite("psi_rad", psi_rad)), 360.0)
    # np.mod can return exactly 360.0 for tiny negative inputs
    return np.asarray(np.where(deg >= 360.0, 0.0, deg), dtype=np.float64)


def ned_to_enu(
    n: ArrayLike, e: ArrayLike, d: ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """NED components (positions or velocities) -> ENU (x=e, y=n, z=-d)."""
    return _finite("e", e), _finite("n", n), -_finite("d", d)


def enu_to_ned(
    x: ArrayLike, y: ArrayLike, z: ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """ENU components -> NED (n=y, e=x, d=-z)."""
    return _finite("y", y), _finite("x", x), -_finite("z", z)


# MAVLink scaled integers: converted once, at decode / encode. Scalars give Python numbers,
# arrays give arrays. Encoders round to nearest (not truncate), so a round trip is within
# half a unit.


def _round_int(name: str, value: ArrayLike, scale: float, lo: int, hi: int) -> IntArray:
    a = np.rint(_finite(name, value) * scale)
    if np.any(a < lo) or np.any(a > hi):
        raise ValueError(f"{name} {value!r} does not fit the MAVLink field ({lo}..{hi})")
    return a.astype(np.int64)


_I32 = (-(2**31), 2**31 - 1)
_I16 = (-(2**15), 2**15 - 1)
_U16 = (0, 2**16 - 1)


@overload
def deg_to_e7(deg: float) -> int: ...
@overload
def deg_to_e7(deg: ArrayLike) -> IntArray: ...
def deg_to_e7(deg: ArrayLike) -> int | IntArray:
    """Degrees -> degE7 (int32), as in GLOBAL_POSITION_INT.lat / COMMAND_INT.x."""
    r = _round_int("deg", deg, 1e7, *_I32)
    return int(r) if np.ndim(deg) == 0 else r


@overload
def e7_to_deg(e7: int) -> float: ...
@overload
def e7_to_deg(e7: ArrayLike) -> FloatArray: ...
def e7_to_deg(e7: ArrayLike) -> float | FloatArray:
    """degE7 -> degrees."""
    r = _finite("e7", e7) * 1e-7
    return float(r) if np.ndim(e7) == 0 else r


@overload
def m_to_mm(m: float) -> int: ...
@overload
def m_to_mm(m: ArrayLike) -> IntArray: ...
def m_to_mm(m: ArrayLike) -> int | IntArray:
    """Metres -> millimetres (int32), as in GLOBAL_POSITION_INT.alt."""
    r = _round_int("m", m, 1e3, *_I32)
    return int(r) if np.ndim(m) == 0 else r


@overload
def mm_to_m(mm: int) -> float: ...
@overload
def mm_to_m(mm: ArrayLike) -> FloatArray: ...
def mm_to_m(mm: ArrayLike) -> float | FloatArray:
    """Millimetres -> metres."""
    r = _finite("mm", mm) * 1e-3
    return float(r) if np.ndim(mm) == 0 else r


@overload
def deg_to_cdeg(deg: float) -> int: ...
@overload
def deg_to_cdeg(deg: ArrayLike) -> IntArray: ...
def deg_to_cdeg(deg: ArrayLike) -> int | IntArray:
    """Compass degrees -> cdeg in 0..35999 (uint16, GLOBAL_POSITION_INT.hdg)."""
    r = np.mod(np.rint(_finite("deg", deg) * 100.0), 36000).astype(np.int64)
    return int(r) if np.ndim(deg) == 0 else r


@overload
def cdeg_to_deg(cdeg: int) -> float: ...
@overload
def cdeg_to_deg(cdeg: ArrayLike) -> FloatArray: ...
def cdeg_to_deg(cdeg: ArrayLike) -> float | FloatArray:
    """cdeg -> degrees (the caller handles UINT16_MAX = 'unknown' before calling)."""
    r = _finite("cdeg", cdeg) * 0.01
    return float(r) if np.ndim(cdeg) == 0 else r


@overload
def m_s_to_cm_s(m_s: float) -> int: ...
@overload
def m_s_to_cm_s(m_s: ArrayLike) -> IntArray: ...
def m_s_to_cm_s(m_s: ArrayLike) -> int | IntArray:
    """m/s -> cm/s (int16, GLOBAL_POSITION_INT.vx/vy/vz)."""
    r = _round_int("m_s", m_s, 100.0, *_I16)
    return int(r) if np.ndim(m_s) == 0 else r


@overload
def cm_s_to_m_s(cm_s: int) -> float: ...
@overload
def cm_s_to_m_s(cm_s: ArrayLike) -> FloatArray: ...
def cm_s_to_m_s(cm_s: ArrayLike) -> float | FloatArray:
    """cm/s -> m/s."""
    r = _finite("cm_s", cm_s) * 0.01
    return float(r) if np.ndim(cm_s) == 0 else r
