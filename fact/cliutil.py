"""Running a typer app so that user errors become one line on stderr and exit code 2."""

from __future__ import annotations

import sys
import warnings

import typer

from fact.errors import FactError, FactWarning

try:  # typer >= 0.20 carries its own copy of click
    from typer import Abort, Exit
    from typer._click.exceptions import ClickException
except ImportError:  # older typer runs on click
    from click.exceptions import Abort, ClickException, Exit


def one_line_warnings(prog: str) -> None:
    """Show FactWarnings as ``PROG: warning: MESSAGE`` (one line, no source path); other warnings as Python does."""
    default = warnings.showwarning

    def show(message, category, filename, lineno, file=None, line=None):
        if issubclass(category, FactWarning):
            print(f"{prog}: warning: {message}", file=file or sys.stderr)
        else:
            default(message, category, filename, lineno, file, line)

    warnings.showwarning = show


def run_app(app: typer.Typer, prog: str, argv: list[str] | None = None) -> int:
    """Run ``app``; FactError and usage errors print one line and return 2, no traceback; FactWarnings one line."""
    one_line_warnings(prog)
    try:
        app(args=argv, prog_name=prog, standalone_mode=False)
    except FactError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    except ClickException as exc:
        exc.show()
        return 2
    except Abort:
        print(f"{prog}: aborted", file=sys.stderr)
        return 130
    except Exit as exc:
        return exc.exit_code
    return 0
