"""Moving objects of a registered pair (fact.features.moving): a car that drove on between two scans is found
in both, with its shadow; a static pair, aligned or shifted, loses (almost) nothing."""

from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest

from fact.features.moving import MovingRule, RangeImage, compact_clusters, moving_points
from fact.features.pair import extract_pair_features
from fact.geometry import make_T
from fact.sensors import HDL32E
from fact.sim.actors import Actor, actors_mesh
from fact.sim.lidar import Lidar, LidarEffects, RayScene
from fact.sim.recipe import get_world, load_recipe

RECIPES = Path(__file__).resolve().parent.parent / "scenes"


def test_range_image_keeps_the_nearest_return_of_each_pixel():
    pts = np.array([[10.0, 0, 0], [5.0, 0, 0], [0, 8.0, 0]])
    img = RangeImage(pts, np.zeros(3), HDL32E)
    pix, r = img.pixels(pts)
    assert pix[0] == pix[1] != pix[2] and r == pytest.approx([10, 5, 8])
    assert img.nearest.ravel()[pix[0]] == 5 and img.nearest.ravel()[pix[2]] == 8
    assert np.isinf(img.nearest).sum() == img.nearest.size - 2
    # the 3x3 minimum reaches one pixel over, in azimuth across the wrap too
    row, col = divmod(int(pix[0]), img.cols)
    around = img.nearest_around().reshape(img.rows, img.cols)
    assert around[row + 1, col + 1] == 5 and around[row, col - 1] == 5 and np.isinf(around[row, col + 2])
    back = RangeImage(np.array([[-10.0, -1e-6, 0]]), np.zeros(3), HDL32E)  # azimuth -pi: column 0
    assert back.nearest_around().reshape(back.rows, back.cols)[:, -1].min() == pytest.approx(10)


def _box_points(lo, hi, step=0.1):
    axes = [np.arange(a, b + 1e-9, step) for a, b in zip(lo, hi)]
    g = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    on_face = np.isclose(g, lo).any(1) | np.isclose(g, hi).any(1)
    return g[on_face]


def test_only_compact_upright_clusters_count_as_moving():
    rule = MovingRule()
    car = _box_points([10, 0, 0], [14.5, 1.8, 1.5])
    wall = _box_points([0, 5, 0], [20, 5.2, 2.0], 0.2)  # 20 m long: a whole surface, not an object
    patch = _box_points([0, -6, 0], [3, -3, 0.05])  # flat: a ground patch at grazing rays
    few = np.array([[30.0, 0, 0], [30.1, 0, 0.3], [30.0, 0.1, 0.6]])  # under min_points
    pts = np.vstack([car, wall, patch, few])
    m = compact_clusters(pts, rule)
    assert m[: len(car)].all() and not m[len(car) :].any()
    assert not compact_clusters(pts[:3], rule).any()
    # the same car with the other cloud's points right beside it (a shifted static object): not clear of them
    near = np.full(len(pts), 0.3)
    assert not compact_clusters(pts, rule, clearance=near).any()
    assert np.array_equal(compact_clusters(pts, rule, clearance=near + 0.5), m)


