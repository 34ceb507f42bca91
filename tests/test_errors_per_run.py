"""Per-run errors: correlated series, the diffusive MSD covariance, D/rate window and xi on short runs."""

import numpy as np
import pytest
from scipy.signal import lfilter

from shearjam.analysis import TransverseMSD, VelocityCorrelation
from shearjam.analysis.uncertainty import diffusive_msd_covariance, series_error, t_factor
from shearjam.frame import Frame


def _ar1(rng, runs, n, a):
    e = rng.normal(size=(runs, n))
    start = a * rng.normal(size=(runs, 1)) / np.sqrt(1 - a * a)
    return lfilter([1.0], [1.0, -a], e, axis=1, zi=start)[0]


def test_series_error_is_calibrated_run_by_run_on_ar1():
    a, n, runs = 0.9, 1000, 300                       # ~50 correlation times per run
    x = _ar1(np.random.default_rng(3), runs, n, a)
    est = [series_error(row) for row in x]
    err = np.array([e.err for e in est])
    half = np.array([e.half_width() for e in est])
    exact = np.sqrt((1 + a) / (1 - a) / (1 - a * a) / n)
    ratio = err / exact
    assert 0.85 < ratio.mean() < 1.2
    assert np.mean((ratio > 0.5) & (ratio < 2)) > 0.95
    cover = np.mean(np.abs(x.mean(1)) < half)
    assert 0.90 < cover < 0.99, cover
    # dof and independent samples are reported and sensible
    assert all(e.dof >= 3 for e in est)
    assert 0.3 < np.median([e.n_eff for e in est]) / (n * (1 - a) / (1 + a)) < 2


def test_t_factor_is_wider_than_gaussian_for_few_blocks():
    assert t_factor(3) == pytest.approx(3.182, abs=1e-3)
    assert t_factor(1e6) == pytest.approx(1.960, abs=1e-3)
    assert t_factor(float("nan")) == float("inf")


def test_diffusive_msd_covariance_matches_monte_carlo():
    rng = np.random.default_rng(0)
    K, reps = 120, 6000
    lags, strides = np.array([2, 5, 16, 32]), np.array([1, 1, 16, 16])
    cov = diffusive_msd_covariance(lags, strides, K - 1 - lags, step_variance=0.5, n_particles=1)
    y = np.concatenate([np.zeros((reps, 1)), np.cumsum(rng.normal(0, np.sqrt(0.5), (reps, K - 1)), 1)], 1)
    m = np.column_stack([np.mean((y[:, np.arange(0, K - a, s) + a] - y[:, np.arange(0, K - a, s)]) ** 2, 1)
                         for a, s in zip(lags, strides)])
    np.testing.assert_allclose(np.cov(m.T), cov, rtol=0.1)
    with pytest.raises(ValueError):
        diffusive_msd_covariance([10], [1], [-1])


def _walks(T, N, sd, dg, seed):
    y = np.cumsum(np.random.default_rng(seed).normal(0, sd, size=(T, N)), axis=0)
    for k in range(T):
        yield Frame(positions=np.zeros((N, 2)), box=(1e9, 1e9, 0.0), time=k * dg,
                    nonaffine_displacement=np.column_stack([np.zeros(N), y[k]]))


def _msd(T, window, seed=0, N=64, sd=0.2, dg=0.05):
    acc = TransverseMSD(rate=1.0, discard_strain=1.0, window=window)
    for frame in _walks(T, N, sd, dg, seed):
        acc.update(frame)
    return acc.result()


def test_d_over_rate_uses_the_whole_window_asked_for_and_says_when_capped():
    long = _msd(2000, (1.0, 10.0))                  # 99 strains steady: the window fits
    assert not long.window_capped
    assert long.window_used[0] >= 1.0 and long.window_used[1] == pytest.approx(9.6, rel=1e-6)
    short = _msd(300, (1.0, 100.0))                 # 14 strains: lags up to a quarter of the run
    assert short.window_capped and short.window_used[1] <= 14 / 4
    sc = short.scalars()
    assert sc["D_over_rate_window_capped"] is True
    for key in ("D_over_rate_err", "D_over_rate_ci95", "D_over_rate_n_eff", "D_over_rate_n_blocks",
                "D_over_rate_window_lo", "D_over_rate_window_hi"):
        assert np.isfinite(float(sc[key])), key
    assert sc["D_over_rate_ci95"] > 1.96 * sc["D_over_rate_err"]      # Student-t, few blocks
    # independent Gaussian walkers: the observed block variance matches the model (factor ~1)
    assert 0.6 < long.error_amplitude < 1.6


def test_d_over_rate_error_falls_as_one_over_root_run_length():
    errs = [np.mean([_msd(T, (1.0, 3.0), seed=s).D_over_rate_err for s in range(4)]) for T in (500, 2000)]
    # steady strains 24 and 99: errors should fall by about sqrt(99 / 24) = 2.0
    assert 1.6 < errs[0] / errs[1] < 2.5, errs


def _wave(n_frames, seed, n=800, box=(40.0, 20.0, 0.0)):
    rng = np.random.default_rng(seed)
    for k in range(n_frames):
        pos = np.column_stack([rng.uniform(0, box[0], n), rng.uniform(0, box[1], n)])
        vy = np.cos(2 * np.pi * pos[:, 0] / 20.0 + rng.uniform(0, 2 * np.pi)) + rng.normal(0, 1.0, n)
        yield Frame(positions=pos, box=box, time=float(k), strain=0.1 * k,
                    velocities=np.column_stack([np.zeros(n), vy]))


def test_xi_has_a_finite_calibrated_error_from_30_frames():
    xis, errs, halves = [], [], []
    for seed in range(16):
        acc = VelocityCorrelation(discard_strain=0.0, seed=seed)
        for frame in _wave(30, seed):
            acc.update(frame)
        res = acc.result()
        xis.append(res.xi)
        errs.append(res.xi_err)
        halves.append(res.xi_ci95)
        assert res.xi_significant and res.n_blocks >= 4 and np.isfinite(res.scalars()["xi_n_eff"])
    xis, errs, halves = map(np.array, (xis, errs, halves))
    assert np.all(np.isfinite(errs)) and np.all(errs > 0)
    scatter = xis.std(ddof=1)
    assert 0.5 < errs.mean() / scatter < 2.0, (errs.mean(), scatter)
    assert np.mean(np.abs(xis - 10.0) < halves) >= 0.8
    # run by run, not only on average: jackknife replicates that chose their own parabola
    # bins gave 11 % of such runs an error > 2x the scatter
    ratio = errs / scatter
    assert np.mean((ratio >= 0.5) & (ratio <= 2.0)) >= 15 / 16, np.round(ratio, 2)
