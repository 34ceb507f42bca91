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

#: Lags summed per pass over a row (512 bits of accumulators per 8 or 16 lags).
_BLOCK = 32

#: Count fields whose rows hold fewer particles than this are summed in float32 (exactly).
_FLOAT32_ROW_TOTAL = 4096.0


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


if njit is not None:
    @intrinsic
    def _lag_block(typingctx, ext_a, ext_b, nx, k0, total):
        """``total[k0 + l] += sum_c a[c] a[c + k0 + l]``, then the same sums of b, for l < 32.

        ``ext_a``, ``ext_b``: each row followed by its periodic continuation
        (``a[c] = ext_a[c]`` for c < nx), float64 or float32; c runs over
        0 .. nx - 1 in order, one fused multiply-add per term, the 64 sums
        in 512-bit registers (8 float64 or 16 float32 lanes; two rows:
        independent chains, so the adds overlap).
        """
        if not (all(isinstance(a, types.Array) and a.ndim == 1 and a.layout == "C"
                    and a.dtype in (types.float64, types.float32) for a in (ext_a, ext_b))
                and ext_a.dtype == ext_b.dtype
                and isinstance(nx, types.Integer) and isinstance(k0, types.Integer)
                and isinstance(total, types.Array) and total.ndim == 1 and total.layout == "C"
                and total.dtype == types.float64):
            return None
        dtype = ext_a.dtype
        lanes = 8 if dtype == types.float64 else 16

        def codegen(context, builder, signature, args):
            flt = context.get_value_type(dtype)
            i64 = ir.IntType(64)
            i32 = ir.IntType(32)
            vt = ir.VectorType(flt, lanes)
            nvec = _BLOCK // lanes
            name = f"llvm.fma.v{lanes}f{64 if lanes == 8 else 32}"
            fma = builder.module.globals.get(name) or ir.Function(
                builder.module, ir.FunctionType(vt, [vt, vt, vt]), name)
            data = [context.make_array(signature.args[q])(context, builder, value=args[q]).data
                    for q in range(2)]
            n = context.cast(builder, args[2], signature.args[2], types.int64)
            k0_ = context.cast(builder, args[3], signature.args[3], types.int64)
            zero = ir.Constant(vt, [0.0] * lanes)
            entry = builder.block
            loop = builder.append_basic_block("lags.loop")
            done = builder.append_basic_block("lags.done")
            builder.cbranch(builder.icmp_signed(">", n, ir.Constant(i64, 0)), loop, done)
            builder.position_at_end(loop)
            c = builder.phi(i64)
            acc = [builder.phi(vt) for _ in range(2 * nvec)]
            c.add_incoming(ir.Constant(i64, 0), entry)
            for a in acc:
                a.add_incoming(zero, entry)
            base = builder.add(c, k0_)
            new = []
            for q, dat in enumerate(data):
                x = builder.load(builder.gep(dat, [c], inbounds=True))
                xv = builder.insert_element(ir.Constant(vt, ir.Undefined), x, ir.Constant(i32, 0))
                xv = builder.shuffle_vector(xv, xv, ir.Constant(ir.VectorType(i32, lanes), [0] * lanes))
                for w in range(nvec):
                    ptr = builder.gep(dat, [builder.add(base, ir.Constant(i64, lanes * w))], inbounds=True)
                    y = builder.load(builder.bitcast(ptr, vt.as_pointer()), align=4)
                    new.append(builder.call(fma, [xv, y, acc[q * nvec + w]]))
            cnext = builder.add(c, ir.Constant(i64, 1))
            c.add_incoming(cnext, loop)
            for a, b in zip(acc, new):
                a.add_incoming(b, loop)
            builder.cbranch(builder.icmp_signed("<", cnext, n), loop, done)
            builder.position_at_end(done)
            sums = [builder.phi(vt) for _ in range(2 * nvec)]
            for q, v in enumerate(sums):
                v.add_incoming(zero, entry)
                v.add_incoming(new[q], loop)
            # into the float64 totals: first row a's sums, then row b's
            tdat = context.make_array(signature.args[4])(context, builder, value=args[4]).data
            vd = ir.VectorType(ir.DoubleType(), lanes)
            for w in range(nvec):
                ptr = builder.bitcast(builder.gep(tdat, [builder.add(k0_, ir.Constant(i64, lanes * w))],
                                                  inbounds=True), vd.as_pointer())
                t = builder.load(ptr, align=8)
                for q in range(2):
                    part = sums[q * nvec + w]
                    if lanes != 8:
                        part = builder.fpext(part, vd)        # exact
                    t = builder.fadd(t, part)
                builder.store(t, ptr, align=8)
            return context.get_dummy_value()

        return types.none(ext_a, ext_b, nx, k0, total), codegen

    @njit(cache=True, nogil=True)
    def _continue_row(row, ext):
        """ext = row, row, row, ... (the periodic continuation, in ext's float type)."""
        nx = row.shape[0]
        j = 0
        for c in range(ext.shape[0]):
            ext[c] = row[j]
            j += 1
            if j == nx:
                j = 0

    @njit(cache=True, nogil=True)
    def _frame_sums(fields, f, ext_a, ext_b, total):
        """Unfolded sums R[k] of frame f into ``total`` (float64, a whole number of lag blocks)."""
        ny, nx = fields.shape[1], fields.shape[2]
        total[:] = 0.0
        for r in range(0, ny, 2):
            _continue_row(fields[f, r], ext_a)
            if r + 1 < ny:
                _continue_row(fields[f, r + 1], ext_b)
            else:
                ext_b[:] = 0.0            # (an odd last row: its partner adds zeros)
            for b in range(total.shape[0] // _BLOCK):
                _lag_block(ext_a, ext_b, nx, b * _BLOCK, total)

    @njit(cache=True, nogil=True)
    def _exact_in_float32(fields, f):
        """Whether frame f holds non-negative integers whose row totals stay below 4096.

        Then every product and partial sum of a row is an integer below 2^24,
        exact in float32, and the float32 sums are the float64 ones.
        """
        for r in range(fields.shape[1]):
            row_total = 0.0
            bad = False
            for c in range(fields.shape[2]):
                x = fields[f, r, c]
                bad |= not (x >= 0.0 and x == np.floor(x))
                row_total += x
            if bad or not row_total < _FLOAT32_ROW_TOTAL:
                return False
        return True

    @njit(cache=True, nogil=True)
    def row_pair_sums(fields, out, counts=False):
        """Folded row pair sums ``out`` (F, nx // 2 + 1) of the fields (F, ny, nx) (see module notes).

        Frames are independent (one row of ``out`` each).  Per lag: each
        row's sum along ``c`` in order (fused multiply-adds), the rows'
        sums added in row order.  ``counts``: the fields are particle counts;
        a frame that is exact in float32 (:func:`_exact_in_float32`) is summed
        in float32, twice the lanes a register, with the same (exact) sums.
        """
        nframes, ny, nx = fields.shape
        lags = out.shape[1]
        nblocks = (lags + _BLOCK - 1) // _BLOCK
        width = nx + nblocks * _BLOCK
        ext64 = (np.empty(width), np.empty(width))
        ext32 = (np.empty(width, np.float32), np.empty(width, np.float32))
        total = np.zeros(nblocks * _BLOCK)
        for f in range(nframes):
            if counts and _exact_in_float32(fields, f):
                _frame_sums(fields, f, ext32[0], ext32[1], total)
            else:
                _frame_sums(fields, f, ext64[0], ext64[1], total)
            for k in range(lags):
                out[f, k] = total[k] if (k == 0 or 2 * k == nx) else 2.0 * total[k]
else:  # pragma: no cover
    row_pair_sums = row_pair_sums_py
