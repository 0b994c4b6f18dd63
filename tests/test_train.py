import dataclasses
import json

import numpy as np
import pytest
import torch
import yaml
from test_shards import TOY_FEATURES, toy_meta, toy_samples, write_toy_shards

from fact.errors import FactError
from fact.learn.metrics import class_figures
from fact.learn.shards import FeatureDataset, ShardWriter
from fact.learn.train import (
    class_prior,
    class_weights,
    eval_loader,
    evaluate,
    input_stats,
    load_config,
    train,
)
from fact.learn.weights import load_model

TINY = {
    "npoints": 128,
    "nblocks": 2,
    "base_channels": 8,
    "transformer_dim": 16,
    "head_hidden": [32, 16],
    "dropout": 0.0,
}
SCENES = {"train_scenes": [f"scene{i}" for i in range(6)], "val_scenes": ["scene6", "scene7"]}


@pytest.fixture(autouse=True)
def one_thread():
    """One torch thread: on a shared 2-core machine, two spinning threads make small ops 10-30x slower."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    """64 samples of 128 points, classes 0 and 4 told apart by the mean of feature 0."""
    return write_toy_shards(tmp_path_factory.mktemp("toy"), n=64, n_points=128, classes=(0, 4))


def toy_config(data, out, **kw):
    base = dict(data=[data], out=out, model="small", model_overrides=TINY, batch_size=4, lr=1e-2, progress=False)
    return load_config(**{**base, **SCENES, **kw})


def test_smoke_training_learns_toy_set(toy, tmp_path):
    result = train(toy_config(toy, tmp_path, epochs=3))
    assert float(np.float64(1e-300) * np.float64(1e-15)) != 0.0  # subnormal flushing is off again
    ds = FeatureDataset(toy, scenes=SCENES["train_scenes"])
    loaded = load_model(tmp_path / "model.pt", feature_names=list(TOY_FEATURES), task="pcr")
    metrics = evaluate(loaded.model, eval_loader(ds, 16))
    assert metrics["accuracy"] > 0.9, metrics["confusion"]
    assert metrics["probabilities"].shape == (len(ds), 5) and len(metrics["keys"]) == len(ds)
    lines = [json.loads(ln) for ln in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    assert [r["epoch"] for r in lines] == [1, 2, 3] and 1 <= result["best_epoch"] <= 3
    resolved = yaml.safe_load((tmp_path / "config.yaml").read_text())
    assert resolved["lr"] == 1e-2 and resolved["network"]["transformer_dim"] == 16
    assert json.loads((tmp_path / "splits.json").read_text())["val"] == ["scene6", "scene7"]
    for name in ("last.pt", "best.pt"):
        torch.load(tmp_path / name, weights_only=True)
    with pytest.raises(FactError, match="resume"):
        train(toy_config(toy, tmp_path, epochs=3))


class Kill(Exception):
    pass


def test_resume_after_kill_matches_uninterrupted_run(toy, tmp_path):
    kw = dict(epochs=3, augment=True, model_overrides={**TINY, "dropout": 0.2})
    train(toy_config(toy, tmp_path / "a", **kw))

    def kill_after_two(epoch, record):
        if epoch == 2:
            raise Kill

    with pytest.raises(Kill):
        train(toy_config(toy, tmp_path / "b", **kw), on_epoch_end=kill_after_two)
    assert torch.load(tmp_path / "b" / "last.pt", weights_only=True)["epoch"] == 2
    with pytest.raises(FactError, match="lr"):
        train(toy_config(toy, tmp_path / "b", resume=True, **{**kw, "lr": 1e-3}))
    train(toy_config(toy, tmp_path / "b", resume=True, **kw))
    a = torch.load(tmp_path / "a" / "last.pt", weights_only=True)
    b = torch.load(tmp_path / "b" / "last.pt", weights_only=True)
    assert b["epoch"] == 3 and a["best_epoch"] == b["best_epoch"]
    for k in a["model"]:
        torch.testing.assert_close(a["model"][k], b["model"][k], rtol=0, atol=0)
    assert a["optimizer"]["state"][0]["step"] == b["optimizer"]["state"][0]["step"]
    assert a["scheduler"]["last_epoch"] == b["scheduler"]["last_epoch"] == 3
    lines_a = (tmp_path / "a" / "metrics.jsonl").read_text().splitlines()
    lines_b = (tmp_path / "b" / "metrics.jsonl").read_text().splitlines()
    strip = [{k: v for k, v in json.loads(ln).items() if k != "time_s"} for ln in lines_a]
    assert strip == [{k: v for k, v in json.loads(ln).items() if k != "time_s"} for ln in lines_b]


def test_balanced_sampling_and_regression_run(toy, tmp_path):
    train(toy_config(toy, tmp_path / "s", epochs=1, balance="sampler"))
    train(toy_config(toy, tmp_path / "w", epochs=1, balance="weights"))
    # A balanced run stores the training class shares as its decision prior; an unbalanced one none.
    labels = FeatureDataset(toy, scenes=SCENES["train_scenes"]).labels
    shares = np.bincount(labels, minlength=5) / len(labels)
    prior = load_model(tmp_path / "w" / "model.pt", feature_names=list(TOY_FEATURES)).class_prior
    assert prior == pytest.approx(np.maximum(shares, 1e-3)) and prior[1] == 1e-3  # class 1 absent: floored
    assert load_model(tmp_path / "s" / "model.pt", feature_names=list(TOY_FEATURES)).class_prior == pytest.approx(prior)
    train(toy_config(toy, tmp_path / "r", epochs=1, head="regression"))
    loaded = load_model(tmp_path / "r" / "model.pt", feature_names=list(TOY_FEATURES))
    assert loaded.class_prior is None  # a regressed epsilon has no class prior
    ds = FeatureDataset(toy, scenes=["scene7"], n_points=128)
    m = evaluate(loaded.model, eval_loader(ds, 8))
    assert m["eps_pred"].shape == (len(ds),) and (m["eps_pred"] >= 0).all()


def test_class_figures_by_hand():
    labels = np.array([0, 0, 1, 2, 4, 4])
    pred = np.array([0, 1, 1, 4, 4, 3])
    m = class_figures(labels, pred, 5)
    assert m["accuracy"] == pytest.approx(3 / 6)
    # recall per present class: 0 -> 1/2, 1 -> 1, 2 -> 0, 4 -> 1/2 (class 3 absent)
    assert m["mean_class_accuracy"] == pytest.approx((0.5 + 1 + 0 + 0.5) / 4)
    assert m["within_one"] == pytest.approx(5 / 6)
    assert m["confusion"][2][4] == 1 and sum(map(sum, m["confusion"])) == 6
    assert m["score"] == pytest.approx(0.7 * 0.5 + 0.3 * 0.5)


def test_class_prior_only_for_balanced_runs():
    labels = np.array([0, 0, 0, 2])
    assert class_prior(labels, 3, "none") is None
    assert class_prior(labels, 3, "weights").tolist() == pytest.approx([0.75, 1e-3, 0.25])


def test_class_weights_and_input_stats(toy):
    w = class_weights(np.array([0, 0, 0, 1]), 3)
    assert w.tolist() == pytest.approx([4 / 9, 4 / 3, 0.0])
    ds = FeatureDataset(toy, augment=True)
    mean, std = input_stats(ds, coords_in_input=True)
    assert mean.shape == std.shape == (11,) and mean[0] == mean[1] == 0.0 and std[0] == std[1]
    assert mean[3] == pytest.approx(ds.arrays["features"][..., 0].mean(), rel=1e-6)


def test_config_from_yaml(tmp_path):
    path = tmp_path / "train.yaml"
    path.write_text(yaml.safe_dump({"data": ["x"], "out": "y", "model": "small", "epochs": 7}))
    config = load_config(path, batch_size=4)
    assert (config.epochs, config.batch_size, config.lr, config.weight_decay) == (7, 4, 1e-4, 1e-4)
    with pytest.raises(FactError, match="invalid"):
        load_config(path, epoch=3)


def test_bad_model_overrides_and_empty_split(toy, tmp_path):
    with pytest.raises(FactError, match="model_overrides"):
        train(toy_config(toy, tmp_path / "a", epochs=1, model_overrides={"wings": 2}))
    with pytest.raises(FactError, match="empty split"):
        train(toy_config(toy, tmp_path / "b", epochs=1, val_scenes=["nowhere"]))


def test_explicit_held_out_scenes_leave_the_rest_for_training(toy, tmp_path):
    from fact.learn.train import resolve_splits

    cfg = toy_config(toy, tmp_path / "run", train_scenes=None, val_scenes=["scene6"], test_scenes=["scene7"])
    splits = resolve_splits(cfg)
    assert splits["val"] == ["scene6"] and splits["test"] == ["scene7"]
    assert "scene6" not in splits["train"] and "scene7" not in splits["train"] and len(splits["train"]) >= 6


def test_init_from_starts_at_the_given_weights(toy, tmp_path):
    train(toy_config(toy, tmp_path / "a", epochs=1))
    first = load_model(tmp_path / "a" / "model.pt", feature_names=list(TOY_FEATURES), task="pcr").model
    start = dict(first.named_parameters())
    train(toy_config(toy, tmp_path / "b", epochs=1, lr=0.0, weight_decay=0.0, init_from=tmp_path / "a" / "model.pt"))
    got = load_model(tmp_path / "b" / "model.pt", feature_names=list(TOY_FEATURES), task="pcr").model
    assert all(torch.equal(start[k], p) for k, p in got.named_parameters())  # (batch-norm statistics still move)
    assert torch.equal(first.input_mean, got.input_mean)
    with pytest.raises(FactError, match="another network configuration"):
        train(toy_config(toy, tmp_path / "c", epochs=1, model_overrides={**TINY, "transformer_dim": 8},
                         init_from=tmp_path / "a" / "model.pt"))  # fmt: skip


def test_init_from_another_head_takes_the_body_and_a_fresh_output(toy, tmp_path):
    train(toy_config(toy, tmp_path / "a", epochs=1))
    first = dict(load_model(tmp_path / "a" / "model.pt", feature_names=list(TOY_FEATURES)).model.named_parameters())
    train(toy_config(toy, tmp_path / "r", epochs=1, lr=0.0, weight_decay=0.0, head="regression",
                     init_from=tmp_path / "a" / "model.pt"))  # fmt: skip
    got = dict(load_model(tmp_path / "r" / "model.pt", feature_names=list(TOY_FEATURES)).model.named_parameters())
    same = {k for k, p in got.items() if first[k].shape == p.shape and torch.equal(first[k], p)}
    assert len(same) == len(got) - 2  # all but the output layer's weight and bias
    assert {k for k in got if k not in same} == {k for k in got if got[k].shape != first[k].shape}
    from fact.learn.infer import TTA_DRAWS, regressed_epsilon  # the regression head's epsilon, as the network gives it

    reg = load_model(tmp_path / "r" / "model.pt", feature_names=list(TOY_FEATURES))
    rng = np.random.default_rng(0)
    coords, feats = rng.normal(size=(3, 128, 3)).astype(np.float32), rng.normal(size=(3, 128, 8)).astype(np.float32)
    with torch.no_grad():
        direct = reg.model(torch.from_numpy(coords), torch.from_numpy(feats)).numpy()
    assert regressed_epsilon(reg, coords, feats) == pytest.approx(direct, rel=1e-5) and (direct > 0).all()
    coords2, feats2 = np.concatenate([coords, coords], 1), np.concatenate([feats, feats], 1)  # 256 points: 4 draws
    gen, draws = torch.Generator().manual_seed(0), []
    with torch.no_grad():
        for _ in range(TTA_DRAWS):
            idx = torch.randperm(256, generator=gen)[:128]
            draws.append(reg.model(torch.from_numpy(coords2)[:, idx], torch.from_numpy(feats2)[:, idx]).numpy())
    assert regressed_epsilon(reg, coords2, feats2) == pytest.approx(np.mean(draws, 0), rel=1e-5)


def test_distillation_keeps_the_network_near_its_teacher(toy, tmp_path):
    train(toy_config(toy, tmp_path / "teacher", epochs=3))
    teacher = tmp_path / "teacher" / "model.pt"
    ds = FeatureDataset(toy, scenes=SCENES["val_scenes"])

    def probs(path):  # class probabilities on the validation items
        net = load_model(path, feature_names=list(TOY_FEATURES), task="pcr").model.eval()
        with torch.no_grad():
            return torch.cat([torch.softmax(net(b["coords"], b["features"]), -1) for b in eval_loader(ds, 16)])

    p_teacher = probs(teacher)

    def gap(run):  # mean |p_student - p_teacher|
        return float((probs(run / "model.pt") - p_teacher).abs().mean())

    # labels flipped 0 <-> 4: the task loss drags the network away, a full-weight distillation holds it
    flipped = tmp_path / "flipped"
    with ShardWriter(flipped, toy_meta(128)) as w:
        for s in toy_samples(64, 128, classes=(0, 4)):
            w.append(dataclasses.replace(s, label=4 - s.label))
    kw = dict(epochs=2, lr=3e-3, init_from=teacher)
    train(toy_config(flipped, tmp_path / "plain", **kw))
    train(toy_config(flipped, tmp_path / "held", distill_from=teacher, distill_weight=1.0, **kw))
    assert gap(tmp_path / "held") < 0.5 * gap(tmp_path / "plain")
    with pytest.raises(FactError, match="another network configuration"):
        train(toy_config(toy, tmp_path / "bad", epochs=1, model_overrides={**TINY, "transformer_dim": 8},
                         distill_from=teacher))  # fmt: skip