@pytest.fixture(scope="module")
def street():
    """Two ideal HDL-32E scans 2 m apart on the tiny town's path; an oncoming car at 10 m/s, 1.5 s apart."""
    town = get_world(load_recipe(RECIPES / "tiny.yaml"))
    lidar = Lidar(town, HDL32E, effects=LidarEffects.ideal())
    poses, scans, static, cars = [], [], [], []
    for s, t in ((50.0, 0.0), (52.0, 1.5)):
        i = int(np.searchsorted(town.path_s, s))
        u = town.path[i + 1] - town.path[i]
        yaw = np.arctan2(u[1], u[0])
        T = make_T(t=np.array([*town.path[i], float(town.ground_height(town.path[i][None])[0]) + 1.8]))
        T[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
        mesh, refl = actors_mesh(town, [Actor("vehicle", 68.0, 3.6, -10.0)], t)
        poses.append(T)
        cars.append(mesh)
        scans.append(lidar.scan(T, np.random.default_rng(0), dynamic=RayScene(mesh, refl)).points.astype(np.float64))
        static.append(lidar.scan(T, np.random.default_rng(0)).points.astype(np.float64))
    T01 = np.linalg.inv(poses[0]) @ poses[1]
    to0 = lambda p, k: p @ T01[:3, :3].T + T01[:3, 3] if k else p  # noqa: E731  (into scan 0's frame)
    cars0 = [m.copy().apply_transform(np.linalg.inv(poses[0])) for m in cars]
    return {"scans": scans, "static": static, "T01": T01, "to0": to0, "cars0": cars0}


def _inside(mesh, p, pad=0.15):
    """Points on the box (within pad of it), the ground under it left out."""
    lo, hi = mesh.bounds
    return ((p >= lo - pad) & (p <= hi + pad)).all(1) & (p[:, 2] > lo[2] + pad)


def test_a_car_that_drove_on_is_found_in_both_scans_with_its_shadow(street):
    p0, p1 = street["scans"][0], street["to0"](street["scans"][1], 1)
    c0, c1 = np.zeros(3), street["T01"][:3, 3]
    m0, m1 = moving_points(p0, p1, c0, c1, HDL32E)
    car0, car1 = _inside(street["cars0"][0], p0), _inside(street["cars0"][1], p1)
    assert car0.sum() > 50 and car1.sum() > 50
    assert m0[car0].mean() > 0.7 and m1[car1].mean() > 0.7
    for m, car, p, mesh in ((m0, car0, p0, street["cars0"][0]), (m1, car1, p1, street["cars0"][1])):
        upper = car & (p[:, 2] > mesh.bounds[0, 2] + 0.8)  # the lower body is often missed (fact.features.moving)
        assert m[upper].mean() > 0.85
    # Whatever else goes lies under the car's own footprint (padded: the ground there that the other sensor
    # does not see) or in the other car's shadow (behind it, seen from the other sensor; two pixels' width around).
    cars = street["cars0"]
    for m, car, p, c, own, other in ((m0, car0, p0, c1, cars[0], cars[1]), (m1, car1, p1, c0, cars[1], cars[0])):
        rest = np.flatnonzero(m & ~car)
        lo, hi = own.bounds
        under = ((p[rest, :2] >= lo[:2] - 0.5) & (p[rest, :2] <= hi[:2] + 0.5)).all(1)
        d = p[rest] - c
        dist = np.linalg.norm(d, axis=1)
        grown = other.copy()  # 1 m more on every side: two pixels at ~20 m
        centre = grown.vertices.mean(0)
        grown.vertices = centre + (grown.vertices - centre) * (1 + 2.0 / other.extents)
        hit, _, _ = RayScene(grown).cast(c, (d / dist[:, None]).astype(np.float32))
        assert len(rest) and (under | (hit < dist)).mean() > 0.95


@pytest.mark.parametrize("shift_m", [0.0, 0.3])
def test_a_static_pair_aligned_or_shifted_loses_almost_nothing(street, shift_m):
    p0, p1 = street["static"][0], street["to0"](street["static"][1], 1) + [0.0, shift_m, 0.0]
    m0, m1 = moving_points(p0, p1, np.zeros(3), street["T01"][:3, 3] + [0.0, shift_m, 0.0], HDL32E)
    assert m0.sum() + m1.sum() <= 0.002 * (len(p0) + len(p1))


def test_the_features_leave_out_a_moving_car(street):
    p0, p1 = street["scans"]
    rule = asdict(MovingRule())
    plain = extract_pair_features(p0, p1, street["T01"], HDL32E, n_samples=256)
    kept = extract_pair_features(p0, p1, street["T01"], HDL32E, n_samples=256, moving=rule)
    car0 = _inside(street["cars0"][0], p0[plain.kept0])
    assert plain.covisible0[car0].mean() > 0.5 and kept.covisible0[car0].mean() < 0.3 * plain.covisible0[car0].mean()
    assert kept.covisible0.sum() < plain.covisible0.sum()
    assert not (kept.covisible0 & ~plain.covisible0).any()
    assert plain.moving0 is None  # the viewer shows the points the rule took out:
    assert np.array_equal(kept.covisible0, plain.covisible0 & ~kept.moving0)


def test_the_rule_travels_from_the_dataset_build_to_the_weights_and_the_predictor(tmp_path):
    import torch

    from fact.features.local import FEATURE_NAMES
    from fact.geometry import CLASS_BOUNDS_M
    from fact.learn.dataset import BuildConfig
    from fact.learn.model import ModelConfig, build_model
    from fact.learn.weights import save_model
    from fact.predict import Predictor

    assert "moving" not in BuildConfig().feature_settings()  # the hash of builds without it is kept
    settings = BuildConfig(n_samples=128, drop_moving=True).feature_settings()
    assert settings["moving"] == asdict(MovingRule())
    torch.manual_seed(0)
    cfg = ModelConfig.small(npoints=128)
    meta = {"task": "pcr", "feature_names": list(FEATURE_NAMES), "class_bounds_m": list(CLASS_BOUNDS_M),
            "feature_settings": settings}  # fmt: skip
    predictor = Predictor(save_model(tmp_path / "m.pt", build_model(cfg).eval(), cfg, meta))
    assert predictor.feature_options["moving"] == asdict(MovingRule())
    meta["feature_settings"] = BuildConfig(n_samples=128).feature_settings()
    assert "moving" not in Predictor(save_model(tmp_path / "p.pt", build_model(cfg).eval(), cfg, meta)).feature_options
