"""Functions stay readable: none in nova_data/ or cli/ is longer than 80 lines (from its
``def`` to its last line, docstring included) unless the line above its ``def`` (or
above its decorators) is a comment starting ``# long:`` that says why."""

from __future__ import annotations

import ast

from tests.paths import REPO

ROOT = REPO
LIMIT = 80


def _long_functions(source: str) -> list[tuple[str, int, int]]:
    """(name, first line, length) of every function longer than LIMIT without a reason."""
    lines = source.splitlines()
    out = []
    for node in ast.walk(ast.parse(source)):
        if not isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            continue
        length = node.end_lineno - node.lineno + 1
        top = min([node.lineno, *(d.lineno for d in node.decorator_list)])
        above = lines[top - 2].strip() if top >= 2 else ""
        if length > LIMIT and not above.startswith("# long:"):
            out.append((node.name, node.lineno, length))
    return out


def test_no_function_is_longer_than_the_limit_without_a_reason():
    found = []
    for folder in ("nova_data", "cli"):
        for path in sorted((ROOT / folder).rglob("*.py")):
            for name, line, length in _long_functions(path.read_text(encoding="utf-8")):
                found.append(f"{path.relative_to(ROOT)}:{line} {name}: {length} lines")
    assert not found, "functions over 80 lines (split them, or say why in '# long:'):\n" + (
        "\n".join(found)
    )


def test_the_check_sees_a_long_function_and_accepts_a_reason():
    body = "\n".join(f"    x{i} = {i}" for i in range(LIMIT))
    plain = f"def f():\n{body}\n"
    assert _long_functions(plain) == [("f", 1, LIMIT + 1)]
    assert _long_functions(f"# long: one table written row by row\n{plain}") == []
    short = "def g():\n    return 1\n"
    assert _long_functions(short) == []
