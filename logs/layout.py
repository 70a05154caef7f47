"""The layout of a mosquito MCAP file: channels, schemas and metadata records.

One file per run, written by `logs.recorder`:

- profile ``""`` (no ROS profile), library ``mosquito-swarm/<version> mcap-python/<version>``;
- one channel per Zenoh key expression (``mosquito/<swarm>/pose/3/-1``, ``.../cmd/0``, ...),
  message encoding ``msgpack``: the payload bytes exactly as received;
- one schema per topic (``mosquito.pose``, ``mosquito.cmd``, ...), encoding ``jsonschema``: a
  JSON Schema of the msgpack map, built from `agent.wire.describe_schemas`. ``bytes`` fields are
  msgpack ``bin`` (float64 little-endian arrays), which JSON Schema can only describe in words;
- log_time = receive time at the recorder, publish_time = the sender's ``stamp`` field (both
  [ns since the epoch], wall clock);
- metadata ``mosquito.run`` (written first): swarm, scenario (JSON), seed, mode, package version,
  git revision, host, start time, schema version, and whatever the launcher adds;
- metadata ``mosquito.recorder`` (written last, only by a clean stop): received, written,
  no_stamp, queue high-water mark, stop reason.

Pure: standard library only (plus agent.wire for the schemas).
"""

from __future__ import annotations

import json
import re
import socket
import subprocess
import time
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from agent import __version__, wire
from agent.errors import LogError

MESSAGE_ENCODING = "msgpack"
SCHEMA_ENCODING = "jsonschema"
SCHEMA_PREFIX = "mosquito."
RUN_METADATA = "mosquito.run"
RECORDER_METADATA = "mosquito.recorder"
UNKNOWN_SCHEMA = "mosquito.unknown"
#: the MCAP header's library field starts with this
LIBRARY = f"mosquito-swarm/{__version__}"

_SIMPLE = {"int": {"type": "integer"}, "float": {"type": "number"}, "str": {"type": "string"},
           "bool": {"type": "boolean"}, "None": {"type": "null"}, "Any": {}}


def _type_schema(text: str) -> dict[str, Any]:
    """JSON Schema of a wire field type text ('tuple[int, ...]', 'float | None', ...)."""
    text = text.strip()
    if "|" in text and "[" not in text.split("|")[0]:
        return {"anyOf": [_type_schema(p) for p in text.split("|")]}
    if text in _SIMPLE:
        return dict(_SIMPLE[text])
    if text == "bytes":
        return {"type": "string", "contentMediaType": "application/octet-stream",
                "description": "msgpack bin: float64 little-endian, shape (n, 2)"}
    m = re.fullmatch(r"(tuple|dict)\[(.*)\]", text)
    if not m:
        return {"description": text}
    kind, inner = m.groups()
    parts = _split_top(inner)
    if kind == "dict":
        return {"type": "object", "additionalProperties": _type_schema(parts[-1])}
    if len(parts) == 2 and parts[1] == "...":
        return {"type": "array", "items": _type_schema(parts[0])}
    return {"type": "array", "prefixItems": [_type_schema(p) for p in parts],
            "minItems": len(parts), "maxItems": len(parts)}


def _split_top(text: str) -> list[str]:
    out, depth, cur = [], 0, ""
    for ch in text:
        if ch == "," and depth == 0:
            out.append(cur.strip())
            cur = ""
            continue
        depth += (ch == "[") - (ch == "]")
        cur += ch
    out.append(cur.strip())
    return out


def schema_name(topic: str) -> str:
    return SCHEMA_PREFIX + topic


def topic_schema(topic: str) -> bytes:
    """The JSON Schema text of one wire topic (what the recorder writes in the schema record)."""
    fields = wire.describe_schemas().get(topic)
    if fields is None:
        return b""
    cls = wire.MESSAGES[topic]
    doc = (cls.__doc__ or "").strip().splitlines()[0]
    props = {name: {**_type_schema(t if name != "v" else "int"), "x-type": t}
             for name, t in fields.items()}
    schema = {"$schema": "https://json-schema.org/draft/2020-12/schema",
              "title": schema_name(topic), "description": f"{doc} (msgpack map, agent/wire.py)",
              "type": "object", "properties": props, "required": ["v"],
              "x-schema-version": wire.SCHEMA_VERSION}
    return json.dumps(schema, sort_keys=True).encode()


# ---- run metadata ------------------------------------------------------------------------------


def git_revision(where: Path | None = None) -> str:
    """`git rev-parse HEAD` of the source tree this code runs from, '+dirty' if it has changes in
    the packages, or 'unknown' outside a git checkout."""
    where = where or Path(__file__).resolve().parent.parent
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
    """The `mosquito.run` record: strings only (MCAP metadata); non-strings go in as JSON."""
    now = time.time_ns()
    meta = {
        "swarm": swarm,
        "package_version": __version__,
        "git_revision": git_revision(),
        "host": socket.gethostname(),
        "start_time": datetime.fromtimestamp(now / 1e9, UTC).isoformat(),
        "start_time_ns": str(now),
        "schema_version": str(wire.SCHEMA_VERSION),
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
    if version > wire.SCHEMA_VERSION:
        raise LogError(f"this log has schema version {version}, from the future: this code reads "
                       f"<= {wire.SCHEMA_VERSION}; upgrade mosquito-swarm to read it")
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
