"""Transverse mean squared displacement and the diffusivity D/rate.

Definitions (paper, Eq. 2 and its footnote)::

    Delta^2(gamma) = < (1/N) sum_i dy_i(tau)^2 >,     gamma = rate * tau
    D / rate       = < Delta^2(gamma) / (2 gamma) >   over 1 < gamma < 100

with dy the transverse (y) displacement, which the affine flow does not touch,
averaged over time origins in steady state.  Units: Delta^2 in d0^2, D/rate in
d0^2 (D in d0^2/t0).

Algorithm: multiple-level ring buffers (the "order-n" scheme of Frenkel and
Smit, Dubbeldam et al., Mol. Sim. 35, 1084 (2009)).  Level ``l`` keeps the last
``m`` transverse positions sampled every ``m**l`` frames and contributes lags
``j m**l`` (``j = 1 .. m-1``), each averaged over *every* origin on its level's
grid.  Lags are therefore quasi-logarithmic, memory is fixed (``16 m N``
positions: up to 16 levels, lags to ``m**16`` frames) and the cost per frame
``O(m N)``, independent of the run length.  On level 0 (lags
below ``m`` frames) every frame is an origin, so those lags equal the
all-origins average (MDAnalysis's EinsteinMSD); level ``l`` equals it on the
trajectory strided by ``m**l``.
Positions are sampled, not averaged, so every level is unbiased; the lags of
one level share its origins and fluctuate together, which shows as small steps
where a level begins in the curve of one run (noise, not bias).

Error of D/rate (the whole window asked for, up to what the run supports):
D/rate is a weighted sum of the MSD at the window's lags, which share time
origins and overlap, so their errors are strongly correlated.  Its variance is
``J C J`` with ``C`` the exact covariance, between the lags and for these
origin grids, of the MSD of independent Brownian walkers with the measured
D/rate (:func:`~shearjam.analysis.uncertainty.diffusive_msd_covariance`; the
kinisi / Bullerjahn et al. 2020 idea).  Real particles move collectively and
their displacements are not Gaussian, which multiplies each lag's variance by a
factor (1 for independent walkers) that depends on the lag where
Delta^2/(2 gamma) is still changing (on our simulator at phi 0.88, rate 1e-2 it
falls from ~1.6 at gamma 1 to ~0.5 at gamma 16).  It is measured at every lag
with at least 3 time blocks (of :class:`~shearjam.analysis.blocks.BlockSums`),
as the ratio of the observed to the predicted variance of the blocks, and
fitted with ``log factor = c0 + c1 log gamma`` (:func:`amplitude_law`: each
block length one measurement, weighted by its degrees of freedom; the slope
kept only where it lowers the weighted residual by more than 2, Akaike's
rule); the covariance is ``D^1/2 C D^1/2`` with ``D`` the fitted factors
(``error_amplitude`` at the first lag, ``error_amplitude_slope`` = ``c1``).
The error's degrees of freedom are those of the fitted factor where the
error's variance sits (at most ``n_blocks - 1`` of the first lag; Student-t
interval ``D_over_rate_ci95``).  The window's upper end is capped at
1/``min_blocks`` of the steady run (every particle then has ``min_blocks``
non-overlapping displacements at the longest lag); ``window_capped`` says so.
The naive scatter over lags (``D_over_rate_err_naive``) is far too small.
"""

from functools import lru_cache

import numpy as np
from scipy import optimize, special

from ..errors import InputError
from .base import Accumulator
from .convergence import ConvergenceMixin
from .blocks import BlockSums, column_block_variances
from ._vectorised import ring_update as _ring_update
from .uncertainty import diffusive_msd_covariance, diffusive_msd_variance, t_factor


