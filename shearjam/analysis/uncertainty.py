"""Per-run statistical errors: correlated series, Student-t intervals, the MSD of a diffusive process.

Three tools, shared by the accumulators:

:func:`series_error`
    mean, error of the mean, effective number of independent samples and the
    degrees of freedom of that error for a correlated stationary series
    (automated blocking, Jonsson, Phys. Rev. E 98, 043304 (2018), applied to
    every sample rather than the last power of two, with the unbiased block
    variance);
:func:`t_factor`
    the Student-t half-width factor of a two-sided interval: an error with
    ``dof`` degrees of freedom covers the truth 95 % of the time at
    ``t_factor(dof) * err``, not ``1.96 * err``;
:func:`diffusive_msd_covariance`
    the covariance, between lags, of the time-origin- and particle-averaged
    squared displacement of independent Brownian walkers, for the origin grids
    of :class:`~shearjam.analysis.TransverseMSD` (as in Bullerjahn et al., J.
    Chem. Phys. 152, 234113 (2020) and kinisi, whose idea, not code, is used).
"""

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy import stats

try:
    from numba import njit
except ImportError:  # pragma: no cover - numba is a dependency
    njit = None


@dataclass(frozen=True)
class MeanError:
    """A mean with its error.

    Attributes
    ----------
    mean, err : float
        Estimate and its one-sigma error (units of the data).
    n_eff : float
        Effective number of independent samples, ``variance / err**2``.
    dof : float
        Degrees of freedom of ``err`` (number of blocks behind it, minus 1).
    n_blocks : int
        Blocks at the level the error was read from.
    """

    mean: float
    err: float
    n_eff: float
    dof: float
    n_blocks: int

    def half_width(self, level=0.95):
        """Half-width of the two-sided Student-t interval at ``level`` (:func:`interval_factor`)."""
        return interval_factor(self.dof, level) * self.err


def t_factor(dof, level=0.95):
    """Student-t factor of a two-sided ``level`` interval (``inf`` for no dof)."""
    dof = float(dof)
    if not dof > 0:
        return float("inf")
    return _t_quantile(0.5 + 0.5 * float(level), dof)


#: scatter of a blocking error about the truth over that of a chi^2 variance with the same
#: dof: sd(log err) is 1.25-1.77 (mean 1.49) x sqrt(1 / (2 dof)) on AR(1) series of 4-1350
#: correlation times and on white noise (benchmarks/error_of_error.py), 1.9 for the xi
#: jackknife of 30 frames, because the level the blocking reads moves from run to run and
#: its 1 + 2 rho_1 correction is itself estimated
ERROR_SCATTER = 1.5


def effective_dof(dof):
    """Degrees of freedom a blocking error's own scatter corresponds to: ``dof / ERROR_SCATTER^2``."""
    return float(dof) / ERROR_SCATTER ** 2


def interval_factor(dof, level=0.95):
    """Student-t factor of a blocking error with ``dof`` (blocks - 1): ``t_factor(effective_dof(dof))``.

    The error's own scatter is wider than chi^2 with ``dof`` (``ERROR_SCATTER``);
    with the plain ``dof`` the 95 % intervals of 30-frame xi runs covered the
    truth 92.3 +- 0.7 % of the time (1000 runs), 96 % with the effective one.
    """
    return t_factor(effective_dof(dof), level)


# scipy's ppf costs ~0.1 ms a call, as much as the blocking analysis it serves, and
# the convergence records ask for the same few quantiles again and again: keep them
@lru_cache(maxsize=1024)
def _t_quantile(prob, dof):
    return float(stats.t.ppf(prob, dof))


@lru_cache(maxsize=256)
def _chi2_tail_quantiles(levels):
    """99 % quantiles of chi-squared with ``levels, levels - 1, ..., 1`` dof (read-only)."""
    q = stats.chi2.ppf(0.99, np.arange(levels, 0, -1))
    q.setflags(write=False)
    return q


