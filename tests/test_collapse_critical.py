"""rate_exponents: the log-log slope against the rate at each phi and at phi_J, on known truth."""

import numpy as np
import pandas as pd
import pytest

from shearjam.collapse import CollapseInputError, rate_exponents, synthetic_table


def _power_law_table(phis, rates, slope_of_phi, noise=0.0, seed=0):
    rng = np.random.default_rng(seed)
    rows = []
    for phi in phis:
        for rate in rates:
            value = 0.3 * (1 + phi) * rate ** slope_of_phi(phi)
            rows.append({"phi": phi, "rate": rate, "value": value * np.exp(noise * rng.standard_normal()),
                         "value_err": noise * value})
    return pd.DataFrame(rows)


def test_noise_free_slope_linear_in_phi_is_interpolated_exactly():
    slope = lambda phi: -0.25 - 4.0 * (phi - 0.8433)  # noqa: E731
    t = _power_law_table([0.83, 0.84, 0.845, 0.85], np.logspace(-5, -3, 5), slope)
    res = rate_exponents(t, "value", phi_J=0.8433)
    assert res.neighbours == (0.84, 0.845)
    assert res.slope == pytest.approx(-0.25, abs=1e-10)
    assert np.allclose(res.per_phi.slope, [slope(p) for p in res.per_phi.phi], atol=1e-10)
    # a wrong sign or a swapped neighbour weight would move it by 4 * 0.0033 = 0.013
    assert res.expected is None and res.deviation is None


def test_phi_J_on_the_grid_uses_that_slope_and_propagates_its_error():
    slope = lambda phi: -0.3 + 2.0 * (phi - 0.84)  # noqa: E731
    t = _power_law_table([0.83, 0.84, 0.85], np.logspace(-5, -3, 4), slope, noise=0.01, seed=3)
    held = rate_exponents(t, "value", error_col="value_err", phi_J=0.84)
    moved = rate_exponents(t, "value", error_col="value_err", phi_J=0.84, phi_J_err=0.005)
    assert held.neighbours == (0.84,)
    assert moved.slope == held.slope
    # the local gradient 2.0 times 0.005 adds 0.01 in quadrature
    assert moved.slope_err == pytest.approx(np.hypot(held.slope_err, 2.0 * 0.005), rel=0.3)


def test_two_branch_synthetic_gives_minus_nu_over_lambda_and_kappa_over_mu_at_phi_J():
    # rates >> |dphi|^b: the plastic branch, where both branches follow rate^(a/b)
    phis = (0.838, 0.841, 0.846, 0.849)
    d = synthetic_table("diffusion", phis=phis, rate_range=(1e-5, 1e-3), n_points=40, noise=0.01,
                        ragged=False, seed=5)
    res = rate_exponents(d, "value", error_col="value_err", expected=-0.25)
    assert abs(res.slope + 0.25) < 3 * res.slope_err
    assert res.slope_err < 0.01
    p = synthetic_table("pressure", phis=phis, rate_range=(1e-5, 1e-3), n_points=40, noise=0.01,
                        ragged=False, seed=6)
    res_p = rate_exponents(p, "value", error_col="value_err", expected=1.1 / 3.5)
    assert abs(res_p.deviation) < 3
    assert res_p.slope > 0  # p grows with the rate: a sign error would fail here


def test_error_is_calibrated_run_by_run():
    """200 noisy tables of known slope: 2-sigma coverage near 95 %, and error vs true scatter."""
    slope = lambda phi: -0.22 - 7.0 * (phi - 0.84)  # noqa: E731
    truth = slope(0.8433)
    rates = np.logspace(-5, -3, 5)
    estimates, errors = [], []
    for seed in range(200):
        t = _power_law_table([0.835, 0.84, 0.845, 0.85], rates, slope, noise=0.02, seed=seed)
        res = rate_exponents(t, "value", error_col="value_err", phi_J=0.8433)
        estimates.append(res.slope)
        errors.append(res.slope_err)
    estimates, errors = np.array(estimates), np.array(errors)
    inside = np.mean(np.abs(estimates - truth) < 2 * errors)
    assert 0.90 <= inside <= 0.99
    ratio = estimates.std(ddof=1) / errors.mean()
    assert 0.8 < ratio < 1.25


def test_errors_understated_threefold_are_widened_by_the_scatter():
    """Stated errors a third of the true noise: the chi2_red scaling restores most coverage.

    (Without it, 2-sigma coverage would be about 50 %; with 3 degrees of freedom
    per fit the scaled error is itself uncertain, hence ~87 %, not 95 %.)
    """
    slope = lambda phi: -0.22 - 7.0 * (phi - 0.84)  # noqa: E731
    inside = []
    for seed in range(200):
        t = _power_law_table([0.835, 0.84, 0.845, 0.85], np.logspace(-5, -3, 5), slope, noise=0.02, seed=seed)
        t["value_err"] /= 3
        res = rate_exponents(t, "value", error_col="value_err", phi_J=0.8433)
        inside.append(abs(res.slope - slope(0.8433)) < 2 * res.slope_err)
    assert np.mean(inside) > 0.8


def test_table_and_window_checks_give_one_line_errors():
    t = _power_law_table([0.83, 0.84, 0.85], np.logspace(-5, -3, 4), lambda phi: -0.25)
    with pytest.raises(CollapseInputError, match="no column 'D_over_rate'"):
        rate_exponents(t, "D_over_rate")
    with pytest.raises(CollapseInputError, match="outside"):
        rate_exponents(t, "value", phi_J=0.87)
    with pytest.raises(CollapseInputError, match="3 or more rates"):
        rate_exponents(t, "value", rate_max=2e-5)
    bad = t.copy()
    bad.loc[0, "value"] = 0.0
    with pytest.raises(CollapseInputError, match="must be > 0"):
        rate_exponents(bad, "value")


def test_nan_rows_are_left_out_and_counted_and_to_dict_is_json_ready():
    import json
    t = _power_law_table([0.83, 0.84, 0.85], np.logspace(-5, -3, 4), lambda phi: -0.25, noise=0.01)
    t.loc[len(t)] = {"phi": 0.85, "rate": 3e-6, "value": np.nan, "value_err": np.nan}
    res = rate_exponents(t, "value", error_col="value_err", expected=-0.25)
    assert res.settings["n_rows_nan"] == 1
    assert res.per_phi.n_rates.tolist() == [4, 4, 4]
    d = json.loads(json.dumps(res.to_dict()))
    assert d["neighbours"] == [0.84, 0.85] and len(d["per_phi"]) == 3
    assert "at phi_J" in res.report()
