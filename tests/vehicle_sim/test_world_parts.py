"""Pure parts: contact checker vs the reference, range sensor, mission file errors, faults."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vehicle_sim.collisions import ContactChecker
from vehicle_sim.faults import FaultInjector, LinkFaults
from vehicle_sim.mission_file import SimConfigError, load_sim_mission, parse_sim_url
from vehicle_sim.sensors import SECTORS, encode_cm, ray_distances
from vehicle_sim.server import SimServer
from vehicle_sim.world import ObstacleField, contacts


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 150), st.integers(0, 6), st.integers(0, 2**31 - 1))
def test_contact_checker_equals_world_contacts(n: int, m: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    q = rng.uniform(-5, 5, (n, 2))
    obs = ObstacleField(rng.uniform(-5, 5, (m, 2)), rng.uniform(0.2, 1.5, m))
    ref = contacts(q, obs, 0.4)
    got = ContactChecker(n, obs, 0.4)(q)
    assert np.array_equal(got.aircraft, ref.aircraft)
    assert np.array_equal(got.obstacle, ref.obstacle)


def test_range_sensor_sees_a_disc_ahead_and_nothing_behind() -> None:
    centre = np.array([[0.0, 3.0]])  # 3 m north
    radius = np.array([1.0])
    psi_north = np.pi / 2
    d = ray_distances(np.zeros(2), psi_north, centre, radius, 5.0)
    assert d.shape == (SECTORS,)
    assert d[0] == pytest.approx(2.0)  # straight ahead: 3 - 1
    assert np.isinf(d[36])  # behind
    cm = encode_cm(d, 5.0)
    assert cm[0] == 200 and cm[36] == 501  # max_distance + 1 means 'nothing seen'
    # sector 18 is 90 deg clockwise of the nose (east when flying north): nothing there
    assert cm[18] == 501
    # inside an obstacle every sector reads 0 ('practically touching')
    inside = ray_distances(np.array([0.0, 3.0]), psi_north, centre, radius, 5.0)
    assert np.all(inside == 0.0)


def test_fault_injector_is_seeded_and_counts() -> None:
    a, b = FaultInjector(7), FaultInjector(7)
    a.faults = b.faults = LinkFaults(loss=0.25, duplicate=0.1, jitter_s=0.01, latency_s=0.02)
    pa = [a.plan() for _ in range(2000)]
    pb = [b.plan() for _ in range(2000)]
    assert pa == pb
    assert abs(a.stats.dropped / 2000 - 0.25) < 0.04
    assert all(0.01 <= d <= 0.03 for p in pa for d in p)
    with pytest.raises(ValueError, match="loss"):
        LinkFaults(loss=1.5)


def test_urls_follow_the_convention() -> None:
    u = parse_sim_url("udpin://0.0.0.0:14540")
    assert (u.direction, u.host, u.port) == ("sim_sends", "127.0.0.1", 14540)
    assert parse_sim_url("udpout:127.0.0.1:14550").direction == "sim_listens"
    with pytest.raises(SimConfigError, match="UDP URL"):
        parse_sim_url("tcp://127.0.0.1:5760")


def test_reference_mission_reads(tmp_path: Path) -> None:
    m = load_sim_mission("missions/paper-fig8-obstacles.yaml")
    assert [a.system_id for a in m.aircraft] == [1, 2, 3, 4, 5]
    assert m.sim.start["uav5"].heading_deg == 45.0
    assert len(m.all_obstacles()) == 3


def test_the_airframe_flies_the_mission_s_autopilot_response(tmp_path: Path) -> None:
    # limits.heading_tau_s / speed_tau_s: the simulated autopilot's heading and speed holds
    # (the same keys the guidance service models them by); default the bundled airframe's
    text = Path("missions/paper-fig8-obstacles.yaml").read_text()
    p = tmp_path / "slow.yaml"
    p.write_text(
        text.replace(
            "a_t_max_m_s2: 5.0", "a_t_max_m_s2: 5.0\n  heading_tau_s: 0.3\n  speed_tau_s: 0.4"
        )
    )
    af = SimServer(load_sim_mission(p)).limits  # what its world steps the aircraft with
    assert (af.tau_heading_s, af.tau_speed_s) == (0.3, 0.4)
    base = SimServer(load_sim_mission("missions/paper-fig8-obstacles.yaml")).limits
    assert (base.tau_heading_s, base.tau_speed_s) == (0.05, 0.05)


@pytest.mark.parametrize(
    ("edit", "field"),
    [
        (lambda t: t.replace("system_id: 2,", "system_id: 1,"), "aircraft[1].system_id"),
        (
            lambda t: t.replace('url: "udpin://127.0.0.1:14541"', 'url: "tcp://x:1"'),
            "aircraft[1].url",
        ),
        (lambda t: t.replace("radius: 1.2}", "radius: -1}"), "obstacles[2].radius"),
        (
            lambda t: t.replace("a_t_max_m_s2: 5.0", "a_t_max_m_s2: 5.0\n  heading_tau_s: 0"),
            "limits.heading_tau_s",
        ),
        (lambda t: t.replace("physics_dt_s: 0.01", "physics_dt_s: fast"), "sim.physics_dt_s"),
        (lambda t: t.replace("    uav5: {x: 0.0", "    uav9: {x: 0.0"), "sim.start.uav9"),
        (lambda t: t.replace("autopilot: px4}", "autopilot: inav}", 1), "aircraft[0].autopilot"),
        (lambda t: t + "\n  bad: [\n", ""),
    ],
)
def test_bad_mission_names_file_and_field(tmp_path: Path, edit, field: str) -> None:  # type: ignore[no-untyped-def]
    text = Path("missions/paper-fig8-obstacles.yaml").read_text()
    p = tmp_path / "bad.yaml"
    p.write_text(edit(text))
    with pytest.raises(SimConfigError) as ei:
        load_sim_mission(p)
    assert str(p) in str(ei.value)
    assert field in str(ei.value)


async def test_position_noise_perturbs_reported_not_true_position() -> None:
    import asyncio

    from pymavlink.dialects.v20 import common as c

    from tests.vehicle_sim.conftest import Gcs, free_udp_port
    from vehicle_sim.mission_file import parse_sim_mission
    from vehicle_sim.server import SimServer

    port = free_udp_port()
    data = {
        "origin": {"lat_deg": 0.0, "lon_deg": 0.0},
        "aircraft": [{"id": "a", "system_id": 1, "url": f"udpin://127.0.0.1:{port}"}],
        "sim": {"position_noise_m": 0.5},
    }
    gcs = Gcs(c)
    tr, _ = await asyncio.get_running_loop().create_datagram_endpoint(
        lambda: gcs, local_addr=("127.0.0.1", port)
    )
    async with SimServer(parse_sim_mission(data, "t"), speed=5.0) as sim:
        xs = []
        for _ in range(40):
            m = await gcs.wait("LOCAL_POSITION_NED")
            xs.append(m.y)  # east; the aircraft is frozen at x = 0
        assert 0.3 < float(np.std(xs)) < 0.8
        assert sim.truth().q[0, 0] == 0.0
    tr.close()
