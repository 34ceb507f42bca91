"""shearjam.collapse: forms, identities, the smooth objective and the HH quality S.

Fast checks with exact answers: noiseless synthetic data, polynomial data,
and a brute-force Houdayer-Hartmann implementation.
"""

import doctest
import subprocess
import sys

import numpy as np
import pytest

import shearjam.collapse as collapse
from shearjam.collapse import (CollapseInputError, fit_master, get_form, houdayer_hartmann,
                               scaling_function, synthetic_table)
from shearjam.collapse.data import prepare_data
from shearjam.collapse.forms import internal_name, public_name


def test_import_loads_neither_simulator_analysis_nor_numba():
    code = ("import sys, shearjam.collapse; "
            "bad = [m for m in sys.modules if m.split('.')[0] == 'numba' or "
            "m.startswith('shearjam.simulate') or m.startswith('shearjam.analysis') or "
            "m.startswith('shearjam.sweep') or m == 'shearjam.errors']; print(bad)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_docstring_examples_run():
    for module in (collapse.fit, collapse.synthetic):
        failed, attempted = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
        assert attempted > 0 and failed == 0


def test_lambda_name_mapping_round_trips():
    for name in ("lambda", "lambda_diffusion", "nu", "phi_J", "mu_stress"):
        assert public_name(internal_name(name)) == name
    assert internal_name("lambda") == "lam" and internal_name("lambda_D") == "lam_D"


@pytest.mark.parametrize("observable", ["diffusion", "length", "pressure", "stress"])
def test_truth_collapses_noiseless_data_exactly(observable):
    df = synthetic_table(observable, n_points=120, noise=0.0, seed=4)
    truth = df.attrs["truth"]
    form = get_form(observable)
    data = prepare_data(df, form, error_col=None)
    u, v, _, branch = form.coordinates(truth, data)
    a, b = form.exponents(truth)
    expected = np.log(scaling_function(np.exp(u), branch == 1, z=a / b,
                                       slopes=collapse.synthetic._DEFAULTS[observable][1]))
    np.testing.assert_allclose(v, expected, rtol=0, atol=1e-12)
    # a wrong phi_J does not collapse: curves of one branch disagree
    wrong = dict(truth, phi_J=truth["phi_J"] + 0.004)
    u2, v2, s2, b2 = form.coordinates(wrong, data)
    assert fit_master(u2, v2, s2, b2, 10).chi2 > 20 * fit_master(u, v, s2, branch, 10).chi2 + 1


@pytest.mark.parametrize("observable", ["diffusion", "pressure"])
def test_branch_free_identity(observable):
    """y x^(-a/b) = H(z) = |z|^a F_pm(|z|^-b) with z = dphi / x^(1/b), exactly."""
    df = synthetic_table(observable, n_points=80, noise=0.0, seed=5)
    truth = df.attrs["truth"]
    two = get_form(observable)
    free = get_form(observable, "branch-free")
    data = prepare_data(df, two)
    a, b = two.exponents(truth)
    z, _ = free.scaling_variable(truth, data)
    _, v_free, _, _ = free.coordinates(truth, data)
    F = scaling_function(np.abs(z) ** -b, z > 0, z=a / b, slopes=collapse.synthetic._DEFAULTS[observable][1])
    np.testing.assert_allclose(v_free, np.log(np.abs(z) ** a * F), rtol=1e-12, atol=1e-12)
    # and the plotted abscissa of the branch-free form is z itself
    u, *_ = free.coordinates(truth, data)
    np.testing.assert_allclose(free.plot_x(truth, data, u), z, rtol=1e-12)


def test_master_fit_recovers_polynomials_and_meets():
    rng = np.random.default_rng(0)
    u = rng.uniform(-3, 5, 200)
    branch = (rng.uniform(size=200) > 0.5).astype(np.int8)
    v = np.where(branch == 1, 1.0 + 0.5 * u - 0.1 * u ** 2, -2.0 + 0.3 * u ** 3 / 10)
    sigma = np.full(200, 0.1)
    fit = fit_master(u, v, sigma, branch, 3)
    assert fit.chi2 < 1e-20 and fit.n_coef == 8
    for b in (0, 1):
        np.testing.assert_allclose(fit.curves[b](u[branch == b]), v[branch == b], atol=1e-10)
    met = fit_master(u, v, sigma, branch, 3, meet=True)
    u_meet = min(met.curves[0].hi, met.curves[1].hi)
    assert met.n_coef == 7
    assert met.curves[0](u_meet) == pytest.approx(met.curves[1](u_meet), abs=1e-10)
    assert met.chi2 > fit.chi2  # the constraint costs when the data do not meet


def _hh_brute_force(u, v, s, branch, curve):
    total, n = 0.0, 0
    for i in range(len(u)):
        pts = []
        for c in np.unique(curve[branch == branch[i]]):
            if c == curve[i]:
                continue
            idx = np.flatnonzero((curve == c) & (branch == branch[i]))
            idx = idx[np.argsort(u[idx])]
            for k in range(len(idx) - 1):
                if u[idx[k]] <= u[i] <= u[idx[k + 1]]:
                    pts += [idx[k], idx[k + 1]]
                    break
        if not pts:
            continue
        w = 1 / s[pts] ** 2
        A = np.vstack([np.ones(len(pts)), u[pts]]).T
        cov = np.linalg.inv(A.T @ (A * w[:, None]))
        coef = cov @ (A.T @ (w * v[pts]))
        x = np.array([1.0, u[i]])
        total += (v[i] - x @ coef) ** 2 / (s[i] ** 2 + x @ cov @ x)
        n += 1
    return total / n, n


def test_houdayer_hartmann_matches_brute_force_and_prefers_truth():
    df = synthetic_table("diffusion", n_points=90, noise=0.03, seed=6)
    form = get_form("diffusion")
    data = prepare_data(df, form, error_col="value_err")
    u, v, s, b = form.coordinates(df.attrs["truth"], data)
    S, n = houdayer_hartmann(u, v, s, b, data.phi)
    S_ref, n_ref = _hh_brute_force(u, v, s, b, data.phi)
    assert n == n_ref and S == pytest.approx(S_ref, rel=1e-10)
    # S is not ~1 even at the truth on a sparse ragged grid: the straight line
    # through bracketing neighbours misses the curvature of the master curve.
    # It must still rank the truth far above a wrong phi_J.
    wrong = dict(df.attrs["truth"], phi_J=df.attrs["truth"]["phi_J"] + 0.004)
    u2, v2, s2, b2 = form.coordinates(wrong, data)
    assert houdayer_hartmann(u2, v2, s2, b2, data.phi)[0] > 2 * S


def test_bad_tables_raise_one_clear_error():
    df = synthetic_table("pressure", n_points=60, seed=1)
    form = get_form("pressure")
    with pytest.raises(CollapseInputError, match="no value column 'p'"):
        prepare_data(df, form, value_col="p")
    bad = df.copy()
    bad.loc[3, "value"] = np.nan
    with pytest.raises(CollapseInputError, match="1 NaN"):
        prepare_data(bad, form)
    bad = df.copy()
    bad.loc[[1, 2], "value"] = -1.0
    with pytest.raises(CollapseInputError, match="2 non-positive"):
        prepare_data(bad, form)
    with pytest.raises(CollapseInputError, match="rate window"):
        prepare_data(df, form, rate_max=1e-9)
    with pytest.raises(CollapseInputError, match="unknown observable"):
        get_form("viscosity")
