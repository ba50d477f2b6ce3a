"""The examples in quest's docstrings run and print what they say (they are documentation users copy)."""

from __future__ import annotations

import doctest
import importlib
import pkgutil

import pytest

import quest

MODULES = sorted(m.name for m in pkgutil.iter_modules(quest.__path__, prefix="quest."))
#: The modules whose docstrings hold examples, and how many (a module that loses its examples, or one that
#: gains some, changes this table: a review found the test passing on modules with nothing to run).
EXAMPLES = {"quest.observer": 2, "quest.quest": 4, "quest.staircase": 4}


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.failed == 0
    assert result.attempted == EXAMPLES.get(name, 0)
