"""The layout of a mosquito MCAP file: channels, schemas and metadata records.

One file per run, written by `logs.recorder`:

- profile ``""`` (no ROS profile), library ``mosquito-swarm/<version> mcap-python``;
- one channel per Zenoh key expression (``mosquito/<swarm>/pose/3/-1``, ``.../cmd/0``, ...),
  message encoding ``msgpack``: the payload bytes exactly as received;
- one schema per topic (``mosquito.pose``, ``mosquito.cmd``, ...), encoding ``jsonschema``: a
  JSON Schema of the msgpack map, built from `agent.messages.describe_schemas`. ``bytes``
  fields are msgpack ``bin`` (float64 little-endian arrays), which JSON Schema can only describe
  in words;
- log_time = receive time at the recorder, publish_time = the sender's ``stamp`` field (both
  [ns since the epoch], wall clock);
- metadata ``mosquito.run`` (written first, built by `logs.metadata`): swarm, scenario (JSON),
  seed, mode, package version, git revision, host, start time, schema version, and whatever the
  launcher adds;
- metadata ``mosquito.recorder`` (written last, only by a clean stop): received, written,
  no_stamp, queue high-water mark, stop reason.

Pure: names and the JSON Schemas, from the standard library and `agent.messages`.
"""

from __future__ import annotations

import json
import re
from typing import Any

from agent import __version__
from agent.messages import MESSAGES, SCHEMA_VERSION, describe_schemas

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
    fields = describe_schemas().get(topic)
    if fields is None:
        return b""
    cls = MESSAGES[topic]
    doc = (cls.__doc__ or "").strip().splitlines()[0]
    props = {name: {**_type_schema(t if name != "v" else "int"), "x-type": t}
             for name, t in fields.items()}
    schema = {"$schema": "https://json-schema.org/draft/2020-12/schema",
              "title": schema_name(topic),
              "description": f"{doc} (msgpack map, agent/messages.py)",
              "type": "object", "properties": props, "required": ["v"],
              "x-schema-version": SCHEMA_VERSION}
    return json.dumps(schema, sort_keys=True).encode()
