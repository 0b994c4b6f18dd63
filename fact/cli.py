"""The `fact` command: import, simulate, register and export scenes (thin: validates, defers heavy imports)."""

from __future__ import annotations

import sys
from pathlib import Path

import typer

from fact.cliutil import run_app
from fact.errors import FactError

app = typer.Typer(add_completion=False, no_args_is_help=True, help="FACT: misalignment classification for lidar maps.")
import_app = typer.Typer(no_args_is_help=True, help="Import a dataset into a native scene folder.")
app.add_typer(import_app, name="import")


def _odometry(method: str):
    from fact.odometry import make_odometry

    return make_odometry(method)


@import_app.command("kitti")
def import_kitti_cmd(
    root: Path = typer.Argument(..., help="KITTI odometry root (holds sequences/ and optionally poses/)"),
    out: Path = typer.Option(..., "--out", help="scene folder to write"),
    sequence: str = typer.Option("00", help="sequence number, e.g. 00"),
    poses: Path | None = typer.Option(None, help="estimated trajectory, KITTI camera convention"),
    sensor: str = typer.Option("hdl64", help="hdl64 or hdl32"),
    first: int = typer.Option(0, help="first scan index"),
    last: int | None = typer.Option(None, help="last scan index (inclusive)"),
    step: int = typer.Option(1, help="keep every step-th scan"),
    odometry: str = typer.Option("icp_p2l", help="odometry when --poses is not given: icp_p2l, gicp or kiss"),
) -> None:
    """KITTI odometry layout: velodyne bins, calib.txt (Tr), poses/XX.txt ground truth."""
    from fact.formats.kitti import import_kitti
    from fact.scene import save_scene

    scene = import_kitti(
        root, sequence, poses_path=poses, sensor=sensor, first=first, last=last, step=step,
        odometry=None if poses else _odometry(odometry),
    )
    save_scene(scene, out)
    typer.echo(f"wrote {out}: {len(scene)} scans, {len(scene.edges)} edges")


@import_app.command("folder")
def import_folder_cmd(
    scans: Path = typer.Argument(..., help="folder of .ply/.pcd/.bin scans (sorted by name)"),
    poses: Path = typer.Option(..., help="trajectory file, one pose per scan"),
    out: Path = typer.Option(..., "--out", help="scene folder to write"),
    pose_format: str = typer.Option("kitti", help="kitti or tum"),
    sensor: str = typer.Option("hdl32", help="hdl32 or hdl64"),
) -> None:
    """A folder of scans plus a KITTI or TUM trajectory."""
    from fact.formats.folder import import_folder
    from fact.scene import save_scene

    scene = import_folder(scans, poses, pose_format=pose_format, sensor=sensor)
    save_scene(scene, out)
    typer.echo(f"wrote {out}: {len(scene)} scans, {len(scene.edges)} edges")


@import_app.command("nuscenes")
def import_nuscenes_cmd(
    dataroot: Path = typer.Argument(..., help="nuScenes data root"),
    scene: str = typer.Option(..., help="scene name, e.g. scene-0061"),
    out: Path = typer.Option(..., "--out", help="scene folder to write"),
    version: str = typer.Option("v1.0-mini", help="table version folder"),
    odometry: str = typer.Option("icp_p2l", help="odometry for the estimate: icp_p2l, gicp, kiss or none (= ground truth)"),
) -> None:
    """nuScenes LIDAR_TOP sweeps of one scene; poses from ego_pose x calibrated_sensor are the ground truth."""
    from fact.formats.nuscenes import import_nuscenes
    from fact.scene import save_scene

    odo = None if odometry == "none" else _odometry(odometry)
    result = import_nuscenes(dataroot, version=version, scene_name=scene, odometry=odo, use_gt_as_estimate=odo is None)
    save_scene(result, out)
    typer.echo(f"wrote {out}: {len(result)} scans, {len(result.edges)} edges")


@app.command()
def simulate(
    recipe: Path = typer.Argument(..., help="scene recipe YAML (see scenes/)"),
    out: Path = typer.Option(..., "--out", help="scene folder to write"),
    seed: int | None = typer.Option(None, help="override the recipe's seed"),
) -> None:
    """Simulate a world, drive a lidar through it and register the scans (ground truth kept)."""
    from fact.scene import save_scene
    from fact.sim.recipe import load_recipe
    from fact.sim.simulate import simulate_scene

    rec = load_recipe(recipe)
    if seed is not None:
        rec = rec.model_copy(update={"seed": seed})
    scene = simulate_scene(rec)
    save_scene(scene, out)
    typer.echo(f"wrote {out}: {len(scene)} scans, {len(scene.edges)} edges")


