"""A short simulated HDL-32E urban drive for tests: scans, ground truth and odometry edges from it."""

from fact.io.scene import Scene, odometry_edges
from fact.sim.recipe import Recipe
from fact.sim.simulate import simulate_scans


def urban_drive(name: str, seed: int, n_scans: int) -> Scene:
    """n_scans scans ~5 m apart through a 150 m urban world; edges are the exact ground-truth odometry."""
    rec = Recipe.model_validate({
        "name": name, "seed": seed, "sensor": "hdl32", "world": {"style": "urban", "seed": seed, "length_m": 150},
        "drive": {"speed_mps": 8, "n_scans": n_scans, "scan_every": 5}, "registration": {"loop_radius_m": 0},
    })  # fmt: skip
    s = simulate_scans(rec, progress=False)
    s.edges = odometry_edges(s.gt_poses)
    return s
