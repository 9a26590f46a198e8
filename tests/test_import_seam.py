"""The import contract (docs/architecture.md): the data library never imports the research
harness (``nova_data.drive``: model, training, scoring) or the command line, and no two
modules of the package import each other, directly or round a loop. Every import
statement counts, those inside functions too: a lazy import is still a dependency."""

from __future__ import annotations

import ast
from pathlib import Path

from tests.paths import REPO

PACKAGE = REPO / "nova_data"
HARNESS = "nova_data.drive"


def _modules() -> dict[str, Path]:
    out = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = path
    return out


def _imports(name: str, path: Path, known: set[str]) -> set[str]:
    """The modules of the package that ``name`` imports (an imported name that is itself a
    module counts as that module)."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            found.add(module)
            found.update(f"{module}.{alias.name}" for alias in node.names)
    return {
        m for m in found if m.startswith("nova_data") and m != name and (m in known or "cli" in m)
    }


def _graph() -> dict[str, set[str]]:
    mods = _modules()
    return {name: _imports(name, path, set(mods)) for name, path in mods.items()}


def test_the_data_library_never_imports_the_harness_or_the_cli():
    wrong = {
        name: sorted(m for m in deps if m.startswith((HARNESS, "nova_data_cli")))
        for name, deps in _graph().items()
        if not name.startswith(HARNESS)
    }
    assert {k: v for k, v in wrong.items() if v} == {}


def test_no_import_cycle():
    graph = _graph()
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    cycles: list[list[str]] = []

    def visit(v: str) -> None:  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph[v]:
            if w not in graph:
                continue
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                cycles.append(sorted(component))

    for v in graph:
        if v not in index:
            visit(v)
    assert cycles == []


def test_the_check_sees_lazy_and_relative_imports(tmp_path):
    """The scanner itself: an import inside a function and a relative one are found."""
    path = tmp_path / "mod.py"
    path.write_text("def f():\n    from nova_data.drive.model import train\nfrom . import x\n")
    known = {"nova_data.drive.model", "nova_data.drive.model.train", "nova_data.a.x"}
    assert _imports("nova_data.a.mod", path, known) == {
        "nova_data.drive.model",
        "nova_data.drive.model.train",
        "nova_data.a.x",
    }


# The town's roles, each importing only those before it (docs/architecture.md): the world
# knows nothing of sensors, formats or scoring; sensors see the world; exports write what
# the world and the sensors give; the closed-loop environment may use all three. The
# town's shared modules (config, signals) and its build-shards source sit outside.
TOWN_LAYERS = ("world", "render", "export", "env")


def test_the_towns_roles_import_only_the_roles_before_them():
    wrong = {}
    for name, deps in _graph().items():
        parts = name.split(".")
        if parts[:2] != ["nova_data", "town"] or len(parts) < 3 or parts[2] not in TOWN_LAYERS:
            continue
        allowed = TOWN_LAYERS[: TOWN_LAYERS.index(parts[2]) + 1]
        bad = sorted(
            d
            for d in deps
            if d.startswith("nova_data.town.")
            and d.split(".")[2] in TOWN_LAYERS
            and d.split(".")[2] not in allowed
        )
        if bad:
            wrong[name] = bad
    assert wrong == {}
