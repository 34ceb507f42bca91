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


def test_lammps_example_runs_quick(tmp_path):
    import os
    import subprocess
    import sys
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    out = subprocess.run([sys.executable, os.path.join(root, "examples", "analyse_lammps_dump.py"),
                          "--quick", "--out", str(tmp_path)], capture_output=True, text=True,
                         timeout=300, check=True).stdout
    assert "known D/rate = 0.5: recovered within" in out
    assert (tmp_path / "lammps_dump_analysis.png").stat().st_size > 1000
