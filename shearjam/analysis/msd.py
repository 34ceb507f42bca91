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

Error of D/rate: contributions are summed per block of *origin* times
(:class:`~shearjam.analysis.blocks.BlockSums`).  Blocks are coarsened until
each is at least as long as the longest lag in the window, so the displacement
intervals of blocks two apart never overlap; D/rate is computed per block and
the error of the mean uses the block variance plus the neighbour covariance
(:func:`~shearjam.analysis.blocks.batch_means_error`).  This accounts for the
correlation between overlapping origins and between lags; the naive scatter
over lags (``D_over_rate_err_naive``) is far too small.  The window's upper end
is clipped to the data so that at least ``min_blocks`` complete blocks remain.
"""

import numpy as np

from ..errors import InputError
from ._steady import StrainAxis
from .blocks import BlockSums, batch_means_error

try:
    from numba import njit
except ImportError:  # pragma: no cover - numba is a dependency
    njit = None


def _sq_disp_numpy(buf, slots, y, out):
    for k, s in enumerate(slots):
        d = buf[s] - y
        out[k] = np.dot(d, d)


if njit is not None:
    @njit(cache=True, nogil=True)
    def _sq_disp(buf, slots, y, out):  # pragma: no cover - compiled
        n = y.shape[0]
        for k in range(slots.shape[0]):
            row = buf[slots[k]]
            acc = 0.0
            for i in range(n):
                d = row[i] - y[i]
                acc += d * d
            out[k] = acc
else:  # pragma: no cover
    _sq_disp = _sq_disp_numpy

_MAX_LEVELS = 16


class TransverseMSD:
    """Accumulator of the transverse MSD versus strain (on the fly or stored).

    Parameters
    ----------
    rate : float, optional
        Shear rate (1/t0).  With frame times, lag strain = ``rate * tau``;
        without it the frames' accumulated strain is used.
    discard_strain : float
        Strain at the start (relative to the first frame seen) left out as
        transient, default 1.
    window : (float, float)
        Strain window of the D/rate average, default (1, 100); its upper end
        is clipped to the data (see module notes).
    max_strain : float, optional
        Shorthand to lower the window's upper end.
    lags_per_level : int
        ``m``: lags ``1..m-1`` times ``m**l`` on level ``l`` (default 16).
    max_blocks : int
        Origin-time blocks kept for the error (default 64).
    min_blocks : int
        Complete blocks required for an error (default 4).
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

    def __init__(self, rate=None, *, discard_strain=1.0, window=(1.0, 100.0), max_strain=None,
                 lags_per_level=16, max_blocks=64, min_blocks=4, timestep=None):
        if lags_per_level < 2:
            raise InputError("lags_per_level must be >= 2")
        lo, hi = window
        if max_strain is not None:
            hi = min(hi, float(max_strain))
        if not 0 < lo < hi:
            raise InputError("window must be (low, high) strains with 0 < low < high")
        self.rate = rate
        self._axis = StrainAxis(rate, discard_strain, timestep)
        self.window = (float(lo), float(hi))
        self.m = int(lags_per_level)
        self.min_blocks = int(min_blocks)
        self._max_blocks = int(max_blocks)
        self._g0 = None          # strain axis value of the first kept frame
        self._dg = None
        self._k = 0              # kept frames so far
        self._buffers = None
        self._filled = np.zeros(_MAX_LEVELS, dtype=np.int64)
        self._blocks = None
        self._n = None

    def update(self, frame):
        """Consume one frame (frames in increasing time, equally spaced)."""
        steady, g = self._axis.steady(frame)
        if not steady:
            return
        if not np.isfinite(g):
            raise InputError("TransverseMSD needs frame times with rate=, or accumulated strains")
        if frame.nonaffine_displacement is None:
            raise InputError("frame has no nonaffine_displacement: pass frames through "
                             "read_trajectory(), which unwraps them")
        y = np.ascontiguousarray(frame.nonaffine_displacement[:, 1], dtype=float)
        if self._g0 is None:
            self._g0 = g
            self._n = y.shape[0]
            self._buffers = np.zeros((_MAX_LEVELS, self.m, self._n))
            self._blocks = BlockSums((_MAX_LEVELS, self.m), block_length=self.m,
                                     max_blocks=self._max_blocks)
        elif y.shape[0] != self._n:
            raise InputError(f"frame with {y.shape[0]} particles; the trajectory has {self._n}")
        else:
            if self._dg is None:
                self._dg = g - self._g0
                if not self._dg > 0:
                    raise InputError("frames must advance in strain (time)")
            expected = self._g0 + self._k * self._dg
            if abs(g - expected) > 1e-6 * max(self._dg, abs(expected) * 1e-6):
                raise InputError(f"frames are not equally spaced in strain: this frame is at "
                                 f"strain {g - self._g0:.6g} after the first steady frame, "
                                 f"expected {self._k * self._dg:.6g}")
        k = self._k
        m = self.m
        out = np.empty(m - 1)
        level, stride = 0, 1
        while level < _MAX_LEVELS and k % stride == 0:
            c = k // stride                      # coarse index on this level
            nvalid = int(min(self._filled[level], m - 1))
            if nvalid:
                j = np.arange(1, nvalid + 1)
                slots = ((c - j) % m).astype(np.int64)
                _sq_disp(self._buffers[level], slots, y, out[:nvalid])
                origins = k - j * stride
                self._blocks.add_many(origins, level * m + j, out[:nvalid] / self._n)
            self._buffers[level, c % m] = y
            self._filled[level] += 1
            level += 1
            stride *= m
        self._k += 1

    # ------------------------------------------------------------------ results
    def _lags(self):
        lev = np.repeat(np.arange(_MAX_LEVELS), self.m)
        j = np.tile(np.arange(self.m), _MAX_LEVELS)
        frames = j * float(self.m) ** lev
        return frames

    def result(self):
        """Return a :class:`TransverseMSDResult` (accumulation may continue)."""
        if self._blocks is None or self._dg is None:
            raise InputError("no steady-state frames accumulated (run longer than discard_strain)")
        sums = self._blocks.sums.reshape(self._blocks.max_blocks, -1)
        counts = self._blocks.counts.reshape(self._blocks.max_blocks, -1)
        tot_s, tot_c = sums.sum(0), counts.sum(0)
        frames = self._lags()
        keep = tot_c > 0
        order = np.argsort(frames[keep])
        lag_frames = frames[keep][order]
        msd = (tot_s[keep] / tot_c[keep])[order]
        cnt = tot_c[keep][order]
        strain = lag_frames * self._dg
        tau = strain / self.rate if self.rate is not None else np.full_like(strain, np.nan)
        import pandas as pd
        table = pd.DataFrame({"strain": strain, "lag_time": tau, "lag_frames": lag_frames.astype(np.int64),
                              "msd": msd, "n_origins": cnt.astype(np.int64)})
        est = self._estimate(frames, keep, tot_s, tot_c)
        return TransverseMSDResult(table, rate=self.rate, n_particles=self._n, n_frames=self._k,
                                   total_strain=self._k * self._dg, **est)

    def _estimate(self, frames, keep, tot_s, tot_c):
        lo, hi = self.window
        strain = frames * self._dg
        last = self._k - 1
        tol = 1e-9 * hi             # lags land on the window's ends up to rounding
        cand = np.flatnonzero(keep & (strain >= lo - tol) & (strain <= hi + tol))
        cand = cand[np.argsort(strain[cand])]
        while cand.size:
            tau_max = frames[cand[-1]]
            bs, bc, length = self._blocks.coarse(tau_max)
            bs = bs.reshape(bs.shape[0], -1)[:, cand]
            bc = bc.reshape(bc.shape[0], -1)[:, cand]
            n_complete = int(max(0, np.floor((last - tau_max + 1) / length)))
            if n_complete >= self.min_blocks:
                break
            cand = cand[:-1]
        else:
            return dict(D_over_rate=float("nan"), D_over_rate_err=float("nan"),
                        D_over_rate_err_naive=float("nan"), window_used=(float("nan"),) * 2,
                        n_blocks=0)
        g = strain[cand]
        # equal weight per unit log strain (the paper averages log-spaced samples)
        logg = np.log(g)
        if g.size == 1:
            w = np.ones(1)
        else:
            edges = np.concatenate([[logg[0]], 0.5 * (logg[1:] + logg[:-1]), [logg[-1]]])
            w = np.diff(edges)
            w /= w.sum()
        ratio = tot_s[cand] / tot_c[cand] / (2.0 * g)
        value = float(np.dot(w, ratio))
        per_block = (bs[:n_complete] / bc[:n_complete]) / (2.0 * g)
        block_values = per_block @ w
        naive = float(np.std(ratio, ddof=1) / np.sqrt(ratio.size)) if ratio.size > 1 else float("nan")
        return dict(D_over_rate=value, D_over_rate_err=batch_means_error(block_values),
                    D_over_rate_err_naive=naive, window_used=(float(g[0]), float(g[-1])),
                    n_blocks=n_complete)


