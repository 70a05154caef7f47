"""`mosquito strategies`: every installed intruder strategy and swarming law (the plug-in points
of docs/strategies.md), with where each comes from and the parameters a scenario can set.

A plug-in that does not load is a ConfigError raised by `agent.plugins.load_group`; the command
line prints it as one line and exits 2.
"""

from __future__ import annotations

import argparse
import ast
import inspect
import json
import math
import textwrap
from typing import Any

from agent import intruders, laws
from agent.plugins import NoParams, Registered, parameter_fields


def field_docs(cls: type) -> dict[str, str]:
    """The docstring under each field of a dataclass (its units), read from its source; empty
    where the source is not available."""
    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    except (OSError, TypeError, SyntaxError):
        return {}
    out: dict[str, str] = {}
    body = tree.body[0].body if tree.body and isinstance(tree.body[0], ast.ClassDef) else []
    for node, after in zip(body, body[1:], strict=False):
        if (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)
                and isinstance(after, ast.Expr) and isinstance(after.value, ast.Constant)
                and isinstance(after.value.value, str)):
            out[node.target.id] = " ".join(after.value.value.split())
    return out


def _value(x: Any) -> Any:
    """A default as JSON can hold it (inf and nan as strings, tuples as lists)."""
    if isinstance(x, float) and not math.isfinite(x):
        return str(x)
    if isinstance(x, tuple):
        return [_value(v) for v in x]
    if isinstance(x, bool | int | float | str) or x is None:
        return x
    return repr(x)


def _params(cls: type) -> list[dict[str, Any]]:
    if cls is NoParams:
        return []
    docs = field_docs(cls)
    return [{"name": name, "type": kind, "default": _value(default), "doc": docs.get(name, "")}
            for name, kind, default in parameter_fields(cls)]


def _common(reg: Registered) -> dict[str, Any]:
    return {"name": reg.name, "origin": reg.origin, "entry_point": reg.value,
            "summary": reg.obj.summary, "params": _params(reg.obj.params)}


def describe() -> dict[str, Any]:
    """Both registries as plain data (the `--json` output). Raises ConfigError for a broken
    plug-in."""
    strategies = [{**_common(reg), "bodies": reg.obj.bodies, "reactive": reg.obj.reactive}
                  for _, reg in sorted(intruders.registry().items())]
    swarm_laws = [{**_common(reg), "neighbours": reg.obj.neighbours}
                  for _, reg in sorted(laws.registry().items())]
    return {"intruders": {"group": intruders.GROUP, "strategies": strategies},
            "laws": {"group": laws.GROUP, "laws": swarm_laws}}


def _param_lines(params: list[dict[str, Any]]) -> list[str]:
    if not params:
        return ["    parameters: none"]
    out = ["    parameters:"]
    for p in params:
        default = "(required)" if p["default"] is None else f"= {p['default']}"
        doc = f"  {p['doc']}" if p["doc"] else ""
        out.append(f"      {p['name']}: {p['type']} {default}{doc}")
    return out


def render(data: dict[str, Any]) -> str:
    """The text listing."""
    lines = [f"intruder strategies ([intruder] strategy = NAME, params = {{...}}; entry-point "
             f"group {data['intruders']['group']}):"]
    for s in data["intruders"]["strategies"]:
        bodies = "1 body" if s["bodies"] == 1 else f"{s['bodies']} bodies"
        react = "reactive (senses guardians)" if s["reactive"] else "not reactive"
        lines += [f"  {s['name']}  [{s['origin']}: {s['entry_point']}]  {bodies}, {react}",
                  f"    {s['summary']}", *_param_lines(s["params"])]
    lines.append(f"swarming laws ([swarm] law = NAME, law_params = {{...}}; entry-point group "
                 f"{data['laws']['group']}):")
    for w in data["laws"]["laws"]:
        nb = "reads its perceived teammates" if w["neighbours"] else "no neighbours"
        lines += [f"  {w['name']}  [{w['origin']}: {w['entry_point']}]  {nb}",
                  f"    {w['summary']}", *_param_lines(w["params"])]
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    data = describe()
    print(json.dumps(data) if args.json else render(data))
    return 0
