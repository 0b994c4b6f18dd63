"""The viewer's pure drawing helpers: palette and legend, colormaps, downsampling, edge cylinders."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from fact.features.local import FEATURE_INDEX, N_FEATURES, SINKHORN_EMPTY
from fact.geometry import CLASS_BOUNDS_M, N_CLASSES, from_xyz_rpy
from factviz.draw import (
    CLASS_COLORS,
    FILTERED_COLOR,
    MOVING_COLOR,
    UNSCORED_COLOR,
    batched_wxyz_position,
    class_color,
    colorbar_html,
    colormap,
    covisibility_colours,
    cylinder_mesh,
    edge_instances,
    evidence_values,
    legend_html,
    legend_rows,
    near_pair,
    probability_bars_html,
    scan_colors,
    value_range,
    voxel_downsample,
    world_heights,
    wxyz_position,
)


def test_palette_is_one_colour_per_class_ordered_green_to_red():
    assert CLASS_COLORS.shape == (N_CLASSES, 3) and CLASS_COLORS.dtype == np.uint8
    assert len({tuple(c) for c in CLASS_COLORS}) == N_CLASSES
    assert CLASS_COLORS[0][1] > CLASS_COLORS[0][0]  # I0 green
    assert CLASS_COLORS[-1][0] > 2 * CLASS_COLORS[-1][1]  # I4 red
    red_minus_green = CLASS_COLORS[:, 0].astype(int) - CLASS_COLORS[:, 1].astype(int)
    assert np.all(np.diff(red_minus_green) > 0)  # ordinal: each class redder than the last
    assert np.array_equal(class_color(None), UNSCORED_COLOR) and np.array_equal(class_color(2), CLASS_COLORS[2])


def test_legend_gives_every_class_bound_in_metres():
    rows = legend_rows()
    assert len(rows) == N_CLASSES + 4
    text = legend_html()
    for b in CLASS_BOUNDS_M:
        assert f"{b:.2f}" in text
    assert (
        "I4 [0.50, inf) m" in text
        and "unscored" in text
        and "evidence beyond FACT" in text
        and "insufficient overlap" in text
    )


def test_voxel_downsample_keeps_the_extent_and_one_point_per_voxel():
    rng = np.random.default_rng(0)
    pts = rng.uniform([-40, -30, -2], [40, 30, 8], size=(20000, 3)).astype(np.float32)
    idx = voxel_downsample(pts, 1.0)
    sub = pts[idx]
    assert len(sub) < len(pts) and np.array_equal(idx, np.unique(idx))
    assert np.all(np.abs(sub.min(0) - pts.min(0)) <= 1.0) and np.all(np.abs(sub.max(0) - pts.max(0)) <= 1.0)
    cells = np.floor(sub / 1.0).astype(int)
    assert len(np.unique(cells, axis=0)) == len(sub)
    assert np.array_equal(voxel_downsample(pts, 0.0), np.arange(len(pts)))
    assert len(voxel_downsample(np.zeros((0, 3)), 0.5)) == 0


def test_colormap_clips_and_greys_out_nan():
    c = colormap(np.array([-5.0, 0.0, 0.5, 1.0, 9.0, np.nan]), 0.0, 1.0, "heat")
    assert c.shape == (6, 3) and c.dtype == np.uint8
    assert np.array_equal(c[0], c[1]) and np.array_equal(c[3], c[4])
    assert np.array_equal(c[5], FILTERED_COLOR)
    assert c[3].astype(int).sum() > c[1].astype(int).sum()  # hot end is bright


def test_covisibility_colours_grey_out_dropped_and_filtered_points():
    kept = np.array([1, 2, 4])
    covisible = np.array([True, False, True])
    score = np.array([0.0, np.nan, 1.0])
    c = covisibility_colours(5, kept, covisible, score)
    for i in (0, 2, 3):  # dropped by range (0, 3) or by the co-visibility filter (2)
        assert np.array_equal(c[i], FILTERED_COLOR)
    assert not np.array_equal(c[1], c[4])
    moved = covisibility_colours(5, kept, covisible, score, moving=np.array([False, False, True]))
    assert np.array_equal(moved[4], MOVING_COLOR) and np.array_equal(moved[:4], c[:4])


def test_the_colour_bar_names_the_moving_swatch_only_when_asked():
    plain, moving = colorbar_html(0.0, 1.0, "score"), colorbar_html(0.0, 1.0, "score", moving=True)
    assert "removed by the co-visibility filter" in plain and "moving" not in plain
    assert "left out as moving" in moving and "#{:02x}{:02x}{:02x}".format(*MOVING_COLOR) in moving


def test_evidence_values_from_feature_columns():
    F = np.zeros((4, N_FEATURES), np.float32)
    F[:, FEATURE_INDEX["sinkhorn"]] = [0.1, SINKHORN_EMPTY, 0.3, 0.0]
    F[:, FEATURE_INDEX["entropy_joint"]] = [2.0, 1.0, 0.0, 0.0]
    F[:, FEATURE_INDEX["entropy_own"]] = [1.5, 1.0, 0.5, 0.0]
    sk = evidence_values(F, "sinkhorn")
    assert np.isnan(sk[1]) and np.allclose(sk[[0, 2, 3]], [0.1, 0.3, 0.0])
    assert np.allclose(evidence_values(F, "entropy"), [0.5, 0.0, -0.5, 0.0])
    lo, hi = value_range(sk)
    assert 0.0 <= lo < hi <= 0.3
    assert value_range(np.full(3, np.nan)) == (0.0, 1.0)
    with pytest.raises(ValueError):
        evidence_values(F, "nope")


def test_scan_colours_distinct_and_probability_bars():
    c = scan_colors(12)
    assert c.shape == (12, 3) and len({tuple(x) for x in c}) == 12
    html = probability_bars_html([0.1, 0.2, 0.3, 0.25, 0.15])
    assert html.count("I") >= 5 and "0.30" in html


def test_edge_instances_put_each_cylinder_between_its_endpoints():
    rng = np.random.default_rng(1)
    a = rng.normal(size=(50, 3)) * 20
    b = a + rng.normal(size=(50, 3)) * 5
    b[0] = a[0] + [0, 0, -3.0]  # antiparallel to the cylinder's axis
    b[1] = a[1] + [0, 0, 2.0]  # parallel
    verts, faces = cylinder_mesh(12)
    assert faces.max() < len(verts) and np.isclose(verts[:, 2].min(), -0.5) and np.isclose(verts[:, 2].max(), 0.5)
    wxyz, pos, scale = edge_instances(a, b, 0.2)
    for k in range(len(a)):
        w, x, y, z = wxyz[k]
        R = Rotation.from_quat([x, y, z, w]).as_matrix()
        ends = (R @ (np.array([[0, 0, -0.5], [0, 0, 0.5]]) * scale[k]).T).T + pos[k]
        assert np.allclose(ends[0], a[k], atol=1e-6) and np.allclose(ends[1], b[k], atol=1e-6)
        assert np.allclose(scale[k, :2], 0.2)


def test_pose_conversions_and_world_heights():
    T = from_xyz_rpy(3.0, -2.0, 1.5, 0.1, -0.2, 1.0)
    w, p = wxyz_position(T)
    R = Rotation.from_quat([w[1], w[2], w[3], w[0]]).as_matrix()
    assert np.allclose(R, T[:3, :3]) and np.allclose(p, T[:3, 3])
    ws, ps = batched_wxyz_position(np.stack([T, np.eye(4)]))
    assert np.allclose(ws[0], w) and np.allclose(ws[1], [1, 0, 0, 0]) and np.allclose(ps[0], p)
    pts = np.array([[1.0, 2.0, 3.0]])
    assert np.allclose(world_heights(pts, T), (T[:3, :3] @ pts[0] + T[:3, 3])[2])


def test_overview_is_cached_and_shares_voxels_between_scans(tmp_path):
    from fact.io.scene import Scan
    from factviz.overview import CACHE_DIR, load_overview, share_voxels

    rng = np.random.default_rng(2)
    scans = [Scan(rng.uniform(-10, 10, size=(3000, 3)).astype(np.float32)) for _ in range(3)]
    (tmp_path / "scans").mkdir()
    for i in range(3):
        (tmp_path / "scans" / f"{i:06d}.bin").write_bytes(b"x" * (i + 1))
    ov = load_overview(tmp_path, scans, 1.0)
    assert len(ov) == 3 and all(p.dtype == np.float32 and len(p) < 3000 for p in ov.points)
    assert list((tmp_path / CACHE_DIR).glob("overview_*.npz"))
    again = load_overview(tmp_path, [None] * 3, 1.0)  # from the cache: the scans are not read
    assert all(np.array_equal(a, b) for a, b in zip(ov.points, again.points))
    poses = np.stack([np.eye(4)] * 3)  # three scans on top of each other: each voxel drawn once
    shared = share_voxels(ov, poses)
    assert np.array_equal(shared.points[0], ov.points[0])

    def cells(points):
        return {tuple(c) for c in np.floor(np.concatenate(points) / 1.0).astype(int)}

    kept = np.concatenate(shared.points)
    assert cells(shared.points) == cells(ov.points) and len(cells([kept])) == len(kept)


def _ground(n_scans: int, spacing_m: float, step_m: float = 0.1, half_m: float = 30.0):
    """n_scans overviews of one flat ground patch (a grid at step_m, +-half_m), their sensors spacing_m apart on x."""
    from factviz.overview import Overview

    g = np.arange(-half_m, half_m, step_m, dtype=np.float32)
    xy = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    pts = np.c_[xy, np.zeros(len(xy), np.float32)]
    poses = np.stack([np.eye(4)] * n_scans)
    poses[:, 0, 3] = spacing_m * np.arange(n_scans)
    return Overview([pts.copy() for _ in range(n_scans)], 0.1), poses


def test_a_map_too_big_to_draw_whole_gets_the_voxel_whose_count_fits():
    from factviz.overview import map_level, n_points

    fine, poses = _ground(12, 5.0)  # ground 115 x 60 m: 690,000 occupied 0.1 m cells
    assert map_level(fine, poses, budget=800_000).voxel_m == 0.1  # fits shared: the fine level
    level = map_level(fine, poses, budget=20_000)
    # a plane of 115 x 60 m in 20,000 cells: cells of at least 0.59 m; a margin of two rounds of 20 % at most
    assert 0.59 <= level.voxel_m <= 0.59 * 1.05 * 1.2**2 + 0.1
    assert 0.3 * 20_000 < n_points(level) <= 20_000
    cells = np.floor(np.concatenate([p + T[:3, 3] for p, T in zip(level.points, poses)]) / level.voxel_m)
    assert len(np.unique(cells, axis=0)) == n_points(level)  # one point per world voxel


def test_the_fine_scans_are_those_nearest_the_focus_within_the_budget():
    from factviz.overview import detail_level

    fine, poses = _ground(10, 10.0, step_m=0.5, half_m=10.0)  # 1,600 points per scan, sensors 10 m apart
    ks, pts = detail_level(fine, poses, np.array([31.0, 0.0, 0.0]), budget=10**6, radius_m=25.0)
    assert ks == [3, 4, 2, 5, 1]  # within 25 m of x = 31, nearest first
    assert len(pts[0]) == 1600 and all(len(p) == 800 for p in pts[1:3])  # a neighbour's half is the nearer's
    ks, pts = detail_level(fine, poses, np.array([31.0, 0.0, 0.0]), budget=2500, radius_m=25.0)
    assert ks == [3, 4] and sum(len(p) for p in pts) == 2400
    assert detail_level(fine, poses, np.array([500.0, 0.0, 0.0])) == ([], [])


def test_a_run_of_scans_is_drawn_in_its_first_scans_frame_and_moves_as_one():
    from types import SimpleNamespace

    from fact.geometry import from_xyz_rpy
    from factviz.mapclouds import MapClouds, scan_runs
    from factviz.overview import Overview

    assert [len(r) for r in scan_runs(450, 200)] == [3] * 150 and [len(r) for r in scan_runs(150, 200)] == [1] * 150
    assert [(r.start, r.stop) for r in scan_runs(7, 3)] == [(0, 3), (3, 6), (6, 7)]
    rng = np.random.default_rng(4)
    clouds = [rng.uniform(-5, 5, (50, 3)).astype(np.float32) for _ in range(4)]
    poses = np.stack([from_xyz_rpy(3.0 * k, 0.5 * k, 0.1, 0.0, 0.02, 0.1 * k) for k in range(4)])
    view = SimpleNamespace(app=SimpleNamespace(overview=Overview(clouds, 0.4), fine=None, height_range=(0.0, 1.0)),
                           colour_dd=SimpleNamespace(value="scan"), palette=scan_colors(4), incoming={})  # fmt: skip
    mc = MapClouds(view)
    pts, cols = mc._cloud(range(4), clouds, poses, poses[0])
    world = np.concatenate([p @ T[:3, :3].T + T[:3, 3] for p, T in zip(clouds, poses)])
    assert np.allclose(pts @ poses[0][:3, :3].T + poses[0][:3, 3], world, atol=1e-4)
    assert np.array_equal(cols[:50], np.tile(scan_colors(4)[0], (50, 1)))
    moved = from_xyz_rpy(10.0, -4.0, 0.0, 0.0, 0.0, 0.7) @ poses  # the whole run moved rigidly: only its pose changes
    assert mc._same(mc._run_state(range(4), moved), mc._run_state(range(4), poses))
    bent = poses.copy()
    bent[2] = bent[2] @ from_xyz_rpy(0.0, 0.3, 0.0, 0.0, 0.0, 0.0)
    assert not mc._same(mc._run_state(range(4), bent), mc._run_state(range(4), poses))
    view.colour_dd.value = "height"  # height colours follow the world pose: a rigid move recolours
    assert not mc._same(mc._run_state(range(4), moved), mc._run_state(range(4), poses))


def test_near_pair_keeps_the_edges_with_an_end_near_the_pair_the_nearest_first():
    poses = np.tile(np.eye(4), (10, 1, 1))
    poses[:, 0, 3] = np.arange(10) * 10.0  # scans 10 m apart on a line
    ends = np.array([(k, k + 1) for k in range(9)] + [(9, 0)])  # a chain and one loop from the last scan to the first
    assert near_pair(ends, poses, (4, 5), 15.0, 100).tolist() == [2, 3, 4, 5, 6]  # an end at 30..70 m
    assert near_pair(ends, poses, (0, 1), 0.0, 100).tolist() == [0, 1, 9]  # an end on the pair itself
    assert near_pair(ends, poses, (4, 5), 15.0, 3).tolist() == [3, 4, 5]  # the 3 nearest, in the edges' order
