"""Dataset items: perturbations hit their target epsilon, class targets stay in their class, a tiny build."""

import json
from dataclasses import replace

import numpy as np
import pytest

from fact.errors import FactError
from fact.geometry import CLASS_BOUNDS_M, N_CLASSES, eps_in_class, epsilon, pcr_class, perturbation_for_epsilon
from fact.learn.dataset import BuildConfig, build_dataset, scene_items
from fact.learn.shards import load_shard, read_meta, shard_files


@pytest.mark.parametrize("target", [0.02, 0.2, 1.5, 8.0])
def test_perturbation_hits_target_epsilon(target):
    rng = np.random.default_rng(1)
    pts = rng.uniform(-20, 20, size=(500, 3))
    D = perturbation_for_epsilon(pts, target, rng)
    assert epsilon(pts, np.eye(4), D) == pytest.approx(target, rel=1e-6)


def test_slide_perturbation_moves_along_the_travel_direction():
    rng = np.random.default_rng(2)
    pts = rng.uniform(-20, 20, size=(500, 3))
    travel = np.array([3.0, 0.4, 0.0])
    D = perturbation_for_epsilon(pts, 2.0, rng, slide=travel)
    t = D[:3, 3]
    cos = abs(t @ travel) / (np.linalg.norm(t) * np.linalg.norm(travel))
    assert cos > 0.99
    assert epsilon(pts, np.eye(4), D) == pytest.approx(2.0, rel=1e-6)


def test_class_targets_stay_inside_their_class():
    rng = np.random.default_rng(3)
    for k in range(N_CLASSES):
        eps = np.array([eps_in_class(k, rng) for _ in range(300)])
        assert (pcr_class(eps) == k).all()
    top = np.array([eps_in_class(N_CLASSES - 1, rng) for _ in range(2000)])
    assert top.min() >= CLASS_BOUNDS_M[-1] and top.max() <= 10.0
    assert (top > 2.0).mean() > 0.3  # log-uniform: metre-scale failures are common


TINY = BuildConfig(n_scenes=1, scans_per_scene=3, gaps=(1, 2), styles=("corridor",), sensors=("hdl32",),
                   n_samples=128, workers=1)  # fmt: skip


@pytest.fixture(scope="module")
def tiny_build(tmp_path_factory):
    """TINY built once: its folder, and the histogram build_dataset returned."""
    out = tmp_path_factory.mktemp("tiny") / "shards"
    return out, build_dataset(TINY, out, progress=False)


def test_tiny_build_writes_odometry_and_perturbed_items(tiny_build):
    out, hist = tiny_build
    assert sum(hist["total"]) == 6  # 3 pairs x 2 kinds
    assert sum(hist["odometry"]) == 3 and sum(hist["perturbed"]) == 3
    z = load_shard(shard_files(out)[0])
    assert z["coords"].shape[1:] == (256, 3) and z["features"].shape[1:] == (256, 8)
    assert (pcr_class(z["eps"]) == z["label"]).all()
    assert read_meta(out).task == "pcr"


def test_more_perturbed_items_per_pair_get_their_own_keys_and_seeds():
    one = scene_items(BuildConfig(gaps=(1,)), "s", 3)
    three = scene_items(BuildConfig(gaps=(1,), perturbed_per_pair=3), "s", 3)
    assert [it[0] for it in one] == ["s:0-1:odometry", "s:0-1:perturbed", "s:1-2:odometry", "s:1-2:perturbed"]
    assert [it[0] for it in three[:4]] == ["s:0-1:odometry", "s:0-1:perturbed", "s:0-1:perturbed1", "s:0-1:perturbed2"]
    assert [it[3] for it in three[:4]] == ["odometry", "perturbed", "perturbed", "perturbed"]
    assert len({it[4] for it in three}) == len(three)  # each item draws its own perturbation
    big = scene_items(BuildConfig(perturbed_per_pair=2), "pcr-2-011-mixed-hdl64", 24)
    assert len({it[4] for it in big}) == len(big)
    assert set(one) <= set(three)  # a build with more items per pair extends one with fewer


def test_scene_spacing_follows_the_configured_range():
    from fact.learn.dataset import scene_recipe
    from fact.sensors import get_sensor

    for lo, hi in [(0.6, 1.4), (1.5, 4.5)]:
        cfg = BuildConfig(spacing_m=(lo, hi), sensors=("hdl64",))
        gaps = []
        for k in range(12):
            d = scene_recipe(cfg, k).drive
            gaps.append(d.scan_every * d.speed_mps / get_sensor("hdl64").rate_hz)
        # a whole number of sensor frames per scan: at most half a frame (<= 0.7 m at 14 m/s) off the range
        assert lo - 0.7 <= min(gaps) and max(gaps) <= hi + 0.7, gaps
    assert BuildConfig().spacing_m == (1.5, 4.5)  # older builds' scenes unchanged


