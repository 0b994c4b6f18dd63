"""Pair statistics, statistics trees (export, evaluation, pooling) and their place in a weights file."""

import dataclasses

import numpy as np
import pytest
import torch
from sklearn.ensemble import HistGradientBoostingClassifier
from test_train import TINY

from fact.errors import FactError
from fact.features.local import FEATURE_INDEX, FEATURE_NAMES, SINKHORN_EMPTY
from fact.features.pairstats import STAT_NAMES, pair_statistics
from fact.learn.shards import Sample, ShardMeta, ShardWriter, config_hash
from fact.learn.train import load_config, train
from fact.learn.train_trees import choose_weight, fit_trees
from fact.learn.trees import TreeEnsemble, combine, from_sklearn
from fact.learn.weights import load_model, write_with
from fact.predict import Predictor

FI = FEATURE_INDEX


def constructed_pair(n=200):
    """Target half: joint entropy 3, own 1 (gain 2), range 5 m; source half: gain 0, range 20 m, and a
    quarter of its points without the other cloud in reach (Sinkhorn SINKHORN_EMPTY)."""
    f = np.zeros((2 * n, 8))
    f[n:, FI["origin"]] = 1
    f[:n, FI["entropy_joint"]], f[:n, FI["entropy_own"]] = 3.0, 1.0
    f[n:, FI["entropy_joint"]], f[n:, FI["entropy_own"]] = -1.0, -1.0
    f[:, FI["sinkhorn"]] = np.e - 1  # log1p -> 1
    f[n : n + n // 4, FI["sinkhorn"]] = SINKHORN_EMPTY
    f[:, FI["covisibility_score"]] = np.r_[np.ones(n), np.zeros(n)]
    f[:, FI["count_ratio_joint"]], f[:, FI["count_ratio_own"]] = 0.2, 0.1
    f[:n, FI["range"]], f[n:, FI["range"]] = 5.0, 20.0
    return f


def test_pair_statistics_on_a_constructed_pair():
    s = dict(zip(STAT_NAMES, pair_statistics(constructed_pair())))
    assert len(STAT_NAMES) == len(set(STAT_NAMES)) == 138
    assert s["target.entropy_gain.q10"] == s["target.entropy_gain.q90"] == 2.0
    assert s["source.entropy_gain.mean"] == 0.0 and s["both.entropy_gain.q50"] == 1.0
    assert s["source.log1p_sinkhorn.q10"] == pytest.approx(1.0)  # the empty ones are left out ...
    assert s["source.sinkhorn_empty_share"] == 0.25 and s["target.sinkhorn_empty_share"] == 0.0  # ... and counted
    assert s["both.log_count_ratio.mean"] == pytest.approx(np.log(2))
    assert s["both.entropy_gain.covisibility_weighted_mean"] == 2.0  # only the target points carry weight
    assert s["band0-8m.share"] == s["band16-30m.share"] == 0.5 and s["band8-16m.share"] == 0.0
    assert s["band0-8m.entropy_gain.median"] == 2.0 and s["band16-30m.entropy_gain.median"] == 0.0
    batch = pair_statistics(np.stack([constructed_pair(), constructed_pair()]))
    assert batch.shape == (2, len(STAT_NAMES)) and np.isfinite(batch).all()


def fitted(n_features=len(STAT_NAMES), n=400, seed=0, **kw):
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, n_features))
    y = np.digitize(x[:, 0] + 0.5 * x[:, 3], [-1.0, -0.3, 0.3, 1.0])
    return HistGradientBoostingClassifier(max_iter=20, random_state=0, **kw).fit(x, y), x, y


def test_exported_trees_match_scikit_learn():
    clf, x, _ = fitted()
    trees = TreeEnsemble.from_dict(from_sklearn(clf).to_dict())  # through the weights-file form
    probe = np.random.default_rng(1).normal(size=(50, len(STAT_NAMES)))
    probe[0, 0] = np.nan  # missing values follow the fitted default direction
    np.testing.assert_allclose(np.exp(trees.log_probabilities(probe)), clf.predict_proba(probe), rtol=0, atol=1e-12)
    with pytest.raises(FactError, match="shape"):
        trees.log_probabilities(probe[:, :10])


def test_malformed_or_foreign_trees_are_refused():
    d = from_sklearn(fitted()[0]).to_dict()
    cyclic = {**d, "left": d["left"].clone()}
    cyclic["left"][int(np.flatnonzero(~d["leaf"].numpy())[0])] = 0  # a child pointing back to the root
    with pytest.raises(FactError, match="malformed"):
        TreeEnsemble.from_dict(cyclic)
    with pytest.raises(FactError, match="pairstats"):
        TreeEnsemble.from_dict({**d, "stats_version": "pairstats/0"})
    with pytest.raises(FactError, match="incomplete"):
        TreeEnsemble.from_dict({k: v for k, v in d.items() if k != "value"})


