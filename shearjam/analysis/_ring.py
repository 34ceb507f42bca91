"""The MSD's multiple-level ring buffers: the update of :class:`~shearjam.analysis.msd.TransverseMSD`.

:func:`ring_update_py` is plain Python (the reference); :func:`ring_update`
is its compiled form, in which the inner pass :func:`level_sums` becomes
:func:`_level_sums_numba`: for rings of 16 slots (the default
``lags_per_level``) one LLVM loop over the particles (:func:`_ring_pass16`)
with the 16 sums held in two 8-wide vector registers and the new sample
written into its slot in the same pass.  Per slot the sum is over the
particles in order with the same operations (d = ring - y, sum += d * d),
so the numbers are those of the Python loop bit for bit; the generic loop
kept the sums in memory and ran ~2x slower (a store-to-load chain per
particle).  (Everything compiled lives in this one file: numba's cache of a
function is invalidated by edits of its own file only.)
"""

import numpy as np

try:
    from llvmlite import ir
    from numba import njit, types
    from numba.extending import intrinsic, overload
except ImportError:  # pragma: no cover - numba is a dependency
    njit = None

__all__ = ["ring_update", "ring_update_py", "level_sums"]


def level_sums(buf, y, slot, acc):
    """``acc[s] = sum_i (buf[i, s] - y[i])**2`` over the particles in order, for every slot s; then ``buf[:, slot] = y``.

    ``buf`` (N, m) is one ring level (particle-major), ``y`` (N,) the new
    sample, ``acc`` (m,) receives the sums.
    """
    m = buf.shape[1]
    acc[:] = 0.0
    for i in range(buf.shape[0]):
        yi = y[i]
        for s in range(m):
            d = buf[i, s] - yi
            acc[s] += d * d
    for i in range(buf.shape[0]):
        buf[i, slot] = y[i]


def ring_update_py(buffers, filled, k0, ys, m, origins, columns, values):
    """Feed samples ``k0, k0+1, ...`` (rows of ``ys``) into the multiple-level ring buffers.

    ``buffers[level]`` is (N, m): particle-major, so that the squared
    displacements against all ``m`` slots of a level are summed in one pass
    over the particles (``m`` independent sums, each in particle order;
    :func:`level_sums`, which also writes the sample into its slot).  For
    every sample and every level whose stride divides its index, the mean
    squared displacements against the up to ``m - 1`` earlier positions of
    that level are written to ``values`` with their origin index and flat lag
    column ``level * m + j``; the sample then enters the level's ring.
    Returns the number of entries written.
    """
    count = 0
    n_levels = buffers.shape[0]
    nb, n = ys.shape
    acc = np.zeros(m)
    for b in range(nb):
        k = k0 + b
        y = ys[b]
        level, stride = 0, 1
        while level < n_levels and (k == 0 or (stride <= k and k % stride == 0)):
            c = k // stride if k else 0
            buf = buffers[level]
            nvalid = min(filled[level], m - 1)
            slot = c % m
            if nvalid:
                level_sums(buf, y, slot, acc)     # the sums against every slot; y into its slot
                for j in range(1, nvalid + 1):
                    origins[count] = k - j * stride
                    columns[count] = level * m + j
                    values[count] = acc[(c - j) % m] / n
                    count += 1
            else:
                for i in range(n):
                    buf[i, slot] = y[i]
            filled[level] += 1
            level += 1
            # strides beyond k never divide it again; never let them overflow
            stride = stride * m if stride <= k // m else k + 1
    return count


