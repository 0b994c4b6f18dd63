"""Cached simulated scenes: a recipe is simulated once and kept outside git."""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

from fact.io.scene import save_scene

DEFAULT_CACHE = Path(os.environ.get("FACT_CACHE", Path.home() / ".cache" / "fact"))
# Enters every cached scene's key: bump it when the simulator's output changes (2: HDL-64E's two laser blocks;
# 3: car-like drives within the recipe's turning radius, yaw rate, lateral and longitudinal limits, the body on
# a suspension; loops from the estimate and place recognition, never ground truth; scene.meta["vehicle"];
# 4: the speedometer's Scene.speeds; 5: registered poses optimised with the loop closures). The sensor model
# enters the key too (a preset's beams may change).
SIMULATOR_VERSION = 5


def recipe_digest(recipe_path: Path) -> str:
    """Short content hash of a recipe file, the trajectory file it names, its sensor model and the simulator
    version (a change of any gives a new scene)."""
    import json

    from fact.sensors import get_sensor
    from fact.sim.recipe import load_recipe

    rec = load_recipe(recipe_path)
    h = hashlib.sha256(Path(recipe_path).read_bytes())
    h.update(f"simulator {SIMULATOR_VERSION}".encode())
    h.update(json.dumps(get_sensor(rec.sensor).to_dict(), sort_keys=True).encode())
    trajectory = rec.drive.trajectory
    if trajectory is not None:
        h.update(Path(trajectory).read_bytes())
    return h.hexdigest()[:10]


def cached_scene(recipe_path: str | Path, cache: str | Path | None = None) -> Path:
    """Folder of the simulated scene of a recipe, simulating it first when not cached."""
    from fact.sim.recipe import load_recipe
    from fact.sim.simulate import simulate_scene

    recipe_path = Path(recipe_path)
    rec = load_recipe(recipe_path)
    root = Path(cache or DEFAULT_CACHE) / "scenes" / f"{rec.name}-{recipe_digest(recipe_path)}"
    if not (root / "scene.yaml").is_file():
        save_scene(simulate_scene(rec), root)
    return root
