import numpy as np

from fact.features.covisibility import (
    HullView,
    covisibility_scores,
    hidden_point_removal,
    pair_covisibility,
    spherical_flip,
)
from fact.features.reference import reference_covisibility


def grid_face(axis, value, n=25, lo=-1.0, hi=1.0):
    u, v = np.meshgrid(np.linspace(lo, hi, n), np.linspace(lo, hi, n))
    pts = np.empty((u.size, 3))
    others = [i for i in range(3) if i != axis]
    pts[:, axis], pts[:, others[0]], pts[:, others[1]] = value, u.ravel(), v.ravel()
    return pts


def cube_surface(n=25):
    faces = [grid_face(ax, s, n) for ax in range(3) for s in (-1.0, 1.0)]
    labels = np.repeat(np.arange(6), n * n)  # 0: -x, 1: +x, 2: -y, 3: +y, 4: -z, 5: +z
    pts = np.vstack(faces)
    interior = (np.abs(pts) < 0.95).sum(1) == 2  # off the cube's edges
    return pts, labels, interior


def test_spherical_flip_radius_and_direction():
    pts = np.array([[2.0, 0, 0], [0, 0, -4.0]])
    c = np.array([1.0, 0.0, 0.0])
    f = spherical_flip(pts, c, exponent=1.0)
    R = 10.0 * np.sqrt(17.0)  # 10**exponent times the largest distance to c, |(-1, 0, -4)|
    np.testing.assert_allclose(np.linalg.norm(f, axis=1), 2 * R - np.array([1.0, np.sqrt(17.0)]))
    np.testing.assert_allclose(f[0] / np.linalg.norm(f[0]), [1, 0, 0])


def test_hpr_on_a_cube_keeps_the_near_face_and_drops_the_far_one():
    pts, labels, interior = cube_surface(41)  # HPR needs the occluder sampled densely enough
    view = hidden_point_removal(pts, np.array([6.0, 0.3, 0.2]))
    seen = np.zeros(len(pts), bool)
    seen[view.visible] = True
    near, far = interior & (labels == 1), interior & (labels == 0)
    assert seen[near].mean() > 0.95
    assert seen[far].mean() < 0.02
    for side in (2, 3, 4, 5):  # side faces are edge-on: hidden behind the near face's rim
        assert seen[interior & (labels == side)].mean() < 0.1


def test_hull_edges_join_visible_points_only():
    pts, _, _ = cube_surface(15)
    view = hidden_point_removal(pts, np.array([0.5, 6.0, -0.4]))
    assert np.isin(view.edges, view.visible).all()
    assert (view.edges[:, 0] < view.edges[:, 1]).all() and len(np.unique(view.edges, axis=0)) == len(view.edges)


def test_score_by_hand():
    # Right angles at the viewpoint: triangle (c, p0, p1) has angles atan(2) at p0 and atan(1/2) at p1.
    pts = np.array([[1.0, 0, 0], [0, 2.0, 0], [0, 0, 3.0]])
    view = HullView(np.arange(3), np.array([[0, 1], [1, 2]]))
    nu = np.array(
        [
            np.arctan(2) - np.arctan(0.5),
            0.5 * ((np.arctan(0.5) - np.arctan(2)) + (np.arctan(1.5) - np.arctan(2 / 3))),
            np.arctan(2 / 3) - np.arctan(1.5),
        ]
    )
    want = (nu - nu.min()) / (nu.max() - nu.min())
    np.testing.assert_allclose(covisibility_scores(pts, np.zeros(3), view), want)


def test_score_is_nan_off_the_hull_and_constant_when_flat():
    pts = np.array([[1.0, 0, 0], [0, 1.0, 0], [5.0, 5.0, 5.0]])
    s = covisibility_scores(pts, np.zeros(3), HullView(np.array([0, 1]), np.array([[0, 1]])))
    assert np.isnan(s[2]) and s[0] == s[1] == 0.5


def test_front_points_score_higher_than_back_points():
    # A step seen from the origin: a near half-wall at x=4 (y<0) next to a far one at x=7 (y>0).
    # Near points at the step have far neighbours (in front of them): high scores; far points
    # next to the step sit behind near ones: low scores.
    near = grid_face(0, 4.0, 41, -2.0, 2.0)
    near = near[near[:, 1] < 0]
    far = grid_face(0, 7.0, 41, -2.0, 2.0)
    far = far[far[:, 1] >= 0.05]
    pts = np.vstack([near, far])
    view = hidden_point_removal(pts, np.zeros(3))
    s = covisibility_scores(pts, np.zeros(3), view)
    is_near = np.r_[np.ones(len(near), bool), np.zeros(len(far), bool)]
    step = np.abs(pts[:, 1]) < 0.2
    front, back = s[is_near & step], s[~is_near & step]
    assert np.isfinite(front).all() and np.isfinite(back).all()
    assert front.mean() > back.mean() + 0.2


