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
from shearjam.cli import main as shearjam_main
from shearjam.collapse.data import prepare_data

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


# -- bad tables: impossible or repeated rows, one line each ----------------------------------

def _cli(*args):
    env = dict(os.environ, MPLBACKEND="Agg")
    return subprocess.run([sys.executable, "-m", "shearjam", "collapse", *map(str, args)],
                          capture_output=True, text=True, env=env, timeout=300)


@pytest.fixture(scope="module")
def small():
    return synthetic_table("pressure", n_points=60, noise=0.03, seed=41)


def test_exact_copies_are_refused_or_dropped_and_never_counted_twice(small):
    form = collapse.get_form("pressure")
    doubled = pd.concat([small, small], ignore_index=True)
    with pytest.raises(CollapseInputError, match=r"60 row\(s\) repeat another row exactly, "
                                                 r"e\.g\. row 60 = row 0 \(phi 0\.8"):
        prepare_data(doubled, form, error_col="value_err")
    dropped = prepare_data(doubled, form, error_col="value_err", duplicates="drop")
    single = prepare_data(small, form, error_col="value_err")
    assert dropped.n_duplicates_dropped == 60 and len(dropped) == len(single) == 60
    for name in ("phi", "log_x", "obs", "sigma"):
        np.testing.assert_array_equal(getattr(dropped, name), getattr(single, name))
    # the fit of the doubled table (copies dropped) is the fit of the table: same errors,
    # not sqrt(2) smaller
    kw = dict(error_col="value_err", search="local", degree=3, params={"phi_J": 0.843})
    a = fit_collapse(small, "pressure", **kw)
    b = fit_collapse(doubled, "pressure", duplicates="drop", **kw)
    assert a.values == b.values and a.stderr == b.stderr and b.n_points == 60
    assert b.n_duplicates_dropped == 60 and "60 exact copies dropped" in b.report()


def test_conflicting_rows_are_refused_naming_them(small):
    form = collapse.get_form("pressure")
    other = small.iloc[:3].assign(value=small.value.iloc[:3] * 1.1)
    table = pd.concat([small, other], ignore_index=True)
    for duplicates in ("refuse", "drop"):
        with pytest.raises(CollapseInputError, match=r"3 \(phi, rate\) point\(s\) have rows with "
                                                     r"different values or errors, e\.g\. rows 0, 60 at phi 0\.8"):
            prepare_data(table, form, error_col="value_err", duplicates=duplicates)
    other = small.iloc[:1].assign(value_err=small.value_err.iloc[:1] * 2)
    with pytest.raises(CollapseInputError, match="different values or errors"):
        prepare_data(pd.concat([small, other], ignore_index=True), form, error_col="value_err")


@pytest.mark.parametrize("column,value,message", [
    ("phi", 1.5, "phi column 'phi' has 1 value(s) outside (0, 1), e.g. 1.5 in row 7"),
    ("phi", 0.0, "outside (0, 1), e.g. 0 in row 7"),
    ("phi", -0.84, "outside (0, 1), e.g. -0.84 in row 7"),
    ("rate", 0.0, "rate column 'rate' has 1 non-positive value(s) (row 7)"),
    ("rate", -1e-4, "non-positive value(s) (row 7)"),
])
def test_impossible_packing_fractions_and_rates_are_refused(small, column, value, message):
    table = small.copy()
    table.loc[7, column] = value
    with pytest.raises(CollapseInputError) as info:
        # a rate window that would drop the bad rate must not hide it
        prepare_data(table, collapse.get_form("pressure"), error_col="value_err", rate_min=1e-3)
    assert message in str(info.value)
    # the finite-size form's control column is rho, which may take any value
    fss = table.assign(phi=table.phi * 10) if column == "phi" else None
    if fss is not None:
        assert len(prepare_data(fss, collapse.get_form("finite-size"), error_col="value_err")) == 60


@pytest.mark.parametrize("edit,message", [
    ("doubled", "60 row(s) repeat another row exactly, e.g. row 60 = row 0"),
    ("conflict", "1 (phi, rate) point(s) have rows with different values or errors"),
    ("phi", "outside (0, 1), e.g. 1.5 in row 7"),
    ("rate", "non-positive value(s) (row 7)"),
    ("single_rate", "which cannot pin kappa, mu"),
])
def test_cli_refuses_bad_rows_with_one_line(small, tmp_path, capsys, edit, message):
    table = small.copy()
    if edit == "doubled":
        table = pd.concat([small, small], ignore_index=True)
    elif edit == "conflict":
        table = pd.concat([small, small.iloc[:1].assign(value=1.0)], ignore_index=True)
    elif edit == "phi":
        table.loc[7, "phi"] = 1.5
    elif edit == "rate":
        table.loc[7, "rate"] = 0.0
    elif edit == "single_rate":
        table = _single_rate_table()
    path = tmp_path / f"{edit}.csv"
    table.to_csv(path, index=False)
    # in-process (the subprocess path of the same errors is tested in test_collapse_cli)
    status = shearjam_main(["collapse", str(path), "--observable", "pressure", "--json"])
    out = capsys.readouterr()
    lines = out.err.strip().splitlines()
    assert status == 2 and len(lines) == 1 and out.out == "", out
    assert lines[0].startswith("shearjam collapse: error: ") and message in lines[0], lines[0]


