"""YAML files a user writes (recipes, sensor files): read as a mapping, validated, one clear line on error."""

from __future__ import annotations

from pathlib import Path

import pydantic
import yaml

from fact.errors import FactError, first_line

# The safe loader; libyaml's where installed: the pure-Python one takes minutes over deeply nested brackets.
LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def read_mapping(path: str | Path, what: str) -> dict:
    """The YAML mapping in ``path``; FactError naming the file (and line) when it is missing or unreadable."""
    path = Path(path)
    if not path.is_file():
        raise FactError(f"{what} not found", path)
    try:
        data = yaml.load(path.read_bytes(), Loader=LOADER)  # bytes: the reader's own error for text not UTF-8
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        problem = getattr(exc, "problem", None) or first_line(exc)
        raise FactError(f"unreadable YAML: {problem}", path, None if mark is None else mark.line + 1) from None
    except RecursionError:
        raise FactError("unreadable YAML: nested too deeply", path) from None
    if not isinstance(data, dict):
        raise FactError(f"a {what} must be a YAML mapping", path)
    return data


def first_error(exc: pydantic.ValidationError) -> str:
    """A validation failure in one line: where, what, and how many more."""
    errs = exc.errors()
    loc = ".".join(str(x) for x in errs[0]["loc"])
    more = f" (and {len(errs) - 1} more)" if len(errs) > 1 else ""
    return f"{loc + ': ' if loc else ''}{errs[0]['msg'].removeprefix('Value error, ')}{more}"
