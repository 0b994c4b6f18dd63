"""`fact simulate` end to end on the tiny recipe: ground truth kept, real registration, loop edges found
without it, the recipe's vehicle limits in the scene's meta."""

from pathlib import Path

import numpy as np
import pytest

from fact.cli import app
from fact.cliutil import run_app
from fact.errors import FactError
from fact.geometry import N_CLASSES, from_xyz_rpy, pcr_class, relative
from fact.io.scene import Scan, Scene, load_scene, odometry_edges, save_scene
from fact.mapping.evidence import VehicleLimits
from fact.mapping.injected import perturbed_graph
from fact.mapping.register import register_scene
from fact.sensors import HDL32E
from fact.sim.recipe import Recipe, SpeedometerSpec, load_recipe
from fact.sim.simulate import sensor_speeds, simulate_scans

RECIPES = Path(__file__).resolve().parent.parent / "scenes"


def test_simulate_tiny(tmp_path):
    out = tmp_path / "tiny"
    assert run_app(app, "fact", ["simulate", str(RECIPES / "tiny.yaml"), "--out", str(out)]) == 0
    scene = load_scene(out)
    assert len(scene) == 8 and scene.gt_poses is not None
    kinds = [e.kind for e in scene.edges]
    assert kinds.count("odometry") == 7 and kinds.count("loop") >= 1
    # The estimate comes from registration, not from the ground truth, but is close in this easy street.
    assert not np.array_equal(scene.poses, scene.gt_poses)
    errors = [scene.true_epsilon(e) for e in scene.edges]
    assert max(errors) < 0.05, errors
    for e in scene.edges:
        assert not np.allclose(e.information, np.eye(6))
    # The recipe's vehicle limits (here the defaults) travel with the scene for the kinematic check.
    assert VehicleLimits.from_dict(scene.meta["vehicle"]) == VehicleLimits()


@pytest.fixture(scope="module")
def tiny_scans():
    rec = load_recipe(RECIPES / "tiny.yaml")
    rec = rec.model_copy(update={"vehicle": rec.vehicle.model_copy(update={"max_yaw_rate": 1.2})})
    return simulate_scans(rec, progress=False)


def test_the_vehicle_limits_round_trip_through_the_scene_folder(tiny_scans, tmp_path):
    assert tiny_scans.meta["vehicle"]["max_yaw_rate"] == 1.2
    loaded = load_scene(save_scene(tiny_scans, tmp_path / "s"))
    assert loaded.meta == tiny_scans.meta
    assert VehicleLimits.from_dict(loaded.meta["vehicle"]) == VehicleLimits(max_yaw_rate=1.2)


def test_the_speedometer_measures_the_drive_and_round_trips(tiny_scans, tmp_path):
    v_true = sensor_speeds(tiny_scans.gt_poses, tiny_scans.timestamps)
    v = tiny_scans.speeds
    assert v is not None and v.shape == (8,) and np.all(v >= 0)
    assert np.abs(v - v_true).max() < 0.05 * v_true.max() + 0.25  # 1 % scale sd, 5 cm/s noise: far inside
    assert 6.0 < np.median(v) < 9.0  # the recipe drives at 8 m/s (slower in curves)
    assert np.array_equal(load_scene(save_scene(tiny_scans, tmp_path / "s")).speeds, v)
    data = load_recipe(RECIPES / "tiny.yaml").model_dump(mode="json") | {"speedometer": None}  # YAML's null
    assert Recipe.model_validate(data).speedometer is None


