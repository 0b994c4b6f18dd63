"""Scan Context place recognition on constructed scenes with known answers: cells, yaw, revisits, aliasing."""

import numpy as np
import pytest

from fact.mapping.place import (
    GROUND_M,
    MAX_RANGE_M,
    RINGS,
    SECTORS,
    place_matches,
    ring_key,
    scan_context,
    shift_distance,
)

SECTOR = 2 * np.pi / SECTORS


def rot(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def pillars(centres: np.ndarray, heights: np.ndarray, n: int = 30) -> np.ndarray:
    """World points: vertical poles from the ground (z = -GROUND_M, the sensor at z = 0) up to their heights."""
    z = np.linspace(0, 1, n)[None, :] * heights[:, None] - GROUND_M
    xy = np.repeat(centres, n, axis=0)
    return np.column_stack([xy, z.ravel()])


def scan_at(world: np.ndarray, x: float, y: float, yaw: float) -> np.ndarray:
    """The world's points within range in the frame of a sensor at (x, y) with heading yaw."""
    local = (world - [x, y, 0.0]) @ rot(yaw)  # R^T p for each row
    return local[np.hypot(local[:, 0], local[:, 1]) < MAX_RANGE_M]


@pytest.fixture(scope="module")
def street():
    """Facades (walls 4-20 m long, 3-15 m high) along both sides of a 300 m street, and poles on it."""
    rng = np.random.default_rng(0)
    walls = []
    for side in (-1, 1):
        x = -60.0
        while x < 360.0:
            length = rng.uniform(4, 20)
            t = np.arange(0, length, 0.25)
            y = side * rng.uniform(8, 20) + rng.uniform(-2, 2) * t / length
            walls.append(
                pillars(np.column_stack([x + t, np.broadcast_to(y, t.shape)]), np.full(len(t), rng.uniform(3, 15)))
            )
            x += length + rng.uniform(2, 10)
    poles = np.column_stack([rng.uniform(-40, 340, 60), rng.choice([-6.0, 6.0], 60)])
    return np.concatenate([*walls, pillars(poles, rng.uniform(3, 8, 60))])


def test_a_point_lands_in_its_ring_and_sector_at_its_height():
    r, az, z = 31.0, np.deg2rad(100.0), 1.5  # ring 10 (3 m rings), sector 16 (6 deg sectors)
    desc = scan_context(np.array([[r * np.cos(az), r * np.sin(az), z], [200.0, 0.0, 5.0]]))
    assert desc.shape == (RINGS, SECTORS) and desc.dtype == np.float32
    assert desc[10, 16] == pytest.approx(z + GROUND_M) and np.count_nonzero(desc) == 1  # the far point is out


def test_the_shift_gives_the_relative_yaw_and_the_ring_key_ignores_it(street):
    a = scan_at(street, 100.0, 0.0, 0.0)
    for yaw in (np.deg2rad(36.0), np.deg2rad(-120.0), np.deg2rad(171.0)):
        b = scan_at(street, 100.0, 0.0, yaw)  # the same place, turned: T_a_b = Rz(yaw)
        da, db = scan_context(a), scan_context(b)
        dist, found = shift_distance(da, db)
        err = (found - yaw + np.pi) % (2 * np.pi) - np.pi
        assert abs(err) <= SECTOR / 2 + 1e-9, (np.degrees(found), np.degrees(yaw))
        assert dist < 0.2  # half a sector off: some points fall into the next sector
        if np.isclose(yaw / SECTOR, round(yaw / SECTOR)):  # a whole number of sectors: exactly the same image
            assert dist == pytest.approx(0.0, abs=1e-6)
            np.testing.assert_allclose(ring_key(da), ring_key(db), rtol=1e-6)
    other = scan_context(scan_at(street, 220.0, 0.0, 0.0))
    assert shift_distance(da, other)[0] > 0.3  # another place


def test_a_drive_out_and_back_matches_each_return_scan_to_its_place_turned_round(street):
    xs = np.arange(0.0, 301.0, 4.0)
    poses = [(x, 0.0, 0.0) for x in xs] + [(x, 1.0, np.pi) for x in xs[::-1]]  # back 1 m to the side
    descs = [scan_context(scan_at(street, *p)) for p in poses]
    travelled = 4.0 * np.arange(len(poses))
    matches = place_matches(descs, travelled, min_index_gap=20)
    back = [m for m in matches if m.j >= len(xs)]
    assert len(back) > 0.8 * len(xs) - 20
    for m in matches:
        assert abs(poses[m.i][0] - poses[m.j][0]) <= 4.0, m  # the same place (within a scan's spacing)
        assert abs(np.cos(m.yaw) + 1.0) < 0.01  # and turned round
        assert m.j - m.i >= 20


def test_a_place_that_looks_alike_all_along_gives_no_match():
    """Identical poles every 10 m: every scan of the row looks like every other, so none is unique."""
    centres = np.array([(x, y) for x in np.arange(-100.0, 400.0, 10.0) for y in (-8.0, 8.0)])
    row = pillars(centres, np.full(len(centres), 6.0))
    poses = [(x, 0.0, 0.0) for x in np.arange(0.0, 300.0, 5.0)]
    descs = [scan_context(scan_at(row, *p)) for p in poses]
    assert place_matches(descs, 5.0 * np.arange(len(poses)), min_index_gap=10) == []
