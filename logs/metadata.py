"""The run metadata of a recording: the one place that writes and reads `mosquito.run`.

`run_metadata` builds the record the recorder writes first (swarm, package version, git
revision, host, start time, schema version, and what the launcher adds); `parse_run_metadata`
reads it back as a `RunInfo`; `version_warnings` compares a log's code with the code running
now. The git revision is asked of git once per process.
"""

from __future__ import annotations

import functools
import json
import socket
import subprocess
import time
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from agent import __version__
from agent.errors import LogError
from agent.messages import SCHEMA_VERSION
from logs.layout import RUN_METADATA

_SOURCE = Path(__file__).resolve().parent.parent


@functools.cache
def git_revision(where: Path = _SOURCE) -> str:
    """`git rev-parse HEAD` of the source tree this code runs from, '+dirty' if it has changes in
    the packages, or 'unknown' outside a git checkout (computed once per process)."""
    try:
        rev = subprocess.run(["git", "-C", str(where), "rev-parse", "HEAD"], capture_output=True,
                             text=True, timeout=5, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(where), "diff", "--quiet", "HEAD", "--",
                                "agent", "simulator", "logs", "ground_station"],
                               capture_output=True, timeout=5).returncode
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return rev + ("+dirty" if dirty == 1 else "")


def run_metadata(swarm: str, extra: dict[str, Any] | None = None) -> dict[str, str]:
    """The `mosquito.run` record: strings only (MCAP metadata); non-strings go in as JSON.

    The fields computed here (version, revision, host, start time, schema version, swarm) win
    over the same keys in `extra`."""
    now = time.time_ns()
    meta = {
        "swarm": swarm,
        "package_version": __version__,
        "git_revision": git_revision(),
        "host": socket.gethostname(),
        "start_time": datetime.fromtimestamp(now / 1e9, UTC).isoformat(),
        "start_time_ns": str(now),
        "schema_version": str(SCHEMA_VERSION),
        "recorder": "logs.recorder",
    }
    for key, value in (extra or {}).items():
        if key in meta:
            continue  # the recorder knows these itself
        meta[str(key)] = value if isinstance(value, str) else json.dumps(value, sort_keys=True)
    return meta


def load_metadata_file(path: Path) -> dict[str, Any]:
    """Read the launcher's --metadata-json FILE: a JSON object (scenario, seed, mode, ...)."""
    try:
        data = json.loads(Path(path).read_text())
    except OSError as exc:
        raise LogError(f"cannot read --metadata-json {path}: {exc.strerror}") from None
    except json.JSONDecodeError as exc:
        raise LogError(f"--metadata-json {path} is not JSON ({exc.msg}, line {exc.lineno})"
                       ) from None
    if not isinstance(data, dict):
        raise LogError(f"--metadata-json {path} must hold a JSON object, not {type(data).__name__}")
    return data


@dataclass(frozen=True)
class RunInfo:
    """What `mosquito.run` says about a recorded run (parsed back from strings)."""

    swarm: str
    schema_version: int
    package_version: str
    git_revision: str
    host: str
    start_time: str
    scenario: dict[str, Any] | None
    """Scenario.to_dict() of the run, if the launcher gave it"""
    seed: int | None
    mode: str | None
    """'lockstep' or 'realtime', if the launcher gave it"""
    raw: dict[str, str]


def parse_run_metadata(meta: dict[str, str]) -> RunInfo:
    """Parse `mosquito.run`; raise LogError if it is unusable or from a future schema."""
    try:
        version = int(meta.get("schema_version", ""))
    except ValueError:
        raise LogError(f"{RUN_METADATA} has no valid schema_version "
                       f"({meta.get('schema_version')!r})") from None
    if version > SCHEMA_VERSION:
        raise LogError(f"this log has schema version {version}, from the future: this code reads "
                       f"<= {SCHEMA_VERSION}; upgrade mosquito-swarm to read it")
    scenario = _json_field(meta, "scenario")
    if scenario is not None and not isinstance(scenario, dict):
        raise LogError(f"{RUN_METADATA} scenario is not a JSON object")
    seed = _json_field(meta, "seed")
    mode = meta.get("mode")
    return RunInfo(swarm=meta.get("swarm", ""), schema_version=version,
                   package_version=meta.get("package_version", "unknown"),
                   git_revision=meta.get("git_revision", "unknown"), host=meta.get("host", ""),
                   start_time=meta.get("start_time", ""), scenario=scenario,
                   seed=seed if isinstance(seed, int) else None,
                   mode=mode if mode else None, raw=dict(meta))


def _json_field(meta: dict[str, str], key: str) -> Any:
    if key not in meta:
        return None
    try:
        return json.loads(meta[key])
    except json.JSONDecodeError:
        raise LogError(f"{RUN_METADATA} field {key!r} is not valid JSON") from None


def version_warnings(run: RunInfo) -> list[str]:
    """Lines to print when the log's code differs from the code installed now."""
    out = []
    if run.package_version != __version__:
        out.append(f"warning: log written by mosquito-swarm {run.package_version}, "
                   f"installed is {__version__}")
    here = git_revision()
    if "unknown" not in (run.git_revision, here) and run.git_revision.split("+")[0] != \
            here.split("+")[0]:
        out.append(f"warning: log written at git revision {run.git_revision[:12]}, "
                   f"this checkout is {here[:12]}")
    return out
