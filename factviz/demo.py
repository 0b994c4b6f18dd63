"""The embedded demo scene: simulated once into the cache and scored by the shipped model (cached too)."""

from __future__ import annotations

from pathlib import Path

DEMO_RECIPE = Path(__file__).resolve().parent / "demo.yaml"  # package data: the demo works from an installed wheel


def prepare_demo(cache: str | Path | None = None, model: str = "pcr", score: bool = True) -> Path:
    """Folder of the demo scene with its predictions.json, simulating and scoring what the cache lacks.

    Predictions made by other weights than the shipped model's, or in an older format, are replaced. With
    ``score`` False they are only removed: the viewer scores the scene in the background as it opens.
    """
    from fact.io.scene import load_scene
    from fact.predict import Predictor, predict_scene
    from fact.sim.cache import cached_scene
    from fact.verdicts import PREDICTIONS_FORMAT, predictions_json, predictions_stamp, write_predictions

    root = cached_scene(DEMO_RECIPE, cache)
    predictor = Predictor(model)
    if predictions_stamp(root / "predictions.json") != (predictor.model_id, PREDICTIONS_FORMAT):  # missing or stale
        if not score:
            (root / "predictions.json").unlink(missing_ok=True)
            return root
        scene = load_scene(root)
        preds = predict_scene(scene, predictor)
        doc = predictions_json(model, preds, scene, model_id=predictor.model_id)
        write_predictions(root / "predictions.json", doc)
    return root
