"""D/rate against xi with errors in both variables (orthogonal distance regression), against known truth."""

import numpy as np
import pandas as pd
import pytest

from scipy.optimize import minimize

from shearjam.analysis import fit_diffusion_vs_xi
from shearjam.analysis.relations import fit_line_both_errors
from shearjam.errors import InputError


def _table(xi, d, xi_err, d_err, rate=1e-3):
    return pd.DataFrame({"xi": xi, "D_over_rate": d, "xi_err": xi_err, "D_over_rate_err": d_err,
                         "rate": rate})


def test_exact_power_law_is_recovered():
    xi = np.array([2.0, 3.0, 5.0, 8.0, 13.0])
    fit = fit_diffusion_vs_xi(_table(xi, 0.3 * xi ** 1.2, 0.05 * xi, 0.05 * 0.3 * xi ** 1.2))
    assert fit["slope"] == pytest.approx(1.2, abs=1e-9)
    assert fit["log_prefactor"] == pytest.approx(np.log(0.3), abs=1e-9)
    assert fit["chi2_red"] < 1e-12 and fit["n_points"] == 5
    # D = c xi exactly: the fixed-slope fit gives c
    fit = fit_diffusion_vs_xi(_table(xi, 0.7 * xi, 0.02 * xi, 0.02 * 0.7 * xi))
    assert fit["c"] == pytest.approx(0.7, rel=1e-9) and fit["slope"] == pytest.approx(1.0)


def test_errors_in_xi_do_not_flatten_the_slope_and_errors_are_calibrated():
    """Monte Carlo: 20 % errors in both logs.  Least squares of ln D on ln xi is biased low by
    var(ln xi) / (var(ln xi) + 0.2^2) ~ 0.8; the orthogonal fit is not, and its slope_err
    matches the scatter of the slopes."""
    rng = np.random.default_rng(7)
    true_x = np.log(np.geomspace(2.0, 6.0, 8))
    slopes, errs, ols = [], [], []
    for _ in range(300):
        x = true_x + rng.normal(0, 0.2, true_x.size)
        y = np.log(0.5) + 1.0 * true_x + rng.normal(0, 0.2, true_x.size)
        fit = fit_diffusion_vs_xi(_table(np.exp(x), np.exp(y), 0.2 * np.exp(x), 0.2 * np.exp(y)))
        slopes.append(fit["slope"])
        errs.append(fit["slope_err"])
        ols.append(np.polyfit(x, y, 1)[0])
    slopes = np.array(slopes)
    assert abs(np.mean(slopes) - 1.0) < 3 * np.std(slopes) / np.sqrt(slopes.size) + 0.01
    assert np.mean(ols) < 0.85                          # the bias the ODR fit removes
    assert 0.75 < np.std(slopes) / np.median(errs) < 1.35


def test_too_few_points_and_rate_cut():
    xi = np.array([2.0, 3.0, 5.0, 8.0])
    table = _table(xi, xi, 0.1 * xi, 0.1 * xi, rate=[1e-4, 1e-3, 1e-2, 1e-1])
    with pytest.raises(InputError, match="at least 3 points"):
        fit_diffusion_vs_xi(table, rate_max=1e-3)
    assert fit_diffusion_vs_xi(table, rate_max=1e-2)["n_points"] == 3


def test_line_fit_is_the_minimum_of_the_full_orthogonal_objective():
    """The effective-variance line equals the minimum over line and every x shift jointly."""
    rng = np.random.default_rng(3)
    x = np.linspace(0.0, 3.0, 9) + rng.normal(0, 0.1, 9)
    y = 0.4 + 1.3 * x + rng.normal(0, 0.2, 9)
    sx, sy = rng.uniform(0.05, 0.2, 9), rng.uniform(0.1, 0.3, 9)
    a, b, cov, chi2 = fit_line_both_errors(x, y, sx, sy, 0.0)

    def joint(p):
        dx = p[2:]
        return np.sum((y - p[0] - p[1] * (x + dx)) ** 2 / sy ** 2 + dx ** 2 / sx ** 2)

    brute = minimize(joint, np.r_[0.0, 1.0, np.zeros(9)], method="BFGS", options={"gtol": 1e-10})
    assert a == pytest.approx(brute.x[0], abs=1e-6) and b == pytest.approx(brute.x[1], abs=1e-6)
    assert chi2 == pytest.approx(brute.fun, rel=1e-8)
    assert cov[0, 0] > 0 and cov[1, 1] > 0
