"""Running a typer app so that user errors become one line on stderr and exit code 2."""

from __future__ import annotations

import sys

import click
import typer

from fact.errors import FactError


def run_app(app: typer.Typer, prog: str, argv: list[str] | None = None) -> int:
    """Run ``app``; FactError and usage errors print one line and return 2, no traceback."""
    try:
        app(args=argv, prog_name=prog, standalone_mode=False)
    except FactError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    except click.ClickException as exc:
        exc.show()
        return 2
    except click.exceptions.Abort:
        print(f"{prog}: aborted", file=sys.stderr)
        return 130
    except click.exceptions.Exit as exc:
        return exc.exit_code
    return 0