# -- fits the data cannot support: refused or flagged, in every output -----------------------

def _single_rate_table():
    grid = synthetic_table("pressure", n_points=11 * 20, noise=0.03, seed=1, ragged=False)
    return grid[grid.rate == np.sort(grid.rate.unique())[10]]


def test_single_rate_cannot_pin_exponents_refused_or_flagged():
    table = _single_rate_table()
    assert len(table) == 11 and table.rate.nunique() == 1
    with pytest.raises(CollapseInputError, match=r"all 11 rows used have one rate .* cannot pin "
                                                 r"kappa, mu .* --fix kappa=VALUE mu=VALUE"):
        fit_collapse(table, "pressure", error_col="value_err")
    with pytest.raises(CollapseInputError, match="cannot pin mu"):
        fit_collapse(table, "pressure", error_col="value_err", fix={"kappa": 1.1})
    res = fit_collapse(table, "pressure", error_col="value_err", fix={"kappa": 1.1, "mu": 3.5},
                       search="local", degree=2)
    assert not res.valid and "every row has the same rate" in res.warnings[0]
    assert res.to_dict()["valid"] is False and "[[Warnings]]" in res.report()


def test_unpinned_parameter_and_one_point_per_curve_are_flagged():
    df = synthetic_table("pressure", n_points=550, noise=0.03, seed=1)
    two = df.groupby("phi").head(2)   # two rates per curve: mu is known to about 0.26
    res = fit_collapse(two, "pressure", error_col="value_err", search="local", degree=2,
                       params={"phi_J": 0.8433, "mu": {"value": 3.5, "min": 3.3, "max": 3.7}})
    assert res.stderr["mu"] > 0.25 * 0.4  # the rule: one sigma over a quarter of the range
    assert "mu" in res.unidentifiable and not res.valid
    assert res.to_dict()["unidentifiable"] == res.unidentifiable
    assert "UNIDENTIFIABLE" in res.report() and "mu is not pinned" in res.report()
    ok = fit_collapse(df, "pressure", error_col="value_err", search="local", degree=4,
                      params={"phi_J": 0.8433})
    assert ok.valid and ok.warnings == [] and ok.unidentifiable == [] and ok.at_bound == []
    one = df.groupby("phi").head(1)
    res = fit_collapse(one, "pressure", error_col="value_err", search="local", degree=2,
                       params={"phi_J": 0.8433})
    assert not res.valid and any("one point per curve" in w for w in res.warnings)


def test_cli_json_flags_a_bound_and_two_runs_are_identical(tmp_path, capsys):
    # true kappa 3.4 lies above the default bound 3: the fit must say so in the JSON too
    df = synthetic_table("pressure", n_points=60, noise=0.03, seed=5,
                         exponents={"kappa": 3.4, "mu": 3.5})
    path = tmp_path / "steep.csv"
    df.to_csv(path, index=False)
    args = [path, "--observable", "pressure", "--degree", "3", "--json"]
    # one run in a fresh process, one in this one; no --seed given
    fresh = _cli(*args)
    assert fresh.returncode == 0, fresh.stderr
    assert shearjam_main(["collapse", *map(str, args)]) == 0
    here = capsys.readouterr().out
    first, second = (text.strip().splitlines()[-1] for text in (fresh.stdout, here))
    assert first == second  # the default seed makes runs reproducible, bit for bit
    result = json.loads(first)
    assert result["valid"] is False and result["at_bound"] == ["kappa"]
    assert result["unidentifiable"] == [] and "kappa = 3 is on the edge" in result["warnings"][0]
    assert "AT BOUND" in fresh.stdout and "[[Warnings]] the fit is NOT valid" in fresh.stdout


# -- large tables: the global search on an even subset, every row in the refinement ----------

def test_spread_subset_keeps_every_curve_and_its_rate_range():
    df = synthetic_table("pressure", n_points=3000, noise=0.03, seed=3)
    data = prepare_data(df, collapse.get_form("pressure"), error_col="value_err")
    sub = data.spread_subset(300)
    assert sub is not data and 290 <= len(sub) <= 310
    assert data.spread_subset(3000) is data and data.spread_subset(None) is data
    for phi in np.unique(data.phi):
        mine, full = sub.log_x[sub.phi == phi], data.log_x[data.phi == phi]
        assert mine.min() == full.min() and mine.max() == full.max() and len(mine) >= 2
    # rows are the table's: each kept row carries its own observation
    np.testing.assert_array_equal(sub.obs, data.obs[np.isin(data.rows, sub.rows)])
    assert sub.spread_subset(300) is sub


def test_search_on_a_subset_finds_the_optimum_of_the_full_search():
    df = synthetic_table("pressure", n_points=300, noise=0.03, seed=4)
    full = fit_collapse(df, "pressure", error_col="value_err", degree=4, search_rows=None)
    scout = fit_collapse(df, "pressure", error_col="value_err", degree=4, search_rows=80)
    assert scout.settings["search_rows"] == 80 and scout.n_points == full.n_points == 300
    for name in full.values:
        assert abs(scout.values[name] - full.values[name]) < 1e-3 * full.stderr[name], name
        assert scout.stderr[name] == pytest.approx(full.stderr[name], rel=1e-3)