def lags_in_window(strain, frames, keep, window, n_frames, min_blocks, spacing):
    """The lags a D/rate estimate averages, sorted by strain, and whether the run capped the window.

    Parameters
    ----------
    strain, frames : numpy.ndarray
        Lag strain and lag in frames of every stored lag.
    keep : numpy.ndarray of bool or bool
        Lags that may be used at all.
    window : (float, float)
        Requested window of lag strains.
    n_frames : int
        Steady frames of the run.
    min_blocks : int
        A lag is used only if the run holds min_blocks non-overlapping
        displacements of it (lags up to (n_frames - 1) / min_blocks frames).
    spacing : float
        Strain between frames.

    Returns
    -------
    (numpy.ndarray, bool)
        Indices of the lags used, in order of strain; True if the run cut the
        window short.
    """
    lo, hi = window
    tol = 1e-9 * hi             # lags land on the window's ends up to rounding
    cap = (n_frames - 1) / min_blocks
    in_window = keep & (strain >= lo - tol) & (strain <= hi + tol)
    cand = np.flatnonzero(in_window & (frames <= cap))
    cand = cand[np.argsort(strain[cand])]
    capped = bool(np.any(in_window & (frames > cap)) or cap * spacing < hi - tol)
    return cand, capped


def log_strain_weights(g):
    """Weights of the lag strains ``g`` (sorted) for equal weight per unit of log strain, summing to 1.

    The paper averages Delta^2/(2 gamma) over log-spaced samples; each lag
    gets the log-strain interval halfway to its neighbours.
    """
    logg = np.log(g)
    if g.size == 1:
        return np.ones(1)
    edges = np.concatenate([[logg[0]], 0.5 * (logg[1:] + logg[:-1]), [logg[-1]]])
    w = np.diff(edges)
    return w / w.sum()


_MAX_LEVELS = 16

#: Samples per batch asked of the driver's compiled records (its buffer is capped at 32 MB:
#: 512 samples at N = 8192).  Each batch, and each return of the compiled loop to deliver
#: one, costs ~0.1-1 ms of Python whatever its size: 256 made the loop return 4 times per
#: 1000 samples, ~3 ms of a 45 ms production at N = 1024 and rate 1e-1 (benchmarks/bench_observables.py).
_RECORD_BATCH = 1024


@lru_cache(maxsize=8)
def _slot_grids(m):
    """Lag and origin stride of every ring slot ``level * m + j`` for ``m`` slots a level, frames (read-only).

    Every convergence record asks for them; made once per ``m``.
    """
    lev = np.repeat(np.arange(_MAX_LEVELS), m)
    j = np.tile(np.arange(m), _MAX_LEVELS)
    frames = j * float(m) ** lev
    strides = np.repeat(float(m) ** np.arange(_MAX_LEVELS), m)
    for a in (frames, strides):
        a.setflags(write=False)
    return frames, strides


