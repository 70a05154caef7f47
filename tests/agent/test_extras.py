"""agent/extras.py: a missing optional dependency names the extra that brings it."""

from __future__ import annotations

import json
import sys

import pytest

from agent.errors import MissingExtraError
from agent.extras import require


def test_an_installed_module_is_returned():
    assert require("json", "plot") is json


def test_a_missing_module_names_its_extra():
    with pytest.raises(MissingExtraError,
                       match=r"needs no_such_package_x, .* pip install 'mosquito-swarm\[plot\]'"):
        require("no_such_package_x.pyplot", "plot")


def test_a_broken_installed_module_is_not_blamed_on_a_missing_extra(tmp_path, monkeypatch):
    (tmp_path / "half_installed_x.py").write_text("import no_such_dependency_y\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(ModuleNotFoundError, match="no_such_dependency_y"):
        require("half_installed_x", "plot")
    sys.modules.pop("half_installed_x", None)
