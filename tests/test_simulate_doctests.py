"""The examples in the simulator's docstrings run and print what they show."""

import doctest

import pytest

import shearjam.simulate.calculator
import shearjam.simulate.driver
import shearjam.simulate.packing


@pytest.mark.parametrize("module", [shearjam.simulate.packing, shearjam.simulate.calculator,
                                    shearjam.simulate.driver], ids=lambda m: m.__name__)
def test_docstring_examples(module):
    result = doctest.testmod(module, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0
    assert result.failed == 0