@app.command()
def register(
    scene_dir: Path = typer.Argument(..., help="scene folder"),
    method: str = typer.Option("icp_p2l", help="icp_p2l, gicp or kiss"),
    loops: bool = typer.Option(True, help="also search and register loop closures"),
) -> None:
    """Estimate the poses of a scene by odometry (replaces poses and graph)."""
    from fact.mapping import register_scene
    from fact.scene import load_scene, save_scene

    scene = load_scene(scene_dir)
    scene.scans = list(scene.scans)  # read all before the folder is replaced
    register_scene(scene, method=method, loops=loops)
    save_scene(scene, scene_dir)
    typer.echo(f"registered {scene_dir}: {len(scene.edges)} edges")


@app.command("export")
def export_cmd(
    scene_dir: Path = typer.Argument(..., help="scene folder"),
    out: Path = typer.Option(..., "--out", help="output folder"),
    voxel: float = typer.Option(0.2, help="voxel size of the merged map in metres"),
) -> None:
    """Merged map (PLY, PCD), poses (KITTI, TUM) and graph (g2o) of a scene."""
    from fact.export import export_scene
    from fact.scene import load_scene

    written = export_scene(load_scene(scene_dir), out, voxel_m=voxel)
    typer.echo("wrote " + ", ".join(str(p) for p in written.values()))


dataset_app = typer.Typer(no_args_is_help=True, help="Build feature datasets from simulated scenes.")
app.add_typer(dataset_app, name="dataset")


@dataset_app.command("build")
def dataset_build(
    out: Path = typer.Option(..., "--out", help="shard folder (resumed when it exists)"),
    task: str = typer.Option("pcr", help="pcr (5 epsilon classes) or synthetic (10 CorAl levels)"),
    scenes: int = typer.Option(40, help="number of simulated scenes"),
    scans: int = typer.Option(24, help="scans per scene"),
    gaps: str = typer.Option("1,2,3", help="scan-index gaps of the pairs"),
    styles: str = typer.Option("", help="comma list of world styles (default all)"),
    sensors: str = typer.Option("", help="comma list of sensors (default hdl32,hdl64)"),
    seed: int = typer.Option(0, help="seed of the scene generator"),
    workers: int = typer.Option(2, help="parallel workers"),
) -> None:
    """Simulate scenes, make registered pairs, extract features into resumable shards."""
    from fact.dataset import SENSORS, STYLES, BuildConfig, build_dataset, styles_sensors

    if task not in ("pcr", "synthetic"):
        raise FactError(f"unknown task {task!r}; choose pcr or synthetic")
    cfg = BuildConfig(task=task, n_scenes=scenes, scans_per_scene=scans, gaps=tuple(int(g) for g in gaps.split(",")),
                      styles=styles_sensors(styles, STYLES), sensors=styles_sensors(sensors, SENSORS), seed=seed,
                      workers=workers)  # fmt: skip
    hist = build_dataset(cfg, out)
    typer.echo(f"{out}: samples per class {hist}")


@app.command()
def train(
    config: Path | None = typer.Argument(None, help="training YAML (see fact/train.py TrainConfig)"),
    data: str = typer.Option("", help="comma list of shard folders (overrides the YAML)"),
    out: Path | None = typer.Option(None, help="run folder (override the YAML)"),
    model: str | None = typer.Option(None, help="paper or small"),
    epochs: int | None = typer.Option(None, help="number of epochs"),
    resume: bool = typer.Option(False, help="continue from the run folder's last checkpoint"),
) -> None:
    """Train a classifier on feature shards (checkpoint every epoch; --resume continues)."""
    from fact.train import load_config
    from fact.train import train as run

    folders = [Path(d) for d in data.split(",") if d]
    over = {k: v for k, v in dict(data=folders, out=out, model=model, epochs=epochs).items() if v}
    result = run(load_config(config, resume=resume, **over))
    typer.echo(f"best validation score {result.get('best_score')}")


@app.command()
def predict(
    scene_dir: Path = typer.Argument(..., help="scene folder"),
    model: str = typer.Option("pcr", help="shipped model name (pcr, synthetic) or a weights file"),
    out: Path | None = typer.Option(None, help="output JSON (default SCENE/predictions.json)"),
) -> None:
    """Score every pose-graph edge of a scene."""
    from fact.predict import Predictor, predict_scene, predictions_json, write_predictions
    from fact.scene import load_scene

    scene = load_scene(scene_dir)
    predictor = Predictor(model)
    preds = predict_scene(scene, predictor)
    path = write_predictions(out or scene_dir / "predictions.json", predictions_json(predictor.name, preds, scene))
    bad = sum(1 for p in preds if p is not None and p.predicted_class >= 3)
    typer.echo(f"wrote {path}: {len(preds)} edges, {bad} predicted class 3-4")


