"""`fact simulate` end to end on the tiny recipe: ground truth kept, real registration, loop edges."""

from pathlib import Path

import numpy as np

from fact.cli import app
from fact.cliutil import run_app
from fact.scene import load_scene

RECIPES = Path(__file__).resolve().parent.parent / "scenes"


def test_simulate_tiny(tmp_path):
    out = tmp_path / "tiny"
    assert run_app(app, "fact", ["simulate", str(RECIPES / "tiny.yaml"), "--out", str(out)]) == 0
    scene = load_scene(out)
    assert len(scene) == 8 and scene.gt_poses is not None
    kinds = [e.kind for e in scene.edges]
    assert kinds.count("odometry") == 7 and kinds.count("loop") >= 1
    # The estimate comes from registration, not from the ground truth, but is close in this easy street.
    assert not np.array_equal(scene.poses, scene.gt_poses)
    errors = [scene.true_epsilon(e) for e in scene.edges]
    assert max(errors) < 0.05, errors
    for e in scene.edges:
        assert not np.allclose(e.information, np.eye(6))


def test_simulate_bad_recipe(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nworld: {style: moon}\ndrive: {n_scans: 3}\n")
    assert run_app(app, "fact", ["simulate", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "bad.yaml" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()