def series_error(series, min_blocks=4):
    """Mean and error of the mean of a correlated stationary series.

    Parameters
    ----------
    series : array_like, shape (n,)
        Samples equally spaced in time.
    min_blocks : int
        Fewest blocks the error may rest on (default 4, so dof >= 3).

    Returns
    -------
    MeanError
        NaN error for fewer than ``min_blocks`` samples.

    Notes
    -----
    Samples are averaged pairwise (a leftover first sample is dropped at each
    level); the level is the first from which the lag-one correlations of all
    coarser levels are consistent with zero (Jonsson's chi-squared test at 99 %),
    plus one: the error is read one level coarser, from the unbiased block
    variance times ``1 + 2 rho_1`` (the remaining neighbour correlation), with
    ``blocks - 1`` degrees of freedom.  Calibrated on AR(1) series by
    ``benchmarks/calibrate_errors.py`` (see docs/errors.md).
    """
    x = np.asarray(series, dtype=float)
    n = x.size
    mean = float(x.mean()) if n else float("nan")
    nan = float("nan")
    if n < max(2, min_blocks):
        return MeanError(mean, nan, nan, nan, int(n))
    var0 = float(x.var(ddof=1))
    if var0 == 0.0:
        return MeanError(mean, 0.0, float(n), float(n - 1), int(n))
    # the levels and the choice of one series in one compiled call: the same numbers as
    # _blocking_levels and _blocking_choice (~15 array expressions on arrays of a few levels,
    # most of a stress or xi record's time)
    levels = 0
    while n >> levels >= min_blocks:
        levels += 1
    err, nb = _blocking_error(np.array(x, dtype=float), levels, _chi2_tail_quantiles(levels))
    n_eff = var0 / err ** 2 if err > 0 else float(n)
    return MeanError(mean, err, float(min(n_eff, n)), float(nb - 1), int(nb))


def series_errors(columns, min_blocks=4):
    """:func:`series_error`'s error for each column of ``columns`` (n, m) at once.

    The same blocking analysis and level choice, column by column, with the
    levels' sums done as array operations (the C(x) jackknife has one series
    per bin).  Returns the errors, shape (m,), NaN where the analysis gives none.
    """
    x = np.asarray(columns, dtype=float)
    n, m = x.shape
    out = np.full(m, np.nan)
    if n < max(2, min_blocks) or m == 0:
        return out
    var0 = x.var(axis=0, ddof=1)
    s, gamma, sizes = _blocking_levels(x, min_blocks)
    out[:] = _blocking_choice(s, gamma, sizes)[0]
    out[var0 == 0.0] = 0.0
    return out


def _blocking_levels(x, min_blocks):
    """Variances ``s`` and lag-one covariances ``gamma`` (levels, m) of columns ``x`` (n, m), and sizes.

    Level 0 is ``x``; each next level averages neighbouring rows pairwise
    (a leftover first row dropped), down to ``min_blocks`` rows.  The sums of
    every level in one compiled pass (:func:`_blocking_sums`): the same block
    series as the array expressions they replace, each sum taken in row order
    (the numbers to rounding, ~1e-15 relative, at ~1/30 of the time: the
    convergence records of every accumulator call this).
    """
    x = np.array(x, dtype=float, order="C")        # (the pass overwrites it)
    n, m = x.shape
    sizes = []
    while n >= min_blocks:
        sizes.append(n)
        n //= 2
    s = np.empty((len(sizes), m))
    gamma = np.empty((len(sizes), m))
    if sizes:
        _blocking_sums(x, s, gamma)
    return s, gamma, np.array(sizes, dtype=float)


def _blocking_choice(s, gamma, sizes):
    """Error of the mean and blocks per column at the level Jonsson's test picks, plus one.

    ``s``, ``gamma``, ``sizes`` from :func:`_blocking_levels`; returns two (m,) arrays.
    """
    levels, m = s.shape
    col_sizes = sizes[:, None]
    with np.errstate(invalid="ignore", divide="ignore"):
        terms = np.where(s > 0, col_sizes * (gamma / np.where(s > 0, s, 1.0)) ** 2, 0.0)
    tail = np.cumsum(terms[::-1], axis=0)[::-1]
    passing = tail < _chi2_tail_quantiles(levels)[:, None]
    # Jonsson's level still leaves a lag-one correlation the test cannot see in
    # few blocks (errors 10-35 % low on AR(1) series 16-50 correlation times
    # long): go one level coarser and correct for the remaining neighbour
    # correlation, 1 + 2 rho_1 (rho_1 from the data, its -1/n bias removed)
    first = np.where(passing.any(axis=0), np.argmax(passing, axis=0) + 1, levels - 1)
    level = np.minimum(first, levels - 1)
    cols = np.arange(m)
    s_l, g_l, nb = s[level, cols], gamma[level, cols], sizes[level]
    with np.errstate(invalid="ignore", divide="ignore"):
        rho1 = np.where(s_l > 0, np.maximum(0.0, g_l / np.where(s_l > 0, s_l, 1.0) + 1.0 / nb), 0.0)
    return np.sqrt(s_l * (1.0 + 2.0 * rho1) / (nb - 1)), nb


