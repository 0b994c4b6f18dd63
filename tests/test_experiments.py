"""The experiments' items (fact.eval.experiments): which pairs, at which transforms, and the CorAl grid asked."""

import numpy as np
import pytest
from simdrive import urban_drive

from fact.eval.experiments import Plan, coral_grid, scene_items
from fact.geometry import relative, rotation_angle


@pytest.fixture(scope="module")
def scene():
    return urban_drive("items", 4, 6)


def test_items_are_a_seeded_subset_and_the_synthetic_levels_are_exact(scene):
    plan = Plan(registered=(), errors=(), validation=(), edges_per_scene=3, synthetic_per_scene=2)
    items = scene_items(scene, plan, 7, synthetic=True)
    assert items == scene_items(scene, plan, 7, synthetic=True)  # the same seed, the same items
    edges = [it for it in items if it.kind == "edge"]
    synth = [it for it in items if it.kind == "synthetic"]
    assert len(edges) == 3 and len(synth) == 2 * 3 and len({it.key for it in items}) == len(items)
    for it in synth:
        T_true = relative(scene.gt_poses[it.target], scene.gt_poses[it.source])
        delta = np.linalg.inv(T_true) @ np.asarray(it.T).reshape(4, 4)  # the perturbation in the source frame
        assert rotation_angle(delta) == pytest.approx(0.01 * it.level, abs=1e-7)
        assert np.linalg.norm(delta[:2, 3]) == pytest.approx(0.1 * it.level, abs=1e-6) and abs(delta[2, 3]) < 1e-6
    assert not [it for it in scene_items(scene, plan, 7, synthetic=False) if it.kind == "synthetic"]


def test_coral_grid_of_named_settings():
    assert coral_grid(["r0.3-2_q0.1", "r0.5-3_q0"]) == (((0.3, 2.0), (0.5, 3.0)), (0.0, 0.1))
    assert len(coral_grid()[0]) == 3 and 0.0 in coral_grid()[1]


def test_models_are_grouped_by_items_and_features_and_the_finetuned_one_by_sensor():
    from types import SimpleNamespace

    from fact.eval.experiments import Models, model_groups

    def model(**options):
        return SimpleNamespace(ready=lambda: SimpleNamespace(feature_options=options))

    pcr, reg, syn, ft = model(r=1), model(r=1), model(r=1), model(r=2)
    models = Models(pcr, reg, syn, ft)
    names = lambda groups: [(kind, [n for n, _ in g]) for kind, g in groups]  # noqa: E731
    assert names(model_groups(models, "hdl64")) == [("edge", ["pcr", "regression"]), ("synthetic", ["synthetic"]),
                                                    ("edge", ["finetuned"])]  # fmt: skip
    assert names(model_groups(models, "hdl32")) == [("edge", ["pcr", "regression"]), ("synthetic", ["synthetic"])]
    assert names(model_groups(Models(pcr, finetuned=model(r=1)), "hdl64")) == [("edge", ["pcr", "finetuned"])]
