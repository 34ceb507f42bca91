"""Compiled inner loops of two estimators: the MSD's ring update and C(x)'s row pair sums.

Each is plain Python (the reference, ``*_py``) and a numba function whose
hot loop is written as LLVM vector IR through numba's ``intrinsic`` (numba
neither keeps these sums in registers nor vectorises them by itself).  The
compiled forms (and the Python functions numba compiles) are in
``shearjam/simulate/_kernels.py`` and re-exported here: the simulator's step
loop sums C(x)'s row pairs of its velocity grids with the same function
(:func:`~shearjam.simulate._kernels.field_pair_sums`), and numba's cache of
a function is invalidated by edits of its own file only (the intrinsics are
compiled into their callers), so they are one file.  This is the one import
of the simulator's code in :mod:`shearjam.analysis` (numba kernels only).

The MSD's ring (:func:`ring_update`, of
:class:`~shearjam.analysis.msd.TransverseMSD`)
------------------------------------------------

:func:`ring_update_py` is plain Python (the reference); :func:`ring_update`
is its compiled form, in which the inner pass :func:`level_sums` becomes
:func:`_level_sums_numba`: for rings of 16 slots (the default
``lags_per_level``) one LLVM loop over the particles (:func:`_ring_pass16`)
with the 16 sums held in two 8-wide vector registers and the new sample
written into its slot in the same pass; on level 0 two consecutive samples
share a pass (:func:`level_sums2`, :func:`_ring_pass16x2`: the ring, the
pass's memory traffic, is read once for both).  Per slot the sum is over the
particles in order with the same operations (d = ring - y, sum += d * d),
so the numbers are those of the Python loop bit for bit; the generic loop
kept the sums in memory and ran ~2x slower (a store-to-load chain per
particle).

C(x)'s row pair sums (:func:`row_pair_sums`, of
:func:`~shearjam.analysis.correlation.binned_pair_sums`)
-----------------------------------------------------

For a field ``a`` of ``ny`` rows of ``nx`` cells (periodic along the row),
the circular autocorrelation summed over the rows,

    R[k] = sum_rows sum_c a[c] a[(c + k) mod nx],      k = 0 .. nx // 2,

folded as ``k`` and ``nx - k`` (``R[nx - k] = R[k]`` for a real field): the
folded sums are ``R[0]`` and ``2 R[k]`` (and ``R[nx/2]`` itself for even
``nx``).  These are what the row FFTs of
:func:`~shearjam.analysis.correlation.binned_pair_sums` computed (power
spectra summed over rows, transformed back, folded); summed directly they
cost ``ny nx (nx // 2 + 1)`` fused multiply-adds a field, 8 lags at a time
in vector registers, two rows and 32 lags per pass (:func:`_lag_block`, an
LLVM loop): cheaper than the transforms at N = 8192 (89 x 177 cells,
177 = 3 x 59, a slow FFT length) and at N = 1024 (31 x 63).  Each lag's
sum runs along each row in order of ``c``, the rows' sums added in row
order, so the particle counts come out as exact integers (the FFTs left
~1e-12 of rounding) and the velocity sums agree with the transforms to
rounding (tests/test_lean_recording.py); the step loop's in-loop sums
of a velocity grid are these sums of that grid, bit for bit
(tests/test_lean_pair_sums.py).  Count fields that are exact in
float32 (non-negative integers, rows below 4096 particles) are summed in
float32 when their rows are long enough (80 cells) to repay the check:
twice the lanes, the same exact sums.
"""

from ..simulate._kernels import (  # noqa: F401  (the compiled forms, see the module notes)
    level_sums, level_sums2, ring_update, ring_update_py, row_pair_sums)

__all__ = ["ring_update", "ring_update_py", "level_sums", "level_sums2", "row_pair_sums",
           "row_pair_sums_py"]


def row_pair_sums_py(fields, out, counts=False):
    """:func:`row_pair_sums` in plain numpy (the reference): ``out`` (F, nx // 2 + 1) from ``fields`` (F, ny, nx)."""
    nx = fields.shape[-1]
    lags = out.shape[-1]
    for f in range(fields.shape[0]):
        for k in range(lags):
            total = 0.0
            for r in range(fields.shape[1]):
                row = fields[f, r]
                for c in range(nx):
                    total += row[c] * row[(c + k) % nx]
            out[f, k] = total if (k == 0 or 2 * k == nx) else 2.0 * total

