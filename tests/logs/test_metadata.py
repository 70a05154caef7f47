"""logs.metadata: the mosquito.run record, written once per run and read back."""

from __future__ import annotations

import json
import subprocess

import pytest

from agent import __version__
from agent.errors import LogError
from agent.messages import SCHEMA_VERSION
from logs import metadata
from logs.metadata import parse_run_metadata, run_metadata, version_warnings


def test_the_recorder_s_own_fields_win_over_the_launcher_s():
    meta = run_metadata("sw", {"seed": 3, "mode": "lockstep", "scenario": {"name": "x"},
                               "package_version": "0.0.1", "git_revision": "abc", "swarm": "other"})
    assert meta["swarm"] == "sw" and meta["package_version"] == __version__
    assert meta["git_revision"] == metadata.git_revision() != "abc"
    assert meta["seed"] == "3" and meta["mode"] == "lockstep"
    assert json.loads(meta["scenario"]) == {"name": "x"}
    assert meta["schema_version"] == str(SCHEMA_VERSION) and meta["recorder"] == "logs.recorder"
    assert all(isinstance(v, str) for v in meta.values())
    info = parse_run_metadata(meta)
    assert (info.swarm, info.seed, info.mode, info.scenario) == ("sw", 3, "lockstep",
                                                                  {"name": "x"})
    assert version_warnings(info) == []


def test_git_is_asked_once_per_process(monkeypatch):
    calls = []
    real = subprocess.run

    def counting(*a, **kw):
        calls.append(a[0])
        return real(*a, **kw)

    metadata.git_revision.cache_clear()
    monkeypatch.setattr(metadata.subprocess, "run", counting)
    try:
        first = metadata.git_revision()
        for _ in range(3):
            run_metadata("sw")
        assert metadata.git_revision() == first
        assert len(calls) <= 2  # rev-parse and diff, once
    finally:
        metadata.git_revision.cache_clear()


def test_a_log_from_other_code_is_named_in_warnings():
    info = parse_run_metadata(dict(run_metadata("sw"), package_version="0.0.1",
                                   git_revision="0123456789abcdef"))
    lines = version_warnings(info)
    assert any("mosquito-swarm 0.0.1" in ln for ln in lines)
    if metadata.git_revision() != "unknown":
        assert any("git revision 0123456789ab" in ln for ln in lines)


@pytest.mark.parametrize("change, message", [
    ({"schema_version": str(SCHEMA_VERSION + 1)}, "from the future"),
    ({"schema_version": "x"}, "no valid schema_version"),
    ({"scenario": "[1, 2]"}, "scenario is not a JSON object"),
    ({"seed": "{"}, "'seed' is not valid JSON"),
])
def test_unusable_metadata_is_one_clear_error(change, message):
    with pytest.raises(LogError, match=message):
        parse_run_metadata(dict(run_metadata("sw"), **change))


def test_metadata_file_must_be_a_json_object(tmp_path):
    f = tmp_path / "m.json"
    f.write_text('{"seed": 1}')
    assert metadata.load_metadata_file(f) == {"seed": 1}
    f.write_text("[1]")
    with pytest.raises(LogError, match="must hold a JSON object"):
        metadata.load_metadata_file(f)
    with pytest.raises(LogError, match="cannot read"):
        metadata.load_metadata_file(tmp_path / "none.json")