def _blocking_sums_py(x, s, gamma):
    """Fill ``s`` and ``gamma`` (levels, m) for the columns of ``x`` (n, m), which is overwritten.

    Per level and column: ``s = sum d^2 / rows`` and ``gamma = sum d_i d_(i+1) / rows``
    with ``d`` the deviation from the column's mean (sum / rows), each sum
    over the rows in order; then neighbouring rows are averaged,
    ``0.5 * (a + b)``, after dropping a leftover first row, into the top of ``x``.
    """
    rows, m = x.shape
    for level in range(s.shape[0]):
        for j in range(m):
            total = 0.0
            for i in range(rows):
                total += x[i, j]
            mean = total / rows
            prev = x[0, j] - mean
            ss = prev * prev
            gg = 0.0
            for i in range(1, rows):
                d = x[i, j] - mean
                ss += d * d
                gg += prev * d
                prev = d
            s[level, j] = ss / rows
            gamma[level, j] = gg / rows
        first = rows % 2
        rows //= 2
        for i in range(rows):
            for j in range(m):
                x[i, j] = 0.5 * (x[first + 2 * i, j] + x[first + 2 * i + 1, j])


def _blocking_error_py(x, levels, quantiles):
    """:func:`_blocking_choice` of :func:`_blocking_levels` for one series ``x`` (overwritten), as ``(err, blocks)``.

    ``levels``: the levels of at least ``min_blocks`` rows; ``quantiles``:
    ``_chi2_tail_quantiles(levels)``.  Every number is made by the operations
    of the array expressions, in their order (tested bit for bit).
    """
    s = np.empty((levels, 1))
    gamma = np.empty((levels, 1))
    _blocking_sums(x.reshape(x.shape[0], 1), s, gamma)
    sizes = np.empty(levels)
    n = x.shape[0]
    for level in range(levels):
        sizes[level] = n
        n //= 2
    terms = np.empty(levels)
    for level in range(levels):
        sl = s[level, 0]
        if sl > 0:
            r = gamma[level, 0] / sl
            terms[level] = sizes[level] * (r * r)
        else:
            terms[level] = 0.0
    # the first level from which the tail sums of the coarser levels pass, plus one
    first = levels - 1
    tail = 0.0
    found = -1
    for level in range(levels - 1, -1, -1):
        tail += terms[level]
        if tail < quantiles[level]:
            found = level
    if found >= 0:
        first = found + 1
    level = min(first, levels - 1)
    s_l, g_l, nb = s[level, 0], gamma[level, 0], sizes[level]
    rho1 = 0.0
    if s_l > 0:
        rho1 = g_l / s_l + 1.0 / nb
        if rho1 < 0.0:          # np.maximum(0.0, rho1): NaN stays NaN
            rho1 = 0.0
    return np.sqrt(s_l * (1.0 + 2.0 * rho1) / (nb - 1)), nb


def _msd_cov_numpy(lags, strides, last, out):
    for p in range(lags.size):
        for q in range(p, lags.size):
            out[p, q] = out[q, p] = _pair_sum(lags[p], strides[p], last[p], lags[q], strides[q], last[q])


