"""One interface for every outside format: `fact import FORMAT SOURCE --out SCENE [options]` dispatches here.

An importer is a module of fact.io that defines the names of ``Importer``; adding a format is one such file and
one line in ``IMPORTERS``. Importer modules import light: an optional dependency is imported inside
``read_scene`` through ``require``, which names the extra to install when it is missing.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any, Protocol

from fact.errors import FactError
from fact.io.scene import Odometry, Scene

# FORMAT -> module; imported only when asked for.
IMPORTERS: dict[str, str] = {
    "kitti": "fact.io.kitti",
    "folder": "fact.io.folder",
    "nuscenes": "fact.io.nuscenes",
    "rosbag": "fact.io.rosbag",
}


@dataclass(frozen=True)
class Option:
    """One option of an importer; on the command line it is --name with dashes. ``default=...`` makes it required.

    An option named ``odometry`` is a method name (icp_p2l, gicp, kiss; "none" where allowed) that the caller
    turns into an ``Odometry`` callable (None for "none") before it calls read_scene. An option named ``deskew``
    is a flag that the caller turns into the deskewing function, fact.mapping.odometry.deskew_scans (None when
    off): fact.io does not import the mapping stage (fact.io.deskewing).
    """

    name: str
    type: type
    default: Any
    help: str


class Importer(Protocol):
    """What an importer module defines."""

    NAME: str  # the FORMAT word
    SUMMARY: str  # one line: what the format is
    SOURCE: str  # what the SOURCE argument names
    OPTIONS: tuple[Option, ...]

    def read_scene(self, source: Path, *, odometry: Odometry | None = None, **options: Any) -> Scene:
        """The Scene of a dataset (scans read lazily where the format allows); FactError on bad input."""
        ...


def get_importer(name: str) -> Importer:
    """The importer of a format name; FactError naming the known formats otherwise."""
    if name not in IMPORTERS:
        raise FactError(f"unknown format {name!r}; choose one of {', '.join(IMPORTERS)}")
    return importlib.import_module(IMPORTERS[name])  # type: ignore[return-value]


def require(module: str, extra: str) -> ModuleType:
    """Import an optional dependency, or fail with the install command of the extra that brings it."""
    try:
        return importlib.import_module(module)
    except ImportError:
        raise FactError(f"this format needs the '{module}' package: pip install 'fact-map-correction[{extra}]' "
                        f"(in a clone: pip install -e '.[{extra}]')") from None  # fmt: skip
