"""`fact simulate`: world + lidar + drive + real registration -> a Scene with ground truth."""

from __future__ import annotations

import numpy as np
from tqdm import tqdm

from fact.io.scene import Scene
from fact.mapping.injected import perturbed_graph
from fact.mapping.register import register_scene
from fact.sensors import get_sensor
from fact.sim.recipe import Recipe, get_lidar, get_poses, get_world, scan_rng


def simulate_scans(recipe: Recipe, progress: bool = True) -> Scene:
    """Scans along the recipe's drive with ground-truth poses; the estimate is still the ground truth."""
    world = get_world(recipe)
    lidar = get_lidar(recipe, world)
    gt = get_poses(recipe, world)
    rng = scan_rng(recipe)
    scans = [lidar.scan(T, rng) for T in tqdm(gt, desc=f"simulate {recipe.name}", unit="scan", disable=not progress)]
    sensor = get_sensor(recipe.sensor)
    dt = recipe.drive.scan_every / sensor.rate_hz
    return Scene(
        scans=scans,
        poses=gt.copy(),
        edges=[],
        sensor=sensor,
        gt_poses=gt,
        name=recipe.name,
        timestamps=np.arange(len(gt)) * dt,
        meta={
            "source": "simulated",
            "recipe": recipe.model_dump(mode="json"),
            "vehicle": recipe.vehicle.model_dump(mode="json"),  # VehicleLimits.from_dict reads it
        },
    )


def simulate_scene(recipe: Recipe, progress: bool = True) -> Scene:
    """Simulate the recipe's drive and register it (odometry + loop closures) into estimated poses."""
    scene = simulate_scans(recipe, progress)
    reg = recipe.registration
    loops = {"loops": reg.loop_radius_m > 0, "loop_radius_m": reg.loop_radius_m, "loop_min_gap": reg.loop_min_gap}
    if reg.method == "perturbed":
        return perturbed_graph(scene, seed=recipe.seed, **loops)
    return register_scene(scene, method=reg.method, **loops, place_recognition=reg.place_recognition, progress=progress)
