"""The `factviz` command: open a scene in the browser viewer, or the embedded demo; export a reviewed scene.

``factviz SCENE [options]`` is short for ``factviz open SCENE [options]``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import typer

from fact.cliutil import run_app

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="Review and fix a registered lidar map in the browser: factviz SCENE (= factviz open SCENE), "
    "factviz demo, factviz export SCENE.",
)


@app.callback()
def _group() -> None:
    """Review and fix a registered lidar map in the browser."""


HOST = typer.Option("127.0.0.1", "--host", help="address to serve on")
PORT = typer.Option(8080, "--port", help="port to serve on")
MODEL = typer.Option("pcr", "--model", help="model name (shipped weights) or .pt file")


@app.command("open")
def open_cmd(
    scene_dir: Path = typer.Argument(..., help="scene folder (its predictions.json and corrections.jsonl are used)"),
    model: str = MODEL,
    host: str = HOST,
    port: int = PORT,
    points: int = typer.Option(
        2_000_000, help="points the browser is sent for the map at most (a big map is drawn coarser; docs/SCALING.md)"
    ),
) -> None:
    """Open a scene folder in the browser viewer (scores its edges first when it has no predictions)."""
    from factviz.app import serve

    serve(scene_dir, model=model, host=host, port=port, points=points)


@app.command()
def demo(
    cache: Path | None = typer.Option(None, help="cache folder for simulated scenes (default ~/.cache/fact)"),
    host: str = HOST,
    port: int = PORT,
    no_viewer: bool = typer.Option(False, "--no-viewer", help="prepare the demo scene and exit"),
) -> None:
    """Simulate the demo scene on first run (cached), then open it: the viewer scores its edges in the background
    (also cached); with --no-viewer they are scored here."""
    from factviz.demo import prepare_demo

    root = prepare_demo(cache, score=no_viewer)
    typer.echo(f"demo scene ready: {root}")
    if no_viewer:
        typer.echo(f"predictions: {root / 'predictions.json'}")
    if not no_viewer:
        from factviz.app import serve

        serve(root, model="pcr", host=host, port=port)


@app.command("export")
def export_cmd(
    scene_dir: Path = typer.Argument(..., help="scene folder (its corrections.jsonl is replayed)"),
    out: Path | None = typer.Option(None, "--out", help="export folder, replaced whole (default SCENE/export)"),
    voxel: float = typer.Option(0.2, "--voxel", help="voxel size of the merged map in metres (0 keeps every point)"),
) -> None:
    """Corrected map (PLY, PCD), poses (KITTI, TUM), graph (g2o) and the review report of a scene."""
    import json

    from factviz.report import export_review, headline
    from factviz.review import Review

    files = export_review(Review.open(scene_dir), out, voxel_m=voxel)
    for name, path in files.items():
        typer.echo(f"{name:>5}: {path}")
    for line in headline(json.loads(files["json"].read_text())["summary"]):
        typer.echo(line)


@app.command("eval-repair")
def eval_repair_cmd(
    scenes: list[Path] = typer.Argument(..., help="scene folders with ground truth and predictions.json"),
    out: Path = typer.Option(Path("reports/repair"), "--out", help="folder of SCENE.json and SCENE.png"),
    budget: int = typer.Option(20, "--budget", min=0, help="edges reviewed one at a time in each order of the curve"),
    model: str = MODEL,
    seed: int = typer.Option(0, "--seed", help="seed of the random order"),
) -> None:
    """Measure the product's repair against ground truth: fix every flagged edge (vs the ground-truth
    replacement), detection of bad edges, and ATE against edges reviewed in six orders: the queue's, FACT's, CorAl's,
    ICP fitness's, random and the oracle's."""
    from fact.predict import Predictor
    from factviz.eval_repair import evaluate, load_for_eval, review_factory, summary_lines, write_report

    loaded = [load_for_eval(root) for root in scenes]  # every scene checked before the model loads
    predictor = Predictor(model)
    for scene, preds, made_by in loaded:
        doc = evaluate(review_factory(scene, preds, predictor, made_by), budget=budget, seed=seed,
                       log=lambda line: typer.echo(line, err=True))  # fmt: skip
        paths = write_report(doc, out)
        typer.echo("\n".join(summary_lines(doc)))
        typer.echo(f"wrote {paths[0]} and {paths[1]}")


def _limit_malloc_arenas(n: int = 2) -> None:
    """At most n glibc malloc arenas (unless MALLOC_ARENA_MAX is set; nothing off glibc). The viewer scores and
    registers in short-lived threads, and glibc's default (8 arenas per core) kept what they freed: under 4 busy
    tabs the server's RSS grew 26-39 % in 4-5 minutes, under 10 % with 2 arenas (scripts/load_viewer.py)."""
    import ctypes
    import os

    if "MALLOC_ARENA_MAX" in os.environ:
        return
    try:
        ctypes.CDLL("libc.so.6").mallopt(-8, n)  # M_ARENA_MAX (malloc.h)
    except (OSError, AttributeError):
        pass


def main(argv: list[str] | None = None) -> None:
    """Entry point of the `factviz` command; a first argument that is no command is a scene for `open`."""
    _limit_malloc_arenas()  # before the server's threads start
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and not argv[0].startswith("-") and argv[0] not in typer.main.get_command(app).commands:
        argv.insert(0, "open")
    sys.exit(run_app(app, "factviz", argv))
