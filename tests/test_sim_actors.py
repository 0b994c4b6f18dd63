"""Moving actors in the simulator: placed on the street's lanes and sidewalks, moving between scans, seen by
the lidar where they are at the scan's time, and absent from a static-only recipe."""

from pathlib import Path

import numpy as np
import pytest

from fact.geometry import make_T
from fact.sensors import HDL32E
from fact.sim.actors import SIZES, Actor, actors_mesh, place_actors
from fact.sim.lidar import Lidar, LidarEffects, RayScene
from fact.sim.recipe import get_world, load_recipe

RECIPES = Path(__file__).resolve().parent.parent / "scenes"


@pytest.fixture(scope="module")
def town():
    return get_world(load_recipe(RECIPES / "tiny.yaml"))


def _pose_on_path(world, s):
    s_path = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(world.path, axis=0), axis=1))])
    i = int(np.searchsorted(s_path, s))
    u = world.path[i + 1] - world.path[i]
    yaw = np.arctan2(u[1], u[0])
    T = make_T(t=np.array([*world.path[i], float(world.ground_height(world.path[i][None])[0]) + 1.8]))
    T[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
    return T


def _on_box(points, centre):
    """Points within a car's half length of its centre, above the ground."""
    return (np.linalg.norm(points[:, :2] - centre[:2], axis=1) <= 2.4) & (np.abs(points[:, 2] - centre[2]) <= 0.55)


def test_a_static_only_recipe_has_no_actors(town):
    rec = load_recipe(RECIPES / "tiny.yaml")
    assert rec.actors.vehicles_per_km == 0 and rec.actors.pedestrians_per_km == 0
    assert place_actors(town, np.random.default_rng(0)) == []
    assert actors_mesh(town, [], 0.0) is None


def test_actors_are_placed_in_the_oncoming_lane_and_on_the_sidewalks(town):
    actors = place_actors(town, np.random.default_rng(0), vehicles_per_km=100, pedestrians_per_km=200)
    cars = [a for a in actors if a.kind == "vehicle"]
    people = [a for a in actors if a.kind == "pedestrian"]
    assert len(cars) > 5 and len(people) > 10
    assert all(a.offset == pytest.approx(2 * 1.8) and a.speed < 0 for a in cars)  # urban: lane offset 1.8 m
    # urban sidewalks 3 m wide beside a 6 m half-width road: 1.8 + 6 + 1.5 left, 1.8 - 6 - 1.5 right of the path
    assert {round(a.offset, 6) for a in people} <= {9.3, -5.7} and all(0.9 <= abs(a.speed) <= 1.7 for a in people)


def test_an_actor_moves_between_scans_and_the_lidar_sees_it_where_it_is(town):
    car = Actor("vehicle", 60.0, 3.6, -10.0)  # oncoming at 10 m/s
    T = _pose_on_path(town, 50.0)
    lidar = Lidar(town, HDL32E, effects=LidarEffects.ideal())
    seen = []
    for t in (0.0, 2.0):
        mesh, refl = actors_mesh(town, [car], t)
        assert len(mesh.faces) == 12 and np.all(refl == 0.5)
        centre = mesh.bounds.mean(0)
        seen.append(centre)
        scan = lidar.scan(T, np.random.default_rng(0), dynamic=RayScene(mesh, refl))
        world = scan.points.astype(np.float64) @ T[:3, :3].T + T[:3, 3]
        static = lidar.scan(T, np.random.default_rng(0))
        world0 = static.points.astype(np.float64) @ T[:3, :3].T + T[:3, 3]

        assert _on_box(world, centre).sum() > 50 and _on_box(world0, centre).sum() == 0
    s_path = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(town.path, axis=0), axis=1))])
    for t, centre in zip((0.0, 2.0), seen):  # 3.6 m beside the path where 10 m/s has taken it along
        gap = np.linalg.norm(town.path - centre[:2], axis=1)
        assert gap.min() == pytest.approx(3.6, abs=0.3) and s_path[gap.argmin()] == pytest.approx(60 - 10 * t, abs=1.5)
    assert SIZES["vehicle"][2] == pytest.approx(mesh.extents[2])
