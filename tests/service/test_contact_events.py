"""NEAR_MISS / COLLISION events from the control tick: one event per approach (hysteresis),
and the endpoint grouping of aircraft by connection URL value, not by its spelling."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from guidance.events import EventKind, Phase
from guidance.mavlink.urls import ConnectionUrl
from guidance.mission import load_mission
from guidance.service import FormationService, ServiceConfig, ServiceError, Slot

ROOT = Path(__file__).resolve().parents[2]


def service(margin: float = 0.25) -> FormationService:
    mission = load_mission(ROOT / "missions/paper-fig8-obstacles.yaml")
    cfg = ServiceConfig.from_mission(mission, near_miss_margin_m=margin)
    svc = FormationService(cfg)
    svc.slots = [Slot(k, a, proxy=None, phase=Phase.FORMATION) for k, a in enumerate(cfg.aircraft)]  # type: ignore[arg-type]
    return svc


def far_apart(svc: FormationService) -> np.ndarray:
    return np.array([[-20.0 - 5.0 * k, -20.0] for k in range(svc.n)])


def kinds(svc: FormationService) -> list[tuple[EventKind, str | None, str]]:
    return [
        (e.kind, e.aircraft, e.detail)
        for e in svc._events
        if e.kind in (EventKind.NEAR_MISS, EventKind.COLLISION)
    ]


def test_one_near_miss_per_approach_despite_jitter_at_the_threshold() -> None:
    svc = service(margin=0.25)
    ok = np.ones(svc.n, dtype=bool)
    o1 = np.array([4.5, 5.2])  # obstacle o1, radius 1.0
    for clearance in (1.0, 0.5, 0.24, 0.26, 0.23, 0.27, 0.24, 0.28):  # hovering at 0.25 m
        q = far_apart(svc)
        q[0] = o1 + np.array([1.0 + clearance, 0.0])
        svc._contact_events(q, ok)
    ev = kinds(svc)
    assert len(ev) == 1, ev
    assert ev[0][0] is EventKind.NEAR_MISS and ev[0][1] == "uav1" and "o1" in ev[0][2]
    # well away (beyond the hysteresis), then a second approach into contact: a new near miss
    # is not repeated, the collision is its own event
    for clearance in (0.5, 0.2, -0.05, 0.02, -0.01):
        q = far_apart(svc)
        q[0] = o1 + np.array([1.0 + clearance, 0.0])
        svc._contact_events(q, ok)
    ev = kinds(svc)
    assert [k for k, _, _ in ev] == [EventKind.NEAR_MISS, EventKind.NEAR_MISS, EventKind.COLLISION]
    # the records' own contact format ("obstacle K") is not used: metrics count no twice
    assert all(not d.startswith(("obstacle ", "aircraft ")) for _, _, d in ev)


def test_aircraft_pair_collision_under_d_coll_and_lost_aircraft_ignored() -> None:
    svc = service(margin=0.25)
    ok = np.ones(svc.n, dtype=bool)
    d_coll = svc.scenario.params.d_coll_u_m
    q = far_apart(svc)
    q[1] = q[2] + np.array([d_coll - 0.05, 0.0])
    svc._contact_events(q, ok)
    ev = kinds(svc)
    assert [(k, a) for k, a, _ in ev] == [(EventKind.COLLISION, "uav2")] and "uav3" in ev[0][2]
    svc.slots[3].phase = Phase.LOST  # an aircraft the service does not see is not judged
    q[3] = q[4] + np.array([0.01, 0.0])
    svc._contact_events(q, ok)
    assert len(kinds(svc)) == 1


def test_one_endpoint_however_spelled() -> None:
    mission = load_mission(ROOT / "missions/paper-fig8-obstacles.yaml")
    cfg = ServiceConfig.from_mission(mission)
    a, b = cfg.aircraft[0], cfg.aircraft[1]
    same: list[Any] = [
        dataclasses.replace(a, url=ConnectionUrl.parse("udp:127.0.0.1:14540")),
        dataclasses.replace(b, url=ConnectionUrl.parse("udpin://127.0.0.1:14540"), system_id=1),
    ]
    with pytest.raises(ServiceError, match="system id 1"):
        dataclasses.replace(cfg, aircraft=tuple(same))


async def test_aircraft_on_one_endpoint_spelled_two_ways_share_one_socket() -> None:
    import socket

    from guidance.mavlink.errors import LinkError
    from guidance.mavlink.link import MavlinkLink

    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(4)]
    for s in socks:
        s.bind(("127.0.0.1", 0))
    ports = [s.getsockname()[1] for s in socks]
    for s in socks:
        s.close()
    mission = load_mission(ROOT / "missions/paper-fig8-obstacles.yaml")
    cfg = ServiceConfig.from_mission(mission, connect_timeout_s=0.3)
    urls = [f"udp:127.0.0.1:{ports[0]}", f"udpin://127.0.0.1:{ports[0]}"]
    urls += [f"udpin://127.0.0.1:{p}" for p in ports[1:]]
    aircraft = tuple(
        dataclasses.replace(a, url=ConnectionUrl.parse(u))
        for a, u in zip(cfg.aircraft, urls, strict=True)
    )
    opened: list[ConnectionUrl] = []

    def factory(url: ConnectionUrl, **kw: Any) -> MavlinkLink:
        opened.append(url)
        return MavlinkLink.open(url, **kw)

    svc = FormationService(dataclasses.replace(cfg, aircraft=aircraft), link_factory=factory)
    with pytest.raises(LinkError):  # nobody answers: a timeout naming the URL
        await svc.run()
    assert len(opened) == 4 and len(set(opened)) == 4
    assert svc.slots[0].proxy.link is svc.slots[1].proxy.link


def seg_dist(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    ab = b - a
    t = float(np.clip(np.dot(p - a, ab) / max(float(np.dot(ab, ab)), 1e-12), 0.0, 1.0))
    return float(np.hypot(*(a + t * ab - p)))


def test_hand_back_circles_and_the_ways_to_them_keep_clear_of_obstacles() -> None:
    """S1 at the hand-back as flown in a separate-process run (issue 4): station keeping at
    their slots the fleet's mean heading points back south-west, across the obstacles just
    passed. Spread ahead along it, uav4's way to its circle (the autopilot's own 2 m radius)
    crossed o3, and it hit o3. Every circle, and every straight way from an aircraft to its
    circle, must keep clear of every obstacle (m_s, plus r_min for the turn onto it); the
    circles stay 2 r + 2 d_coll apart."""
    svc = service()
    for s in svc.slots:
        s.loiter_radius_m = 2.0  # as the autopilot reported NAV_LOITER_RAD
    q = np.array([[14.3, 16.0], [14.4, 13.0], [11.5, 17.3], [12.0, 12.9], [16.0, 17.0]])
    compass = np.array([239.1, 242.1, 204.0, 231.3, 75.9])
    psi = np.radians(90.0 - compass)
    c = svc.loiter_centres(q, psi, np.ones(5, dtype=bool))
    assert c is not None
    prm = svc.scenario.params
    obs = svc.scenario.obstacles
    r = 2.0
    for i in range(5):
        for k in range(obs.m):
            centre, radius = obs.centre[k], float(obs.radius[k])
            assert np.hypot(*(c[i] - centre)) >= radius + r + prm.m_s_m, (i, k, c[i])
            way = seg_dist(centre, q[i], c[i])
            assert way >= radius + prm.m_s_m + svc.scenario.limits.r_min_m, (i, k, way)
    d = np.hypot(*(c[:, None, :] - c[None, :, :]).transpose(2, 0, 1))
    assert np.all(d[np.triu_indices(5, 1)] >= 2.0 * r + 2.0 * prm.d_coll_u_m)
    # and not trivially far: each flies less than 15 m to its circle
    assert np.all(np.hypot(*(c - q).T) < 15.0)


def test_hand_back_spread_flies_on_along_the_heading_when_that_is_clear() -> None:
    """In open air (no obstacle near) the circles lie ahead along the fleet's heading."""
    svc = service()
    for s in svc.slots:
        s.loiter_radius_m = 2.0
    q = np.array([[28.5, 31.5], [28.5, 28.5], [27.0, 31.5], [27.0, 28.5], [30.0, 30.0]])
    psi = np.full(5, np.radians(45.0))
    c = svc.loiter_centres(q, psi, np.ones(5, dtype=bool))
    assert c is not None
    ahead = (c - q) @ np.array([np.cos(psi[0]), np.sin(psi[0])])
    assert np.all(ahead > 0.0), ahead
