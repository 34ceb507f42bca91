"""Statistical errors of correlated data: time blocks in bounded memory.

Two tools, both independent of what is averaged:

:class:`BlockSums`
    per-time-block sums of an array (and counts), kept in at most
    ``max_blocks`` blocks: when full, neighbouring blocks are merged and the
    block length doubles.  Memory stays bounded whatever the run length, and
    block means over any coarser block length can be recovered at the end.
:func:`blocking_error`
    the error of the mean of a correlated time series by the automated
    blocking method of Jonsson, Phys. Rev. E 98, 043304 (2018) (repeated
    pairwise averaging of Flyvbjerg and Petersen, J. Chem. Phys. 91, 461
    (1989), with the block level chosen by a chi-squared test).
"""

import numpy as np
from scipy import stats

try:
    from numba import njit
except ImportError:  # pragma: no cover - numba is a dependency
    njit = None


def _scatter_add_py(sums, counts, blocks, columns, values):
    """``sums[b, c] += v`` and ``counts[b, c] += 1`` entry by entry, in order (as ``np.add.at``)."""
    for e in range(values.shape[0]):
        sums[blocks[e], columns[e]] += values[e]
        counts[blocks[e], columns[e]] += 1.0


_scatter_add = njit(cache=True, nogil=True)(_scatter_add_py) if njit is not None else _scatter_add_py


def _add_rows_py(sums, counts, blocks, values, count):
    """``sums[blocks[r]] += values[r]`` and ``counts[blocks[r]] += count`` row by row, in order (as ``np.add.at``).

    ``sums``, ``counts`` (blocks, K) and ``values`` (rows, K) flat per row.
    """
    for r in range(values.shape[0]):
        b = blocks[r]
        for j in range(values.shape[1]):
            sums[b, j] += values[r, j]
            counts[b, j] += count


_add_rows = njit(cache=True, nogil=True)(_add_rows_py) if njit is not None else _add_rows_py


class BlockSums:
    """Sums and counts of an array per block of consecutive frame indices.

    Parameters
    ----------
    shape : tuple of int
        Shape of one contribution.
    block_length : int
        Initial block length, frames.
    max_blocks : int
        Blocks kept before pairs are merged (even, >= 4).
    """

    def __init__(self, shape, block_length=1, max_blocks=64):
        if max_blocks < 4 or max_blocks % 2:
            raise ValueError("max_blocks must be an even number >= 4")
        self.block_length = int(block_length)
        self.max_blocks = int(max_blocks)
        self.sums = np.zeros((max_blocks,) + tuple(shape))
        self.counts = np.zeros((max_blocks,) + tuple(shape))

    def _fit(self, index):
        while index // self.block_length >= self.max_blocks:
            half = self.max_blocks // 2
            for arr in (self.sums, self.counts):
                arr[:half] = arr[0::2] + arr[1::2]
                arr[half:] = 0.0
            self.block_length *= 2

    def add(self, index, values, counts=1.0):
        """Add ``values`` (with ``counts``) at frame ``index``."""
        self._fit(index)
        b = index // self.block_length
        self.sums[b] += values
        self.counts[b] += counts

    def add_rows(self, first, values, counts=1.0):
        """Add ``values[r]`` (with ``counts``) at frame ``first + r`` for every row r, as ``add`` one by one.

        Rows that fall in the same block are added to it in order, and blocks
        are merged at the same frames as :meth:`add` merges them, so the sums
        are those of the loop of :meth:`add`, bit for bit.
        """
        values = np.asarray(values, dtype=float)
        r, total = 0, values.shape[0]
        while r < total:
            self._fit(first + r)
            # rows up to the frame that needs the next merge go in with this block length
            end = min(total, self.max_blocks * self.block_length - first)
            b = (first + np.arange(r, end)) // self.block_length
            if np.ndim(counts) == 0:        # one compiled pass, the same adds in the same order
                flat = self.max_blocks, -1
                _add_rows(self.sums.reshape(flat), self.counts.reshape(flat), b,
                          values[r:end].reshape(end - r, -1), float(counts))
            else:
                np.add.at(self.sums, b, values[r:end])
                np.add.at(self.counts, b, counts)
            r = end

    def add_many(self, indices, columns, values):
        """Add scalar ``values[i]`` at frame ``indices[i]``, flat entry ``columns[i]``."""
        indices = np.asarray(indices)
        if indices.size == 0:
            return
        self._fit(int(indices.max()))
        b = indices // self.block_length
        flat_s = self.sums.reshape(self.max_blocks, -1)
        flat_c = self.counts.reshape(self.max_blocks, -1)
        _scatter_add(flat_s, flat_c, b.astype(np.int64), np.asarray(columns, dtype=np.int64),
                     np.asarray(values, dtype=float))

    def coarse(self, block_length):
        """Sums and counts over blocks of at least ``block_length`` frames.

        Returns ``(sums, counts, length)`` with the leading axis over blocks.
        """
        return coarsen(self.sums, self.counts, self.block_length, block_length)

    def coarse_length(self, block_length):
        """The block length :meth:`coarse` reaches for ``block_length`` (without summing anything)."""
        rows, length = self.sums.shape[0], self.block_length
        while length < block_length and rows > 1:
            rows //= 2
            length *= 2
        return length


