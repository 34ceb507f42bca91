"""Spatial correlation of transverse non-affine velocities and the rigid-cluster size xi.

Definition (paper, Sec. III B)::

    C(x) = < v_y(x_i, y_i) v_y(x_i + x, y_i) >

averaged over particles and steady-state frames; ``v_y`` is the transverse
non-affine velocity (the affine flow has no y component).  ``xi`` is the
position of the negative minimum of ``C(x)/C(0)``; it cannot exceed ``Lx/2``.

"At the same y" is made concrete by a tent kernel: a pair (i, j) at separation
``(dx, dy)`` (nearest image in the sheared cell) contributes to the bin at
``x_k = k h_x`` with weight ``T(dy / h_y) T(dx / h_x - k)``, ``T(u) = max(0,
1 - |u|)``; ``C(x_k)`` is the weighted mean of ``v_yi v_yj`` over pairs
``i != j`` and ``C(0) = <v_y^2>``.  Two estimators of the same quantity:

``method="pairs"``
    the definition, summed over all pairs (O(N^2) per frame; for checks and
    small N);
``method="grid"``
    (default) velocities and counts binned on a grid of cells ``h_x * h_y``
    shifted by a random offset each frame; pairs in the same row ``c`` cells
    apart are summed along x (directly for rows of up to 191 cells,
    O(N + cells nx); by FFTs beyond, O(N + cells log nx)).  Averaged over
    offsets, a pair in the same row ``k`` cells apart has exactly the tent
    weight above, so the grid estimator is an unbiased estimate of the pair
    definition (tested).

Error of xi: delete-one jackknife over time blocks (single frames by default,
at most ``max_blocks`` of them); the pseudo-values form a time series whose
correlations are handled by the blocking analysis of
:func:`~shearjam.analysis.uncertainty.series_error`, so a run of 30 frames has
a finite error with its degrees of freedom (Student-t intervals).
"""

import numpy as np

from ..errors import InputError
from ..system import nearest_image, wrap_positions
from .base import Accumulator
from .convergence import ConvergenceMixin
from .blocks import BlockSums
from ._vectorised import row_pair_sums
from .uncertainty import MeanError, interval_factor, series_error, series_errors


def _geometry(box, bin_width, strip_width):
    lx, ly, _ = box
    nx = max(4, int(round(lx / bin_width)))
    ny = max(1, int(round(ly / strip_width)))
    return nx, ny, lx / nx, ly / ny


def grid_pair_sums(positions, values, box, bin_width, strip_width, offset=(0.0, 0.0)):
    """Row pair sums of a binned field: ``(sum v_i v_j, number of pairs)`` per cell separation.

    Returns two arrays of length ``nx // 2 + 1`` indexed by the separation
    ``k`` in cells along x (``k`` and ``nx - k`` folded), over ordered pairs
    ``i != j`` (each unordered pair counted twice).
    """
    lx, ly, xy = box
    nx, ny, hx, hy = _geometry(box, bin_width, strip_width)
    # a point wrapped across the y boundary is seen at its sheared image
    # (x - xy, y - Ly); along a row the cell is then periodic in x with period Lx
    wrapped, _ = wrap_positions(positions[:, :2] + np.asarray(offset, dtype=float), box)
    col = np.floor(np.mod(wrapped[:, 0], lx) / hx).astype(np.int64) % nx
    row = np.floor(wrapped[:, 1] / hy).astype(np.int64) % ny
    cell = row * nx + col
    v = np.bincount(cell, weights=values, minlength=nx * ny).reshape(ny, nx)
    n = np.bincount(cell, minlength=nx * ny).astype(float).reshape(ny, nx)
    return binned_pair_sums(v, n, np.dot(values, values), values.shape[0])


