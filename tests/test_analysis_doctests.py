"""The examples in shearjam.analysis docstrings run and give what they show."""

import doctest
import importlib

import pytest

MODULES = ["shearjam.analysis.trajectory", "shearjam.analysis.msd"]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    module = importlib.import_module(name)
    failures, tried = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
    assert tried > 0 and failures == 0

