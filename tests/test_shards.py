import dataclasses
import json

import numpy as np
import pytest
import torch

from fact.errors import FactError
from fact.learn.shards import (
    FeatureDataset,
    Sample,
    ShardMeta,
    ShardWriter,
    collate,
    config_hash,
    load_shard,
    read_meta,
    shard_files,
    split_scenes,
)

TOY_FEATURES = tuple(f"f{i}" for i in range(8))


def toy_meta(n_points=256, task="pcr"):
    return ShardMeta(task=task, feature_names=TOY_FEATURES, n_points=n_points, config_hash=config_hash({"toy": 1}))


def toy_samples(n=64, n_points=256, n_scenes=8, classes=(0, 1, 2, 3, 4), seed=0):
    """Separable toy samples: the class is the mean of feature 0 (times 2); scenes mix all classes."""
    rng = np.random.default_rng(seed)
    for i in range(n):
        label = classes[i % len(classes)]
        features = rng.normal(size=(n_points, 8)).astype(np.float32)
        features[:, 0] += 2.0 * label
        yield Sample(
            key=f"scene{i % n_scenes}:{i}-{i + 1}:odometry",
            coords=(rng.normal(size=(n_points, 3)) * 10).astype(np.float32),
            features=features,
            eps=[0.01, 0.05, 0.2, 0.4, 1.0][label % 5],
            label=label,
            scene_id=f"scene{i % n_scenes}",
            sensor="hdl64",
            pair=(i, i + 1),
            source="odometry",
        )


def write_toy_shards(root, n=64, n_points=256, shard_size=16, **kw):
    with ShardWriter(root, toy_meta(n_points), shard_size=shard_size) as w:
        for s in toy_samples(n, n_points, **kw):
            w.append(s)
    return root


def test_round_trip(tmp_path):
    samples = list(toy_samples(10, 32))
    with ShardWriter(tmp_path, toy_meta(32), shard_size=4) as w:
        assert all(w.append(s) for s in samples)
    assert [p.name for p in shard_files(tmp_path)] == ["shard_00000.npz", "shard_00001.npz", "shard_00002.npz"]
    meta = json.loads((tmp_path / "meta.json").read_text())
    assert meta["format"] == "fact-shards/1" and meta["n_features"] == 8 and meta["n_classes"] == 5
    assert meta["class_bounds_m"] == [0.03, 0.1, 0.25, 0.5]
    assert read_meta(tmp_path) == toy_meta(32)
    z = load_shard(shard_files(tmp_path)[0])
    assert z["coords"].dtype == np.float32 and z["coords"].shape == (4, 32, 3)
    assert z["features"].dtype == np.float32 and z["eps"].dtype == np.float64 and z["label"].dtype == np.int64
    assert z["pair"].shape == (4, 2) and z["scene_id"].dtype.kind == "U"
    ds = FeatureDataset(tmp_path)
    assert len(ds) == 10
    for i, s in enumerate(samples):
        item = ds[i]
        assert item["key"] == s.key and item["label"] == s.label and item["eps"] == pytest.approx(s.eps)
        np.testing.assert_array_equal(item["coords"].numpy(), s.coords)
        np.testing.assert_array_equal(item["features"].numpy(), s.features)
    assert (tmp_path / "done.txt").read_text().splitlines() == [s.key for s in samples]


def test_resume_after_kill_has_no_duplicates(tmp_path):
    samples = list(toy_samples(10, 16))
    w = ShardWriter(tmp_path, toy_meta(16), shard_size=4)
    for s in samples[:6]:
        w.append(s)
    del w  # killed: the 4 samples of shard 0 are safe, the 2 queued ones are lost
    (tmp_path / "shard_00001.npz.tmp").write_bytes(b"half a shard")
    w = ShardWriter(tmp_path, toy_meta(16), shard_size=4)
    assert not (tmp_path / "shard_00001.npz.tmp").exists()
    assert w.n_done == 4
    appended = [w.append(s) for s in samples]
    w.close()
    assert appended == [False] * 4 + [True] * 6
    keys = FeatureDataset(tmp_path).arrays["key"].tolist()
    assert sorted(keys) == sorted(s.key for s in samples)


