"""Translation constraint of a scan's planes, on constructed scenes with known answers."""

import numpy as np
import pytest

from fact.mapping.degeneracy import WEAK_CONSTRAINT, translation_constraint

RNG = np.random.default_rng(0)


def plane(n, origin, u, v, size_u, size_v):
    a, b = RNG.uniform(-0.5, 0.5, (2, n, 1))
    return np.asarray(origin) + a * size_u * np.asarray(u) + b * size_v * np.asarray(v)


def noisy(p):
    return p + RNG.normal(0, 0.005, p.shape)


def test_corridor_is_unconstrained_along_its_axis():
    x, y, z = np.eye(3)
    pts = np.vstack([plane(4000, [0, 0, -1.5], x, y, 60, 4), plane(4000, [0, 2, 0], x, z, 60, 3),
                     plane(4000, [0, -2, 0], x, z, 60, 3)])  # fmt: skip
    c = translation_constraint(noisy(pts))
    assert c.share < WEAK_CONSTRAINT / 2 and c.weak and abs(c.axis[0]) > 0.99  # the rest: the normals' noise
    assert np.linalg.norm(c.axis) == pytest.approx(1.0)


def test_room_constrains_every_direction():
    x, y, z = np.eye(3)
    walls = [plane(2000, [0, 0, -1.5], x, y, 10, 10)]
    walls += [plane(2000, [s * 5, 0, 0], y, z, 10, 3) for s in (-1, 1)]
    walls += [plane(2000, [0, s * 5, 0], x, z, 10, 3) for s in (-1, 1)]
    c = translation_constraint(noisy(np.vstack(walls)))
    # floor 1/5 of the normals along z, walls 2/5 each along x and y: the smallest share is ~0.2
    assert c.share == pytest.approx(0.2, abs=0.03) and not c.weak and abs(c.axis[2]) > 0.95


def test_too_few_or_too_far_points_constrain_nothing():
    assert translation_constraint(np.zeros((5, 3))).share == 0.0
    far = plane(3000, [100, 0, 0], [0, 1, 0], [0, 0, 1], 20, 20)  # beyond MAX_RANGE_M
    assert translation_constraint(far).weak
