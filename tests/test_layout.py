"""The package layout: every module imports, no import cycles, and each stage imports only the stages below it.

Imports are read from the source (module level and inside functions alike), so a lazy import that would close
a circle counts too. The stages are those of docs/ARCHITECTURE.md.
"""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
PACKAGES = ("fact", "factviz")

# fact's stages, lowest first: a module may import its own stage and the stages before it.
STAGES = (
    (
        "fact",
        "fact.errors",
        "fact.children",
        "fact.yamlfile",
        "fact.geometry",
        "fact.sensors",
        "fact.beam_layout",
        "fact.cliutil",
    ),
    ("fact.io",),
    ("fact.features", "fact.mapping"),
    ("fact.sim", "fact.baselines"),
    ("fact.learn",),
    ("fact.verdicts", "fact.predict", "fact.repair", "fact.triage"),
    ("fact.cluster",),
    ("fact.eval",),
    ("fact.adapt",),
    ("fact.cli",),
)
# factviz: the review model (state, journal, report, demo) never imports the drawing layer.
VIEWER_MODEL = (
    "factviz.review",
    "factviz.journal",
    "factviz.lock",
    "factviz.report",
    "factviz.demo",
    "factviz.eval_repair",
)
VIEWER_DRAWING = ("factviz.app", "factviz.view", "factviz.pairview", "factviz.draw", "factviz.overview",
                  "factviz.mapclouds", "factviz.export_panel", "factviz.worker")  # fmt: skip


def modules() -> dict[str, Path]:
    """Every module of the project's packages, by dotted name."""
    out = {}
    for pkg in PACKAGES:
        for path in sorted((REPO / pkg).rglob("*.py")):
            parts = list(path.relative_to(REPO).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


def imports(path: Path, known: dict[str, Path]) -> set[str]:
    """The project modules a file imports (a `from P import name` counts P.name when that is a module)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found |= {
                f"{node.module}.{a.name}" if f"{node.module}.{a.name}" in known else node.module for a in node.names
            }
    return {m for m in found if m in known}


def graph() -> dict[str, set[str]]:
    known = modules()
    return {name: imports(path, known) - {name} for name, path in known.items()}


def stage(name: str) -> int:
    best = None
    for k, prefixes in enumerate(STAGES):
        for p in prefixes:
            if (name == p or name.startswith(p + ".")) and (best is None or len(p) > best[1]):
                best = (k, len(p))
    assert best is not None, f"{name} belongs to no stage of docs/ARCHITECTURE.md"
    return best[0]


@pytest.mark.parametrize("name", sorted(modules()))
def test_every_module_imports(name):
    importlib.import_module(name)


def test_no_import_cycle():
    g = graph()
    index, low, stack, on_stack, cycles = {}, {}, [], set(), []

    def visit(v: str) -> None:  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in g[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    for v in sorted(g):
        if v not in index:
            visit(v)
    assert not cycles, f"import cycles: {cycles}"


def test_stages_import_downwards():
    g = graph()
    up = [f"{a} -> {b}" for a, deps in g.items() if a.startswith("fact") and not a.startswith("factviz")
          for b in deps if not b.startswith("factviz") and stage(b) > stage(a)]  # fmt: skip
    assert not up, "imports of a higher stage: " + ", ".join(sorted(up))
    assert not any(a.startswith("factviz") is False and b.startswith("factviz") for a, deps in g.items() for b in deps)
    drawn = [f"{a} -> {b}" for a in VIEWER_MODEL for b in g[a] if b in VIEWER_DRAWING]
    assert not drawn, "the review model imports the drawing layer: " + ", ".join(drawn)
