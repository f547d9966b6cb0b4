"""LTM, eqs 1-7 and Def. 1, against hand-worked values and the per-pair reference."""

from __future__ import annotations

import math

import numpy as np
import pytest
from core_reference import free_angle_ref
from hypothesis import given, settings
from hypothesis import strategies as st

from guidance.core import light_transmission as lt

DELTA, DR_MAX = 0.45, 5.0


def ltm(q, centre, d_lim, heading=None, normalize=True):
    q = np.asarray(q, dtype=float).reshape(-1, 2)
    centre = np.asarray(centre, dtype=float).reshape(-1, 2)
    d_lim = np.asarray(d_lim, dtype=float).reshape(-1)
    heading = np.zeros(q.shape[0]) if heading is None else np.asarray(heading, dtype=float)
    pairs = lt.near_pairs(q, centre, DR_MAX)
    return lt.light_transmission(q, heading, pairs, centre, d_lim, DELTA, DR_MAX, normalize)


def test_single_obstacle_free_angle_is_2pi_minus_tangent_angle() -> None:
    # eq 1: A = 2 pi - 2 asin(d/z); d = d_lim = 1.25, z = 3
    res = ltm([[0.0, 0.0]], [[3.0, 0.0]], [1.25])
    assert res.free_angle[0] == pytest.approx(2 * math.pi - 2 * math.asin(1.25 / 3.0), abs=1e-12)
    assert res.n_detected[0] == 1
    # eq 5 row 1: Delta r = z; D6: P = (A / 2pi) exp(-delta (dr_max - z))
    expected = (1 - math.asin(1.25 / 3.0) / math.pi) * math.exp(-DELTA * (DR_MAX - 3.0))
    assert res.delta_r[0] == pytest.approx(3.0)
    assert res.p[0] == pytest.approx(expected, rel=1e-12)


def test_eq7_as_printed_when_not_normalised() -> None:
    res = ltm([[0.0, 0.0]], [[3.0, 0.0]], [1.25], normalize=False)
    expected = (1 - math.asin(1.25 / 3.0) / math.pi) * math.exp(DELTA * 3.0)
    assert res.p[0] == pytest.approx(expected, rel=1e-12)


def test_two_obstacles_give_the_gap_angle() -> None:
    # obstacles at bearings +-0.9 rad, z = 3, d = 1: the two free sectors are
    # front 1.8 - 2a and back 2pi - 1.8 - 2a; put the UAV so the front gap is the largest
    a = math.asin(1.0 / 3.0)
    b = 2.2
    centre = [[3 * math.cos(b), 3 * math.sin(b)], [3 * math.cos(-b), 3 * math.sin(-b)]]
    res = ltm([[0.0, 0.0]], centre, [1.0, 1.0])
    front = 2 * b - 2 * a
    back = 2 * math.pi - 2 * b - 2 * a
    assert front > back
    assert res.free_angle[0] == pytest.approx(front, abs=1e-12)
    # the sector is bounded by the two obstacles: a != b, start at the lower cone's end
    sec = res.sector
    assert {int(sec.a[0]), int(sec.b[0])} == {0, 1}
    # Delta r: the heading ray (east, psi = 0) misses the segment between the centres
    # (it lies behind, at x = 3 cos 2.2 < 0), so D9's perpendicular foot is used: |x|
    assert res.delta_r[0] == pytest.approx(abs(3 * math.cos(b)), abs=1e-12)


def test_delta_r_uses_the_heading_ray_when_it_meets_the_segment() -> None:
    # obstacles at (4, 2) and (4, -2); heading 0.3 rad meets x = 4 at y = 4 tan 0.3 (< 2)
    res = ltm([[0.0, 0.0]], [[4.0, 2.0], [4.0, -2.0]], [0.6, 0.6], heading=[0.3])
    assert res.n_detected[0] == 2
    assert res.delta_r[0] == pytest.approx(4.0 / math.cos(0.3), abs=1e-12)


def test_overlapping_cones_merge() -> None:
    # two touching obstacles seen from afar form one cluster: A = 2pi - union width
    centre = [[4.0, 0.3], [4.0, -0.3]]
    res = ltm([[0.0, 0.0]], centre, [1.0, 1.0])
    z = math.hypot(4.0, 0.3)
    half = math.asin(1.0 / z) + math.atan2(0.3, 4.0)
    assert res.free_angle[0] == pytest.approx(2 * math.pi - 2 * half, abs=1e-12)


def test_no_obstacle_gives_p_one() -> None:
    res = ltm([[0.0, 0.0], [1.0, 1.0]], np.zeros((0, 2)), [])
    assert np.all(res.p == 1.0)
    assert np.all(res.free_angle == 2 * math.pi)
    # an obstacle beyond dr_max is not detected (eq 6)
    res = ltm([[0.0, 0.0]], [[DR_MAX + 0.5, 0.0]], [1.0])
    assert res.n_detected[0] == 0 and res.p[0] == 1.0