def binned_pair_sums(v, n, sumsq, count):
    """:func:`grid_pair_sums` from the binned field: ``v``, ``n`` (..., ny, nx) sums and counts per cell.

    ``sumsq`` (sum of the squared values) and ``count`` (number of values)
    remove the self pairs; leading axes are frames (a batch recorded by the
    driver), summed at once.  Rows of up to ``2 * _DIRECT_LAGS - 1`` cells
    are summed directly (:func:`._vectorised.row_pair_sums`: exact counts, the
    velocity sums those of the transforms to rounding, cheaper at these
    sizes); longer rows by FFTs.
    """
    nx = v.shape[-1]
    if nx // 2 + 1 <= _DIRECT_LAGS:
        pv, pn = _direct_pair_sums(v), _direct_pair_sums(n, counts=True)
    else:
        pv, pn = _fold(_row_power_sums(v), nx), _fold(_row_power_sums(n), nx)
    return _without_self_pairs(pv, pn, sumsq, count)


def _without_self_pairs(pv, pn, sumsq, count):
    """Row pair sums ``pv``, ``pn`` (..., bins) less the self pairs i = j at separation 0, in place."""
    pv[..., 0] -= sumsq
    pn[..., 0] -= count
    return pv, pn


#: Most lags (nx // 2 + 1) summed directly: three passes of 32 lags.  At 89 x 177 cells
#: (N = 8192; 177 = 3 x 59) direct sums cost ~110 us a field against ~180 us for the FFTs,
#: at 31 x 63 (N = 1024) ~8 us against ~11; they grow as nx^2 and lose to the FFTs beyond.
_DIRECT_LAGS = 96


