"""The faster convergence records give the numbers of the formulas they replace (issue 8).

The blocking sums of :func:`~shearjam.analysis.uncertainty.series_error` (one
compiled pass instead of array expressions), the MSD error's per-lag block
variances (the window's columns coarsened once, the independent-walker
variances in one call) and the trigamma of its degrees of freedom are checked
against frozen copies of the code before the change: on synthetic series, and
on every estimate, error, n_eff and convergence row of a real run of the four
observables (run twice from one state, once with the old formulas patched in).
"""

import math

import pickle

import numpy as np
import pytest
from scipy import special

from shearjam.analysis import blocks, msd, observables, uncertainty
from shearjam.analysis.sampling import attach
from shearjam.simulate import OverdampedShear, SoftDisks, random_packing

try:
    from numba import njit
except ImportError:  # pragma: no cover - numba is a dependency
    def njit(f):
        return f


# ---------------------------------------------------------------- the code before the change
def _old_blocking_levels(x, min_blocks):
    s, gamma, sizes = [], [], []
    while x.shape[0] >= min_blocks:
        d = x - x.mean(axis=0)
        s.append(np.einsum("ij,ij->j", d, d) / x.shape[0])
        gamma.append(np.einsum("ij,ij->j", d[:-1], d[1:]) / x.shape[0])
        sizes.append(x.shape[0])
        x = x[x.shape[0] % 2:]
        x = 0.5 * (x[0::2] + x[1::2])
    return np.array(s), np.array(gamma), np.array(sizes, dtype=float)


def _old_coarse(self, block_length):
    sums, counts, length = self.sums, self.counts, self.block_length
    while length < block_length and sums.shape[0] > 1:
        n = sums.shape[0] // 2 * 2
        sums = sums[0:n:2] + sums[1:n:2]
        counts = counts[0:n:2] + counts[1:n:2]
        length *= 2
    return sums, counts, length


