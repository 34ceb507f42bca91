"""Row pair sums of binned fields by direct sums: the inputs of C(x)'s grid estimator.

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
rounding (tests/test_lean_recording.py).  (Compiled
code lives in this one file: numba's cache follows its own file.)
"""

import numpy as np

try:
    from llvmlite import ir
    from numba import njit, types
    from numba.extending import intrinsic
except ImportError:  # pragma: no cover - numba is a dependency
    njit = None

__all__ = ["row_pair_sums"]

#: Lags summed per pass over a row (four 8-wide vector accumulators).
_BLOCK = 32


def row_pair_sums_py(fields, out):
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


if njit is not None:
    _FMA = "llvm.fma.v8f64"

    @intrinsic
    def _lag_block(typingctx, ext_a, ext_b, nx, k0):
        """Partial sums of two rows: ``(sum_c a[c] a[c + k0 + l], l < 32)`` then the same for b.

        ``ext_a``, ``ext_b``: each row followed by its periodic continuation
        (``a[c] = ext_a[c]`` for c < nx); c runs over 0 .. nx - 1 in order,
        one fused multiply-add per term, the 64 sums in eight 8-wide
        registers (two rows: independent chains, so the adds overlap).
        """
        if not (all(isinstance(a, types.Array) and a.ndim == 1 and a.dtype == types.float64
                    and a.layout == "C" for a in (ext_a, ext_b))
                and isinstance(nx, types.Integer) and isinstance(k0, types.Integer)):
            return None
        result = types.UniTuple(types.float64, 2 * _BLOCK)

        def codegen(context, builder, signature, args):
            dbl = ir.DoubleType()
            i64 = ir.IntType(64)
            i32 = ir.IntType(32)
            v8 = ir.VectorType(dbl, 8)
            nvec = _BLOCK // 8
            fma = builder.module.globals.get(_FMA) or ir.Function(
                builder.module, ir.FunctionType(v8, [v8, v8, v8]), _FMA)
            data = [context.make_array(signature.args[q])(context, builder, value=args[q]).data
                    for q in range(2)]
            n = context.cast(builder, args[2], signature.args[2], types.int64)
            k0_ = context.cast(builder, args[3], signature.args[3], types.int64)
            zero = ir.Constant(v8, [0.0] * 8)
            entry = builder.block
            loop = builder.append_basic_block("lags.loop")
            done = builder.append_basic_block("lags.done")
            builder.cbranch(builder.icmp_signed(">", n, ir.Constant(i64, 0)), loop, done)
            builder.position_at_end(loop)
            c = builder.phi(i64)
            acc = [builder.phi(v8) for _ in range(2 * nvec)]
            c.add_incoming(ir.Constant(i64, 0), entry)
            for a in acc:
                a.add_incoming(zero, entry)
            base = builder.add(c, k0_)
            new = []
            for q, dat in enumerate(data):
                x = builder.load(builder.gep(dat, [c], inbounds=True))
                xv = builder.insert_element(ir.Constant(v8, ir.Undefined), x, ir.Constant(i32, 0))
                xv = builder.shuffle_vector(xv, xv, ir.Constant(ir.VectorType(i32, 8), [0] * 8))
                for w in range(nvec):
                    ptr = builder.gep(dat, [builder.add(base, ir.Constant(i64, 8 * w))], inbounds=True)
                    y = builder.load(builder.bitcast(ptr, v8.as_pointer()), align=8)
                    new.append(builder.call(fma, [xv, y, acc[q * nvec + w]]))
            cnext = builder.add(c, ir.Constant(i64, 1))
            c.add_incoming(cnext, loop)
            for a, b in zip(acc, new):
                a.add_incoming(b, loop)
            builder.cbranch(builder.icmp_signed("<", cnext, n), loop, done)
            builder.position_at_end(done)
            totals = [builder.phi(v8) for _ in range(2 * nvec)]
            out = context.get_constant_undef(result)
            for q, total in enumerate(totals):
                total.add_incoming(zero, entry)
                total.add_incoming(new[q], loop)
                for lane in range(8):
                    out = builder.insert_value(
                        out, builder.extract_element(total, ir.Constant(i32, lane)), 8 * q + lane)
            return out

        return result(ext_a, ext_b, nx, k0), codegen

    @njit(cache=True, nogil=True)
    def _continue_row(row, ext):
        """ext = row, row, row, ... (the periodic continuation; no integer modulo per cell)."""
        nx = row.shape[0]
        start = 0
        while start < ext.shape[0]:
            stop = min(ext.shape[0], start + nx)
            ext[start:stop] = row[:stop - start]
            start = stop

    @njit(cache=True, nogil=True)
    def row_pair_sums(fields, out):
        """Folded row pair sums ``out`` (F, nx // 2 + 1) of the fields (F, ny, nx) (see module notes).

        Frames are independent (one row of ``out`` each).  Per lag: each
        row's sum along ``c`` in order (fused multiply-adds), the rows'
        sums added in row order.
        """
        nframes, ny, nx = fields.shape
        lags = out.shape[1]
        nblocks = (lags + _BLOCK - 1) // _BLOCK
        width = nx + nblocks * _BLOCK
        ext_a = np.empty(width)
        ext_b = np.empty(width)
        total = np.zeros(nblocks * _BLOCK)
        for f in range(nframes):
            total[:] = 0.0
            for r in range(0, ny, 2):
                _continue_row(fields[f, r], ext_a)
                if r + 1 < ny:
                    _continue_row(fields[f, r + 1], ext_b)
                else:
                    ext_b[:] = 0.0            # (an odd last row: its partner adds zeros)
                for b in range(nblocks):
                    t = _lag_block(ext_a, ext_b, nx, b * _BLOCK)
                    for lane in range(_BLOCK):
                        total[b * _BLOCK + lane] += t[lane]
                    for lane in range(_BLOCK):
                        total[b * _BLOCK + lane] += t[_BLOCK + lane]
            for k in range(lags):
                out[f, k] = total[k] if (k == 0 or 2 * k == nx) else 2.0 * total[k]
else:  # pragma: no cover
    row_pair_sums = row_pair_sums_py