def _direct_pair_sums(field, counts=False):
    """Folded row pair sums (..., nx // 2 + 1) of a field (..., ny, nx), summed directly (``counts``: of particle counts)."""
    frames = np.asarray(field, dtype=float).reshape((-1,) + field.shape[-2:])
    out = np.empty((frames.shape[0], field.shape[-1] // 2 + 1))
    row_pair_sums(frames, out, counts)
    return out.reshape(field.shape[:-2] + out.shape[-1:])


#: Samples per batch asked of the driver's velocity-grid records (see ``msd._RECORD_BATCH``).
_RECORD_BATCH = 256

#: Bytes of binned field transformed at a time: a batch of frames in one transform would
#: leave the cache (the spectra are twice the field's size) and run ~1.5x slower.
_FFT_CHUNK_BYTES = 1 << 18


def _row_power_sums(field):
    """Inverse transform of the rows' power spectra summed over rows (it is linear): (..., nx).

    Leading axes (frames) are transformed a few at a time; each frame's
    numbers are those of one transform of the whole batch.
    """
    nx = field.shape[-1]
    if field.ndim < 3:
        return np.fft.irfft(_power(np.fft.rfft(field, axis=-1)).sum(-2), n=nx, axis=-1)
    lead = field.shape[:-2]
    frames = field.reshape((-1,) + field.shape[-2:])
    step = max(1, _FFT_CHUNK_BYTES // max(1, frames[0].nbytes))
    out = np.empty((frames.shape[0], nx))
    for lo in range(0, frames.shape[0], step):
        part = frames[lo:lo + step]
        out[lo:lo + step] = np.fft.irfft(_power(np.fft.rfft(part, axis=-1)).sum(-2), n=nx, axis=-1)
    return out.reshape(lead + (nx,))


def _power(z):
    """|z|^2 of a complex array."""
    return z.real * z.real + z.imag * z.imag


def _fold(p, nx):
    half = nx // 2
    out = p[..., :half + 1].copy()
    out[..., 1:(nx + 1) // 2] += p[..., nx - 1:nx - (nx + 1) // 2:-1]
    return out


def exact_pair_sums(positions, values, box, bin_width, strip_width, chunk=512):
    """The pair definition (tent kernels), summed over all pairs: O(N^2).

    Same output layout as :func:`grid_pair_sums`.
    """
    lx, ly, xy = box
    nx, ny, hx, hy = _geometry(box, bin_width, strip_width)
    half = nx // 2
    sv = np.zeros(half + 1)
    sn = np.zeros(half + 1)
    x, y = positions[:, 0], positions[:, 1]
    n = x.shape[0]
    for start in range(0, n, chunk):
        sl = slice(start, min(n, start + chunk))
        d = nearest_image(np.stack([x[None, :] - x[sl, None], y[None, :] - y[sl, None]], axis=-1), box)
        dx, dy = d[..., 0], d[..., 1]
        wy = np.clip(1.0 - np.abs(dy) / hy, 0.0, None)
        idx = np.arange(sl.start, sl.stop)
        wy[idx - sl.start, idx] = 0.0            # no self pairs
        prod = values[sl, None] * values[None, :]
        u = np.abs(dx) / hx
        k0 = np.floor(u).astype(np.int64)
        frac = u - k0
        for k, w in ((k0, 1.0 - frac), (k0 + 1, frac)):
            k = np.where(k > half, nx - k, k)     # fold as the circular grid does
            ok = wy > 0
            kk = k[ok]
            ww = (w * wy)[ok]
            sv += np.bincount(kk, weights=ww * prod[ok], minlength=half + 1)[:half + 1]
            sn += np.bincount(kk, weights=ww, minlength=half + 1)[:half + 1]
    return sv, sn


class VelocityCorrelation(Accumulator):
    """Accumulator of C(x) of the transverse non-affine velocity.

    Parameters
    ----------
    bin_width : float
        ``h_x``, bin width along x (d0), default 0.5.
    strip_width : float
        ``h_y``, half-width of the tent kernel in y (d0), default 1.
    method : {"grid", "pairs"}
        Estimator (see module notes).
    rate, discard_strain :
        Strain axis and transient cut (see :class:`TransverseMSD`).
    block_strain : float, optional
        Minimum strain per block of the jackknife error; default None: the
        finest blocks kept (time correlation is handled by blocking the
        pseudo-values).
    seed : int
        Seed of the random grid offsets.
    max_blocks : int
        Time blocks kept in memory (default 64), merged pairwise as the run
        grows; the jackknife uses blocks of at least ``block_strain``.
    """

    requires = frozenset({"velocities"})

    def __init__(self, *, bin_width=0.5, strip_width=1.0, method="grid", rate=None,
                 discard_strain=1.0, block_strain=None, seed=0, max_blocks=64):
        if method not in ("grid", "pairs"):
            raise InputError("method must be 'grid' or 'pairs'")
        if not (bin_width > 0 and strip_width > 0):
            raise InputError("bin_width and strip_width must be positive")
        self.bin_width, self.strip_width, self.method = float(bin_width), float(strip_width), method
        super().__init__(rate, discard_strain=discard_strain)
        self.block_strain = None if block_strain is None else float(block_strain)
        self._rng = np.random.default_rng(seed)
        self._offsets = np.zeros((0, 2))    # drawn, not yet used: part of the state (checkpoints)
        self._max_blocks = max_blocks
        self._geom = None
        self._blocks = None
        self._k = 0
        self._g = [None, None]

    @property
    def record_kind(self):
        """``"velocity_grid"`` for the grid estimator (binned inside the driver's loop), else None."""
        return "velocity_grid" if self.method == "grid" else None

    def record_options(self, box):
        """The options of ``driver.record("velocity_grid", ...)`` for a driver of cell ``box``."""
        nx, ny, _, _ = _geometry(box, self.bin_width, self.strip_width)
        # borrow: the grids are transformed right away, none kept; batch: few returns of the
        # compiled loop (the driver caps the grid buffer at 32 MB: 133 grids at N = 8192);
        # pair_sums: rows short enough to be summed directly are summed inside the loop (the
        # same function, the same bits), and only their sums stored, not the grid
        return {"grid": (nx, ny), "offsets": self._peek_offsets, "borrow": True, "batch": _RECORD_BATCH,
                "pair_sums": nx // 2 + 1 <= _DIRECT_LAGS}

    # the grid offsets: one per frame seen (transient frames included), in the generator's order,
    # so that frames and batches recorded by the driver get the same ones
    def _peek_offsets(self, k):
        """The next ``k`` grid offsets (fractions of a cell, (k, 2)), drawn but not used up."""
        short = k - self._offsets.shape[0]
        if short > 0:
            self._offsets = np.concatenate([self._offsets, self._rng.uniform(0.0, 1.0, (short, 2))])
        return self._offsets[:k].copy()

    def _take_offsets(self, k):
        out = self._peek_offsets(k)
        self._offsets = self._offsets[k:]
        return out

    def __setstate__(self, state):
        state.setdefault("_offsets", np.zeros((0, 2)))     # pickled before offsets were queued
        self.__dict__.update(state)

    def _missing_hint(self, name):
        return "a LAMMPS dump needs vx vy columns; leave out the corr observable otherwise"

    def update(self, frame):
        """Consume one frame (frames in increasing time)."""
        self._offset = self._take_offsets(1)[0] if self.method == "grid" else None
        super().update(frame)

    def update_batch(self, batch):
        """Consume a batch of the driver's ``"velocity_grid"`` records (see :meth:`Accumulator.update_batch`)."""
        used = self._take_offsets(len(batch))
        if not np.array_equal(used, batch.offsets):
            raise InputError("this velocity-grid batch was binned with offsets other than this "
                             "accumulator's next ones (is it recorded by two drivers?)")
        # the convergence records split a batch into parts (~7 in a short scene): its rows'
        # contributions are made once, from the first part on, and added part by part
        self._batch_cache = {}
        try:
            super().update_batch(batch)
        finally:
            del self._batch_cache

    def _start(self, box):
        """Geometry of the first frame; refuse a later change of Lx."""
        geom = _geometry(box, self.bin_width, self.strip_width) + (box[0],)
        if self._geom is None:
            self._geom = geom
            self._blocks = BlockSums((3, geom[0] // 2 + 1), max_blocks=self._max_blocks)
        elif abs(geom[4] - self._geom[4]) > 1e-9 * geom[4]:
            raise InputError("the box length Lx changed during the trajectory")
        return geom

    def _add(self, contribution, g):
        """One frame's (sum v_i v_j, pair count, self term) per separation (3, nx // 2 + 1)."""
        self._blocks.add(self._k, contribution, counts=1.0)
        if self._g[0] is None:
            self._g[0] = g
        self._g[1] = g
        self._k += 1

    def _consume(self, frame, g):
        vy = np.asarray(frame.velocities[:, 1], dtype=float)
        geom = self._start(frame.box)
        if self.method == "grid":
            sv, sn = grid_pair_sums(frame.positions, vy, frame.box, self.bin_width,
                                    self.strip_width, offset=self._offset * np.array(geom[2:4]))
        else:
            sv, sn = exact_pair_sums(frame.positions, vy, frame.box, self.bin_width, self.strip_width)
        self_term = np.zeros_like(sv)
        self_term[0] = np.dot(vy, vy) / vy.size
        self._add(np.stack([sv, sn, self_term]), g)

    def _consume_batch(self, batch, mask, g):
        lx, ly = batch.meta["box"]
        self._start((lx, ly, 0.0))
        rows = np.flatnonzero(mask)
        cache = self.__dict__.get("_batch_cache")     # (within update_batch: this batch's)
        if cache is None:
            contributions = _grid_contributions(batch, rows)
        else:
            if not cache or cache["first"] > rows[0]:
                cache["first"] = int(rows[0])
                cache["rows"] = _grid_contributions(batch, np.arange(rows[0], len(batch)))
            contributions = cache["rows"][rows - cache["first"]]
        strains = np.asarray(g)[rows]
        self._blocks.add_rows(self._k, contributions, counts=1.0)
        if self._g[0] is None:
            self._g[0] = float(strains[0])
        self._g[1] = float(strains[-1])
        self._k += strains.size

    def _record_scalars(self):
        """xi, its error and independent blocks, without C(x)'s errors and table."""
        sums, counts, x = self._pooled()
        total, nframes = sums.sum(0), counts.sum()
        c = _normalised(total, nframes)
        fit_bins = _fit_bins(c)
        xi = _minimum(c, x, fit_bins) if fit_bins is not None else float("nan")
        _, xi_stats = _jackknife_errors(sums, counts, total, nframes, x, curve_errors=False,
                                        full=(c, xi), fit_bins=fit_bins)
        return {"xi": xi, "xi_err": xi_stats.err, "xi_n_eff": xi_stats.n_eff}

    def _pooled(self):
        """Per-block sums (blocks, 3, bins), frames per block and the bin positions x (d0)."""
        if self._blocks is None:
            raise InputError("no steady-state frames accumulated")
        nx, ny, hx, hy, lx = self._geom
        frames_per_block = 1
        if self.block_strain is not None and self._k > 1:
            per_frame = (self._g[1] - self._g[0]) / (self._k - 1)
            if np.isfinite(per_frame) and per_frame > 0:
                frames_per_block = int(np.ceil(self.block_strain / per_frame))
        sums, counts, _ = self._blocks.coarse(max(1, frames_per_block))
        used = counts[:, 2, 0] > 0
        return sums[used], counts[used, 2, 0], np.arange(nx // 2 + 1) * hx

    def result(self):
        """Return a :class:`VelocityCorrelationResult`."""
        sums, frame_counts, x = self._pooled()
        lx = self._geom[4]
        total = sums.sum(0)
        nframes = frame_counts.sum()
        c, xi = _curve(total, nframes, x)
        c_err, xi_stats = _jackknife_errors(sums, frame_counts, total, nframes, x, full=(c, xi))
        import pandas as pd
        table = pd.DataFrame({"x": x, "C": c * total[2, 0] / nframes, "C_norm": c, "C_norm_err": c_err})
        res = VelocityCorrelationResult(table, xi=xi, xi_err=xi_stats.err, half_box=lx / 2,
                                        n_frames=int(nframes), n_blocks=xi_stats.n_blocks,
                                        xi_n_eff=xi_stats.n_eff, xi_dof=xi_stats.dof)
        return self._with_convergence(res)


def _grid_contributions(batch, rows):
    """Per row of a velocity-grid batch: (sum v_i v_j, pair count, self term) per separation (rows, 3, bins).

    The batch holds the grids, or (recorded with ``pair_sums=True``) their row pair sums.
    """
    if rows[-1] - rows[0] + 1 == rows.size:     # a slice: no copy of the grids
        rows = slice(rows[0], rows[-1] + 1)
    sumsq = np.asarray(batch.sumsq)[rows]
    pairs = getattr(batch, "pair_sums", None)
    if pairs is None:
        v, n = batch.grid[rows, 0], batch.grid[rows, 1]
        count = float(n[0].sum())            # particles per frame (integer counts: exact)
        sv, sn = binned_pair_sums(v, n, sumsq, count)
    else:
        count = float(batch.meta["particles"])      # (n[0].sum() of the grid: the same float)
        sv, sn = _without_self_pairs(np.array(pairs[rows, 0]), np.array(pairs[rows, 1]), sumsq, count)
    contributions = np.zeros((sv.shape[0], 3, sv.shape[-1]))
    contributions[:, 0], contributions[:, 1] = sv, sn
    contributions[:, 2, 0] = sumsq / count
    return contributions


#: ``fit_bins`` of :func:`_jackknife_errors` not given (None means "no negative minimum").
_UNSET = object()


def _jackknife_errors(sums, frame_counts, total, nframes, x, curve_errors=True, full=None,
                      fit_bins=_UNSET):
    """Errors of C(x)/C(0) and xi from delete-one-block jackknife pseudo-values.

    The pseudo-values ``n theta - (n - 1) theta_(-b)`` of time-ordered blocks
    are a time series whose mean is the jackknife estimate; their error is
    :func:`~shearjam.analysis.uncertainty.series_error`'s, so blocks shorter
    than the correlation time (e.g. one frame each in a short run) still give
    a calibrated error, with its degrees of freedom.  ``full``: the
    ``_curve(total, nframes, x)`` of the caller, not computed again, and
    ``fit_bins`` its ``_fit_bins``.  Without ``curve_errors`` the replicates
    are normalised at the fit's bins only (the same numbers there).
    """
    n_b = sums.shape[0]
    nan = float("nan")
    no_xi = MeanError(nan, nan, nan, nan, int(n_b))
    if n_b < 4:
        return np.full(x.size, nan), no_xi
    c_full, xi_full = _curve(total, nframes, x) if full is None else full
    # every replicate fits its parabola over the bins the full sample chose: a replicate
    # that chose its own bins (its lowest bin moved by one) jumped by ~0.1 bin, i.e. its
    # pseudo-value by ~0.1 n_b bins, and those jumps made 11 % of 30-frame errors > 2x the
    # true scatter (benchmarks/calibrate_errors.py, docs/errors.md)
    if fit_bins is _UNSET:
        fit_bins = _fit_bins(c_full)
    # all leave-one-out replicates at once: totals minus each block
    left = nframes - np.asarray(frame_counts, dtype=float)
    if curve_errors or fit_bins is None:
        jk_c = _normalised(total[None] - sums, left)
        jk_xi = _minima(jk_c, x, fit_bins)
    else:
        sel = fit_bins[2]
        jk_xi = _minima(_normalised_at(total, sums, left, sel), x, fit_bins, at_fit_bins=True)
    c_err = np.full(x.size, nan)
    if curve_errors:                    # (a convergence record stores xi's error only)
        whole = np.flatnonzero(np.all(np.isfinite(jk_c), axis=0))
        whole = whole[whole > 0]
        c_err[whole] = series_errors(n_b * c_full[whole] - (n_b - 1) * jk_c[:, whole])
    c_err[0] = 0.0
    if not (np.isfinite(xi_full) and np.all(np.isfinite(jk_xi))):
        return c_err, no_xi
    return c_err, series_error(n_b * xi_full - (n_b - 1) * jk_xi)


def _curve(total, nframes, x, fit_bins=None):
    """Normalised C(x)/C(0) and xi (parabolic minimum, over ``fit_bins`` if given) from pooled sums."""
    c = _normalised(total, nframes)
    return c, _minimum(c, x, fit_bins)


def _normalised(total, nframes):
    """C(x)/C(0) from pooled sums ``total`` (..., 3, bins) over ``nframes`` (...) frames."""
    sv, sn, self_sum = total[..., 0, :], total[..., 1, :], total[..., 2, :]
    c0 = self_sum[..., 0] / nframes
    with np.errstate(invalid="ignore", divide="ignore"):
        c = np.where(sn > 0, sv / np.where(sn > 0, sn, 1.0), np.nan) / np.asarray(c0)[..., None]
    c[..., 0] = 1.0
    return c


def _normalised_at(total, sums, left, cols):
    """``_normalised(total[None] - sums, left)[:, cols]`` (bins ``cols`` > 0), without the other bins."""
    part = total[None, :2, cols] - sums[:, :2, cols]
    self0 = total[None, 2, 0] - sums[:, 2, 0]
    sv, sn = part[:, 0], part[:, 1]
    c0 = self0 / left
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(sn > 0, sv / np.where(sn > 0, sn, 1.0), np.nan) / c0[:, None]


def _parabola(u, values):
    """``(a2, a1)`` of the least-squares parabolas ``a2 u^2 + a1 u + a0`` through ``values`` at ``u``.

    ``values``: (len(u),) or (len(u), curves).  :func:`numpy.polyfit`'s
    scaled solve, step by step (its numbers, without its checks).
    """
    lhs = np.vander(u, 3)
    scale = np.sqrt((lhs * lhs).sum(axis=0))
    lhs /= scale
    coef = np.linalg.lstsq(lhs, values, rcond=u.size * np.finfo(float).eps)[0]
    return coef[0] / scale[0], coef[1] / scale[1]


def _minima(curves, x, fit_bins, at_fit_bins=False):
    """:func:`_minimum` of each row of ``curves`` (replicates, bins) over the same ``fit_bins``.

    The parabolas share their design matrix, so they are fitted in one
    least-squares solve (as :func:`numpy.polyfit` scales and solves it); rows
    with a non-finite value among the bins take the one-row path.
    ``at_fit_bins``: the columns of ``curves`` are the fit's bins (``fit_bins[2]``) only.
    """
    out = np.full(curves.shape[0], np.nan)
    if fit_bins is None:
        return out
    k, half_width, sel = fit_bins
    at_sel = curves if at_fit_bins else curves[:, sel]
    whole = np.all(np.isfinite(at_sel), axis=1)
    if sel.size < 3:
        out[whole] = float(x[k])
    elif whole.any():
        h = x[1] - x[0]
        u = (x[sel] - x[k]) / h
        a2, a1 = _parabola(u, at_sel[whole].T)
        with np.errstate(invalid="ignore", divide="ignore"):
            shift = np.where(a2 > 0, -0.5 * a1 / np.where(a2 > 0, a2, 1.0), 0.0)
        out[whole] = x[k] + np.clip(shift, -half_width - 0.5, half_width + 0.5) * h
    for row in np.flatnonzero(~whole):
        if at_fit_bins:          # (a replicate with a non-finite bin: at its finite ones)
            curve = np.full(x.size, np.nan)
            curve[sel] = curves[row]
            out[row] = _minimum(curve, x, fit_bins)
        else:
            out[row] = _minimum(curves[row], x, fit_bins)
    return out


#: half-width of the parabola that locates xi, as a fraction of the lowest bin's position
FIT_FRACTION = 0.2


def _fit_bins(c):
    """Lowest bin ``k`` of c over x > 0 and the bins of its parabola, or None (no negative minimum).

    The bins are ``k`` and ``max(1, round(0.2 k))`` either side (fewer at the
    ends, only finite values).
    """
    inner = np.where(np.isfinite(c[1:]), c[1:], np.inf)
    k = int(np.argmin(inner)) + 1
    if not c[k] < 0:
        return None
    half_width = max(1, int(round(FIT_FRACTION * k)))
    sel = np.arange(max(1, k - half_width), min(c.size, k + half_width + 1))
    return k, half_width, sel[np.isfinite(c[sel])]


def _minimum(c, x, fit_bins=None):
    """Position of the negative minimum of c over x > 0, refined by a parabola.

    The parabola is a least-squares fit to the lowest bin ``k`` and
    ``max(1, round(0.2 k))`` bins either side (fewer at the ends): near the
    bottom of the well, where C is parabolic, but over more than three bins,
    whose noise made the three-point vertex jump between bins (4x the scatter
    on a standing wave of xi = 10, and errors a jackknife could not follow;
    benchmarks/calibrate_errors.py).  ``fit_bins`` (from :func:`_fit_bins` of
    another curve) fixes the bins, as the jackknife replicates do.
    """
    if fit_bins is None:
        fit_bins = _fit_bins(c)
        if fit_bins is None:
            return float("nan")
    k, half_width, sel = fit_bins
    sel = sel[np.isfinite(c[sel])]
    if sel.size < 3:
        return float(x[k])
    h = x[1] - x[0]
    u = (x[sel] - x[k]) / h
    a2, a1 = _parabola(u, c[sel] + 0.0)        # (+ 0.0: polyfit's copy; -0.0 becomes 0.0)
    shift = -0.5 * a1 / a2 if a2 > 0 else 0.0
    return float(x[k] + np.clip(shift, -half_width - 0.5, half_width + 0.5) * h)


class VelocityCorrelationResult(ConvergenceMixin):
    """C(x), its normalised form and the rigid-cluster size xi.

    Attributes
    ----------
    table : pandas.DataFrame
        Columns ``x`` (d0), ``C`` (d0^2/t0^2), ``C_norm`` = C(x)/C(0),
        ``C_norm_err`` (jackknife).
    xi, xi_err : float
        Position of the negative minimum of C(x) (d0) and its jackknife error;
        NaN when C(x) never goes negative.
    xi_at_half_box : bool
        True when the minimum sits at the largest separation ``Lx/2``: xi is
        then limited by the box, not measured.
    xi_significant : bool
        True when C(xi)/C(0) is below zero by more than three times its error (an
        uncorrelated field also has a lowest point, and one bin in ~20 is 2 sigma low).
    xi_n_eff, xi_dof, xi_ci95 : float
        Effective number of independent blocks, degrees of freedom of
        ``xi_err`` (blocks - 1) and the 95 % Student-t half-width (with the
        effective dof of a blocking error, ``uncertainty.interval_factor``).
    n_blocks : int
        Blocks behind ``xi_err`` (after the blocking analysis).
    """

    def __init__(self, table, *, xi, xi_err, half_box, n_frames, n_blocks, xi_n_eff=float("nan"),
                 xi_dof=float("nan")):
        self.table = table
        self.xi = xi
        self.xi_err = xi_err
        self.xi_n_eff = xi_n_eff
        self.xi_dof = xi_dof
        self.xi_ci95 = interval_factor(xi_dof) * xi_err
        self.half_box = half_box
        self.n_frames = n_frames
        self.n_blocks = n_blocks
        dx = float(table["x"].iloc[1] - table["x"].iloc[0])
        self.xi_at_half_box = bool(np.isfinite(xi) and xi >= table["x"].iloc[-1] - 0.5 * dx)
        self.xi_significant = False
        if np.isfinite(xi):
            k = int(np.argmin(np.abs(table["x"].to_numpy() - xi)))
            depth, err = table["C_norm"].iloc[k], table["C_norm_err"].iloc[k]
            self.xi_significant = bool(np.isfinite(err) and depth < -3.0 * err)

    def scalars(self):
        """Per-scene scalars: ``xi``, ``xi_err``, ``xi_ci95``, ``xi_n_eff``, ``xi_n_blocks``, flags."""
        return {"xi": self.xi, "xi_err": self.xi_err, "xi_ci95": self.xi_ci95, "xi_n_eff": self.xi_n_eff,
                "xi_n_blocks": float(self.n_blocks), "xi_at_half_box": self.xi_at_half_box,
                "xi_significant": self.xi_significant}

    def to_frame(self):
        """The result's tidy table."""
        return self.table

    def to_dict(self):
        """Scalars and the table as plain Python types."""
        return {**self.scalars(), "half_box": self.half_box, "n_frames_steady": self.n_frames,
                "n_blocks": self.n_blocks, "correlation": {k: v.tolist() for k, v in self.table.items()}}

    def plot(self, ax=None, label=None):
        """C(x)/C(0) versus x (the paper's Fig. 4), with xi marked."""
        from ._plotting import axes
        ax = axes(ax)
        t = self.table
        ax.plot(t["x"], t["C_norm"], "o-", ms=3, label=label)
        ax.axhline(0.0, color="0.5", lw=0.5)
        if np.isfinite(self.xi):
            ax.axvline(self.xi, color="0.5", ls=":")
        ax.set_xlabel(r"$x$ [$d_0$]")
        ax.set_ylabel(r"$C(x)/C(0)$")
        return ax

    def __repr__(self):
        return (f"VelocityCorrelationResult(xi={self.xi:.4g} +/- {self.xi_err:.2g}, "
                f"xi_at_half_box={self.xi_at_half_box}, xi_significant={self.xi_significant})")


def velocity_correlation(traj, *, rate=None, timestep=None, format=None, velocities=None, **options):
    """C(x) and xi of a stored trajectory (any source :func:`read_trajectory` accepts).

    ``**options`` go to :class:`VelocityCorrelation`.
    """
    from .trajectory import accumulate
    acc = VelocityCorrelation(rate=rate, **options)
    accumulate(traj, acc, timestep=timestep, rate=rate, format=format,
               velocities=velocities)
    return acc.result()