if njit is not None:
    _level_sums_loop = njit(cache=True, nogil=True)(level_sums)

    @intrinsic
    def _ring_pass16(typingctx, buf, y, slot):
        """:func:`level_sums` of a 16-slot ring as one LLVM loop: returns the 16 sums as a tuple."""
        if not (isinstance(buf, types.Array) and buf.ndim == 2 and buf.layout == "C"
                and buf.dtype == types.float64 and isinstance(y, types.Array) and y.ndim == 1
                and y.dtype == types.float64 and isinstance(slot, types.Integer)):
            return None
        result = types.UniTuple(types.float64, 16)

        def codegen(context, builder, signature, args):
            dbl = ir.DoubleType()
            i64 = ir.IntType(64)
            i32 = ir.IntType(32)
            v8 = ir.VectorType(dbl, 8)
            barr = context.make_array(signature.args[0])(context, builder, value=args[0])
            yarr = context.make_array(signature.args[1])(context, builder, value=args[1])
            slot_ = context.cast(builder, args[2], signature.args[2], types.int64)
            n = builder.extract_value(barr.shape, 0)
            ystride = builder.extract_value(yarr.strides, 0)      # bytes (y may be a strided view)
            bdat = barr.data
            ydat = builder.bitcast(yarr.data, ir.IntType(8).as_pointer())
            zero = ir.Constant(v8, [0.0] * 8)
            entry = builder.block
            loop = builder.append_basic_block("ring.loop")
            done = builder.append_basic_block("ring.done")
            builder.cbranch(builder.icmp_signed(">", n, ir.Constant(i64, 0)), loop, done)
            builder.position_at_end(loop)
            i = builder.phi(i64)
            acc = [builder.phi(v8) for _ in range(2)]
            i.add_incoming(ir.Constant(i64, 0), entry)
            for a in acc:
                a.add_incoming(zero, entry)
            yi = builder.load(builder.bitcast(builder.gep(ydat, [builder.mul(i, ystride)]),
                                              dbl.as_pointer()))
            yv = builder.insert_element(ir.Constant(v8, ir.Undefined), yi, ir.Constant(i32, 0))
            yv = builder.shuffle_vector(yv, yv, ir.Constant(ir.VectorType(i32, 8), [0] * 8))
            row = builder.mul(i, ir.Constant(i64, 16))
            new = []
            for q, a in enumerate(acc):
                ptr = builder.gep(bdat, [builder.add(row, ir.Constant(i64, 8 * q))], inbounds=True)
                d = builder.fsub(builder.load(builder.bitcast(ptr, v8.as_pointer()), align=8), yv)
                new.append(builder.fadd(a, builder.fmul(d, d)))
            # the new sample into its slot, after the row was read
            builder.store(yi, builder.gep(bdat, [builder.add(row, slot_)], inbounds=True))
            inext = builder.add(i, ir.Constant(i64, 1))
            i.add_incoming(inext, loop)
            for a, b in zip(acc, new):
                a.add_incoming(b, loop)
            builder.cbranch(builder.icmp_signed("<", inext, n), loop, done)
            builder.position_at_end(done)
            totals = [builder.phi(v8) for _ in range(2)]       # (phis first in a block)
            out = context.get_constant_undef(result)
            for q, total in enumerate(totals):
                total.add_incoming(zero, entry)
                total.add_incoming(new[q], loop)
                for lane in range(8):
                    out = builder.insert_value(
                        out, builder.extract_element(total, ir.Constant(i32, lane)), 8 * q + lane)
            return out

        return result(buf, y, slot), codegen

    @overload(level_sums, jit_options={"cache": True, "nogil": True})
    def _level_sums_numba(buf, y, slot, acc):
        if not (isinstance(buf, types.Array) and buf.layout == "C"):
            return lambda buf, y, slot, acc: _level_sums_loop(buf, y, slot, acc)

        def impl(buf, y, slot, acc):
            if buf.shape[1] != 16:
                _level_sums_loop(buf, y, slot, acc)
                return
            sums = _ring_pass16(buf, y, slot)
            for s in range(16):
                acc[s] = sums[s]
        return impl

    ring_update = njit(cache=True, nogil=True)(ring_update_py)
else:  # pragma: no cover
    ring_update = ring_update_py