def two_walls(n=61):
    a = grid_face(0, 5.0, n, -3.0, 3.0)  # a wall between the sensors
    b = grid_face(0, 8.0, n // 3, -3.0, 3.0)  # a wall behind sensor 1, sampled more sparsely
    return a, b


def test_pair_covisibility_removes_what_the_other_sensor_cannot_see():
    a, b = two_walls()
    c0, c1 = np.zeros(3), np.array([6.5, 0.0, 0.0])
    p0 = a  # sensor 0 sees the near side of wall a
    p1 = np.vstack([a, b])  # sensor 1, between the walls, sees a from behind and b
    vis = pair_covisibility(p0, p1, c0, c1)
    inner = lambda p: (np.abs(p[:, 1:]) < 2.5).all(1)  # noqa: E731
    assert vis.mask0[inner(p0)].mean() > 0.95
    on_b = np.r_[np.zeros(len(a), bool), np.ones(len(b), bool)]
    assert vis.mask1[~on_b & inner(p1)].mean() > 0.95
    assert vis.mask1[on_b & inner(p1)].mean() < 0.05  # wall b is hidden from sensor 0 by wall a
    assert np.isfinite(vis.score0[vis.mask0]).all() and np.isfinite(vis.score1[vis.mask1]).all()
    assert np.nanmin(vis.score1) == 0.0 and np.nanmax(vis.score1) == 1.0


def test_matches_the_open3d_reference():
    rng = np.random.default_rng(0)
    a, b = two_walls(30)
    p0 = np.vstack([a, b]) + rng.normal(0, 0.01, (len(a) + len(b), 3))
    p1 = np.vstack([a, b]) + rng.normal(0, 0.01, (len(a) + len(b), 3))
    c0, c1 = np.zeros(3), np.array([2.0, 1.0, 0.5])
    fast, ref = pair_covisibility(p0, p1, c0, c1), reference_covisibility(p0, p1, c0, c1)
    np.testing.assert_array_equal(fast.mask0, ref.mask0)
    np.testing.assert_array_equal(fast.mask1, ref.mask1)
    np.testing.assert_allclose(fast.score0, ref.score0, atol=1e-9)
    np.testing.assert_allclose(fast.score1, ref.score1, atol=1e-9)


def test_own_sensor_runs_are_rigid_invariant_and_cached():
    from fact.features.covisibility import _own_views, own_view
    from fact.geometry import from_xyz_rpy, transform_points

    rng = np.random.default_rng(4)
    a, b = two_walls()
    p1_own = np.vstack([a, b]) + rng.normal(scale=0.01, size=(len(a) + len(b), 3))
    T = from_xyz_rpy(3.0, -1.0, 0.2, 0.01, -0.02, 0.7)
    p0, p1, c1 = a + [0.0, 0.5, 0.0], transform_points(T, p1_own), T[:3, 3]
    plain = pair_covisibility(p0, p1, np.zeros(3), c1)
    _own_views.clear()
    cached = pair_covisibility(p0, p1, np.zeros(3), c1, p1_own=p1_own)
    assert len(_own_views._items) == 2  # both own-sensor runs stored
    assert np.array_equal(plain.mask0, cached.mask0) and np.array_equal(plain.mask1, cached.mask1)
    np.testing.assert_allclose(plain.score1, cached.score1, equal_nan=True)
    again = pair_covisibility(p0, p1, np.zeros(3), c1, p1_own=p1_own)
    assert len(_own_views._items) == 2 and np.array_equal(again.mask1, cached.mask1)
    assert own_view(p1_own, np.zeros(3)) is own_view(p1_own.copy(), np.zeros(3))  # keyed by content: reused


def _own_view_in_child(points):
    from fact.features.covisibility import own_view

    own_view(points, np.zeros(3))


def test_own_view_works_in_a_child_forked_while_the_cache_lock_is_held():
    # the viewer forks feature workers while a re-scoring thread may be inside own_view
    import multiprocessing as mp

    import fact.features.covisibility as cov

    a, b = two_walls()
    with cov._own_views._lock:
        child = mp.get_context("fork").Process(target=_own_view_in_child, args=(np.vstack([a, b]),))
        child.start()
        child.join(timeout=30)
    if child.is_alive():
        child.kill()
    assert child.exitcode == 0
