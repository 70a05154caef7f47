"""agent/cli.py: the `mosquito` entry point assembles each package's registered commands."""

from __future__ import annotations

from importlib.metadata import EntryPoint

import pytest

from agent import cli


def test_every_package_registers_its_commands_in_help_order():
    names = [ep.name for ep in cli._registrations()]
    assert names[:4] == list(cli.ORDER)
    commands = set(cli.build_parser()._subparsers._group_actions[0].choices)
    assert {"theory", "agent", "router", "credentials", "run", "world", "param", "sweep",
            "record", "replay", "verify", "analyze", "plot", "info", "export", "animate",
            "view", "ground-station", "fake-motive", "fake-arduino", "hil"} <= commands


def test_a_package_that_is_not_installed_leaves_its_commands_out():
    ep = EntryPoint("absent", "no_such_package_q.commands:register", cli.GROUP)
    assert cli._load(ep) is None


def test_a_broken_dependency_of_a_present_package_is_not_hidden(tmp_path, monkeypatch):
    pkg = tmp_path / "half_package_q"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "commands.py").write_text("import no_such_dependency_q\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    ep = EntryPoint("half", "half_package_q.commands:register", cli.GROUP)
    with pytest.raises(ModuleNotFoundError, match="no_such_dependency_q"):
        cli._load(ep)


def test_a_user_mistake_is_one_line_and_exit_2(capsys):
    assert cli.main(["run", "--scenario", "no-such-preset"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("mosquito run: error: ") and err.count("\n") == 1
