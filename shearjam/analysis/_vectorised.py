"""Compiled inner loops of two estimators: the MSD's ring update and C(x)'s row pair sums.

Each is plain Python (the reference, ``*_py``) and a numba function whose
hot loop is written as LLVM vector IR through numba's ``intrinsic`` (numba
neither keeps these sums in registers nor vectorises them by itself).  One
file: numba's cache of a function is invalidated by edits of its own file
only, and the intrinsics are compiled into their callers.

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
rounding (tests/test_lean_recording.py).  Count fields that are exact in
float32 (non-negative integers, rows below 4096 particles) are summed in
float32 when their rows are long enough (80 cells) to repay the check:
twice the lanes, the same exact sums.
"""

import numpy as np

try:
    from llvmlite import ir
    from numba import njit, types
    from numba.extending import intrinsic, overload
except ImportError:  # pragma: no cover - numba is a dependency
    njit = None

__all__ = ["ring_update", "ring_update_py", "level_sums", "level_sums2", "row_pair_sums",
           "row_pair_sums_py"]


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


def level_sums2(buf, y1, y2, slot1, slot2, acc1, acc2):
    """:func:`level_sums` of two consecutive samples: ``y1`` into ``slot1``, then ``y2`` into ``slot2``."""
    level_sums(buf, y1, slot1, acc1)
    level_sums(buf, y2, slot2, acc2)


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
    acc_next = np.zeros(m)
    ahead = False          # this sample's level-0 sums were taken with the previous sample's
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
                # the sums against every slot, y into its slot; on level 0 two samples a pass
                # (the ring read once for both: the same numbers, the pass is memory-bound)
                sums = acc
                if level == 0 and ahead:
                    sums = acc_next
                    ahead = False
                elif level == 0 and b + 1 < nb:
                    level_sums2(buf, y, ys[b + 1], slot, (k + 1) % m, acc, acc_next)
                    ahead = True
                else:
                    level_sums(buf, y, slot, acc)
                for j in range(1, nvalid + 1):
                    origins[count] = k - j * stride
                    columns[count] = level * m + j
                    values[count] = sums[(c - j) % m] / n
                    count += 1
            else:
                for i in range(n):
                    buf[i, slot] = y[i]
            filled[level] += 1
            level += 1
            # strides beyond k never divide it again; never let them overflow
            stride = stride * m if stride <= k // m else k + 1
    return count


#: Lags summed per pass over a row (512 bits of accumulators per 8 or 16 lags).
_BLOCK = 32

#: Count fields whose rows hold fewer particles than this are summed in float32 (exactly).
_FLOAT32_ROW_TOTAL = 4096.0