def test_world_presets_and_lidar_variation_in_the_recipes():
    from fact.learn.dataset import BUILD_SENSORS, DEFAULT_SENSORS, WORLD_PRESETS, scene_recipe, styles_sensors
    from fact.sim.lidar import LidarEffects

    plain = BuildConfig(styles=("urban", "alley"))
    varied = BuildConfig(styles=("urban", "alley"), lidar_variation=True)
    for k in range(4):
        a, b = scene_recipe(plain, k), scene_recipe(varied, k)
        assert a.lidar == {} and a.effects() == LidarEffects()  # without variation: the default sensor
        assert b.model_copy(update={"lidar": {}}) == a  # variation changes nothing else about the scene
        fx = b.effects()
        assert 0.01 <= fx.range_noise_m <= 0.035 and 0 <= fx.beam_range_bias_m <= 0.02 and fx.random_drop <= 0.15
        if k % 2:  # alley: the urban simulator with narrow streets
            assert a.world.style == "urban" and a.world.params == WORLD_PRESETS["alley"][1] and "alley" in a.name
        else:
            assert a.world.style == "urban" and a.world.params == {}
    with pytest.raises(FactError, match="unknown forest; choose from"):
        styles_sensors("urban,forest", ("urban",), ("urban", "alley"))
    # The simulated Ouster OS1-128 is a builder sensor, not a default one.
    assert "os128" not in DEFAULT_SENSORS and styles_sensors("hdl64,os128", DEFAULT_SENSORS, BUILD_SENSORS) == (
        "hdl64",
        "os128",
    )
    assert scene_recipe(BuildConfig(sensors=("os128",), styles=("facade",)), 0).sensor == "os128"


def test_sweep_realism_draws_the_three_sweep_modes_and_actors_and_changes_nothing_else():
    from fact.learn.dataset import scene_recipe

    plain, real = (
        BuildConfig(styles=("urban", "suburban")),
        BuildConfig(styles=("urban", "suburban"), sweep_realism=True),
    )
    modes = set()
    for k in range(12):
        a, b = scene_recipe(plain, k), scene_recipe(real, k)
        same = b.model_copy(update={"lidar": {}, "actors": a.actors, "registration": a.registration})
        assert same == a  # the scene's other choices are a plain build's
        moving, deskew = b.effects().sweep_motion, b.registration.deskew
        modes.add("instant" if not moving else "deskewed" if deskew else "raw")
        assert 0 <= b.actors.vehicles_per_km <= 30 and 0 <= b.actors.pedestrians_per_km <= 80
        assert a.actors.vehicles_per_km == 0 and not a.effects().sweep_motion
    assert modes == {"instant", "raw", "deskewed"}


def test_a_build_with_raw_deskewed_sweeps_and_actors(tmp_path):
    from fact.learn.dataset import scene_recipe

    cfg = BuildConfig(n_scenes=2, scans_per_scene=2, gaps=(1,), styles=("urban",), sensors=("hdl32",),
                      n_samples=128, workers=1, sweep_realism=True, seed=1)  # fmt: skip
    modes = [(scene_recipe(cfg, k).effects().sweep_motion, scene_recipe(cfg, k).registration.deskew) for k in range(2)]
    assert modes == [(True, True), (True, False)]  # this seed's two scenes: deskewed, then raw
    hist = build_dataset(cfg, tmp_path / "shards", progress=False)
    assert sum(hist["total"]) == 4  # 2 scenes x 1 pair x 2 kinds


def test_resuming_with_other_scene_options_is_refused(tiny_build, tmp_path):
    import shutil

    from fact.learn.dataset import check_resume

    cfg, out = TINY, tmp_path / "shards"
    shutil.copytree(tiny_build[0], out)
    before = sorted(p.name for p in out.iterdir())
    check_resume(replace(cfg, n_scenes=3, gaps=(1, 2), perturbed_per_pair=2, workers=2), out)  # extends: fine
    for change in [dict(seed=1), dict(styles=("urban",)), dict(spacing_m=(0.6, 1.4)), dict(scans_per_scene=4)]:
        with pytest.raises(FactError, match=next(iter(change))):
            build_dataset(replace(cfg, **change), out, progress=False)
    assert sorted(p.name for p in out.iterdir()) == before  # nothing written
    # a folder from before spacing_m was recorded resumes under the default spacing
    meta = json.loads((out / "meta.json").read_text())
    del meta["extra"]["build"]["spacing_m"]
    (out / "meta.json").write_text(json.dumps(meta))
    check_resume(cfg, out)
    with pytest.raises(FactError, match="spacing_m"):
        check_resume(replace(cfg, spacing_m=(0.6, 1.4)), out)


def test_a_killed_build_keeps_the_items_it_made_within_a_scene(tiny_build, tmp_path, monkeypatch):
    import fact.learn.dataset as dataset
    from fact.learn.shards import Sample

    monkeypatch.setattr(dataset, "FLUSH_EVERY", 2)
    z = load_shard(shard_files(tiny_build[0])[0])
    made = {str(k): Sample(str(k), z["coords"][i], z["features"][i], float(z["eps"][i]), int(z["label"][i]),
                           str(z["scene_id"][i]), str(z["sensor"][i]), tuple(z["pair"][i]), str(z["source"][i]))
            for i, k in enumerate(z["key"])}  # fmt: skip
    out, on_disk, asked = tmp_path / "shards", [], []

    def killed_at_the_third(cfg, todo, folder):
        def scene(items):
            for n, it in enumerate(items):
                if n == 2:  # what a kill here would leave: the first two, flushed
                    on_disk.append((folder / "done.txt").read_text().split())
                    raise RuntimeError("killed")
                yield made[it[0]]

        return (scene(items) for _, _, items in todo)

    def whole(cfg, todo, folder):
        asked.extend(it[0] for _, _, items in todo for it in items)
        return ([made[it[0]] for it in items] for _, _, items in todo)

    with pytest.raises(RuntimeError, match="killed"):
        build_dataset(TINY, out, progress=False, scenes=killed_at_the_third)
    keys = [k for k, *_ in scene_items(TINY, next(iter(made.values())).scene_id, TINY.scans_per_scene)]
    assert on_disk == [keys[:2]]
    assert (out / "done.txt").read_text().split() == keys[:2]
    build_dataset(TINY, out, progress=False, scenes=whole)
    assert asked == keys[2:]  # the resumed build makes only the rest of the scene
    assert sorted((out / "done.txt").read_text().split()) == sorted(keys) == sorted(made)