class TransverseMSD(Accumulator):
    """Accumulator of the transverse MSD versus strain (on the fly or stored).

    Parameters
    ----------
    rate : float, optional
        Shear rate (1/t0).  Lags are in the frames' accumulated strain;
        ``rate * tau`` only for frames that carry a time but no strain.
    discard_strain : float
        Strain at the start (relative to the first frame seen) left out as
        transient, default 1.
    window : (float, float)
        Strain window of the D/rate average, default (1, 100); its upper end
        is capped at what the run supports (see module notes).
    max_strain : float, optional
        Shorthand to lower the window's upper end.
    lags_per_level : int
        ``m``: lags ``1..m-1`` times ``m**l`` on level ``l`` (default 16).
    max_blocks : int
        Origin-time blocks kept for the error (default 64).
    min_blocks : int
        The window's longest lag is at most 1/``min_blocks`` of the steady
        run (default 4).
    timestep : float, optional
        Time between frames (t0), used only for frames that carry no time.

    Notes
    -----
    Frames must be equally spaced in strain (checked).  ``requires`` is
    ``{"nonaffine_displacement"}``: its y component is the unwrapped
    transverse displacement (see :class:`~shearjam.analysis.Unwrapper`).

    Examples
    --------
    >>> import numpy as np
    >>> from shearjam.analysis import read_trajectory, TransverseMSD
    >>> rng = np.random.default_rng(1)
    >>> y = np.cumsum(rng.normal(0, 0.3, size=(400, 50)), axis=0) % 10.0
    >>> pos = np.stack([np.zeros_like(y), y], axis=2)
    >>> msd = TransverseMSD(rate=0.01, discard_strain=0.0)
    >>> for frame in read_trajectory(pos, box=(10.0, 10.0, 0.0), timestep=1.0):
    ...     msd.update(frame)
    >>> res = msd.result()
    >>> bool(abs(res.msd["msd"].iloc[0] - 0.09) < 0.02)
    True
    """

    requires = frozenset({"nonaffine_displacement"})
    record_kind = "nonaffine_displacement"

    def __init__(self, rate=None, *, discard_strain=1.0, window=(1.0, 100.0), max_strain=None,
                 lags_per_level=16, max_blocks=64, min_blocks=4, timestep=None):
        if lags_per_level < 2:
            raise InputError("lags_per_level must be >= 2")
        lo, hi = window
        if max_strain is not None:
            hi = min(hi, float(max_strain))
        if not 0 < lo < hi:
            raise InputError("window must be (low, high) strains with 0 < low < high")
        super().__init__(rate, discard_strain=discard_strain, timestep=timestep)
        self.window = (float(lo), float(hi))
        self.m = int(lags_per_level)
        self.min_blocks = int(min_blocks)
        self._max_blocks = int(max_blocks)
        self._g0 = None          # strain axis value of the first kept frame
        self._dg = None
        self._g_prev = None      # strain axis value of the last kept frame
        self._k = 0              # kept frames so far
        self._buffers = None
        self._y0 = None
        self._ring_layout = "particle-major"
        self._filled = np.zeros(_MAX_LEVELS, dtype=np.int64)
        self._blocks = None
        self._n = None

    def __setstate__(self, state):
        # accumulators pickled (checkpointed) before the rings became particle-major
        if state.get("_buffers") is not None and "_ring_layout" not in state:
            state["_buffers"] = np.ascontiguousarray(state["_buffers"].transpose(0, 2, 1))
        state["_ring_layout"] = "particle-major"
        state.setdefault("_g_prev", None)      # pickled before the spacing was checked frame to frame
        state.setdefault("_y0", None)          # pickled with all 16 ring levels allocated: never grown
        self.__dict__.update(state)

    def _missing_hint(self, name):
        return "pass frames through read_trajectory(), which unwraps them"

    def _consume(self, frame, g):
        if not np.isfinite(g):
            raise InputError("TransverseMSD needs frame times with rate=, or accumulated strains")
        y = np.ascontiguousarray(frame.nonaffine_displacement[:, 1], dtype=float)
        self._feed(np.array([g]), y[None, :])

    def record_options(self, box):
        """The driver records the y component only and lends its buffer (the rings copy what they keep)."""
        return {"components": "y", "borrow": True, "batch": _RECORD_BATCH}

    def _consume_batch(self, batch, mask, g):
        values = np.asarray(batch.values)
        y = values.shape[-1] - 1      # (B, N, 2) x and y, or (B, N, 1) y only (components="y")
        rows = np.flatnonzero(mask)
        if rows[-1] - rows[0] + 1 == rows.size:     # a slice: no copy of a lent, y-only buffer
            rows = slice(rows[0], rows[-1] + 1)
        self._feed(g[rows], np.ascontiguousarray(values[rows, :, y], dtype=float))

    def _feed(self, g, ys):
        """Samples at strains ``g`` with transverse displacements ``ys`` (one row each)."""
        if self._g0 is None:
            self._g0 = float(g[0])
            self._n = ys.shape[1]
            self._buffers = np.zeros((1, self._n, self.m))     # particle-major, levels as reached
            self._y0 = ys[0].copy()      # the first sample: the first origin of every level
            self._blocks = BlockSums((_MAX_LEVELS, self.m), block_length=self.m,
                                     max_blocks=self._max_blocks)
        elif ys.shape[1] != self._n:
            raise InputError(f"frame with {ys.shape[1]} particles; the trajectory has {self._n}")
        k = self._k + np.arange(g.size)
        later = k > 0
        if later.any():
            if self._dg is None:
                self._dg = float(g[later][0] - self._g0)
                if not self._dg > 0:
                    raise InputError("frames must advance in strain (time)")
            # each frame one spacing after the previous one; checked locally, because strains
            # read from float32 files (GSD) carry ~1e-7 relative rounding, which a check against
            # g0 + k dg would accumulate (a missing or repeated frame is off by a whole dg)
            previous = np.concatenate([[self._g0 if self._g_prev is None else self._g_prev], g[:-1]])
            expected = previous + self._dg
            off = np.abs(g - expected) > 1e-3 * self._dg + 1e-6 * np.abs(expected)
            off &= later
            if off.any():
                bad = int(np.argmax(off))
                raise InputError(f"frames are not equally spaced in strain: this frame is at "
                                 f"strain {g[bad] - self._g0:.6g} after the first steady frame, "
                                 f"expected {expected[bad] - self._g0:.6g}")
        self._g_prev = float(g[-1])
        self._grow_levels(self._k + g.size - 1)
        # at most m - 1 lags per level, and levels above 0 are reached ever more rarely
        size = g.size * (self.m - 1) * 2 + (self.m - 1) * _MAX_LEVELS
        origins = np.empty(size, np.int64)
        columns = np.empty(size, np.int64)
        values = np.empty(size)
        count = _ring_update(self._buffers, self._filled, self._k, ys, self.m, origins, columns, values)
        self._blocks.add_many(origins[:count], columns[:count], values[:count])
        self._k += g.size

    def _grow_levels(self, k_last):
        """Ring levels up to the highest that sample ``k_last`` reaches (stride m**l <= k_last).

        Levels are added as the run reaches them rather than all 16 at the
        start, so that a checkpoint holds only the rings in use (16 levels of
        N = 1024 are 2 MB, most of a scene's checkpoint, though a scene of
        thousands of frames fills three).
        """
        levels, stride = 1, self.m
        while levels < _MAX_LEVELS and stride <= k_last:
            levels += 1
            stride *= self.m
        have = self._buffers.shape[0]
        if levels > have:
            new = np.zeros((levels - have,) + self._buffers.shape[1:])
            if self._k > 0:
                # sample 0 (fed already) enters every level at slot 0, as the ring update does
                new[:, :, 0] = self._y0
                self._filled[have:levels] += 1
            self._buffers = np.concatenate([self._buffers, new])

    # ------------------------------------------------------------------ results
    def _lags(self):
        """Lag of every slot, frames (float; read-only, shared by the accumulators of one ``m``)."""
        return _slot_grids(self.m)[0]

    def result(self):
        """Return a :class:`TransverseMSDResult` (accumulation may continue)."""
        spacing, frames, keep, tot_s, tot_c = self._totals()
        order = np.argsort(frames[keep])
        lag_frames = frames[keep][order]
        msd = (tot_s[keep] / tot_c[keep])[order]
        cnt = tot_c[keep][order]
        strain = lag_frames * spacing
        tau = strain / self.rate if self.rate is not None else np.full_like(strain, np.nan)
        import pandas as pd
        table = pd.DataFrame({"strain": strain, "lag_time": tau, "lag_frames": lag_frames.astype(np.int64),
                              "msd": msd, "n_origins": cnt.astype(np.int64)})
        est = self._estimate(frames, keep, tot_s, tot_c, spacing)
        res = TransverseMSDResult(table, rate=self.rate, n_particles=self._n, n_frames=self._k,
                                  total_strain=self._k * spacing, **est)
        return self._with_convergence(res)

    def _totals(self):
        """Strain per frame, lag of every slot (frames), slots with data, summed MSD and counts per slot."""
        if self._blocks is None or self._dg is None:
            raise InputError("no steady-state frames accumulated (run longer than discard_strain)")
        sums = self._blocks.sums.reshape(self._blocks.max_blocks, -1)
        counts = self._blocks.counts.reshape(self._blocks.max_blocks, -1)
        tot_s, tot_c = sums.sum(0), counts.sum(0)
        return self._spacing(), self._lags(), tot_c > 0, tot_s, tot_c

    def _record_scalars(self):
        """D/rate with its error and independent samples, without the MSD table."""
        spacing, frames, keep, tot_s, tot_c = self._totals()
        est = self._estimate(frames, keep, tot_s, tot_c, spacing)
        return {"D_over_rate": est["D_over_rate"], "D_over_rate_err": est["D_over_rate_err"],
                "D_over_rate_n_eff": est["n_eff"]}

    def _spacing(self):
        """Strain per frame: the mean over the run (a single difference of float32 strains is ~1e-6 off)."""
        last = self._g_prev
        if last is not None and self._k > 1 and last > self._g0:
            return (last - self._g0) / (self._k - 1)
        return self._dg

    def _estimate(self, frames, keep, tot_s, tot_c, spacing):
        nan = float("nan")
        strain = frames * spacing
        n_frames = self._k
        # the run supports lags up to 1/min_blocks of its length: every particle
        # then has min_blocks non-overlapping displacements at the longest lag
        cand, capped = lags_in_window(strain, frames, keep, self.window, n_frames, self.min_blocks,
                                      spacing)
        empty = dict(D_over_rate=nan, D_over_rate_err=nan, D_over_rate_err_naive=nan,
                     window_used=(nan, nan), window_capped=capped, n_blocks=0, n_eff=nan,
                     dof=nan, error_amplitude=nan, error_amplitude_slope=nan)
        if not cand.size:
            return empty
        g = strain[cand]
        w = log_strain_weights(g)
        ratio = tot_s[cand] / tot_c[cand] / (2.0 * g)
        value = float(np.dot(w, ratio))
        naive = float(np.std(ratio, ddof=1) / np.sqrt(ratio.size)) if ratio.size > 1 else nan
        out = dict(empty, D_over_rate=value, D_over_rate_err_naive=naive,
                   window_used=(float(g[0]), float(g[-1])))
        if not value > 0:
            return out
        lags = np.rint(frames[cand]).astype(np.int64)
        strides = np.rint(self._strides()[cand]).astype(np.int64)
        step_var = 2.0 * value * spacing      # diffusive model: Delta^2 = step_var * lag
        jac = w / (2.0 * g)
        cov = diffusive_msd_covariance(lags, strides, n_frames - 1 - lags, step_var, self._n)
        law = amplitude_law(self._amplitudes(cand, g, lags, strides, step_var))
        n_b = self._first_lag_blocks(lags[0])
        if law is None:
            return dict(out, n_blocks=n_b)
        # each lag's MSD scaled by its own factor: the covariance D^1/2 C D^1/2
        dx = np.log(g) - law["x0"]
        scale = np.sqrt(np.exp(law["c0"] + law["c1"] * dx))
        terms = (jac * scale)[:, None] * cov * (jac * scale)[None, :]
        var = float(terms.sum())
        if not var > 0:
            return dict(out, n_blocks=n_b)
        err = float(np.sqrt(var))
        # the error's log variance from the law's: d log var / d c1 is the variance-weighted mean of dx
        x_eff = float(np.sum(terms * 0.5 * (dx[:, None] + dx[None, :])) / var)
        grad = np.array([1.0, x_eff])
        # block lengths share their data (coarser blocks are sums of finer ones), so their
        # pooled dof overstate what the error rests on: at most the first lag's blocks - 1
        fit_dof = dof_of_log_variance(float(grad @ law["cov"] @ grad))
        # the law is unbiased in log(variance); the Student-t interval wants the variance itself
        # unbiased (err^2 ~ sigma^2 chi^2_dof / dof): undo the log-mean of chi^2 at the fit's dof,
        # which for one point gives back the measured factor
        unbias = float(np.exp(log_chi2_mean(fit_dof))) if np.isfinite(fit_dof) else 1.0
        err *= np.sqrt(unbias)
        dof = min(fit_dof, float(n_b - 1))
        return dict(out, D_over_rate_err=err, n_blocks=n_b, dof=dof,
                    n_eff=float(2.0 * value ** 2 / err ** 2), error_amplitude=float(scale[0] ** 2 * unbias),
                    error_amplitude_slope=law["c1"])

    def _first_lag_blocks(self, lag):
        """Time blocks at least ``lag`` frames long (those of the window's first lag)."""
        length = self._blocks.coarse_length(int(lag))
        return int(max(0, (self._k - int(lag)) // length))

    def _strides(self):
        """Origin spacing of every lag slot, frames (float: high levels overflow int64; read-only)."""
        return _slot_grids(self.m)[1]

    def _amplitudes(self, cand, g, lags, strides, step_var):
        """Observed / independent-walker variance of the block values of every lag with >= 3 blocks.

        Correlated particles (collective motion) or non-Gaussian displacements
        make the MSD noisier than the independent-walker covariance says, by a
        factor that depends on the lag where Delta^2/(2 gamma) is still
        changing.  For each lag of the window, its MSD over time blocks at
        least as long as the lag (:meth:`BlockSums.coarse`) gives a block
        variance; neighbouring blocks overlap in time, which lowers it by
        ``2 C_1 / n``, and the model's ``C_1`` is taken off the prediction.
        Lags that share a block length share their blocks, so their factors
        are strongly correlated: each lag is returned with the number of lags
        of its block length, over which its weight is split in the fit.

        Returns
        -------
        list of (float, float, int, int)
            ``(log strain, factor, blocks, lags sharing its block length)`` per lag.
        """
        # the window's columns only, coarsened as the (ascending) lags need, in one compiled pass:
        # coarse(a0) of the whole array and np.var for every lag were most of a record's cost
        flat = self._blocks.max_blocks, -1
        n_bs, spans, observed = column_block_variances(
            self._blocks.sums.reshape(flat)[:, cand], self._blocks.counts.reshape(flat)[:, cand],
            self._blocks.block_length, lags, self._k, 2.0 * g)
        found = [(i, int(n_bs[i]), int(spans[i]), float(observed[i])) for i in np.flatnonzero(n_bs >= 3)]
        if not found:
            return []
        at = np.array([f[0] for f in found])
        spans = np.array([f[2] for f in found], dtype=np.int64)
        # variance of one block's mean and of the mean of two neighbouring blocks
        one, two = (diffusive_msd_variance(lags[at], strides[at], width - 1, step_var, self._n)
                    for width in (spans, 2 * spans))
        lengths = [f[2] for f in found]
        points = []
        for (i, n_b, length, observed), v1, v2 in zip(found, one, two):
            var_one = float(v1) / (2.0 * g[i]) ** 2
            c_adj = 2.0 * float(v2) / (2.0 * g[i]) ** 2 - var_one
            expected = var_one - 2.0 * c_adj / n_b
            points.append((float(np.log(g[i])), observed / expected, n_b, lengths.count(length)))
        return points


def amplitude_law(points):
    """Fit ``log factor = c0 + c1 (log gamma - x0)`` to the per-block-length factors of a D/rate error.

    Parameters
    ----------
    points : list of (float, float, int, int)
        ``(log strain, factor, blocks, lags sharing the blocks)`` (``TransverseMSD._amplitudes``).

    Returns
    -------
    dict or None
        ``c0``, ``c1``, ``x0`` and ``cov`` (2 x 2 covariance of ``c0``, ``c1``);
        None without a point of at least 3 blocks.

    Notes
    -----
    A factor from ``n`` blocks is ``chi^2_nu / nu`` times the true one
    (``nu = n - 1``): its log has mean ``psi(nu/2) - log(nu/2)`` and
    variance ``psi_1(nu/2)``, so each point's log is corrected by that mean
    and weighted by the inverse variance (a long lag's few blocks count
    little), split over the lags that share those blocks (one block length
    counts as one measurement; its lags' trend still informs the slope).
    The law is thus unbiased in the log; ``TransverseMSD`` scales the
    variance back by ``exp(psi(nu/2) - log(nu/2))`` at the law's dof, so that
    the variance itself is unbiased (one point: the measured factor).
    One point (a short run) gives a constant factor (``c1 = 0``).
    """
    pts = [p for p in points if p[2] >= 3 and np.isfinite(p[1]) and p[1] > 0]
    if not pts:
        return None
    x = np.array([p[0] for p in pts])
    nu = np.array([p[2] - 1.0 for p in pts])
    y = np.log([p[1] for p in pts]) - log_chi2_mean(nu)
    var = _trigamma(nu / 2)
    w = 1.0 / (var * np.array([p[3] for p in pts], dtype=float))
    x0 = float(np.sum(w * x) / np.sum(w))
    c0 = float(np.sum(w * y) / np.sum(w))
    sxx = float(np.sum(w * (x - x0) ** 2))
    if len(pts) < 2 or not sxx > 0:
        return {"c0": c0, "c1": 0.0, "x0": x0, "cov": np.array([[1.0 / np.sum(w), 0.0], [0.0, 0.0]])}
    c1 = float(np.sum(w * (x - x0) * y) / sxx)
    constant = {"c0": c0, "c1": 0.0, "x0": x0, "cov": np.array([[1.0 / np.sum(w), 0.0], [0.0, 0.0]])}
    # the slope only where the data ask for it (Akaike: it must lower the weighted residual by more
    # than 2); a slope fitted from a few blocks' noise would scatter the error more than it corrects
    if c1 ** 2 * sxx <= 2.0:
        return constant
    return {"c0": c0, "c1": c1, "x0": x0, "cov": np.array([[1.0 / np.sum(w), 0.0], [0.0, 1.0 / sxx]])}


def log_chi2_mean(nu):
    """Mean of ``log(chi^2_nu / nu)``: ``psi(nu/2) - log(nu/2)`` (negative; -0.37 at nu = 3)."""
    nu = np.asarray(nu, dtype=float)
    return special.digamma(nu / 2) - np.log(nu / 2)


def dof_of_log_variance(var_log):
    """Degrees of freedom ``nu`` of a variance estimate whose log has variance ``var_log`` (``psi_1(nu/2)``)."""
    if not var_log > 0:
        return float("inf")
    hi = 1e8
    if _trigamma(hi / 2) >= var_log:
        return hi
    return float(optimize.brentq(lambda nu: _trigamma(nu / 2) - var_log, 1e-6, hi, xtol=1e-6))


def _trigamma(x):
    """``special.polygamma(1, x)``, bit for bit: ``polygamma`` computes ``(-1)^2 gamma(2) zeta(2, x)``.

    Called directly, without polygamma's array wrapping (~5 us a call), as the
    root search of :func:`dof_of_log_variance` calls it some 30 times per D/rate error.
    """
    return special.zeta(2.0, x)


class TransverseMSDResult(ConvergenceMixin):
    """Transverse MSD versus strain and the diffusivity D/rate.

    Attributes
    ----------
    msd : pandas.DataFrame
        Columns ``strain`` (gamma), ``lag_time`` (t0), ``lag_frames``, ``msd``
        (d0^2), ``n_origins``.
    D_over_rate, D_over_rate_err : float
        ``<Delta^2/(2 gamma)>`` over ``window_used`` (d0^2) and its error.
    D_over_rate_err_naive : float
        Scatter over lags / sqrt(number of lags): shown for comparison only;
        it ignores correlations and is too small.
    window_used : (float, float)
        Strains of the first and last lag averaged.
    window_capped : bool
        True when the run was too short for the window asked for: its upper
        end was lowered to ``window_used[1]`` (lags of at most
        1/``min_blocks`` of the steady run).
    n_blocks : int
        Time blocks behind the error's amplitude (at the window's shortest lags).
    dof : float
        Degrees of freedom of the error (of its fitted factor, at most
        ``n_blocks - 1``): intervals are Student-t.
    n_eff : float
        Equivalent number of independent Gaussian squared displacements,
        ``2 (D/rate)^2 / err^2``.
    error_amplitude : float
        Observed block variance over the independent-walker prediction at
        the window's first lag, from the fitted law (1 for independent
        Gaussian walkers; larger for collective motion).
    error_amplitude_slope : float
        ``d log(factor) / d log(gamma)`` of that law (0 where the data do not
        ask for a slope).
    D_over_rate_ci95 : float
        Half-width of the 95 % Student-t interval.
    """

    def __init__(self, msd, *, rate, n_particles, n_frames, total_strain, D_over_rate,
                 D_over_rate_err, D_over_rate_err_naive, window_used, n_blocks,
                 window_capped=False, n_eff=float("nan"), dof=float("nan"),
                 error_amplitude=float("nan"), error_amplitude_slope=float("nan")):
        self.msd = msd
        self.rate = rate
        self.n_particles = n_particles
        self.n_frames = n_frames
        self.total_strain = total_strain
        self.D_over_rate = D_over_rate
        self.D_over_rate_err = D_over_rate_err
        self.D_over_rate_err_naive = D_over_rate_err_naive
        self.window_used = window_used
        self.window_capped = bool(window_capped)
        self.n_blocks = n_blocks
        self.n_eff = n_eff
        self.dof = dof
        self.error_amplitude = error_amplitude
        self.error_amplitude_slope = error_amplitude_slope
        self.D_over_rate_ci95 = t_factor(dof) * D_over_rate_err

    @property
    def D(self):
        """Diffusivity D = rate * D/rate, d0^2/t0 (NaN without a rate)."""
        return self.D_over_rate * self.rate if self.rate else float("nan")

    def scalars(self):
        """The per-scene scalars: D/rate, its error, interval, samples and window (flat, float/bool)."""
        return {"D_over_rate": self.D_over_rate, "D_over_rate_err": self.D_over_rate_err,
                "D_over_rate_ci95": self.D_over_rate_ci95, "D_over_rate_n_eff": self.n_eff,
                "D_over_rate_n_blocks": float(self.n_blocks),
                "D_over_rate_window_lo": float(self.window_used[0]),
                "D_over_rate_window_hi": float(self.window_used[1]),
                "D_over_rate_window_capped": self.window_capped}

    def to_frame(self):
        """The MSD table (tidy: one row per lag)."""
        return self.msd

    def to_dict(self):
        """All scalars and the MSD table as plain Python types (JSON-ready)."""
        return {**self.scalars(), "D_over_rate_err_naive": self.D_over_rate_err_naive,
                "window_used": list(self.window_used), "n_blocks": self.n_blocks,
                "dof": self.dof, "error_amplitude": self.error_amplitude,
                "error_amplitude_slope": self.error_amplitude_slope,
                "n_particles": self.n_particles, "n_frames_steady": self.n_frames,
                "steady_strain": self.total_strain, "rate": self.rate,
                "msd": {k: v.tolist() for k, v in self.msd.items()}}

    def plot(self, ax=None, label=None, diffusive_line=True):
        """Log-log plot of Delta^2 versus gamma (the paper's Fig. 2)."""
        from ._plotting import axes
        ax = axes(ax)
        t = self.msd
        ax.loglog(t["strain"], t["msd"], "o-", ms=3, label=label)
        if diffusive_line and np.isfinite(self.D_over_rate):
            g = t["strain"].to_numpy()
            ax.loglog(g, 2 * self.D_over_rate * g, "k--", lw=0.8)
        ax.set_xlabel(r"$\gamma = \dot\gamma\tau$")
        ax.set_ylabel(r"$\Delta^2$ [$d_0^2$]")
        return ax

    def __repr__(self):
        return (f"TransverseMSDResult(D_over_rate={self.D_over_rate:.4g} +/- "
                f"{self.D_over_rate_err:.2g}, window={self.window_used}, n_blocks={self.n_blocks}, "
                f"n_eff={self.n_eff:.3g})")


def transverse_msd(traj, rate=None, *, timestep=None, format=None, **options):
    """Transverse MSD and D/rate of a stored trajectory (any source).

    Parameters
    ----------
    traj : anything :func:`~shearjam.analysis.read_trajectory` accepts
    rate : float, optional
        Shear rate, 1/t0.
    timestep, format :
        Passed to :func:`~shearjam.analysis.read_trajectory`.
    **options :
        Passed to :class:`TransverseMSD` (``window``, ``discard_strain``, ...).

    Returns
    -------
    TransverseMSDResult
    """
    from .trajectory import accumulate
    acc = TransverseMSD(rate=rate, **options)
    accumulate(traj, acc, timestep=timestep, rate=rate, format=format)
    return acc.result()
