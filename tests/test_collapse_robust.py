"""shearjam.collapse: module structure, bad tables, flags of doubtful fits, determinism, scale.

The reference numbers below were recorded by running the same fits with the
code of main before the uncertainty code moved to collapse/uncertainty.py
(commit 176b7cb); they are outputs of that code, not tuned constants.
"""

import ast
import json
import os
import pathlib
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

import shearjam.collapse as collapse
from shearjam.collapse import CollapseInputError, fit_collapse, synthetic_table

# -- the uncertainty module: same numbers as before the move, no import cycle ----------------

#: main @ 176b7cb: pressure, 130 points, local search from phi_J 0.843, degree 5, mu = kappa + 2.4,
#: 8 bootstrap refits (seed 4); covers covariance scaling (redchi > 1), expr propagation,
#: derived errors and the bootstrap
_REF_PRESSURE = {
    "values": {"phi_J": 0.8435602559629855, "kappa": 1.0977507177957753, "mu": 3.497750717795775},
    "stderr": {"phi_J": 0.00011180833767551186, "kappa": 0.010821529273854977,
               "mu": 0.010821529274707009},
    "covariance": [[1.2501104373761286e-08, -6.548715954338988e-07],
                   [-6.548715954338988e-07, 0.0001171054958249002]],
    "correlation": -0.5412442859496361,
    "derived": {"kappa/mu": (0.31384475520529936, 0.0021228639967837883), "mu-kappa": (2.4, 0.0)},
    "stderr_bootstrap": {"phi_J": 0.00013758703451744646, "kappa": 0.02111410945136943,
                         "mu": 0.021114109451369375},
    "error_scale": 1.7566440093120634,
}
#: main @ 176b7cb: diffusion, 130 points, no error column (covariance scaled by redchi < 1)
_REF_DIFFUSION = {
    "values": {"phi_J": 0.8431812880816323, "nu": 1.011531270811873, "lambda": 4.076388443235565},
    "stderr": {"phi_J": 0.0004512466823538919, "nu": 0.018155666628515248,
               "lambda": 0.05632841791656184},
    "covariance": [[2.036235683353942e-07, 2.806130540887545e-06, -3.7265300412336124e-06],
                   [2.8061305408875473e-06, 0.0003296282307257823, 0.0008190794966470834],
                   [-3.7265300412336115e-06, 0.0008190794966470834, 0.0031728906649828447]],
    "derived": {"nu/lambda": (0.24814398453376713, 0.0026704567974817615),
                "1-nu/lambda": (0.7518560154662328, 0.002670456797621182)},
    "error_scale": 0.5930778749448898,
}


def _same(a, b):
    return a == pytest.approx(b, rel=1e-12, abs=0)


def test_errors_identical_to_main_before_the_uncertainty_module():
    df = synthetic_table("pressure", n_points=130, noise=0.03, seed=25)
    res = fit_collapse(df, "pressure", error_col="value_err", search="local", degree=5, seed=4,
                       params={"phi_J": 0.843, "mu": {"expr": "kappa + 2.4"}}, bootstrap=8)
    ref = _REF_PRESSURE
    assert _same(res.values, ref["values"]) and _same(res.stderr, ref["stderr"])
    assert _same(res.covariance.values.ravel().tolist(), sum(ref["covariance"], []))
    assert _same(res.correlations.loc["phi_J", "kappa"], ref["correlation"])
    for name, (value, err) in ref["derived"].items():
        assert _same(res.derived[name][0], value) and _same(res.derived[name][1], err)
    assert _same(res.stderr_bootstrap, ref["stderr_bootstrap"])
    assert _same(res.quality["error_scale"], ref["error_scale"])

    df = synthetic_table("diffusion", n_points=130, noise=0.03, seed=26)
    res = fit_collapse(df, "diffusion", search="local", degree=4, params={"phi_J": 0.8435})
    ref = _REF_DIFFUSION
    assert _same(res.values, ref["values"]) and _same(res.stderr, ref["stderr"])
    assert _same(res.covariance.values.ravel().tolist(), sum(ref["covariance"], []))
    for name, (value, err) in ref["derived"].items():
        assert _same(res.derived[name][0], value) and _same(res.derived[name][1], err)
    assert _same(res.quality["error_scale"], ref["error_scale"])


def _imports_of(path, package):
    """Modules of ``package`` that the file imports anywhere (top level or inside functions)."""
    tree = ast.parse(path.read_text())
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level == 1:
            if node.module:
                out.add(node.module.split(".")[0])
            else:
                out.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith(package + "."):
            out.add(node.module.split(".")[2])
    return out


def test_no_import_cycle_inside_collapse():
    folder = pathlib.Path(collapse.__file__).parent
    modules = {p.stem: p for p in folder.glob("*.py") if p.stem != "__init__"}
    graph = {m: _imports_of(p, "shearjam.collapse") & set(modules) for m, p in modules.items()}

    def reaches(start, target, seen=()):
        return any(n == target or (n not in seen and reaches(n, target, seen + (n,)))
                   for n in graph[start])
    cycles = sorted(m for m in graph if reaches(m, m))
    assert cycles == [], graph
    assert "uncertainty" in graph["fit"] and "fit" not in graph["result"]
