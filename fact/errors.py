"""The project's own exception: errors a user can cause, shown as one line by the CLIs."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


class FactError(Exception):
    """A user-caused error (bad file, bad argument); the CLI prints it as one line, exit 2."""

    def __init__(self, message: str, path: str | Path | None = None, line: int | None = None):
        self.path = Path(path) if path is not None else None
        self.line = line
        where = ""
        if path is not None:
            where = f"{path}:{line}: " if line is not None else f"{path}: "
        super().__init__(where + message)


def first_line(exc: BaseException) -> str:
    """The first line of an exception's message (other libraries' errors run over several)."""
    return str(exc).partition("\n")[0]


@contextmanager
def naming(path: str | Path) -> Iterator[None]:
    """FactErrors raised inside that name no file name ``path``: what was read from it was wrong."""
    try:
        yield
    except FactError as exc:
        if exc.path is not None:
            raise
        raise FactError(str(exc), path) from None


class FactWarning(UserWarning):
    """A fallback the user should know of (an ignored file, an older format); the CLIs print it as one line."""


class InsufficientOverlap(FactError):
    """A pair too thin for FACT to judge (too few co-visible points, or points on one line or plane): its state is
    "insufficient overlap", never a guessed class."""


INSUFFICIENT = "insufficient overlap"  # that state's name, in predictions.json, the journal and the viewer
