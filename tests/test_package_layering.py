"""The whole tree's structure, read from the source with ``ast``: each package imports only what
``../shared/DESIGN.md``'s package table allows, and no function grows long.

Every import counts, including those inside functions (a lazy import hides a dependency, it does
not remove it).
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

#: First-party packages each package may import (DESIGN.md's "may import" column).
FIRST_PARTY = {
    "checks": set(),
    "quest": {"checks"},
    "jnd": {"checks"},
    "stimuli": {"checks", "jnd"},
    "analysis": {"checks", "jnd", "quest"},
    "experiments": {"checks", "jnd", "quest", "stimuli", "analysis"},
}
#: Third-party packages each package may import; None: any.  ``checks`` sits below everything and
#: ``quest`` is numpy only; ``jnd`` never draws (no pandas, matplotlib, GL or progress bars).
THIRD_PARTY = {
    "checks": {"numpy"},
    "quest": {"numpy"},
    "jnd": {"numpy", "scipy", "trimesh", "numba", "DracoPy"},
    "stimuli": None,
    "analysis": None,
    "experiments": None,
}


def _imported(tree: ast.AST):
    """``(line, top-level module name)`` of every absolute import of a module."""
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name.split(".")[0]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            yield node.lineno, node.module.split(".")[0]


def layering_violations(root: Path) -> list[str]:
    """``path:line: package imports name`` for every import the tables above do not allow."""
    out = []
    for package in FIRST_PARTY:
        for path in sorted((root / package).rglob("*.py")):
            tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
            for line, name in _imported(tree):
                if name == package or name == "__future__" or name in sys.stdlib_module_names:
                    continue
                if name in FIRST_PARTY:
                    ok = name in FIRST_PARTY[package]
                else:
                    ok = THIRD_PARTY[package] is None or name in THIRD_PARTY[package]
                if not ok:
                    out.append(f"{path.relative_to(root)}:{line}: {package} imports {name}")
    return out


def test_each_package_imports_only_what_the_design_allows():
    assert layering_violations(REPO) == []


def test_the_layering_check_finds_a_forbidden_import(tmp_path):
    """The check above can fail: quest importing jnd, checks importing pandas lazily, jnd importing tqdm."""
    for package in FIRST_PARTY:
        (tmp_path / package).mkdir()
        (tmp_path / package / "__init__.py").write_text("import numpy\nimport os\n")
    (tmp_path / "quest" / "bad.py").write_text("from jnd.display import Display\nfrom checks import real\n")
    (tmp_path / "checks" / "bad.py").write_text("def f():\n    import pandas\n")
    (tmp_path / "jnd" / "bad.py").write_text("from tqdm import tqdm\n")
    assert layering_violations(tmp_path) == ["checks/bad.py:2: checks imports pandas", "quest/bad.py:1: quest imports jnd",
                                             "jnd/bad.py:1: jnd imports tqdm"]


# --------------------------------------------------------------------------- function length

#: A command's body reads as a list of named steps: no function of experiments/cli over this many lines
#: (docstring included).  The longest on 2026-12-16: ratings ``register`` at 71.
CLI_MAX_LINES = 80
#: The same bound for the session runner, the stimulus-set builder and the rating model, split into
#: steps for issue 15 (they were 93, 100 and 125 lines).
SPLIT_FUNCTIONS = {
    "experiments/session.py": "run_session",
    "experiments/stimulus_set.py": "build_stimulus_set",
    "analysis/ratings/model.py": "fit_mixed_model",
}


def function_lengths(path: Path) -> dict[str, int]:
    """``{qualified name: lines}`` of every function and method in ``path`` (decorators excluded)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    out = {}

    def visit(node, prefix):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                out[prefix + child.name] = child.end_lineno - child.lineno + 1
                visit(child, prefix + child.name + ".")
            elif isinstance(child, ast.ClassDef):
                visit(child, prefix + child.name + ".")

    visit(tree, "")
    return out


def test_no_command_function_is_long():
    long = {f"{p.name}:{name}": n for p in sorted((REPO / "experiments" / "cli").glob("*.py"))
            for name, n in function_lengths(p).items() if n > CLI_MAX_LINES}
    assert long == {}


@pytest.mark.parametrize("path, name", sorted(SPLIT_FUNCTIONS.items()))
def test_the_split_functions_stay_split(path, name):
    assert function_lengths(REPO / path)[name] <= CLI_MAX_LINES


def test_function_lengths_counts_nested_and_methods(tmp_path):
    (tmp_path / "m.py").write_text("def f():\n    def g():\n        return 1\n    return g\n\n\n"
                                   "class C:\n    @property\n    def p(self):\n        return 2\n")
    assert function_lengths(tmp_path / "m.py") == {"f": 4, "f.g": 2, "C.p": 2}