def coarsen(sums, counts, length, block_length):
    """Merge neighbouring blocks of ``sums``, ``counts`` (blocks first) of ``length`` frames until >= ``block_length``.

    :meth:`BlockSums.coarse` of the arrays; on a slice of columns (``sums[:, cols]``)
    it gives those columns of the whole array's result bit for bit (each sum
    is its own), and from an earlier result of the same arrays it continues
    where that left off, as from the start.  Returns ``(sums, counts, length)``.
    """
    while length < block_length and sums.shape[0] > 1:
        n = sums.shape[0] // 2 * 2
        sums = sums[0:n:2] + sums[1:n:2]
        counts = counts[0:n:2] + counts[1:n:2]
        length *= 2
    return sums, counts, length


def _block_variances_py(sums, counts, block_length, min_lengths, frames, scale, n_blocks, lengths, variances):
    """Per column ``i``: the blocks of ``sums``, ``counts`` (blocks, columns) merged pairwise until
    at least ``min_lengths[i]`` frames long (as :func:`coarsen`; ``min_lengths`` ascending),
    ``n_blocks[i] = (frames - min_lengths[i]) // length`` of them kept (``lengths[i]`` frames
    each), and the sample variance (``ddof=1``) of their values ``sums / counts / scale[i]``;
    NaN below 3 blocks.  ``sums`` and ``counts`` are overwritten.
    """
    rows = sums.shape[0]
    length = block_length
    for i in range(min_lengths.shape[0]):
        while length < min_lengths[i] and rows > 1:
            rows //= 2
            for r in range(rows):
                for j in range(sums.shape[1]):
                    sums[r, j] = sums[2 * r, j] + sums[2 * r + 1, j]
                    counts[r, j] = counts[2 * r, j] + counts[2 * r + 1, j]
            length *= 2
        n = max(0, (frames - min_lengths[i]) // length)
        n_blocks[i] = n
        lengths[i] = length
        variances[i] = np.nan
        if n >= 3:
            total = 0.0
            for r in range(n):
                total += sums[r, i] / counts[r, i] / scale[i]
            mean = total / n
            ss = 0.0
            for r in range(n):
                d = sums[r, i] / counts[r, i] / scale[i] - mean
                ss += d * d
            variances[i] = ss / (n - 1)


_block_variances = njit(cache=True, nogil=True)(_block_variances_py) if njit is not None else _block_variances_py


def column_block_variances(sums, counts, block_length, min_lengths, frames, scale):
    """Sample variances of the block values of several columns, each at its own block length.

    Parameters
    ----------
    sums, counts : numpy.ndarray, shape (blocks, columns)
        Per-block sums and counts of :class:`BlockSums` (its columns of interest).
    block_length : int
        Frames per block of ``sums``.
    min_lengths : array_like of int, ascending
        Column ``i`` is read at the first block length (doubling from
        ``block_length``) of at least ``min_lengths[i]`` frames (:meth:`BlockSums.coarse`).
    frames : int
        Frames added: ``(frames - min_lengths[i]) // length`` blocks are complete for column ``i``.
    scale : array_like of float
        Column ``i``'s values are ``sums / counts / scale[i]``.

    Returns
    -------
    n_blocks, lengths : numpy.ndarray of int
    variances : numpy.ndarray
        ``np.var(values, ddof=1)`` of each column's complete blocks to rounding
        (sums in block order), NaN below 3 blocks.
    """
    min_lengths = np.asarray(min_lengths, dtype=np.int64)
    if np.any(np.diff(min_lengths) < 0):
        raise ValueError("min_lengths must be ascending")
    n_blocks = np.empty(min_lengths.size, np.int64)
    lengths = np.empty(min_lengths.size, np.int64)
    variances = np.empty(min_lengths.size)
    _block_variances(np.array(sums, dtype=float, order="C"), np.array(counts, dtype=float, order="C"),
                     int(block_length), min_lengths, int(frames), np.asarray(scale, dtype=float),
                     n_blocks, lengths, variances)
    return n_blocks, lengths, variances


def batch_means_error(values):
    """Error of the mean of block values whose neighbours overlap in time.

    ``sqrt((c0 + 2 c1) / n)`` with ``c0`` the variance and ``c1`` the lag-one
    autocovariance of the ``n`` block values (blocks further apart are taken
    as independent); ``c1`` is not allowed to reduce the error below the
    independent-block value ``sqrt(c0 / n)``.  NaN for fewer than 3 blocks.
    """
    values = np.asarray(values, dtype=float)
    n = values.size
    if n < 3:
        return float("nan")
    d = values - values.mean()
    c0 = float(np.dot(d, d) / (n - 1))
    c1 = float(np.dot(d[:-1], d[1:]) / (n - 1))
    return float(np.sqrt(max(c0 + 2.0 * c1, c0) / n))


def blocking_error(series):
    """Mean and error of the mean of a correlated, stationary time series.

    Parameters
    ----------
    series : array_like, shape (n,)
        Samples equally spaced in time (at least 16).

    Returns
    -------
    mean : float
        Mean over all samples.
    error : float
        Standard error of the mean from the automated blocking method
        (Jonsson 2018) applied to the last ``2**floor(log2 n)`` samples.
    n_independent : float
        Effective number of independent samples, ``var / error**2``.
    """
    x = np.asarray(series, dtype=float)
    n = x.size
    mean = float(x.mean()) if n else float("nan")
    if n < 16:
        return mean, float("nan"), float("nan")
    d = int(np.floor(np.log2(n)))
    x = x[n - 2 ** d:].copy()
    var0 = float(x.var())
    if var0 == 0.0:
        return mean, 0.0, float(n)
    s, gamma = np.empty(d), np.empty(d)
    for i in range(d):
        m = x.size
        mu = x.mean()
        s[i] = np.mean((x - mu) ** 2)
        gamma[i] = np.sum((x[:-1] - mu) * (x[1:] - mu)) / m
        x = 0.5 * (x[0::2] + x[1::2])
    sizes = 2.0 ** np.arange(d, 0, -1)
    M = np.cumsum(((gamma / s) ** 2 * sizes)[::-1])[::-1]
    q = stats.chi2.ppf(0.99, np.arange(1, d + 1))
    level = d - 1
    for k in range(d):
        if M[k] < q[k]:
            level = k
            break
    error = float(np.sqrt(s[level] / sizes[level]))
    return mean, error, float(var0 / error ** 2) if error > 0 else float("nan")
