"""The house rules the code keeps, read from its own source: module size, private names, __all__, defaults."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "torchflow"
MODULES = sorted(PACKAGE.rglob("*.py"))
MAX_LINES = 450


def _name(path: Path) -> str:
    return str(path.relative_to(PACKAGE.parent))


def _assigned(statement: ast.stmt) -> set[str]:
    """The names a module-level assignment binds."""
    if isinstance(statement, ast.Assign):
        return {t.id for t in statement.targets if isinstance(t, ast.Name)}
    if isinstance(statement, ast.AnnAssign) and isinstance(statement.target, ast.Name):
        return {statement.target.id}
    return set()


def _tree(path: Path) -> ast.Module:
    return ast.parse(path.read_text(), filename=str(path))


@pytest.mark.parametrize("path", MODULES, ids=_name)
def test_module_is_at_most_450_lines(path):
    assert path.read_text().count("\n") <= MAX_LINES


@pytest.mark.parametrize("path", MODULES, ids=_name)
def test_no_private_name_is_imported_from_another_module(path):
    private = [
        f"{node.module}.{alias.name}"
        for node in ast.walk(_tree(path))
        if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("torchflow")
        for alias in node.names
        if alias.name.startswith("_") and not alias.name.startswith("__")
    ]
    assert private == []


@pytest.mark.parametrize("path", MODULES, ids=_name)
def test_public_module_declares_all_before_its_first_definition(path):
    body = _tree(path).body
    definitions = [i for i, s in enumerate(body) if isinstance(s, (ast.FunctionDef, ast.ClassDef))]
    public = [s for s in body if isinstance(s, (ast.FunctionDef, ast.ClassDef)) and s.name[0] != "_"]
    declared = [i for i, s in enumerate(body) if "__all__" in _assigned(s)]
    if public:
        assert declared, "a module with public definitions names them in __all__"
    if declared and definitions:
        assert declared[0] < definitions[0], "__all__ stands right after the imports"


def test_the_paper_size_is_written_once():
    places = [_name(path) for path in MODULES if "(480, 640)" in path.read_text()]
    assert places == ["torchflow/arguments.py"]
