"""Where a model's weights file is (a path, or a shipped model's name) and its id; no torch needed, so that
the viewer names its model and checks its predictions against it before torch loads (fact.predict.Predictor)."""

from __future__ import annotations

import hashlib
from pathlib import Path

from fact.errors import FactError

MODELS_DIR = Path(__file__).resolve().parent.parent / "models"


def resolve_weights(path_or_name: str | Path) -> Path:
    """A path as given, or a shipped model's file for a bare name ('pcr' -> fact/models/pcr.pt)."""
    p = Path(path_or_name)
    if p.exists() or p.suffix or len(p.parts) > 1:
        return p
    return MODELS_DIR / f"{p.name}.pt"


def weights_file(path_or_name: str | Path) -> Path:
    """resolve_weights, and a clear error naming the shipped models when there is no such file."""
    path = resolve_weights(path_or_name)
    if not path.is_file():
        shipped = sorted(q.stem for q in MODELS_DIR.glob("*.pt"))
        raise FactError(f"no such weights file (shipped models: {', '.join(shipped) or 'none'})", path)
    return path


def model_id(raw: bytes) -> str:
    """A weights file's id: the first 12 hex digits of its sha256 (tells two versions of one name apart)."""
    return hashlib.sha256(raw).hexdigest()[:12]
