"""The vectorised error paths equal the one-at-a-time code they replace, on fixed inputs."""

import numpy as np
import pytest
from scipy import stats

from shearjam.analysis import correlation
from shearjam.analysis.uncertainty import MeanError, series_error, series_errors, t_factor


def _reference_series_error(series, min_blocks=4):
    """series_error as it was before this change (one series at a time, np.dot): the reference."""
    x = np.asarray(series, dtype=float)
    n = x.size
    mean = float(x.mean()) if n else float("nan")
    nan = float("nan")
    if n < max(2, min_blocks):
        return MeanError(mean, nan, nan, nan, int(n))
    var0 = float(x.var(ddof=1))
    if var0 == 0.0:
        return MeanError(mean, 0.0, float(n), float(n - 1), int(n))
    s, gamma, sizes = [], [], []
    while x.size >= min_blocks:
        mu = x.mean()
        d = x - mu
        s.append(float(np.dot(d, d) / x.size))
        gamma.append(float(np.dot(d[:-1], d[1:]) / x.size))
        sizes.append(x.size)
        x = x[x.size % 2:]
        x = 0.5 * (x[0::2] + x[1::2])
    s, gamma, sizes = np.array(s), np.array(gamma), np.array(sizes, dtype=float)
    levels = s.size
    with np.errstate(invalid="ignore", divide="ignore"):
        terms = np.where(s > 0, sizes * (gamma / np.where(s > 0, s, 1.0)) ** 2, 0.0)
    tail = np.cumsum(terms[::-1])[::-1]
    q = stats.chi2.ppf(0.99, np.arange(levels, 0, -1))
    passing = np.flatnonzero(tail < q)
    # Jonsson's level still leaves a lag-one correlation the test cannot see in
    # few blocks (errors 10-35 % low on AR(1) series 16-50 correlation times
    # long): go one level coarser and correct for the remaining neighbour
    # correlation, 1 + 2 rho_1 (rho_1 from the data, its -1/n bias removed)
    level = min(int(passing[0]) + 1 if passing.size else levels - 1, levels - 1)
    nb = sizes[level]
    rho1 = max(0.0, gamma[level] / s[level] + 1.0 / nb) if s[level] > 0 else 0.0
    err = float(np.sqrt(s[level] * (1.0 + 2.0 * rho1) / (nb - 1)))
    n_eff = var0 / err ** 2 if err > 0 else float(n)
    return MeanError(mean, err, float(min(n_eff, n)), float(nb - 1), int(nb))


def _reference_jackknife(sums, frame_counts, total, nframes, x):
    """The C(x) jackknife as it was: one replicate, one parabola, one blocking analysis at a time."""
    n_b = sums.shape[0]
    c_full, xi_full = correlation._curve(total, nframes, x)
    fit_bins = correlation._fit_bins(c_full)
    jk = [correlation._curve(total - sums[b], nframes - frame_counts[b], x, fit_bins) for b in range(n_b)]
    jk_c, jk_xi = np.array([c for c, _ in jk]), np.array([xi for _, xi in jk])
    c_err = np.full(x.size, np.nan)
    for k in range(1, x.size):
        if np.all(np.isfinite(jk_c[:, k])):
            c_err[k] = _reference_series_error(n_b * c_full[k] - (n_b - 1) * jk_c[:, k]).err
    c_err[0] = 0.0
    return c_err, _reference_series_error(n_b * xi_full - (n_b - 1) * jk_xi)


def _block_sums(n_b, bins, seed, empty_bin=None):
    """Per-block (sum v_i v_j, pair count, self term) of a noisy damped wave with a negative well."""
    rng = np.random.default_rng(seed)
    x = np.arange(bins) * 0.5
    sums = np.zeros((n_b, 3, bins))
    sums[:, 1] = rng.uniform(900.0, 1100.0, (n_b, bins))
    wave = np.cos(np.pi * x / x[-1] * 1.3) * np.exp(-x / x[-1])
    sums[:, 0] = sums[:, 1] * (wave + rng.normal(0.0, 0.05, (n_b, bins)))
    sums[:, 2, 0] = rng.uniform(0.9, 1.1, n_b)
    if empty_bin is not None:            # a bin no pair reached in one block: NaN in that replicate
        sums[:, :2, empty_bin] = 0.0
        sums[0, :2, empty_bin] = 1.0
    return sums, np.ones(n_b), x