def test_pooling_by_hand():
    net = np.array([[0.5, 0.25, 0.25]])
    tree_logp = np.log([[0.25, 0.25, 0.5]])
    np.testing.assert_allclose(combine(net, tree_logp, 0.0), net)
    np.testing.assert_allclose(combine(net, tree_logp, 1.0), np.exp(tree_logp))
    g = np.sqrt([0.5 * 0.25, 0.25 * 0.25, 0.25 * 0.5])  # geometric mean at weight 1/2
    np.testing.assert_allclose(combine(net, tree_logp, 0.5), [g / g.sum()])


def test_weight_choice_prefers_the_better_pool_and_the_smaller_weight_on_ties():
    labels = np.array([0, 1, 2, 1])
    net = np.full((4, 3), 1 / 3) + np.array([0.1, 0, -0.1])  # says class 0 for all
    trees = np.log(np.eye(3)[labels] * 0.9 + 0.05)  # right everywhere
    w, scores = choose_weight(net, trees, labels, None)
    assert scores[0.0] < scores[w] == max(scores.values()) and w == min(k for k, v in scores.items() if v == scores[w])
    w, _ = choose_weight(np.eye(3)[labels] * 0.9 + 0.05, trees, labels, None)
    assert w == 0.0  # the network alone is as good: no trees


def gain_shards(root, n=80, n_points=128):
    """Toy shards with the real feature names: the class is in the joint-minus-own entropy level."""
    meta = ShardMeta(task="pcr", feature_names=FEATURE_NAMES, n_points=n_points, config_hash=config_hash({"gain": 1}))
    rng = np.random.default_rng(0)
    with ShardWriter(root, meta, shard_size=16) as w:
        for i in range(n):
            label = i % 5
            f = rng.normal(size=(n_points, 8)).astype(np.float32)
            f[:, FI["origin"]] = np.arange(n_points) >= n_points // 2
            f[:, FI["entropy_joint"]] += 0.8 * label
            f[:, FI["sinkhorn"]] = np.abs(f[:, FI["sinkhorn"]])
            f[:, FI["count_ratio_joint"]] = f[:, FI["count_ratio_own"]] = 0.1
            coords = (rng.normal(size=(n_points, 3)) * 10).astype(np.float32)
            w.append(Sample(key=f"scene{i % 8}:{i}", coords=coords, features=f, eps=[0.01, 0.05, 0.2, 0.4, 1.0][label],
                            label=label, scene_id=f"scene{i % 8}", sensor="hdl64", pair=(i, i + 1), source="odometry"))  # fmt: skip
    return root


def test_train_trees_adds_trees_the_predictor_uses(tmp_path):
    data = gain_shards(tmp_path / "shards")
    scenes = {"train_scenes": [f"scene{i}" for i in range(6)], "val_scenes": ["scene6", "scene7"]}
    cfg = load_config(data=[data], out=tmp_path / "run", model="small", model_overrides=TINY, batch_size=8, lr=1e-6,
                      epochs=1, progress=False, balance="weights", **scenes)  # fmt: skip
    train(cfg)  # a network that has learnt nothing (lr 1e-6, one epoch)
    net_file, out = tmp_path / "run" / "model.pt", tmp_path / "with_trees.pt"
    with pytest.raises(FactError, match="balance"):
        fit_trees(cfg.model_copy(update={"balance": "none"}), net_file, out, progress=False)
    result = fit_trees(cfg, net_file, out, progress=False)
    assert result["weight"] > 0 and result["val_score"] > result["val_score_network"]
    torch.load(out, weights_only=True)
    loaded = load_model(out)
    assert loaded.trees is not None and loaded.trees.weight == result["weight"]
    assert loaded.meta["trees_trained_on"]["n_val"] == 20
    before, after = load_model(net_file).model.state_dict(), loaded.model.state_dict()
    assert all(torch.equal(before[k], after[k]) for k in before)  # the network is kept as it was
    z = np.load(sorted(data.glob("shard_*.npz"))[0])
    with_trees, alone = Predictor(loaded), Predictor(dataclasses.replace(loaded, trees=None))
    p, q = (
        with_trees.probabilities(z["coords"], z["features"]),
        alone.probabilities(z["coords"], z["features"]),
    )
    assert p.shape == q.shape == (16, 5) and np.allclose(p.sum(1), 1, atol=1e-5)
    assert (p.argmax(1) == z["label"]).mean() > (q.argmax(1) == z["label"]).mean()
    # A weights file whose trees do not fit is refused with a clear error.
    bad = {**loaded.meta["trees"], "baseline": loaded.meta["trees"]["baseline"][:3]}
    with pytest.raises(FactError, match="malformed"):
        write_with(out, tmp_path / "bad.pt", trees=bad)