def _pair_sum(a, sa, la, b, sb, lb):
    """Sum over origins t1 (grid sa, <= la) and t2 (grid sb, <= lb) of overlap^2 / (n_a n_b).

    The sum over t2 for one t1 (:func:`_origin_sum`) repeats with t1 mod sb
    wherever its t2 range is cut by neither 0 nor lb: those t1 (all but ~(a + b) / sa
    of them) are summed one period of ``q = lcm(sa, sb) / sa`` origins at a time.
    Every term and partial sum is an integer (exact below 2^53), so the total
    is the direct double sum's to the bit, at O(q + (a + b) / sa) inner sums
    instead of O(la / sa).
    """
    # the origins t1 whose t2 range [t1 - b + 1, t1 + a - 1] lies inside [0, lb]
    first = ((max(0, b - 1) + sa - 1) // sa) * sa
    top = min(la, lb - a + 1)
    last = (top // sa) * sa if top >= 0 else -1
    whole = (last - first) // sa + 1 if last >= first else 0
    x, y = sa, sb
    while y:
        x, y = y, x % y
    period = sb // x
    total = 0.0
    t1 = 0
    while t1 <= la:
        if t1 == first and whole > period:
            cycle = 0.0
            head = 0.0
            for j in range(period):
                term = _origin_sum(first + j * sa, a, b, sb, lb)
                cycle += term
                if j < whole % period:
                    head += term
            total += (whole // period) * cycle + head
            t1 = last + sa
            continue
        total += _origin_sum(t1, a, b, sb, lb)
        t1 += sa
    return total / ((la // sa + 1) * (lb // sb + 1))


def _origin_sum(t1, a, b, sb, lb):
    """Sum over the origins t2 (grid sb, <= lb) of the squared overlap of [t1, t1 + a) and [t2, t2 + b)."""
    total = 0.0
    lo = t1 - b + 1
    t2 = 0 if lo <= 0 else ((lo + sb - 1) // sb) * sb
    hi = min(t1 + a - 1, lb)
    while t2 <= hi:
        ov = min(t1 + a, t2 + b) - max(t1, t2)
        if ov > 0:
            total += ov * ov
        t2 += sb
    return total


def _msd_var_numpy(lags, strides, last, out):
    for p in range(lags.size):
        out[p] = _pair_sum(lags[p], strides[p], last[p], lags[p], strides[p], last[p])


if njit is not None:
    _origin_sum = njit(cache=True, nogil=True)(_origin_sum)
    _pair_sum = njit(cache=True, nogil=True)(_pair_sum)
    _msd_cov = njit(cache=True, nogil=True)(_msd_cov_numpy)
    _msd_var = njit(cache=True, nogil=True)(_msd_var_numpy)
    _blocking_sums = njit(cache=True, nogil=True)(_blocking_sums_py)
    _blocking_error = njit(cache=True, nogil=True)(_blocking_error_py)
else:  # pragma: no cover
    _blocking_error = _blocking_error_py
    _msd_cov = _msd_cov_numpy
    _msd_var = _msd_var_numpy
    _blocking_sums = _blocking_sums_py


def _origin_grids(lags, strides, last_origin):
    """``lags``, ``strides`` and the last origins on each stride's grid, as int64; checked."""
    lags = np.asarray(lags, dtype=np.int64)
    strides = np.asarray(strides, dtype=np.int64)
    last = np.asarray(last_origin, dtype=np.int64) // strides * strides
    if np.any(last < 0) or np.any(strides < 1):
        raise ValueError("every lag needs at least one origin and a positive stride")
    return lags, strides, last


def diffusive_msd_covariance(lags, strides, last_origin, step_variance=1.0, n_particles=1):
    """Covariance between lags of the MSD of independent Brownian walkers (one component).

    Parameters
    ----------
    lags, strides : array_like of int
        Lag of each MSD point and the spacing of its time origins (frames);
        origins are ``0, s, 2 s, ...``.
    last_origin : array_like of int
        Last origin of each lag (frames): ``frames - 1 - lag`` for a full run.
    step_variance : float
        Variance of one frame's displacement, ``2 D dt`` (length^2).
    n_particles : int
        Independent walkers averaged.

    Returns
    -------
    ndarray, shape (n_lags, n_lags)
        ``Cov(M_a, M_b) = 2 step_variance^2 / N * mean over origin pairs of overlap^2``
        (overlap of the two displacement intervals, frames): a squared
        Gaussian displacement has ``Cov(d1^2, d2^2) = 2 Cov(d1, d2)^2``.
    """
    lags, strides, last = _origin_grids(lags, strides, last_origin)
    out = np.empty((lags.size, lags.size))
    _msd_cov(lags, strides, last, out)
    return 2.0 * step_variance ** 2 / n_particles * out


def diffusive_msd_variance(lags, strides, last_origin, step_variance=1.0, n_particles=1):
    """The diagonal of :func:`diffusive_msd_covariance`, for lags each with its own origin grid.

    Element ``p`` is ``diffusive_msd_covariance([lags[p]], [strides[p]],
    [last_origin[p]], ...)[0, 0]`` bit for bit, for all ``p`` in one call
    (the MSD's error asks for two such variances per lag).

    Returns
    -------
    ndarray, shape (n_lags,)
        Variances, length^4.
    """
    lags, strides, last = _origin_grids(lags, strides, last_origin)
    out = np.empty(lags.size)
    _msd_var(lags, strides, last, out)
    return 2.0 * step_variance ** 2 / n_particles * out