def test_kill_between_shard_and_done_list(tmp_path):
    samples = list(toy_samples(8, 16))
    write = ShardWriter(tmp_path, toy_meta(16), shard_size=4)
    for s in samples:
        write.append(s)
    write.close()
    # The shard of samples 4..7 reached disk but its keys did not (the last line was cut short).
    done = tmp_path / "done.txt"
    done.write_text("".join(s.key + "\n" for s in samples[:4]) + samples[4].key[:5])
    w = ShardWriter(tmp_path, toy_meta(16), shard_size=4)
    assert w.n_done == 8 and samples[7].key in w
    assert not any(w.append(s) for s in samples)
    w.skip("sceneX:1-2:odometry")
    w.close()
    with ShardWriter(tmp_path, toy_meta(16)) as again:
        assert "sceneX:1-2:odometry" in again and again.n_done == 9
    assert len(FeatureDataset(tmp_path)) == 8


def test_other_settings_refused(tmp_path):
    ShardWriter(tmp_path, toy_meta(16)).close()
    other = ShardMeta(task="pcr", feature_names=TOY_FEATURES, n_points=16, config_hash="0" * 16)
    with pytest.raises(FactError, match="other settings"):
        ShardWriter(tmp_path, other)
    with pytest.raises(ValueError):
        ShardWriter(tmp_path, toy_meta(16)).append(next(toy_samples(1, 32)))
    with pytest.raises(FactError, match="meta.json"):
        FeatureDataset(tmp_path / "nowhere")


def test_dataset_scene_filter_subsample_and_augment(tmp_path):
    write_toy_shards(tmp_path, n=16, n_points=64, n_scenes=4)
    ds = FeatureDataset(tmp_path, scenes=["scene1", "scene3"], n_points=32)
    assert len(ds) == 8 and set(ds.scene_ids) == {"scene1", "scene3"}
    a, b = ds[0], ds[0]
    assert a["coords"].shape == (32, 3) and a["features"].shape == (32, 8)
    assert torch.equal(a["coords"], b["coords"])  # fixed subsample without augmentation
    full = FeatureDataset(tmp_path, scenes=["scene1"])[0]
    torch.manual_seed(0)
    aug = FeatureDataset(tmp_path, scenes=["scene1"], augment=True)[0]
    assert not torch.allclose(aug["coords"], full["coords"])
    # A rotation about z keeps the range, the height and the features.
    torch.testing.assert_close(aug["coords"].norm(dim=1), full["coords"].norm(dim=1))
    torch.testing.assert_close(aug["coords"][:, 2], full["coords"][:, 2])
    assert torch.equal(aug["features"], full["features"])
    batch = collate([ds[i] for i in range(3)])
    assert batch["coords"].shape == (3, 32, 3) and batch["features"].dtype == torch.float32
    assert batch["label"].dtype == torch.long and batch["eps"].shape == (3,) and len(batch["key"]) == 3


def test_split_by_scene():
    scenes = [f"s{i // 7}" for i in range(140)]  # 20 scenes, 7 pairs each
    train, val, test = split_scenes(scenes, (0.6, 0.15, 0.25), seed=3)
    assert not (set(train) & set(val) or set(train) & set(test) or set(val) & set(test))
    assert set(train) | set(val) | set(test) == set(scenes)
    assert (len(train), len(val), len(test)) == (12, 3, 5)
    assert split_scenes(scenes, seed=3) == (train, val, test)
    assert split_scenes(scenes, seed=4) != (train, val, test)
    assert all(len(part) == 1 for part in split_scenes(["a", "b", "c"]))
    with pytest.raises(FactError):
        split_scenes(scenes, (0.5, 0.5))


def test_dataset_drops_items_by_folder_and_source(tmp_path):
    a, b = write_toy_shards(tmp_path / "a", n=10), tmp_path / "b"
    with ShardWriter(b, toy_meta(), shard_size=4) as w:
        for s in toy_samples(10, 256, seed=1):
            w.append(dataclasses.replace(s, key=s.key + "-b", source="perturbed" if s.pair[0] % 2 else "odometry"))
    assert len(FeatureDataset([a, b])) == 20
    kept = FeatureDataset([a, b], drop_sources={str(b): ["odometry"]})
    assert len(kept) == 15 and set(kept.arrays["source"][10:]) == {"perturbed"}
    with pytest.raises(FactError, match="not among the data"):
        FeatureDataset([a], drop_sources={str(b): ["odometry"]})
    with pytest.raises(FactError, match="unknown item sources"):
        FeatureDataset([a, b], drop_sources={str(b): ["icp"]})
