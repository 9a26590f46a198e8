"""The import contract (docs/architecture.md): the data library never imports the research
harness (``nova_data.drive``: model, training, scoring) or the command line, no two
modules of the package import each other, directly or round a loop, and neither do two
of its packages (``sources`` and ``town``, ...). Every import statement counts, those
inside functions too: a lazy import is still a dependency."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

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


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one node (Tarjan's algorithm)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    cycles: list[list[str]] = []

    def visit(v: str) -> None:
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
    return cycles


def test_no_import_cycle():
    assert _cycles(_graph()) == []


def _package_of(module: str) -> str:
    """The top-level unit a module belongs to: its package under ``nova_data``
    (``nova_data.sources``) or, for a top-level module, the module itself."""
    return ".".join(module.split(".")[:2])


def test_no_import_cycle_between_packages():
    """The packages read as the data flow: no package imports one that imports it back
    (sources -> town -> features -> log_objects -> sources was such a loop)."""
    graph: dict[str, set[str]] = {}
    for name, deps in _graph().items():
        unit = _package_of(name)
        graph.setdefault(unit, set()).update(
            _package_of(d) for d in deps if d.startswith("nova_data.") and _package_of(d) != unit
        )
    assert _cycles(graph) == []


def test_every_package_is_installed():
    """pyproject.toml lists every package folder (a missing one is absent from a wheel)."""
    import tomllib

    listed = set(
        tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"]
    )
    found = {".".join(p.parent.relative_to(REPO).parts) for p in PACKAGE.rglob("__init__.py")}
    assert found - listed == set()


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
# knows nothing of sensors or formats; sensors see the world; exports write what the world
# and the sensors give. Its config and its build-shards source sit outside; the
# closed-loop environment is the harness's (nova_data.drive.env).
TOWN_LAYERS = ("world", "render", "export")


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


def test_a_nuscenes_build_imports_nothing_of_the_town():
    """What a nuScenes build runs (the build, the nuScenes source, the CLI command), in the
    driver and in every worker, reaches no module of the synthetic town."""
    graph = _graph()
    seen, todo = set(), ["nova_data.build", "nova_data.sources.nuscenes.spec"]
    todo += ["nova_data.sources.nuscenes.source"]
    while todo:
        name = todo.pop()
        if name in seen or name not in graph:
            continue
        seen.add(name)
        todo += graph[name]
    assert sorted(m for m in seen if m.startswith("nova_data.town")) == []


@pytest.mark.slow
def test_build_shards_source_nuscenes_loads_no_town_module(nuscenes_root, tmp_path):
    """The command itself, run on a dataroot: no nova_data.town module is ever loaded."""
    code = (
        "import sys, runpy\n"
        "sys.argv = ['nova-data', 'build-shards', '--source', 'nuscenes', '--root', sys.argv[1],"
        " '--out', sys.argv[2], '--workers', '1']\n"
        "try:\n"
        "    runpy.run_module('nova_data_cli.main', run_name='__main__')\n"
        "except SystemExit as e:\n"
        "    assert not e.code, e.code\n"
        "print(sorted(m for m in sys.modules if m.startswith('nova_data.town')))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code, str(nuscenes_root), str(tmp_path / "out")],
        capture_output=True,
        text=True,
        check=True,
    )
    assert out.stdout.strip().splitlines()[-1] == "[]"
    assert (tmp_path / "out" / "manifest.json").is_file()
