"""The importer interface: every registered format is a module of the Importer names, and `fact import` has a
command with its options for each."""

from __future__ import annotations

import inspect

import pytest

from fact.cli import app
from fact.cliutil import run_app
from fact.errors import FactError
from fact.io.importers import IMPORTERS, Option, get_importer, require


@pytest.mark.parametrize("name", sorted(IMPORTERS))
def test_each_format_is_an_importer(name):
    imp = get_importer(name)
    assert imp.NAME == name and imp.SUMMARY and imp.SOURCE
    assert all(isinstance(o, Option) for o in imp.OPTIONS)
    params = inspect.signature(imp.read_scene).parameters
    assert "odometry" in params or any(p.kind is p.VAR_KEYWORD for p in params.values())


@pytest.mark.parametrize("name", sorted(IMPORTERS))
def test_import_help_lists_the_options(name, capsys):
    assert run_app(app, "fact", ["import", name, "--help"]) == 0
    text = capsys.readouterr().out
    assert "--out" in text and all("--" + o.name.replace("_", "-") in text for o in get_importer(name).OPTIONS)


def test_unknown_format_and_missing_package():
    with pytest.raises(FactError, match="choose one of kitti"):
        get_importer("las")
    with pytest.raises(FactError, match=r"pip install 'fact-map-correction\[someextra\]'"):
        require("no_such_package_for_fact", "someextra")
    assert run_app(app, "fact", ["import", "las", "x"]) == 2
