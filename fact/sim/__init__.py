"""Lidar simulator: procedural worlds, a ray-cast spinning lidar, vehicle drives and scene recipes.

world = build_world("mixed", seed=0, length_m=1500)
lidar = Lidar(world, get_sensor("hdl32"))
poses = drive_poses(world, lidar.sensor, speed_mps=10, n_scans=100, every=8)
scans = [lidar.scan(T, rng) for T in poses]
"""

from fact.sim.drive import drive_poses, poses_from_trajectory
from fact.sim.lidar import Lidar, LidarEffects, RayScene, simulate_scan
from fact.sim.recipe import Recipe, get_lidar, get_poses, get_world, load_recipe, scan_rng
from fact.sim.worlds import STYLES, World, build_world

__all__ = [
    "STYLES",
    "Lidar",
    "LidarEffects",
    "RayScene",
    "Recipe",
    "World",
    "build_world",
    "drive_poses",
    "get_lidar",
    "get_poses",
    "get_world",
    "load_recipe",
    "poses_from_trajectory",
    "scan_rng",
    "simulate_scan",
]
