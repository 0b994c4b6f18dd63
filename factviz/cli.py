"""The `factviz` command: open a scene in the browser viewer, or the embedded demo."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Optional

import typer

from fact.cliutil import run_app

app = typer.Typer(add_completion=False, no_args_is_help=True, help="Review and fix a registered lidar map in the browser.")
DEMO_RECIPE = Path(__file__).resolve().parent.parent / "scenes" / "demo.yaml"


@app.callback()
def _group() -> None:
    """Review and fix a registered lidar map in the browser."""


@app.command()
def demo(cache: Optional[Path] = typer.Option(None, help="cache folder for simulated scenes (default ~/.cache/fact)")) -> None:
    """Simulate the demo scene on first run (cached), then open it."""
    from fact.sim.cache import cached_scene

    root = cached_scene(DEMO_RECIPE, cache)
    typer.echo(f"demo scene ready: {root}")
    typer.echo("the viewer is not built yet (issue 4); open the scene folder with `fact export` meanwhile")


def main() -> None:
    """Entry point of the `factviz` command."""
    sys.exit(run_app(app, "factviz"))
