"""The package's shape: one-way dependencies, no import circle, no private name across modules,
no module over 700 lines, packaging that does not load the master."""
from __future__ import annotations

import ast
import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGE_DIRS = {"tdpa": REPO / "cosim", "tdpa.fmu_src": REPO / "fmu_src"}
MAX_LINES = 700


def _modules() -> dict[str, Path]:
    out = {}
    for prefix, folder in PACKAGE_DIRS.items():
        for path in folder.rglob("*.py"):
            parts = list(path.relative_to(folder).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join([prefix, *parts])] = path
    return out


MODULES = _modules()


def _imports(name: str, path: Path) -> list[tuple[str, str]]:
    """``[(imported module, imported name or "")]`` of every import in the module, also those
    inside functions (a circle held apart by a function-level import is still a circle)."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found += [(a.name, "") for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
                base = f"{anchor}.{base}" if base else anchor
            for a in node.names:
                sub = f"{base}.{a.name}"
                found.append((sub, "") if sub in MODULES else (base, a.name))
    return [(m, n) for m, n in found if m in MODULES]


GRAPH = {name: sorted({m for m, _ in _imports(name, path)} - {name}) for name, path in MODULES.items()}


def _cycle() -> list[str] | None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node):
        state[node] = 1
        stack.append(node)
        for nxt in GRAPH[node]:
            if state.get(nxt) == 1:
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in state:
                found = visit(nxt)
                if found:
                    return found
        stack.pop()
        state[node] = 2
        return None

    for node in GRAPH:
        if node not in state:
            found = visit(node)
            if found:
                return found
    return None


def test_no_import_circle():
    assert _cycle() is None, " -> ".join(_cycle())


def test_the_circle_check_finds_a_circle():
    GRAPH["tdpa.loop"].append("tdpa.experiments")  # experiments imports loop: a circle
    try:
        assert _cycle() is not None
    finally:
        GRAPH["tdpa.loop"].remove("tdpa.experiments")


def test_no_private_name_is_imported_across_modules():
    private = [(name, m, n) for name, path in MODULES.items() for m, n in _imports(name, path)
               if n.startswith("_") and not n.startswith("__")]
    assert private == []


def _core_private_uses(text: str) -> list[str]:
    """``alias._name`` uses in a core's source, where ``alias`` is another core it loaded
    (``from . import tdpa_x as alias`` or ``alias = sibling_module(...)``)."""
    aliases = set(re.findall(r"from \. import tdpa_\w+ as (\w+)", text))
    aliases |= set(re.findall(r"^(\w+) = (?:\w+\.)?sibling_module\(", text, re.M))
    return [m.group(0) for a in aliases for m in re.finditer(rf"\b{a}\._[a-z]\w*", text)]


def test_no_core_uses_a_private_helper_of_another():
    uses = {p.name: _core_private_uses(p.read_text()) for p in sorted((REPO / "fmu_src").glob("tdpa_*.py"))}
    assert {k: v for k, v in uses.items() if v} == {}


def test_the_private_helper_check_finds_one():
    text = "from . import tdpa_passivity_core as one_port\nx = one_port._clip(1.0, 2.0)\n"
    assert _core_private_uses(text) == ["one_port._clip"]
    assert _core_private_uses("_p = _twoport.sibling_module('a.py')\ny = _p._finite('v', 1)\n") == ["_p._finite"]


@pytest.mark.parametrize("importer, forbidden", [
    ("tdpa.master", "tdpa.fmu_src"),  # the master knows nothing of passivity
    ("tdpa.loop", "tdpa.master"),  # the loop's data loads no co-simulation
    ("tdpa.build.ssp", "tdpa.master"),
    ("tdpa.build.container", "tdpa.master"),
    ("tdpa.build.common", "tdpa.build."),  # the steps' shared module depends on no step
])
def test_dependencies_point_one_way(importer, forbidden):
    reached, todo = set(), [m for m in MODULES if m == importer or m.startswith(importer + ".")]
    while todo:
        m = todo.pop()
        if m in reached:
            continue
        reached.add(m)
        todo += GRAPH[m]
    own = {m for m in MODULES if m == importer or m.startswith(importer + ".")}
    assert sorted(m for m in reached - own if m.startswith(forbidden)) == []


def test_nothing_imports_the_cli():
    assert [m for m, deps in GRAPH.items() if "tdpa.cli" in deps] == []


def test_packaging_does_not_load_the_master():
    code = ("import sys, tdpa.build.ssp, tdpa.build.container, tdpa.loop; "
            "print([m for m in sys.modules if m.startswith('tdpa.master') or m == 'tdpa.experiments'])")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"


@pytest.mark.parametrize("path", sorted([*MODULES.values(), *(REPO / "benchmarks").glob("*.py")]),
                         ids=lambda p: str(p.relative_to(REPO)))
def test_no_module_over_700_lines(path):
    assert len(path.read_text().splitlines()) <= MAX_LINES
