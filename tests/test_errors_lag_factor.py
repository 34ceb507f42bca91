"""The D/rate error's factor as a function of lag (``msd.amplitude_law``) and its use in the covariance."""

import numpy as np
import pytest
from scipy import special

from shearjam.analysis import TransverseMSD
from shearjam.analysis import msd as msd_module
from shearjam.analysis.msd import amplitude_law, dof_of_log_variance
from shearjam.frame import Frame


def test_amplitude_law_recovers_a_power_law_from_chi2_noisy_factors():
    # factors a(g) = 2 g^-0.5 measured from blocks: each chi^2_nu / nu times the truth
    rng = np.random.default_rng(0)
    g = np.array([1.0, 2.0, 4.0, 8.0, 16.0])
    blocks = np.array([60, 30, 15, 8, 4])
    truth = 2.0 * g ** -0.5
    fits = []
    for _ in range(2000):
        nu = blocks - 1.0
        a = truth * rng.chisquare(nu) / nu
        fits.append(amplitude_law([(np.log(gi), ai, int(b), 1) for gi, ai, b in zip(g, a, blocks)]))
    c1 = np.array([f["c1"] for f in fits])
    # the log of a factor from few blocks is biased low by psi(nu/2) - log(nu/2): corrected, so
    # the fitted law at its centre is the truth there on average
    at_centre = np.array([f["c0"] - np.log(2.0) + 0.5 * f["x0"] for f in fits])
    assert np.mean(c1[c1 != 0]) == pytest.approx(-0.5, abs=0.05)
    assert abs(np.mean(at_centre)) < 0.03
    # the fit's own slope error is the scatter of the slopes where it kept one
    kept = [f for f in fits if f["c1"] != 0]
    assert np.std([f["c1"] for f in kept]) == pytest.approx(np.sqrt(np.mean([f["cov"][1, 1] for f in kept])), rel=0.2)


def test_amplitude_law_keeps_a_constant_factor_when_the_data_do_not_ask_for_a_slope():
    rng = np.random.default_rng(1)
    g = np.array([1.0, 2.0, 4.0, 8.0])
    blocks = np.array([40, 20, 10, 5])
    slopes = []
    for _ in range(1000):
        a = rng.chisquare(blocks - 1.0) / (blocks - 1.0)
        slopes.append(amplitude_law([(np.log(gi), ai, int(b), 1) for gi, ai, b in zip(g, a, blocks)])["c1"])
    # a flat truth: Akaike's rule keeps the constant in most runs (a slope only where
    # chi^2_1 > 2, ~16 % of them)
    assert 0.75 < np.mean(np.asarray(slopes) == 0.0) < 0.92
    # one point (a short run): a constant, with that point's dof
    one = amplitude_law([(0.0, 1.3, 8, 1)])
    assert one["c1"] == 0.0 and dof_of_log_variance(one["cov"][0, 0]) == pytest.approx(7.0, rel=1e-6)
    assert amplitude_law([(0.0, 1.3, 2, 1)]) is None


def test_dof_of_log_variance_inverts_the_trigamma_law():
    for nu in (2.0, 7.0, 37.0, 500.0):
        assert dof_of_log_variance(special.polygamma(1, nu / 2)) == pytest.approx(nu, rel=1e-5)
    assert dof_of_log_variance(0.0) == np.inf


def _collective_walks(T, N, seed, collective=0.0, tau=40):
    """Independent Gaussian walkers plus a common displacement (an Ornstein-Uhlenbeck position, correlation ``tau`` frames)."""
    rng = np.random.default_rng(seed)
    y = np.cumsum(rng.normal(0, 0.2, size=(T, N)), axis=0)
    c = np.zeros(T)
    a = np.exp(-1.0 / tau)
    kick = rng.normal(0, collective * np.sqrt(1 - a * a), T)
    for k in range(1, T):
        c[k] = a * c[k - 1] + kick[k]
    y = y + c[:, None] * rng.normal(1.0, 0.3, N)[None, :]
    for k in range(T):
        yield Frame(positions=np.zeros((N, 2)), box=(1e9, 1e9, 0.0), time=k * 0.05,
                    nonaffine_displacement=np.column_stack([np.zeros(N), y[k]]))


