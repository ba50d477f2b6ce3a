"""The examples in quest's docstrings run and print what they say (they are documentation users copy)."""

from __future__ import annotations

import doctest
import importlib
import pkgutil

import pytest

import quest

MODULES = sorted(m.name for m in pkgutil.iter_modules(quest.__path__, prefix="quest."))


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.failed == 0
