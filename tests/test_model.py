import numpy as np
import pytest
import torch

from fact.errors import FactError
from fact.learn.model import (
    ModelConfig,
    build_model,
    count_parameters,
    farthest_point_sample,
    knn,
    model_config,
    predict_proba,
)
from fact.learn.modelfile import resolve_weights
from fact.learn.weights import load_model, save_model, with_prior

FEATURES = [f"f{i}" for i in range(8)]
TINY = dict(npoints=64, nblocks=2, base_channels=8, transformer_dim=16, head_hidden=(16, 8))


@pytest.fixture(autouse=True)
def one_thread():
    """One torch thread: on a shared 2-core machine, two spinning threads make small ops 10-30x slower."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def inputs(b=2, n=256, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(b, n, 3, generator=g) * 10, torch.randn(b, n, 8, generator=g)


@pytest.mark.parametrize("preset", ["paper", "small"])
@pytest.mark.parametrize(("head", "n_classes", "shape"), [("classification", 5, (2, 5)), ("classification", 10, (2, 10)), ("regression", 5, (2,))])  # fmt: skip
def test_output_shapes(preset, head, n_classes, shape):
    torch.manual_seed(0)
    model = build_model(model_config(preset, head=head, n_classes=n_classes))
    coords, feats = inputs(n=128)
    out = model(coords, feats)
    assert out.shape == shape and out.dtype == torch.float32 and torch.isfinite(out).all()
    if head == "regression":
        assert (out >= 0).all()
    out.sum().backward()
    assert all(torch.isfinite(p.grad).all() for p in model.parameters() if p.grad is not None)


def test_presets():
    paper, small = ModelConfig.paper(), ModelConfig.small()
    assert (paper.npoints, paper.transformer_dim, paper.nblocks, paper.nneighbor) == (2048, 256, 4, 16)
    assert (small.npoints, small.transformer_dim) == (1024, 64)
    assert ModelConfig.from_dict(paper.to_dict()) == paper
    assert model_config("small", dropout=0.0).dropout == 0.0
    with pytest.raises(ValueError):
        model_config("huge")
    model = build_model(paper)
    assert model.head[-1].out_features == 5 and model.fc_in[0].in_features == 11
    assert [d.lin2.out_features for d in model.downs] == [64, 128, 256, 512]
    assert count_parameters(build_model(small)) < count_parameters(model)


def test_knn_matches_brute_force():
    g = torch.Generator().manual_seed(1)
    pts, query = torch.randn(2, 50, 3, generator=g), torch.randn(2, 7, 3, generator=g)
    idx = knn(query, pts, 5)
    d = ((query[:, :, None] - pts[:, None]) ** 2).sum(-1).numpy()
    expected = np.argsort(d, axis=-1)[..., :5]
    np.testing.assert_array_equal(idx.numpy(), expected)
    assert knn(pts[:, :3], pts[:, :3], 16).shape == (2, 3, 3)  # k capped by the number of points


def test_fps_picks_far_points():
    g = torch.Generator().manual_seed(2)
    corners = torch.tensor([[x, y, z] for x in (-5.0, 5.0) for y in (-5.0, 5.0) for z in (-5.0, 5.0)])
    pts = torch.cat([torch.rand(40, 3, generator=g) - 0.5, corners])[torch.randperm(48, generator=g)]
    idx = farthest_point_sample(pts[None], 8)[0]
    assert sorted(map(tuple, pts[idx].tolist())) == sorted(map(tuple, corners.tolist()))
    # Against a plain greedy reference from the same start.
    x = torch.randn(1, 100, 3, generator=g)
    got = farthest_point_sample(x, 10)[0].tolist()
    p = x[0].numpy()
    ref = [int(np.argmax(((p - p.mean(0)) ** 2).sum(1)))]
    for _ in range(9):
        dmin = np.min([((p - p[j]) ** 2).sum(1) for j in ref], axis=0)
        ref.append(int(np.argmax(dmin)))
    assert got == ref


def test_permutation_invariance():
    torch.manual_seed(0)
    model = build_model(ModelConfig.small(**TINY)).eval()
    coords, feats = inputs(n=64)
    perm = torch.randperm(64)
    with torch.no_grad():
        torch.testing.assert_close(model(coords, feats), model(coords[:, perm], feats[:, perm]), rtol=1e-4, atol=1e-5)


def test_predict_proba():
    model = build_model(ModelConfig.small(**TINY)).train()
    p = predict_proba(model, *inputs(n=64))
    assert p.shape == (2, 5) and torch.allclose(p.sum(-1), torch.ones(2)) and model.training
    with pytest.raises(ValueError):
        predict_proba(build_model(ModelConfig.small(**TINY, head="regression")), *inputs(n=64))


def _saved(tmp_path, **meta):
    torch.manual_seed(0)
    config = ModelConfig.small(**TINY)
    model = build_model(config)
    model.set_input_stats(torch.arange(11.0), torch.full((11,), 2.0))
    info = {"task": "pcr", "feature_names": FEATURES, "trained_on": {"scenes": ["a"]}, "metrics": {"acc": 0.9}}
    path = save_model(tmp_path / "m.pt", model, config, {**info, **meta})
    return model, path


def test_weights_round_trip_weights_only(tmp_path):
    model, path = _saved(tmp_path)
    raw = torch.load(path, weights_only=True)
    assert raw["task"] == "pcr" and raw["class_bounds_m"] == [0.03, 0.1, 0.25, 0.5] and raw["n_classes"] == 5
    loaded = load_model(path, feature_names=FEATURES)
    assert not loaded.model.training and loaded.config == model.config and loaded.meta["metrics"] == {"acc": 0.9}
    coords, feats = inputs(n=64)
    with torch.no_grad():
        torch.testing.assert_close(loaded.model(coords, feats), model.eval()(coords, feats))


def test_with_prior_by_hand():
    p = np.array([[0.5, 0.5], [0.2, 0.8]], np.float32)
    q = with_prior(p, np.array([0.75, 0.25]))
    # (0.375, 0.125) / 0.5 and (0.15, 0.2) / 0.35
    np.testing.assert_allclose(q, [[0.75, 0.25], [3 / 7, 4 / 7]], rtol=1e-6)
    assert q.dtype == np.float32 and with_prior(p, None) is p


def test_weights_metadata_errors(tmp_path):
    _, path = _saved(tmp_path)
    with pytest.raises(FactError, match="features"):
        load_model(path, feature_names=FEATURES[::-1])
    with pytest.raises(FactError, match="task"):
        load_model(path, feature_names=FEATURES, task="synthetic")
    raw = torch.load(path, weights_only=True)
    for change, message in [
        ({"class_bounds_m": [0.05, 0.1, 0.25, 0.5]}, "class bounds"),
        ({"n_classes": 10}, "classes"),
        ({"model_config": {**raw["model_config"], "wings": 2}}, "model_config"),
        ({"feature_names": FEATURES[:7]}, "feature names"),
        ({"class_prior": [0.5, 0.5]}, "class_prior"),
        ({"class_prior": [0.5, 0.5, 0.0, 0.0, 0.0]}, "class_prior"),
    ]:
        torch.save({**raw, **change}, tmp_path / "bad.pt")
        with pytest.raises(FactError, match=message):
            load_model(tmp_path / "bad.pt", feature_names=FEATURES)
    torch.save({k: v for k, v in raw.items() if k != "model_config"}, tmp_path / "bad.pt")
    with pytest.raises(FactError, match="missing model_config"):
        load_model(tmp_path / "bad.pt")
    torch.save({**raw, "state_dict": {}}, tmp_path / "bad.pt")
    with pytest.raises(FactError, match="do not fit"):
        load_model(tmp_path / "bad.pt", feature_names=FEATURES)
    (tmp_path / "junk.pt").write_bytes(b"not a torch file")
    with pytest.raises(FactError, match="cannot read"):
        load_model(tmp_path / "junk.pt")
    with pytest.raises(FactError, match="shipped models"):
        load_model("no_such_model")
    assert resolve_weights("pcr").parts[-2:] == ("models", "pcr.pt")
    with pytest.raises(TypeError):
        _saved(tmp_path, trained_on={"x": object()})