def _old_first_lag_blocks(self, lag):
    length = _old_coarse(self._blocks, int(lag))[2]
    return int(max(0, (self._k - int(lag)) // length))


def _old_amplitudes(self, cand, g, lags, strides, step_var):
    points, lengths = [], []
    for i in range(cand.size):
        a0, s0 = int(lags[i]), int(strides[i])
        bs, bc, length = _old_coarse(self._blocks, a0)
        n_b = int(max(0, (self._k - a0) // length))
        if n_b < 3:
            continue
        col = cand[i]
        bs = bs.reshape(bs.shape[0], -1)[:n_b, col]
        bc = bc.reshape(bc.shape[0], -1)[:n_b, col]
        block_values = bs / bc / (2.0 * g[i])
        one, two = (float(uncertainty.diffusive_msd_covariance([a0], [s0], [span - 1], step_var, self._n)[0, 0])
                    for span in (length, 2 * length))
        var_one = one / (2.0 * g[i]) ** 2
        c_adj = 2.0 * two / (2.0 * g[i]) ** 2 - var_one
        expected = var_one - 2.0 * c_adj / n_b
        points.append((float(np.log(g[i])), float(np.var(block_values, ddof=1) / expected), n_b))
        lengths.append(length)
    return [p + (lengths.count(length),) for p, length in zip(points, lengths)]


def _old_pair_sum(a, sa, la, b, sb, lb):
    total = 0.0
    t1 = 0
    while t1 <= la:
        lo = t1 - b + 1
        t2 = 0 if lo <= 0 else ((lo + sb - 1) // sb) * sb
        hi = min(t1 + a - 1, lb)
        while t2 <= hi:
            ov = min(t1 + a, t2 + b) - max(t1, t2)
            if ov > 0:
                total += ov * ov
            t2 += sb
        t1 += sa
    return total / ((la // sa + 1) * (lb // sb + 1))


_old_pair_sum_compiled = njit(_old_pair_sum)


def _old_msd_cov_compiled(lags, strides, last, out):
    for p in range(lags.size):
        for q in range(p, lags.size):
            out[p, q] = out[q, p] = _old_pair_sum_compiled(lags[p], strides[p], last[p], lags[q], strides[q],
                                                           last[q])


def _use_old_formulas(monkeypatch):
    monkeypatch.setattr(uncertainty, "_blocking_levels", _old_blocking_levels)
    monkeypatch.setattr(msd.TransverseMSD, "_amplitudes", _old_amplitudes)
    monkeypatch.setattr(msd.TransverseMSD, "_first_lag_blocks", _old_first_lag_blocks)
    monkeypatch.setattr(msd, "_trigamma", lambda x: special.polygamma(1, x))
    monkeypatch.setattr(uncertainty, "_msd_cov", _old_msd_cov_compiled)


def _assert_same(new, old, where, rtol=1e-12):
    """Equal to rounding: floats within ``rtol`` (NaN where NaN), everything else exactly."""
    if isinstance(new, float) or isinstance(old, float):
        assert (math.isnan(new) and math.isnan(old)) or new == pytest.approx(old, rel=rtol, abs=0.0), \
            f"{where}: {new!r} != {old!r}"
    else:
        assert new == old, f"{where}: {new!r} != {old!r}"


# ---------------------------------------------------------------- synthetic series
def _ar1(n, rho, seed, m=1, mean=0.0):
    rng = np.random.default_rng(seed)
    x = np.empty((n, m))
    x[0] = rng.normal(size=m)
    for i in range(1, n):
        x[i] = rho * x[i - 1] + np.sqrt(1 - rho * rho) * rng.normal(size=m)
    return mean + x


@pytest.mark.parametrize("n, rho, mean", [(4, 0.0, 0.0), (5, 0.5, 1.0), (37, 0.9, -3.0), (1000, 0.0, 0.04),
                                          (1000, 0.95, 0.04), (1023, 0.99, 2.0), (4097, 0.7, 1e3)])
def test_series_error_is_the_old_blocking_to_rounding(n, rho, mean, monkeypatch):
    x = _ar1(n, rho, seed=n, mean=mean)[:, 0]
    new_levels = uncertainty._blocking_levels(x[:, None], 4)
    old_levels = _old_blocking_levels(x[:, None], 4)
    for a, b in zip(new_levels, old_levels):
        assert a.shape == b.shape
    np.testing.assert_allclose(new_levels[0], old_levels[0], rtol=1e-13, atol=0.0)
    # a lag-one covariance near 0 is a sum of products that cancel: to the rounding of the
    # deviations (eps |x|) times their size
    spread = np.sqrt(old_levels[0])
    np.testing.assert_array_less(np.abs(new_levels[1] - old_levels[1]), 1e-13 * spread * (spread + abs(mean)))
    np.testing.assert_array_equal(new_levels[2], old_levels[2])
    new = uncertainty.series_error(x)
    monkeypatch.setattr(uncertainty, "_blocking_levels", _old_blocking_levels)
    old = uncertainty.series_error(x)
    for name in ("mean", "err", "n_eff", "dof", "n_blocks"):
        _assert_same(float(getattr(new, name)), float(getattr(old, name)), name)


def test_series_errors_of_columns_are_the_old_ones(monkeypatch):
    cols = _ar1(61, 0.8, seed=3, m=33, mean=0.5)
    cols[:, 5] = 1.25                        # a constant column: error 0
    cols[7, 9] = np.nan                      # a non-finite column: NaN
    new = uncertainty.series_errors(cols)
    monkeypatch.setattr(uncertainty, "_blocking_levels", _old_blocking_levels)
    old = uncertainty.series_errors(cols)
    np.testing.assert_allclose(new, old, rtol=1e-12, atol=0.0, equal_nan=True)
    assert new[5] == 0.0 and np.isnan(new[9]) and np.all(np.isfinite(np.delete(new, 9)))


def test_blocking_levels_leave_their_input_alone():
    x = _ar1(100, 0.5, seed=1, m=2)
    kept = x.copy()
    uncertainty._blocking_levels(x, 4)
    np.testing.assert_array_equal(x, kept)


def test_msd_variances_are_the_covariance_diagonal_bit_for_bit():
    lags = np.array([1, 7, 16, 48, 240, 256])
    strides = np.array([1, 1, 16, 16, 16, 256])
    last = np.array([0, 13, 31, 100, 600, 1000])
    one_by_one = [uncertainty.diffusive_msd_covariance([a], [s], [t], 0.37, 300)[0, 0]
                  for a, s, t in zip(lags, strides, last)]
    np.testing.assert_array_equal(uncertainty.diffusive_msd_variance(lags, strides, last, 0.37, 300), one_by_one)
    with pytest.raises(ValueError):
        uncertainty.diffusive_msd_variance([4], [2], [-1])


def test_pair_sums_by_periods_are_the_direct_double_sum_bit_for_bit():
    # origin grids of the ring levels (powers of 16) and others, origins cut by either end
    rng = np.random.default_rng(6)
    grids = [1, 2, 3, 16, 48, 256]
    for _ in range(3000):
        sa, sb = (int(v) for v in rng.choice(grids, 2))
        a, b = (int(v) for v in rng.integers(1, 700, 2))
        la, lb = (int(v) for v in rng.integers(0, 4000, 2))
        assert uncertainty._pair_sum(a, sa, la, b, sb, lb) == _old_pair_sum_compiled(a, sa, la, b, sb, lb), \
            (a, sa, la, b, sb, lb)
    lags, strides = np.array([16, 48, 160, 256, 768]), np.array([16, 16, 16, 256, 256])
    cov = uncertainty.diffusive_msd_covariance(lags, strides, 20000 - 1 - lags, 0.2, 1000)
    old = np.empty((5, 5))
    _old_msd_cov_compiled(lags, strides, (20000 - 1 - lags) // strides * strides, old)
    np.testing.assert_array_equal(cov, 2.0 * 0.2 ** 2 / 1000 * old)


def test_trigamma_is_polygamma_bit_for_bit():
    x = np.concatenate([np.geomspace(1e-6, 1e8, 400), [0.5, 1.0, 1.5, 2.0, 3.5]])
    np.testing.assert_array_equal(msd._trigamma(x), special.polygamma(1, x))
    assert msd._trigamma(2.5) == special.polygamma(1, 2.5)


def test_coarsen_of_columns_continues_as_from_the_start():
    rng = np.random.default_rng(4)
    acc = blocks.BlockSums((3, 5), block_length=2, max_blocks=16)
    for k in range(100):
        acc.add(k, rng.normal(size=(3, 5)))
    cols = np.array([1, 4, 12])
    flat = (acc.sums.reshape(16, -1)[:, cols], acc.counts.reshape(16, -1)[:, cols], acc.block_length)
    step = flat
    for want in (1, 3, 8, 9, 30, 200):
        step = blocks.coarsen(*step, want)
        whole = _old_coarse(acc, want)
        np.testing.assert_array_equal(step[0], whole[0].reshape(whole[0].shape[0], -1)[:, cols])
        np.testing.assert_array_equal(step[1], whole[1].reshape(whole[1].shape[0], -1)[:, cols])
        assert step[2] == whole[2] == acc.coarse_length(want)
        np.testing.assert_array_equal(acc.coarse(want)[0], whole[0])


def test_column_block_variances_are_np_var_of_the_coarse_blocks():
    rng = np.random.default_rng(8)
    acc = blocks.BlockSums((4, 6), block_length=16, max_blocks=64)
    frames = 3000
    for k in range(frames):
        acc.add(k, rng.gamma(2.0, size=(4, 6)))
    cols = np.array([2, 3, 9, 10, 17, 23])
    mins = np.array([16, 20, 64, 130, 700, 1500])
    scale = rng.uniform(0.5, 2.0, cols.size)
    n_b, lengths, var = blocks.column_block_variances(acc.sums.reshape(64, -1)[:, cols],
                                                      acc.counts.reshape(64, -1)[:, cols], acc.block_length,
                                                      mins, frames, scale)
    for i, (col, lo) in enumerate(zip(cols, mins)):
        bs, bc, length = _old_coarse(acc, lo)
        n = (frames - lo) // length
        assert (n_b[i], lengths[i]) == (n, length)
        values = bs.reshape(bs.shape[0], -1)[:n, col] / bc.reshape(bc.shape[0], -1)[:n, col] / scale[i]
        if n >= 3:
            assert var[i] == pytest.approx(np.var(values, ddof=1), rel=1e-13, abs=0.0)
        else:
            assert np.isnan(var[i])
    assert n_b[-1] < 3 <= n_b[0]
    with pytest.raises(ValueError):
        blocks.column_block_variances(acc.sums.reshape(64, -1)[:, :2], acc.counts.reshape(64, -1)[:, :2], 16,
                                      [64, 16], frames, [1.0, 1.0])


# ---------------------------------------------------------------- a real run of the four observables
@pytest.fixture(scope="module")
def start_state():
    atoms = random_packing(384, 0.84, seed=5)
    atoms.calc = SoftDisks()
    OverdampedShear(atoms, 0.0, dt=0.1).run(200)
    atoms.info["shear_strain"] = 0.0
    dyn = OverdampedShear(atoms, 0.1, dt=0.1)
    dyn.run(77)
    return dyn.state_dict()


def _run_all_four(state, msd_interval, steps=1900, resume_at=None):
    """Every scalar and convergence row of a scene of all four observables (reference intervals).

    ``resume_at``: a checkpoint there (driver state and accumulators pickled, then restored).
    """
    dyn = OverdampedShear.from_state_dict(state)
    settings = observables.Settings(rate=0.1, discard_strain=0.0, seed=2, mobile_threshold=3.0)
    accs = observables.make_accumulators(["msd", "corr", "stress", "mobile"], settings)
    intervals = {"msd": msd_interval, "corr": 10, "stress": 2, "mobile": 50}   # 0.1, 0.02, 0.5 strain
    attach(dyn, accs, intervals)
    if resume_at is not None:
        dyn.run(resume_at)
        saved, accs = pickle.loads(pickle.dumps((dyn.state_dict(), accs)))
        dyn = OverdampedShear.from_state_dict(saved)
        attach(dyn, accs, intervals)
        steps -= resume_at
    dyn.run(steps)
    dyn.flush_records()
    out = {}
    for name, acc in accs.items():
        res = acc.result()
        out[name] = (res.scalars(), res.convergence.drop(columns="wall_s"), res)
    return out


# msd every 0.02 strain (the reference's 0.016, rounded to steps): the D/rate window's lags are
# all on ring level 1 (stride 16 frames); every 0.2 strain: on levels 0 and 1
@pytest.mark.parametrize("msd_interval", [2, 20])
def test_a_run_of_the_four_observables_reports_the_old_numbers(start_state, msd_interval, monkeypatch):
    new = _run_all_four(start_state, msd_interval)
    with monkeypatch.context() as patch:
        _use_old_formulas(patch)
        old = _run_all_four(start_state, msd_interval)
    assert list(new) == list(old)
    for name in new:
        scalars, conv, res = new[name]
        old_scalars, old_conv, old_res = old[name]
        assert list(scalars) == list(old_scalars)
        for key in scalars:
            _assert_same(scalars[key], old_scalars[key], f"{name}.{key}")
        # the convergence records (convergence.csv): as many rows, the same numbers
        assert conv.shape == old_conv.shape and len(conv) >= 5, name
        assert list(conv.observable) == list(old_conv.observable)
        for col in ("strain", "estimate", "err", "rel_err", "n_eff"):
            np.testing.assert_allclose(conv[col].to_numpy(float), old_conv[col].to_numpy(float),
                                       rtol=1e-12, atol=0.0, equal_nan=True, err_msg=f"{name}.{col}")
    # what the D/rate error rests on, beyond the headline scalars
    msd_new, msd_old = new["msd"][2], old["msd"][2]
    assert np.isfinite(msd_new.D_over_rate_err) and msd_new.n_blocks >= 3
    strides = msd_new.msd.lag_frames[(msd_new.msd.strain >= msd_new.window_used[0])
                                      & (msd_new.msd.strain <= msd_new.window_used[1])]
    assert (strides.min() < 16) == (msd_interval == 20)
    for key in ("dof", "error_amplitude", "error_amplitude_slope", "n_blocks"):
        _assert_same(float(getattr(msd_new, key)), float(getattr(msd_old, key)), f"msd.{key}")
    np.testing.assert_allclose(new["corr"][2].table["C_norm_err"], old["corr"][2].table["C_norm_err"],
                               rtol=1e-12, atol=0.0, equal_nan=True)