def test_sensor_speeds_known_answers():
    t = np.arange(12) * 0.4
    line = np.stack([np.eye(4)] * 12)
    line[:, 0, 3] = 5 * t + 0.75 * t**2  # constant acceleration: differences are exact
    assert np.allclose(sensor_speeds(line, t), 5 + 1.5 * t)
    w, r = 0.5, 20.0  # a circle at 10 m/s, heading along it: the arcs, not the chords (9.93 m/s)
    circle = np.stack([from_xyz_rpy(r * np.sin(w * tk), r * (1 - np.cos(w * tk)), 0, 0, 0, w * tk) for tk in t])
    assert np.allclose(sensor_speeds(circle, t), 10.0)
    assert np.allclose(sensor_speeds(line[:2], t[:2]), np.linalg.norm(line[1, :3, 3]) / 0.4)
    exact = SpeedometerSpec(scale_sd=0.0, noise_mps=0.0)
    assert np.array_equal(exact.measure(np.array([3.0, 4.0]), np.random.default_rng(0)), [3.0, 4.0])
    scaled = SpeedometerSpec(scale_sd=0.02, noise_mps=0.0).measure(np.array([3.0, 4.0]), np.random.default_rng(0))
    assert scaled[1] / scaled[0] == pytest.approx(4 / 3) and scaled[0] != 3.0  # one scale error per drive


def test_registration_never_reads_the_ground_truth(tiny_scans):
    """Garbage ground-truth poses give the same odometry and the same loops."""

    def register(gt):
        scene = Scene(list(tiny_scans.scans), tiny_scans.poses.copy(), [], tiny_scans.sensor, gt_poses=gt)
        return register_scene(scene, method="gicp", loop_radius_m=8.0, loop_min_gap=2, progress=False)

    truth = register(tiny_scans.gt_poses.copy())
    loops = [e.key for e in truth.edges if e.kind == "loop"]
    assert loops
    garbage = np.random.default_rng(0).normal(size=tiny_scans.gt_poses.shape) * 1e3
    other = register(garbage)
    assert [e.key for e in other.edges] == [e.key for e in truth.edges]
    np.testing.assert_allclose(other.poses, truth.poses, atol=1e-6)
    for a, b in zip(other.edges, truth.edges):
        np.testing.assert_allclose(a.T, b.T, atol=1e-6)


def test_simulate_bad_recipe(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nworld: {style: moon}\ndrive: {n_scans: 3}\n")
    assert run_app(app, "fact", ["simulate", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "bad.yaml" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()


def test_simulate_perturbed_errors_of_every_class(tmp_path):
    """registration.method perturbed: each edge's true epsilon is inside a drawn class; poses chain the odometry."""
    recipe = (RECIPES / "tiny.yaml").read_text().replace("method: gicp", "method: perturbed")
    recipe = recipe.replace("n_scans: 8", "n_scans: 30").replace("length_m: 150", "length_m: 400")
    (tmp_path / "p.yaml").write_text(recipe)
    out = tmp_path / "p"
    assert run_app(app, "fact", ["simulate", str(tmp_path / "p.yaml"), "--out", str(out)]) == 0
    scene = load_scene(out)
    odo = [e for e in scene.edges if e.kind == "odometry"]
    assert len(odo) == 29 and any(e.kind == "loop" for e in scene.edges)
    for e in odo:  # the estimated poses are the chained odometry edges
        np.testing.assert_allclose(relative(scene.poses[e.target], scene.poses[e.source]), e.T, atol=1e-9)
    classes = np.array([pcr_class(scene.true_epsilon(e)) for e in scene.edges])
    counts = np.bincount(classes, minlength=N_CLASSES)
    assert (counts >= 2).all(), counts  # every class present (uniform draw: ~6 each of ~33 edges)
    eps = np.array([scene.true_epsilon(e) for e in scene.edges])
    assert eps.max() <= 10.0 + 1e-6 and eps.min() >= 0.0


def test_injected_errors_need_ground_truth():
    poses = np.stack([np.eye(4)] * 2)
    scene = Scene([Scan(np.zeros((3, 3), np.float32))] * 2, poses, odometry_edges(poses), HDL32E, name="nogt")
    with pytest.raises(FactError, match="ground-truth poses"):
        perturbed_graph(scene)