class TransverseMSDResult:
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
    n_blocks : int
        Independent time blocks behind the error.
    """

    def __init__(self, msd, *, rate, n_particles, n_frames, total_strain, D_over_rate,
                 D_over_rate_err, D_over_rate_err_naive, window_used, n_blocks):
        self.msd = msd
        self.rate = rate
        self.n_particles = n_particles
        self.n_frames = n_frames
        self.total_strain = total_strain
        self.D_over_rate = D_over_rate
        self.D_over_rate_err = D_over_rate_err
        self.D_over_rate_err_naive = D_over_rate_err_naive
        self.window_used = window_used
        self.n_blocks = n_blocks

    @property
    def D(self):
        """Diffusivity D = rate * D/rate, d0^2/t0 (NaN without a rate)."""
        return self.D_over_rate * self.rate if self.rate else float("nan")

    def scalars(self):
        """The per-scene scalars: ``D_over_rate``, ``D_over_rate_err``."""
        return {"D_over_rate": self.D_over_rate, "D_over_rate_err": self.D_over_rate_err}

    def to_frame(self):
        """The MSD table (tidy: one row per lag)."""
        return self.msd

    def to_dict(self):
        """All scalars and the MSD table as plain Python types (JSON-ready)."""
        return {**self.scalars(), "D_over_rate_err_naive": self.D_over_rate_err_naive,
                "window_used": list(self.window_used), "n_blocks": self.n_blocks,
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
                f"{self.D_over_rate_err:.2g}, window={self.window_used}, n_blocks={self.n_blocks})")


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