def test_enclosing_ring_gives_p_zero() -> None:
    k = np.arange(12)
    centre = np.stack((3 * np.cos(2 * np.pi * k / 12), 3 * np.sin(2 * np.pi * k / 12)), axis=1)
    res = ltm([[0.0, 0.0]], centre, np.full(12, 1.25))
    assert not res.collided[0]
    assert res.free_angle[0] == 0.0
    assert res.p[0] == 0.0


def test_definition_1_collision_gives_p_zero_without_nan() -> None:
    # inside a limit circle, and exactly on an obstacle centre (z = 0)
    res = ltm([[0.5, 0.0], [3.0, 0.0]], [[0.0, 0.0], [3.0, 0.0]], [1.25, 1.25])
    assert np.all(res.collided)
    assert np.all(res.p == 0.0)
    assert np.all(np.isfinite(res.free_angle)) and np.all(np.isfinite(res.delta_r))


def test_filter_applies_zero_at_once_and_converges() -> None:
    pf = np.array([0.8, 0.8])
    out = lt.filter_transmission(pf, np.array([0.0, 0.4]), 0.05, 0.2)
    assert out[0] == 0.0
    assert out[1] == pytest.approx(0.8 + 0.25 * (0.4 - 0.8))
    with pytest.raises(ValueError, match="dt"):
        lt.filter_transmission(pf, pf, -1.0, 0.2)


def test_weights_eqs_8_to_10() -> None:
    kp = np.array([[0.3, 0.5, 0.1], [0.3, 0.5, 0.1]])
    w1, w2, w3 = lt.ltm_weights(np.array([1.0, 0.0]), kp, 0.05, 20.0)
    assert w1.tolist() == pytest.approx([1.3, 1.0])
    assert w2.tolist() == pytest.approx([1.5, 11.0])  # 1 + 0.5 / max(0, 0.05)
    assert w3.tolist() == pytest.approx([1.1, 3.0])


@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        st.tuples(st.floats(-5, 5), st.floats(-5, 5), st.floats(0.2, 1.5)),
        min_size=0,
        max_size=7,
    ),
    st.floats(-3, 3),
)
def test_vectorised_free_angle_equals_reference(obstacles, heading) -> None:
    # (an obstacle within 1e-9 m of the detection range's edge may fall either side of it by
    # rounding: hypot here, squared distances in the core; either answer is right there)
    obs = [
        (x, y, d)
        for x, y, d in obstacles
        if math.hypot(x, y) > d + 1e-3 and abs(math.hypot(x, y) - DR_MAX) > 1e-9
    ]
    centre = np.array([(x, y) for x, y, _ in obs]).reshape(-1, 2)
    d_lim = np.array([d for _, _, d in obs])
    res = ltm([[0.0, 0.0]], centre, d_lim, heading=[heading])
    seen = [(x, y, d) for x, y, d in obs if math.hypot(x, y) <= DR_MAX]
    assert res.free_angle[0] == pytest.approx(free_angle_ref((0.0, 0.0), seen), abs=1e-9)
    assert 0.0 <= res.p[0] <= 1.0


def test_many_aircraft_at_once_equal_one_at_a_time() -> None:
    rng = np.random.default_rng(3)
    q = rng.uniform(-10, 10, size=(40, 2))
    centre = rng.uniform(-10, 10, size=(25, 2))
    d_lim = rng.uniform(0.3, 1.5, size=25)
    heading = rng.uniform(-math.pi, math.pi, size=40)
    together = ltm(q, centre, d_lim, heading)
    for i in range(40):
        alone = ltm(q[i : i + 1], centre, d_lim, heading[i : i + 1])
        assert together.free_angle[i] == pytest.approx(alone.free_angle[0], abs=1e-12)
        assert together.p[i] == pytest.approx(alone.p[0], abs=1e-12)


def test_kd_tree_and_dense_pairs_agree() -> None:
    rng = np.random.default_rng(4)
    q = rng.uniform(0, 100, size=(300, 2))
    centre = rng.uniform(0, 100, size=(200, 2))
    big = lt.near_pairs(q, centre, 5.0)  # 60000 pairs: k-d tree path
    assert q.shape[0] * centre.shape[0] > lt.DENSE_PAIR_LIMIT
    z = np.sqrt(((q[:, None, :] - centre[None]) ** 2).sum(-1))
    ii, oo = np.nonzero(z <= 5.0)
    assert big.i.tolist() == ii.tolist() and big.o.tolist() == oo.tolist()
    assert np.allclose(big.z, z[ii, oo])


def test_bad_input_raises() -> None:
    with pytest.raises(ValueError, match="shape"):
        lt.near_pairs(np.zeros((3, 3)), np.zeros((1, 2)), 5.0)
    with pytest.raises(ValueError, match="finite"):
        lt.near_pairs(np.array([[np.nan, 0.0]]), np.zeros((1, 2)), 5.0)
