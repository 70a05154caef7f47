"""docs/architecture.md is true: the real import graph against the page's tables.

The graph is read from the source (every `import`, also those deferred into functions), so the
page cannot drift from the code: each package imports only what its row of "Packages and what
they may import" names, no two files or packages import each other in a circle, the pure
modules listed under "The pure core" load neither zenoh nor serial, and the agent process loads
nothing but its own package and its runtime dependencies.
"""

from __future__ import annotations

import ast
import json
import re
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("agent", "simulator", "logs", "ground_station")
PAGE = (ROOT / "docs" / "architecture.md").read_text()
TRANSPORT = ("zenoh", "serial")


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


MODULES = _modules()


def _imports(name: str, path: Path) -> set[str]:
    """Every name `name` imports (absolute; relative ones resolved), at any depth."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            found.add(base)
            found.update(f"{base}.{a.name}" for a in node.names)
    return found


def _graph() -> dict[str, set[str]]:
    """module -> the project modules it imports."""
    return {name: {m for m in _imports(name, path) if m in MODULES and m != name}
                for name, path in MODULES.items()}


def _allowed() -> dict[str, set[str]]:
    """package -> the project packages its row in the page says it may import."""
    section = PAGE.split("## Packages and what they may import", 1)[1].split("\n## ", 1)[0]
    rows = {}
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        m = re.fullmatch(r"`(\w+)/`", cells[0]) if len(cells) >= 3 else None
        if m and m.group(1) in PACKAGES:
            rows[m.group(1)] = set(re.findall(r"`(\w+)`", cells[-1])) & set(PACKAGES)
    return rows


def _pure() -> list[str]:
    section = PAGE.split("## The pure core", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"`((?:agent|simulator|logs|ground_station)(?:\.\w+)+)`", section)


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one node (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    sys.setrecursionlimit(10_000)
    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_the_page_has_a_row_for_every_package():
    assert set(_allowed()) == set(PACKAGES)


def test_each_package_imports_only_what_the_page_says():
    allowed = _allowed()
    wrong = defaultdict(set)
    for src, targets in _graph().items():
        for dst in targets:
            a, b = src.split(".")[0], dst.split(".")[0]
            if a != b and b not in allowed[a]:
                wrong[f"{a} -> {b}"].add(f"{src} imports {dst}")
    assert not wrong, dict(wrong)


def test_no_import_circle_between_packages():
    packages = defaultdict(set)
    for src, targets in _graph().items():
        packages[src.split(".")[0]].update(d.split(".")[0] for d in targets)
    for pkg in packages:
        packages[pkg].discard(pkg)
    assert _cycles(packages) == []


def test_no_import_circle_between_files():
    assert _cycles(_graph()) == []


def test_the_pure_modules_exist_and_have_no_transport_import_statement():
    pure = _pure()
    assert len(pure) >= 10 and len(set(pure)) == len(pure)
    for name in pure:
        assert name in MODULES, f"the page lists {name}, which does not exist"
        bad = {m for m in _imports(name, MODULES[name]) if m.split(".")[0] in TRANSPORT}
        assert not bad, f"{name} imports {bad}"


def test_the_pure_modules_load_neither_zenoh_nor_serial():
    code = ("import importlib, json, sys\n"
            f"for name in {_pure()!r}: importlib.import_module(name)\n"
            "print(json.dumps(sorted(m for m in sys.modules\n"
            f"                        if m.split('.')[0] in {TRANSPORT!r})))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                         timeout=120, check=True)
    assert json.loads(out.stdout) == []


@pytest.mark.parametrize("entry", ["agent.__main__", "agent.node", "agent.cli"])
def test_the_agent_process_loads_only_its_package_and_runtime_dependencies(entry):
    """It must run unchanged on a vehicle's onboard computer, installed without extras."""
    code = (f"import sys, {entry}; "
            "print(sorted({m.split('.')[0] for m in sys.modules} & "
            "{'simulator', 'logs', 'ground_station', 'matplotlib', 'tqdm', 'mcap', 'foxglove'}))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                         timeout=60, check=True)
    assert out.stdout.strip() == "[]"


def test_the_cli_registers_every_command_without_loading_an_extra():
    """`mosquito --help` must work on an install without extras (and stay fast)."""
    code = ("import sys, agent.cli; agent.cli.build_parser(); "
            "print(sorted({m.split('.')[0] for m in sys.modules} & "
            "{'matplotlib', 'tqdm', 'foxglove', 'dask', 'imageio', 'PIL', 'pandas'}))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                         timeout=60, check=True)
    assert out.stdout.strip() == "[]"
