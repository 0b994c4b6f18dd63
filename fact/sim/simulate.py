"""`fact simulate`: world + lidar + drive + real registration -> a Scene with ground truth."""

from __future__ import annotations

import numpy as np
from tqdm import tqdm

from fact.geometry import relative, se3_log
from fact.io.scene import Scene
from fact.mapping.deskew import sweep_twist
from fact.mapping.injected import perturbed_graph
from fact.mapping.register import register_scene, scene_odometry
from fact.sensors import get_sensor
from fact.sim.actors import actors_mesh, place_actors
from fact.sim.lidar import RayScene
from fact.sim.recipe import Recipe, get_drive, get_lidar, get_world, scan_rng


def simulate_scans(recipe: Recipe, progress: bool = True) -> Scene:
    """Scans along the recipe's drive with ground-truth poses; the estimate is still the ground truth."""
    world = get_world(recipe)
    lidar = get_lidar(recipe, world)
    gt, true_speeds = get_drive(recipe, world)
    rng = scan_rng(recipe)
    sensor = get_sensor(recipe.sensor)
    times = np.arange(len(gt)) * recipe.drive.scan_every / sensor.rate_hz
    moving, a = lidar.effects.sweep_motion, recipe.actors
    actors = place_actors(world, np.random.default_rng([recipe.seed, 31]), vehicles_per_km=a.vehicles_per_km,
                          pedestrians_per_km=a.pedestrians_per_km)  # fmt: skip
    scans = []
    for k, T in enumerate(tqdm(gt, desc=f"simulate {recipe.name}", unit="scan", disable=not progress)):
        dynamic = None if (placed := actors_mesh(world, actors, times[k])) is None else RayScene(*placed)
        scans.append(lidar.scan(T, rng, sweep_twist(gt, times, k) if moving else None, dynamic))
    speeds = None
    if recipe.speedometer is not None:
        true_speeds = sensor_speeds(gt, times) if true_speeds is None else true_speeds
        speeds = recipe.speedometer.measure(true_speeds, np.random.default_rng([recipe.seed, 23]))
    return Scene(
        scans=scans,
        poses=gt.copy(),
        edges=[],
        sensor=sensor,
        gt_poses=gt,
        name=recipe.name,
        timestamps=times,
        meta={
            "source": "simulated",
            "recipe": recipe.model_dump(mode="json"),
            "vehicle": recipe.vehicle.model_dump(mode="json"),  # VehicleLimits.from_dict reads it
        },
        speeds=speeds,
    )


def sensor_speeds(poses: np.ndarray, times: np.ndarray) -> np.ndarray:
    """The sensor's speed (m/s) at each pose of a trajectory without speeds: the path lengths of the steps before and after it (each the arc of
    its constant twist) over their time, one-sided at the ends (exact on a line at constant acceleration and on
    a circle at constant speed)."""
    arcs = np.array([np.linalg.norm(se3_log(relative(a, b))[3:]) for a, b in zip(poses[:-1], poses[1:])])
    dts = np.diff(times)
    if len(arcs) == 0:
        return np.zeros(len(poses))
    mean = arcs / dts  # each step's mean speed, the speed at its middle under constant acceleration
    if len(arcs) == 1:
        return np.full(2, mean[0])
    inner = (arcs[:-1] + arcs[1:]) / (dts[:-1] + dts[1:])
    return np.maximum(np.concatenate([[2 * mean[0] - inner[0]], inner, [2 * mean[-1] - inner[-1]]]), 0.0)


def simulate_scene(recipe: Recipe, progress: bool = True) -> Scene:
    """Simulate the recipe's drive and register it (odometry + loop closures) into estimated poses."""
    scene = simulate_scans(recipe, progress)
    reg = recipe.registration
    loops = {"loops": reg.loop_radius_m > 0, "loop_radius_m": reg.loop_radius_m, "loop_min_gap": reg.loop_min_gap}
    if reg.method == "perturbed":
        if recipe.effects().sweep_motion and reg.deskew:  # as a mapping pipeline does: by the motion it estimates
            scene.scans = scene_odometry(scene, "gicp", deskew=True, progress=progress)[0]  # its poses not kept
        return perturbed_graph(scene, seed=recipe.seed, **loops)
    return register_scene(scene, method=reg.method, **loops, place_recognition=reg.place_recognition,
                          deskew=reg.deskew, progress=progress)  # fmt: skip