@pytest.mark.parametrize("n_b, empty_bin", [(4, None), (30, None), (64, None), (30, 5), (30, 20)])
def test_vectorised_jackknife_equals_the_loop(n_b, empty_bin):
    sums, counts, x = _block_sums(n_b, 31, seed=n_b, empty_bin=empty_bin)
    total, nframes = sums.sum(0), counts.sum()
    ref_err, ref_xi = _reference_jackknife(sums, counts, total, nframes, x)
    got_err, got_xi = correlation._jackknife_errors(sums, counts, total, nframes, x)
    assert np.isfinite(ref_xi.err)
    if empty_bin is not None:            # one replicate is NaN there: no error for that bin
        assert np.isnan(ref_err[empty_bin])
    if empty_bin == 20:                  # ... and inside the parabola's bins: the one-row fit path
        assert 20 in correlation._fit_bins(correlation._normalised(total, nframes))[2]
    np.testing.assert_allclose(got_err, ref_err, rtol=1e-10, atol=1e-15, equal_nan=True)
    for field in ("mean", "err", "n_eff", "dof", "n_blocks"):
        np.testing.assert_allclose(getattr(got_xi, field), getattr(ref_xi, field), rtol=1e-10,
                                   equal_nan=True)


def test_vectorised_minima_equal_polyfit_rows():
    sums, counts, x = _block_sums(16, 31, seed=3)
    curves = correlation._normalised(sums, counts)
    fit_bins = correlation._fit_bins(correlation._normalised(sums.sum(0), counts.sum()))
    assert fit_bins is not None
    want = [correlation._minimum(c, x, fit_bins) for c in curves]
    np.testing.assert_allclose(correlation._minima(curves, x, fit_bins), want, rtol=1e-12)
    assert np.ptp(want) > 0                # the replicates differ: the check is not trivial


@pytest.mark.parametrize("n", [2, 3, 4, 5, 7, 30, 64, 257])
def test_series_errors_equal_series_error_per_column(n):
    rng = np.random.default_rng(n)
    white = rng.normal(size=(n, 6))
    cols = np.column_stack([white[:, 0], np.cumsum(white[:, 1]), white[:, 2] + np.cumsum(white[:, 3]) * 0.3,
                            np.full(n, 2.5), white[:, 4] * 1e-3, np.cumsum(np.cumsum(white[:, 5]))])
    want = [_reference_series_error(cols[:, j]) for j in range(cols.shape[1])]
    np.testing.assert_allclose(series_errors(cols), [w.err for w in want], rtol=1e-10, atol=0,
                               equal_nan=True)
    for j, ref in enumerate(want):          # and the one-series function, every field
        got = series_error(cols[:, j])
        np.testing.assert_allclose([got.mean, got.err, got.n_eff, got.dof, got.n_blocks],
                                   [ref.mean, ref.err, ref.n_eff, ref.dof, ref.n_blocks], rtol=1e-10,
                                   equal_nan=True)


def test_cached_t_factor_is_scipys():
    for dof in (1.0, 3.0, 29.0, 7.5):
        for level in (0.68, 0.95):
            assert t_factor(dof, level) == float(stats.t.ppf(0.5 + 0.5 * level, dof))
    assert t_factor(0.0) == float("inf")


def _stress_accumulator(n=300, seed=0):
    from shearjam.analysis import FlowCurve
    from shearjam.frame import Frame
    rng = np.random.default_rng(seed)
    acc = FlowCurve(discard_strain=0.0)
    noise = np.cumsum(rng.normal(size=(n, 2)), axis=0) * 0.01 + rng.normal(size=(n, 2)) * 0.02
    for k in range(n):
        acc.update(Frame(positions=np.zeros((1, 2)), box=(1.0, 1.0, 0.0), strain=0.02 * k, time=float(k),
                         pressure=1.0 + noise[k, 0], shear_stress=0.2 + noise[k, 1]))
    return acc


def _corr_accumulator(n_frames=40, seed=2):
    from shearjam.analysis import VelocityCorrelation
    from shearjam.frame import Frame
    rng = np.random.default_rng(seed)
    box, n = (20.0, 10.0, 0.0), 400
    acc = VelocityCorrelation(discard_strain=0.0)
    for k in range(n_frames):
        pos = np.column_stack([rng.uniform(0, box[0], n), rng.uniform(0, box[1], n)])
        vy = np.cos(2 * np.pi * pos[:, 0] / 10.0 + rng.uniform(0, 2 * np.pi)) + rng.normal(0, 0.5, n)
        acc.update(Frame(positions=pos, box=box, time=float(k), strain=0.1 * k,
                         velocities=np.column_stack([np.zeros(n), vy])))
    return acc


@pytest.mark.parametrize("make", [_stress_accumulator, _corr_accumulator])
def test_record_scalars_equal_the_full_results(make):
    from shearjam.analysis.convergence import headline
    acc = make()
    fast, full = headline(acc._record_scalars()), headline(acc.result().scalars())
    assert [row[0] for row in fast] == [row[0] for row in full] and fast
    np.testing.assert_array_equal([row[1:] for row in fast], [row[1:] for row in full])
    assert np.all(np.isfinite([row[2] for row in full]))        # real errors, not NaN == NaN
    # the run kept its records through the fast path, with finite errors
    conv = acc.result().convergence
    assert len(conv) > len(fast) and np.all(np.isfinite(conv.err))
