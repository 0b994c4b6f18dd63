"""Procedural worlds: every style builds, deterministic, differs by seed and style, drivable, revisits places."""

import time

import numpy as np
import pytest

from fact.errors import FactError
from fact.sim.lidar import RayScene
from fact.sim.worlds import STYLES, build_world

SMALL = {"urban": 300, "suburban": 300, "highway": 400, "carpark": 600, "corridor": 300, "mixed": 300}


@pytest.fixture(scope="module")
def worlds():
    out = {}
    for style in STYLES:
        t = time.perf_counter()
        out[style] = build_world(style, seed=1, length_m=SMALL[style])
        w = out[style]
        dt = time.perf_counter() - t
        print(f"{style}: {w.n_triangles} triangles, path {w.path_length_m:.0f} m, built in {dt:.2f} s")
    return out


def test_every_style_builds_a_world_with_a_long_enough_path(worlds):
    for style, w in worlds.items():
        assert w.style == style and w.seed == 1
        assert 1000 < w.n_triangles < 300_000
        assert w.reflectivity.shape == (w.n_triangles,)
        assert 0.0 <= w.reflectivity.min() and w.reflectivity.max() <= 1.0
        assert w.path.shape[1] == 2 and w.path_length_m >= SMALL[style]
        assert len(w.path_style) == len(w.path)
        assert np.isfinite(w.mesh.vertices).all()


def test_mixed_world_passes_every_zone_style(worlds):
    assert {"urban", "highway", "carpark", "corridor"} <= set(worlds["mixed"].path_style)
    with_suburbs = build_world("mixed", seed=1, length_m=300, suburban_walk_m=150, urban={"car_density": 1.0})
    assert "suburban" in set(with_suburbs.path_style) and with_suburbs.n_triangles < 300_000


def test_worlds_are_deterministic():
    a = build_world("suburban", seed=4, length_m=200)
    b = build_world("suburban", seed=4, length_m=200)
    np.testing.assert_array_equal(a.mesh.vertices, b.mesh.vertices)
    np.testing.assert_array_equal(a.mesh.faces, b.mesh.faces)
    np.testing.assert_array_equal(a.path, b.path)


def test_worlds_differ_by_seed_and_style(worlds):
    other = build_world("urban", seed=2, length_m=SMALL["urban"])
    assert other.n_triangles != worlds["urban"].n_triangles or not np.allclose(other.path, worlds["urban"].path)
    counts = {w.n_triangles for w in worlds.values()}
    assert len(counts) == len(worlds)


def test_ground_is_uneven_but_gentle(worlds):
    w = worlds["suburban"]
    z = w.ground_height(w.path)
    assert z.std() > 0.05
    slope = np.abs(np.diff(z)) / np.maximum(np.linalg.norm(np.diff(w.path, axis=0), axis=1), 1e-6)
    assert slope.max() < 0.08


def test_paths_keep_clear_of_props(worlds):
    """A vehicle on the path never drives through a prop: horizontal rays at 0.7 m and 1.6 m find > 1 m free."""
    angles = np.linspace(0, 2 * np.pi, 16, endpoint=False)
    dirs = np.stack([np.cos(angles), np.sin(angles), np.zeros_like(angles)], 1)
    for style, w in worlds.items():
        scene = RayScene.of(w)
        for xy in w.path[::5]:
            for h in (0.7, 1.6):
                origin = np.array([xy[0], xy[1], w.ground_height(xy[None])[0] + h])
                t, _, _ = scene.cast(origin, dirs)
                assert t.min() > 1.0, f"{style}: prop {t.min():.2f} m from the path at {xy.round(1)}"


def test_paths_revisit_places(worlds):
    """Loop closures exist: the path comes back within 8 m of where it was at least 60 m earlier."""
    for style in ("urban", "carpark", "corridor", "mixed"):
        w = worlds[style]
        p, s = w.path[::2], np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(w.path[::2], axis=0), axis=1))])
        near = np.linalg.norm(p[:, None] - p[None], axis=2) < 8.0
        far_in_time = np.abs(s[:, None] - s[None]) > 60.0
        assert (near & far_in_time).any(), style


def test_triangle_budget_of_a_long_route():
    w = build_world("mixed", seed=0, length_m=1500)
    print(f"mixed 1.5 km: {w.n_triangles} triangles, path {w.path_length_m:.0f} m")
    assert w.n_triangles < 300_000


@pytest.mark.parametrize(
    "style, params, match",
    [
        ("nowhere", {}, "unknown world style"),
        ("urban", {"skyscrapers": 3}, "unknown urban world parameter 'skyscrapers'"),
        ("urban", {"block_m": "wide"}, "urban world parameter block_m"),
        ("mixed", {"carpark": {"occupancy": "full"}}, "carpark world parameter occupancy"),
    ],
)
def test_bad_world_arguments_raise_fact_error(style, params, match):
    with pytest.raises(FactError, match=match):
        build_world(style, seed=0, length_m=100, **params)


@pytest.mark.parametrize("relief", [False, True])
def test_facade_relief_gives_the_street_facade_depth_and_dark_panes(relief):
    from fact.sim import props

    mb = props.MeshBuilder()
    # Facade in the plane y=0, facing -y, 20 m wide and 12 m high; rays straight at it from y=-10.
    props.building(mb, np.random.default_rng(3), (0.0, 0.0, 0.0), 0.0, 20.0, 10.0, 12.0, l_shape_p=0.0, relief=relief)
    mesh, refl = mb.build()
    x, z = np.meshgrid(np.linspace(-9.5, 9.5, 80), np.linspace(0.5, 11.5, 40))
    origins = np.stack([x.ravel(), np.full(x.size, -10.0), z.ravel()], 1)
    scene = RayScene(mesh, refl)
    hits = np.array([scene.cast(o, np.array([[0.0, 1.0, 0.0]], np.float32))[:2] for o in origins])[:, :, 0]
    depth, face = 10.0 - hits[:, 0], hits[:, 1].astype(int)
    assert np.isfinite(depth).all()
    if not relief:
        np.testing.assert_allclose(depth, 0.0, atol=1e-4)  # a flat box
        return
    proud = depth > 0.05
    assert 0.1 < proud.mean() < 0.9  # piers and spandrels in front, openings behind
    assert 0.08 - 1e-4 <= depth[proud].max() <= 0.35 + 1e-4
    assert np.all(depth[~proud] <= 0.02 + 1e-4)  # the openings: panes 0-2 cm in front of the wall
    assert (refl[face[~proud]] < 0.1).mean() > 0.8  # ... and they are dark glass