def _result(frames):
    acc = TransverseMSD(rate=1.0, discard_strain=0.0, window=(1.0, 100.0))
    for frame in frames:
        acc.update(frame)
    return acc, acc.result()


def test_a_collective_motion_that_saturates_gives_a_factor_falling_with_lag():
    # the common displacement saturates after ~tau = 2 strain: it inflates the MSD's noise at the
    # first lags (a factor >> 1) but not at long ones, where the walkers' own diffusion dominates
    _, res = _result(_collective_walks(4000, 64, seed=3, collective=1.0))
    assert res.error_amplitude > 3.0 and res.error_amplitude_slope < -0.3
    # independent walkers: a factor ~1 and (here) no slope
    _, flat = _result(_collective_walks(4000, 64, seed=3))
    assert 0.6 < flat.error_amplitude < 1.6 and abs(flat.error_amplitude_slope) < 0.3


def test_the_error_is_the_covariance_scaled_lag_by_lag(monkeypatch):
    acc, res = _result(_collective_walks(1500, 32, seed=4))
    law = {"c0": np.log(2.0), "c1": -1.0, "x0": 0.0, "cov": np.diag([0.01, 0.01])}
    monkeypatch.setattr(msd_module, "amplitude_law", lambda points: law)
    got = acc.result()
    # by hand: D^1/2 C D^1/2 with the factors 2 / g at the window's lags, and the same jacobian
    spacing, frames, keep, tot_s, tot_c = acc._totals()
    strain = frames * spacing
    cand, _ = msd_module.lags_in_window(strain, frames, keep, acc.window, acc._k, acc.min_blocks, spacing)
    g = strain[cand]
    jac = msd_module.log_strain_weights(g) / (2 * g)
    lags = np.rint(frames[cand]).astype(np.int64)
    strides = np.rint(acc._strides()[cand]).astype(np.int64)
    cov = msd_module.diffusive_msd_covariance(lags, strides, acc._k - 1 - lags,
                                              2 * got.D_over_rate * spacing, acc._n)
    scale = np.sqrt(2.0 / g)
    terms = (jac * scale)[:, None] * cov * (jac * scale)[None, :]
    dx = np.log(g)
    x_eff = np.sum(terms * 0.5 * (dx[:, None] + dx[None, :])) / terms.sum()
    fit_dof = dof_of_log_variance(0.01 * (1 + x_eff ** 2))
    # the law is unbiased in the log: the variance is scaled back to be unbiased itself
    unbias = np.exp(msd_module.log_chi2_mean(fit_dof))
    assert 0.9 < unbias < 1.0
    assert got.D_over_rate_err == pytest.approx(np.sqrt(unbias * terms.sum()), rel=1e-10)
    assert got.error_amplitude == pytest.approx(unbias * 2.0 / g[0]) and got.D_over_rate == res.D_over_rate


def test_a_short_run_keeps_the_measured_first_lag_factor():
    # one block length (a constant law from one point): the error is the old single-factor
    # error, the measured variance ratio times the model, unbiased in the variance
    acc, res = _result(_collective_walks(160, 64, seed=0))
    spacing, frames, keep, tot_s, tot_c = acc._totals()
    strain = frames * spacing
    cand, _ = msd_module.lags_in_window(strain, frames, keep, acc.window, acc._k, acc.min_blocks, spacing)
    g = strain[cand]
    lags = np.rint(frames[cand]).astype(np.int64)
    strides = np.rint(acc._strides()[cand]).astype(np.int64)
    points = acc._amplitudes(cand, g, lags, strides, 2 * res.D_over_rate * spacing)
    assert len(points) == 1 and points[0][2] == res.n_blocks
    assert res.error_amplitude == pytest.approx(points[0][1], rel=1e-10)
    assert res.dof == pytest.approx(res.n_blocks - 1, rel=1e-6)