#: ... if their rows are at least this many cells long: on shorter rows the exactness check
#: (:func:`_exact_in_float32`, ~1.2 ns a cell) costs more than the float32 lanes save (a frame
#: of 31 x 63 cells, N = 1024: 4.5 us in float64, 6.0 in float32; 45 x 89: equal; 89 x 177,
#: N = 8192: 183 vs 132 us; a loaded 2-core machine).  The sums are the same either way.
_FLOAT32_MIN_ROW = 80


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


    def _counted_loop(builder, n, name, starts):
        """Open an LLVM loop c = 0 .. n - 1 that carries the values ``starts`` (phis).

        Returns ``(c, phis, finish)``; ``finish(new)`` closes the loop with the
        carried values' next ones and returns their values after it (``starts``
        when n <= 0).
        """
        i64 = ir.IntType(64)
        entry = builder.block
        loop = builder.append_basic_block(name + ".loop")
        done = builder.append_basic_block(name + ".done")
        builder.cbranch(builder.icmp_signed(">", n, ir.Constant(i64, 0)), loop, done)
        builder.position_at_end(loop)
        c = builder.phi(i64)
        phis = [builder.phi(s.type) for s in starts]
        c.add_incoming(ir.Constant(i64, 0), entry)
        for phi, s in zip(phis, starts):
            phi.add_incoming(s, entry)

        def finish(new):
            cnext = builder.add(c, ir.Constant(i64, 1))
            body_end = builder.block
            c.add_incoming(cnext, body_end)
            for phi, v in zip(phis, new):
                phi.add_incoming(v, body_end)
            builder.cbranch(builder.icmp_signed("<", cnext, n), loop, done)
            builder.position_at_end(done)
            after = [builder.phi(s.type) for s in starts]      # (phis first in a block)
            for phi, s, v in zip(after, starts, new):
                phi.add_incoming(s, entry)
                phi.add_incoming(v, body_end)
            return after

        return c, phis, finish

    
    def _splat(builder, x, vt):
        """The vector of type ``vt`` with every lane ``x``."""
        i32 = ir.IntType(32)
        v = builder.insert_element(ir.Constant(vt, ir.Undefined), x, ir.Constant(i32, 0))
        return builder.shuffle_vector(v, v, ir.Constant(ir.VectorType(i32, vt.count), [0] * vt.count))

    _level_sums_loop = njit(cache=True, nogil=True)(level_sums)

    def _ring_pass16_of(count):
        """An intrinsic: :func:`level_sums` of ``count`` (1 or 2) consecutive samples of a 16-slot ring.

        ``f(buf, y1, slot1)`` or ``f(buf, y1, y2, slot1, slot2)``: one LLVM
        loop over the particles, each row of 16 slots read once into two
        8-wide registers, the 16 sums of each sample in registers; the
        second sample's differences are taken against the row with y1 in
        ``slot1`` (a lane select), as after :func:`level_sums` of y1; the
        samples are then stored into their slots, in order.  Returns the
        16 sums of y1 (then of y2) as a tuple.
        """
        def check(buf, ys, slots):
            return (isinstance(buf, types.Array) and buf.ndim == 2 and buf.layout == "C"
                    and buf.dtype == types.float64
                    and all(isinstance(y, types.Array) and y.ndim == 1 and y.dtype == types.float64
                            for y in ys)
                    and all(isinstance(q, types.Integer) for q in slots))

        result = types.UniTuple(types.float64, 16 * count)
        if count == 1:
            def typer(typingctx, buf, y1, slot1):
                return (result(buf, y1, slot1), codegen) if check(buf, (y1,), (slot1,)) else None
        else:
            def typer(typingctx, buf, y1, y2, slot1, slot2):
                return ((result(buf, y1, y2, slot1, slot2), codegen)
                        if check(buf, (y1, y2), (slot1, slot2)) else None)

        def codegen(context, builder, signature, args):
            dbl = ir.DoubleType()
            i64 = ir.IntType(64)
            i32 = ir.IntType(32)
            v8 = ir.VectorType(dbl, 8)
            vi = ir.VectorType(i64, 8)
            barr = context.make_array(signature.args[0])(context, builder, value=args[0])
            ys = [context.make_array(signature.args[1 + q])(context, builder, value=args[1 + q])
                  for q in range(count)]
            slots = [context.cast(builder, args[1 + count + q], signature.args[1 + count + q],
                                  types.int64) for q in range(count)]
            n = builder.extract_value(barr.shape, 0)
            bdat = barr.data
            # lanes of the row (its two halves) that hold slot1
            firsts = [builder.icmp_signed("==", ir.Constant(vi, list(range(8 * h, 8 * h + 8))),
                                          _splat(builder, slots[0], vi)) for h in range(2)]
            zero = ir.Constant(v8, [0.0] * 8)
            i, acc, finish = _counted_loop(builder, n, "ring", [zero] * (2 * count))
            values = []
            for yarr in ys:
                stride = builder.extract_value(yarr.strides, 0)      # bytes (y may be a strided view)
                base = builder.bitcast(yarr.data, ir.IntType(8).as_pointer())
                values.append(builder.load(builder.bitcast(builder.gep(base, [builder.mul(i, stride)]),
                                                           dbl.as_pointer())))
            splats = [_splat(builder, x, v8) for x in values]
            row = builder.mul(i, ir.Constant(i64, 16))
            new = [None] * (2 * count)
            for h in range(2):
                ptr = builder.gep(bdat, [builder.add(row, ir.Constant(i64, 8 * h))], inbounds=True)
                r = builder.load(builder.bitcast(ptr, v8.as_pointer()), align=8)
                for q in range(count):
                    d = builder.fsub(r, splats[q])
                    new[2 * q + h] = builder.fadd(acc[2 * q + h], builder.fmul(d, d))
                    r = builder.select(firsts[h], splats[0], r)      # (y1 in its slot, for y2)
            for x, slot in zip(values, slots):     # the samples into their slots, in order
                builder.store(x, builder.gep(bdat, [builder.add(row, slot)], inbounds=True))
            out = context.get_constant_undef(result)
            for q, total in enumerate(finish(new)):
                for lane in range(8):
                    out = builder.insert_value(
                        out, builder.extract_element(total, ir.Constant(i32, lane)), 8 * q + lane)
            return out

        typer.__name__ = f"_ring_pass16x{count}"
        return intrinsic(typer)

    _ring_pass16 = _ring_pass16_of(1)
    _ring_pass16x2 = _ring_pass16_of(2)

    @overload(level_sums2, jit_options={"cache": True, "nogil": True})
    def _level_sums2_numba(buf, y1, y2, slot1, slot2, acc1, acc2):
        if not (isinstance(buf, types.Array) and buf.layout == "C"):
            def generic(buf, y1, y2, slot1, slot2, acc1, acc2):
                _level_sums_loop(buf, y1, slot1, acc1)
                _level_sums_loop(buf, y2, slot2, acc2)
            return generic

        def impl(buf, y1, y2, slot1, slot2, acc1, acc2):
            if buf.shape[1] != 16:
                _level_sums_loop(buf, y1, slot1, acc1)
                _level_sums_loop(buf, y2, slot2, acc2)
                return
            sums = _ring_pass16x2(buf, y1, y2, slot1, slot2)
            for s in range(16):
                acc1[s] = sums[s]
                acc2[s] = sums[16 + s]
        return impl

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
            c, acc, finish = _counted_loop(builder, n, "lags", [zero] * (2 * nvec))
            base = builder.add(c, k0_)
            new = []
            for q, dat in enumerate(data):
                xv = _splat(builder, builder.load(builder.gep(dat, [c], inbounds=True)), vt)
                for w in range(nvec):
                    ptr = builder.gep(dat, [builder.add(base, ir.Constant(i64, lanes * w))], inbounds=True)
                    y = builder.load(builder.bitcast(ptr, vt.as_pointer()), align=4)
                    new.append(builder.call(fma, [xv, y, acc[q * nvec + w]]))
            sums = finish(new)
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
        a frame that is exact in float32 (:func:`_exact_in_float32`) and has rows of
        at least ``_FLOAT32_MIN_ROW`` cells is summed in float32, twice the lanes a
        register, with the same (exact) sums.
        """
        nframes, ny, nx = fields.shape
        lags = out.shape[1]
        nblocks = (lags + _BLOCK - 1) // _BLOCK
        width = nx + nblocks * _BLOCK
        ext64 = (np.empty(width), np.empty(width))
        ext32 = (np.empty(width, np.float32), np.empty(width, np.float32))
        total = np.zeros(nblocks * _BLOCK)
        for f in range(nframes):
            if counts and nx >= _FLOAT32_MIN_ROW and _exact_in_float32(fields, f):
                _frame_sums(fields, f, ext32[0], ext32[1], total)
            else:
                _frame_sums(fields, f, ext64[0], ext64[1], total)
            for k in range(lags):
                out[f, k] = total[k] if (k == 0 or 2 * k == nx) else 2.0 * total[k]
    ring_update = njit(cache=True, nogil=True)(ring_update_py)
else:  # pragma: no cover
    ring_update = ring_update_py
    row_pair_sums = row_pair_sums_py
