"""Numbers read from the fields of a text line, as every text format here reads them."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fact.errors import FactError


def finite_floats(fields: list[str], path: Path, n: int) -> np.ndarray:
    """The fields as finite floats; a clear error naming the file and line ``n`` otherwise."""
    try:
        vals = np.array([float(f) for f in fields])
    except ValueError:
        raise FactError("expected numbers", path, n) from None
    if not np.all(np.isfinite(vals)):
        raise FactError("values must be finite", path, n)
    return vals
