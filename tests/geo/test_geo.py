"""LocalFrame, heading and frame conventions, scaled integers: round trips and an exact oracle."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from guidance import geo
from guidance.geo import LocalFrame, geodetic_to_ecef

ZURICH = LocalFrame(47.397742, 8.545594, 488.0)

lats = st.floats(-85.0, 85.0)
lons = st.floats(-180.0, 180.0)
offsets_m = st.floats(-5000.0, 5000.0)


def enu_exact(frame: LocalFrame, lat: np.ndarray, lon: np.ndarray, alt: np.ndarray):
    """Oracle: WGS84 -> ECEF -> ENU rotation at the origin (exact, textbook)."""
    x, y, z = geodetic_to_ecef(lat, lon, alt)
    x0, y0, z0 = geodetic_to_ecef(frame.lat_deg, frame.lon_deg, frame.alt_m)
    dx, dy, dz = x - x0, y - y0, z - z0
    la, lo = math.radians(frame.lat_deg), math.radians(frame.lon_deg)
    e = -math.sin(lo) * dx + math.cos(lo) * dy
    n = -math.sin(la) * math.cos(lo) * dx - math.sin(la) * math.sin(lo) * dy + math.cos(la) * dz
    return e, n


def test_ecef_oracle_known_point() -> None:
    # equator / prime meridian is at (a, 0, 0); the north pole at (0, 0, b)
    x, y, z = geodetic_to_ecef(0.0, 0.0, 0.0)
    assert (float(x), float(y), float(z)) == pytest.approx((6378137.0, 0.0, 0.0))
    _, _, zp = geodetic_to_ecef(90.0, 0.0, 0.0)
    assert float(zp) == pytest.approx(6356752.314245, abs=1e-3)


def test_one_degree_of_latitude_and_longitude_in_metres() -> None:
    f = LocalFrame(45.0, 0.0, 0.0)
    x, y = f.to_enu(45.01, 0.01)
    # WGS84 at 45 deg: 111,132.95 m per degree of latitude, 78,846.8 m per degree of longitude
    assert float(y) == pytest.approx(1111.3295, rel=1e-4)
    assert float(x) == pytest.approx(788.468, rel=1e-4)


@pytest.mark.parametrize("lat0", [0.0, 20.0, 47.397742, -60.0, 80.0, 85.0])
@pytest.mark.parametrize("d_m", [50.0, 500.0, 1500.0, 5000.0])
def test_error_bound_against_ecef(lat0: float, d_m: float) -> None:
    f = LocalFrame(lat0, 8.5, 488.0)
    rng = np.random.default_rng(1)
    th = rng.uniform(0, 2 * np.pi, 4000)
    r = d_m * np.sqrt(rng.uniform(0, 1, 4000))
    r[:8] = d_m  # the rim, where the bound is tightest
    lat, lon = f.to_geodetic(r * np.cos(th), r * np.sin(th))
    e, n = enu_exact(f, lat, lon, np.full_like(lat, f.alt_m))
    x, y = f.to_enu(lat, lon)
    err = np.hypot(x - e, y - n)
    bound = r**2 * (0.65 * abs(math.tan(math.radians(lat0))) + 0.01) / 6.3e6
    assert np.all(err <= bound + 1e-9)
    if lat0 == 47.397742 and d_m == 50.0:
        assert err.max() < 1e-3  # the docstring's mission-scale figure


@settings(max_examples=300, deadline=None)
@given(lat0=lats, lon0=lons, x=offsets_m, y=offsets_m)
def test_enu_geodetic_round_trip(lat0: float, lon0: float, x: float, y: float) -> None:
    f = LocalFrame(lat0, lon0, 100.0)
    lat, lon = f.to_geodetic(x, y)
    assert -180.0 <= float(lon) < 180.0
    x2, y2 = f.to_enu(lat, lon)
    assert float(x2) == pytest.approx(x, abs=1e-6)
    assert float(y2) == pytest.approx(y, abs=1e-6)


def test_vectorised_matches_scalar_and_keeps_shape() -> None:
    rng = np.random.default_rng(2)
    x = rng.uniform(-100, 100, (3, 4))
    y = rng.uniform(-100, 100, (3, 4))
    lat, lon = ZURICH.to_geodetic(x, y)
    assert lat.shape == (3, 4) and lon.shape == (3, 4)
    for i in range(3):
        for j in range(4):
            la, lo = ZURICH.to_geodetic(float(x[i, j]), float(y[i, j]))
            assert float(la) == lat[i, j] and float(lo) == lon[i, j]
    x2, y2 = ZURICH.to_enu(lat, lon)
    np.testing.assert_allclose(x2, x, atol=1e-8)
    np.testing.assert_allclose(y2, y, atol=1e-8)


def test_antimeridian_is_continuous() -> None:
    f = LocalFrame(-17.0, 179.9995, 0.0)
    x_w, _ = f.to_enu(-17.0, -179.9995)  # 0.001 deg east, across the antimeridian
    assert float(x_w) == pytest.approx(0.001 * 111319.49 * math.cos(math.radians(17.0)), rel=2e-3)
    lat, lon = f.to_geodetic(200.0, 0.0)
    assert float(lon) < -179.99 and float(lat) == pytest.approx(-17.0)


def test_altitude_helpers() -> None:
    assert float(ZURICH.alt_to_up(538.0)) == pytest.approx(50.0)
    assert float(ZURICH.up_to_alt(50.0)) == pytest.approx(538.0)


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        ({"lat_deg": 89.0, "lon_deg": 0.0}, "lat_deg"),
        ({"lat_deg": float("nan"), "lon_deg": 0.0}, "lat_deg"),
        ({"lat_deg": 0.0, "lon_deg": 181.0}, "lon_deg"),
        ({"lat_deg": 0.0, "lon_deg": 0.0, "alt_m": float("inf")}, "alt_m"),
    ],
)
def test_bad_origin_is_a_value_error(kwargs: dict[str, float], needle: str) -> None:
    with pytest.raises(ValueError, match=needle):
        LocalFrame(**kwargs)


def test_non_finite_and_impossible_inputs_raise() -> None:
    with pytest.raises(ValueError, match="lat_deg"):
        ZURICH.to_enu([47.0, float("nan")], [8.0, 8.0])
    with pytest.raises(ValueError, match="lat_deg"):
        ZURICH.to_enu(91.0, 8.0)
    with pytest.raises(ValueError, match="x_m"):
        ZURICH.to_geodetic(float("inf"), 0.0)
    with pytest.raises(ValueError, match="pole"):
        ZURICH.to_geodetic(0.0, 1e7)
    with pytest.raises(ValueError, match="heading_deg"):
        geo.compass_deg_to_enu_rad(float("nan"))


@pytest.mark.parametrize(
    ("compass_deg", "psi_rad"),
    [(0.0, math.pi / 2), (90.0, 0.0), (180.0, -math.pi / 2), (270.0, math.pi), (45.0, math.pi / 4)],
)
def test_compass_enu_known_values(compass_deg: float, psi_rad: float) -> None:
    assert float(geo.compass_deg_to_enu_rad(compass_deg)) == pytest.approx(psi_rad)
    assert float(geo.enu_rad_to_compass_deg(psi_rad)) == pytest.approx(compass_deg)


@given(st.floats(-1e4, 1e4))
def test_compass_round_trip(h: float) -> None:
    psi = geo.compass_deg_to_enu_rad(h)
    assert -math.pi < float(psi) <= math.pi
    back = float(geo.enu_rad_to_compass_deg(psi))
    assert 0.0 <= back < 360.0
    d = (back - h) % 360.0
    assert min(d, 360.0 - d) < 1e-9 * max(1.0, abs(h))


@given(st.floats(-1e3, 1e3), st.floats(-1e3, 1e3), st.floats(-1e3, 1e3))
def test_ned_enu_round_trip(a: float, b: float, c: float) -> None:
    x, y, z = geo.ned_to_enu(a, b, c)
    assert (float(x), float(y), float(z)) == (b, a, -c)  # east, north, up
    n, e, d = geo.enu_to_ned(x, y, z)
    assert (float(n), float(e), float(d)) == (a, b, c)


@given(st.floats(-180.0, 180.0))
def test_e7_round_trip_within_half_unit(deg: float) -> None:
    e7 = geo.deg_to_e7(deg)
    assert isinstance(e7, int)
    assert abs(geo.e7_to_deg(e7) - deg) <= 0.5e-7 + 1e-15


@given(st.integers(-1_800_000_000, 1_800_000_000))
def test_e7_integers_are_exact(e7: int) -> None:
    assert geo.deg_to_e7(geo.e7_to_deg(e7)) == e7


def test_scaled_integer_helpers() -> None:
    assert geo.m_to_mm(488.0005) in (488000, 488001)
    assert geo.m_to_mm(-1.2344) == -1234
    assert geo.mm_to_m(538000) == pytest.approx(538.0)
    assert geo.deg_to_cdeg(359.996) == 0  # wraps into 0..35999
    assert geo.deg_to_cdeg(-90.0) == 27000
    assert geo.cdeg_to_deg(27000) == pytest.approx(270.0)
    assert geo.m_s_to_cm_s(-2.505) in (-250, -251)
    assert geo.cm_s_to_m_s(250) == pytest.approx(2.5)
    arr = geo.deg_to_e7(np.array([47.397742, 8.545594]))
    assert arr.dtype == np.int64 and arr.tolist() == [473977420, 85455940]
    with pytest.raises(ValueError, match="does not fit"):
        geo.deg_to_e7(300.0)
    with pytest.raises(ValueError, match="does not fit"):
        geo.m_s_to_cm_s(400.0)


def test_default_frame_matches_vehicle_sim_map() -> None:
    """The default WGS84 frame reproduces vehicle_sim's AircraftGeo (the simulated GNSS)."""
    from vehicle_sim.autopilot import AircraftGeo

    sim = AircraftGeo(47.397742, 8.545594, 488.0)
    f = LocalFrame(47.397742, 8.545594, 488.0)
    rng = np.random.default_rng(3)
    x, y = rng.uniform(-50, 50, 100), rng.uniform(-50, 50, 100)
    lat_s, lon_s = sim.to_geo(x, y)
    lat_f, lon_f = f.to_geodetic(x, y)
    np.testing.assert_allclose(lat_f, lat_s, rtol=0, atol=1e-12)
    np.testing.assert_allclose(lon_f, lon_s, rtol=0, atol=1e-12)
    # a spherical frame (PX4's R_earth) differs from it by its east scale, ~0.29 % here
    sphere = LocalFrame(47.397742, 8.545594, 488.0, radius_m=6371000.0)
    xs, _ = sphere.to_enu(lat_s, lon_s)
    assert np.max(np.abs(xs - x)) == pytest.approx(0.0029 * np.max(np.abs(x)), rel=0.05)
    with pytest.raises(ValueError, match="radius_m"):
        LocalFrame(0.0, 0.0, radius_m=-1.0)