@app.command()
def classify(
    target: Path = typer.Argument(..., help="target scan (.ply/.pcd/.bin), its own sensor frame"),
    source: Path = typer.Argument(..., help="source scan"),
    transform: Path = typer.Option(..., help="4x4 (or 3x4) text file: T_target_source"),
    sensor: str = typer.Option("hdl32", help="hdl32 or hdl64"),
    model: str = typer.Option("pcr", help="model name or weights file"),
) -> None:
    """Classify one registered pair."""
    import numpy as np

    from fact.formats.pointcloud import read_scan
    from fact.predict import Predictor, summarise
    from fact.sensors import get_sensor

    try:
        vals = np.loadtxt(transform, dtype=np.float64).reshape(-1)
    except ValueError:
        raise FactError("transform must hold 12 or 16 numbers", transform) from None
    if vals.size not in (12, 16) or not np.all(np.isfinite(vals)):
        raise FactError(f"transform must hold 12 or 16 finite numbers, found {vals.size}", transform)
    T = np.eye(4)
    T[: vals.size // 4] = vals.reshape(-1, 4)
    probs, _ = Predictor(model).score_pair(read_scan(target).points, read_scan(source).points, T, get_sensor(sensor))
    p = summarise(probs, 0, 1, "pair")
    typer.echo(f"class {p.predicted_class}  expected error {p.expected_error_m:.3f} m  probabilities "
               + " ".join(f"{x:.3f}" for x in p.probabilities))  # fmt: skip


@app.command("eval")
def eval_cmd(
    scenes: list[Path] = typer.Argument(..., help="scene folders with ground truth"),
    model: str = typer.Option("pcr", help="model name or weights file"),
    out: Path = typer.Option(Path("eval"), help="folder for report.json and confusion.png"),
) -> None:
    """Predict every edge of held-out scenes and score against ground truth (accuracy, within-one, recall)."""
    import json

    import numpy as np

    from fact.evaluate import confusion_png, pcr_metrics
    from fact.geometry import pcr_class
    from fact.predict import Predictor, predict_scene
    from fact.scene import load_scene

    predictor = Predictor(model)
    true, pred, p_bad, per_scene = [], [], [], {}
    for root in scenes:
        scene = load_scene(root)
        if scene.gt_poses is None:
            raise FactError("scene has no ground truth to evaluate against", root)
        preds = predict_scene(scene, predictor)
        t = [int(pcr_class(scene.true_epsilon(e))) for e, p in zip(scene.edges, preds) if p is not None]
        q = [p for p in preds if p is not None]
        per_scene[str(root)] = pcr_metrics(np.array(t), np.array([p.predicted_class for p in q]))
        true += t
        pred += [p.predicted_class for p in q]
        p_bad += [p.p_bad for p in q]
    report = pcr_metrics(np.array(true), np.array(pred), np.array(p_bad))
    out.mkdir(parents=True, exist_ok=True)
    (out / "report.json").write_text(json.dumps({"model": str(model), "all": report, "scenes": per_scene}, indent=1))
    confusion_png(np.array(report["confusion"]), out / "confusion.png", f"{model}: {len(true)} edges")
    typer.echo(f"{len(true)} edges: accuracy {report['accuracy']:.3f}, within one {report['within_one']:.3f}, "
               f"eps>=0.25 recall {report['bad_recall']:.3f} precision {report['bad_precision']:.3f}; wrote {out}")  # fmt: skip


@app.command()
def bench(
    pairs: int = typer.Option(5, help="number of simulated HDL-32E pairs"),
    json_out: Path | None = typer.Option(None, "--json", help="write the timings as JSON"),
    reference: bool = typer.Option(True, help="also time the straightforward reference pipeline"),
    sinkhorn_cap: int = typer.Option(64, help="Sinkhorn points per side (0: exact)"),
) -> None:
    """Time per-pair feature extraction (per-stage medians) against the reference pipeline."""
    from fact.bench import run_bench

    res = run_bench(pairs, reference=reference, sinkhorn_max_points=sinkhorn_cap or None, json_path=json_out)
    typer.echo(f"per pair: median {res['per_pair_s']['median']:.2f} s (min {res['per_pair_s']['min']:.2f}, "
               f"max {res['per_pair_s']['max']:.2f}) over {res['n_pairs']} pairs")  # fmt: skip
    if "reference_per_pair_s" in res:
        typer.echo(f"reference: median {res['reference_per_pair_s']['median']:.2f} s")
    for k, v in res["stages_s"].items():
        typer.echo(f"  {k:14s} {v:.3f} s")


def main() -> None:
    """Entry point of the `fact` command."""
    sys.exit(run_app(app, "fact"))
