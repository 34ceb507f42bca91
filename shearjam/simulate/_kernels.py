"""Compiled (numba) kernels of the soft-disk simulator.

Geometry
--------
Positions are Cartesian ``(x, y)``; the lattice is spanned by a = (Lx, 0) and
b = (xy, Ly).  A pair entry ``(i, j, code, sr)`` (uint32 rows, a uint16
image code, the radius sum R_i + R_j as float64) stands for the separation

    d_ij = r_i - r_j + s_code ,   s = na Lx e_x + nb b ,   b = (xy, Ly),

where the image (na, nb) is coded by :func:`image_code` and the shifts
s of every code are a small table (:func:`image_shifts`) made again for
the current tilt before each force evaluation, so the stored image stays
valid while the tilt xy changes (the affine shear of the cell) as long as
positions are not re-wrapped: the driver wraps only when it rebuilds the
list.  18 bytes per pair (32 with the shift as two float64 per pair), one
2-wide load of the shift instead of two loads, a product and two sums.
``sr`` is stored, not gathered from the radii: the gather cost ~1 ns per
disk at N = 8192.  The compiled driver sorts particles by cell at every
build, so pairs come ordered by i (within a band, below) and partners j
are close in memory.

Pair order and threads
----------------------
The list is built band by band: the cell rows are cut into
:func:`band_count` bands, and the pairs of the even bands come first, then
those of the odd bands (``band_pairs``: where each band's pairs start, in
that order).  A pair of band b touches only disks of band b and of the
first row of band b + 1 (the half stencil reaches one row up), so the even
bands' pairs never share a disk with each other, nor do the odd ones: two
threads can scatter forces of different even bands (then of different odd
bands) with no conflict, and every disk still receives its pair forces in
list order.  The forces, and the virial (summed per band, then over bands
in order), are therefore the same bits for any number of threads.  The
one-sweep step on threads (:func:`fused_step_threads`) needs no second
region: each thread sweeps a run of bands, even ones first, and an odd
band waits only for the two even bands beside it (:func:`_sweep_run`);
and the steps between two samples or list builds need no region each
(:func:`fused_steps_threads`: the threads meet between steps by flags).
The list search runs on the threads too (:func:`build_pairs_cells_threads`),
the same list.

Status codes returned by :func:`run_steps` are the ``STATUS_*`` constants.

Sampling inside the loop
------------------------
:func:`run_steps` can record, at steps chosen by recorders (``rec_*``
arrays: kind, interval, next due step), the virial of the pair pass of that
step (raw sums, not divided by the area) and the non-affine displacement (in
original particle order) into batch buffers; the caller drains them when the
call returns (STATUS_RECORDS when a buffer is full).
"""

import math

import numba
import numpy as np
from llvmlite import ir
from numba import njit, prange, types
from numba.extending import intrinsic, overload

STATUS_OK = 0
STATUS_OVERFLOW = 1       # pair arrays too small: grow them and call again
STATUS_NONFINITE = 2      # NaN or inf in forces/positions
STATUS_RUNAWAY = 3        # a disk jumped more than the largest diameter in one step
STATUS_CHECK = 4          # Gershgorin bound says dt may be unstable: verify in Python
STATUS_RECORDS = 5        # a record buffer is full: drain it and call again
STATUS_BAD_POSITION = 6   # a position is NaN/inf at a list build (worst = its row)

# indices into the float and int state arrays of run_steps
XY, STRAIN, STRAIN_REF = 0, 1, 2
NPAIRS, NEED_REBUILD, NREBUILDS, NEEDED, CHECK_SKIP, FORCES_VALID = 0, 1, 2, 3, 4, 5
NBANDS, IMAGE_KA, IMAGE_KB, NROWS = 6, 7, 8, 9
# which of the two buffers of pos, base, radii, perm holds the state (a list build writes the
# other one and flips it); states saved before it have none: 0
PARITY = 10
ISTATE_SIZE = 11

# most bands of rows of a pair list (see "Pair order and threads")
MAX_BANDS = 16
# disks per batch of rows of the one-sweep step (its rows' state stays in L2 cache)
SWEEP_BATCH = 2048
# most image codes of a pair list (uint16 codes; a cell list uses 9)
MAX_CODES = 4096
#: Most steps one parallel region takes (:func:`fused_steps_threads`; its scratch per step).
STEPS_PER_REGION = 256
#: Runs of bands per thread in a region of several steps (at most MAX_BANDS / 2 runs): a
#: thread that is done with its own runs takes those of a slower thread nobody has taken.
#: One: four per thread cost ~3 % at N = 8192 (20 steps in one region, 3.67-3.69 against
#: 3.53-3.60 ns per disk, more handovers and shorter sweeps) and did not help beside a CPU hog
#: on one core (a thread stopped mid-run holds the others up, whatever the runs).
RUNS_PER_THREAD = 1
#: Most runs of a step (two bands each at least).
MAX_RUNS = MAX_BANDS // 2
#: int64 slots between two runs' flags: each on a 128-byte line of its own (two threads that
#: claim and publish their own runs' flags in one line would pass it back and forth).
FLAG_STRIDE = 16
# pairs ahead of the one-sweep step's pair loop that its records are prefetched (64 and 256
# cost the same at N = 1e6, 1024 a little more; with _prefetch_state 128 and 256 took ~0.3 ns
# per disk more off than 64 at 1e6, and made no difference at 65536)
PREFETCH_PAIRS = np.uint64(64)
PREFETCH_PAIRS_FAR = np.uint64(256)
# from this many disks the one-sweep step also prefetches the state of the disks it is about
# to reach (_prefetch_state), and a list build's search and Gershgorin bound prefetch theirs
# (_prefetch_search, _prefetch_bound); below, the state is in cache and the prefetches only cost
SWEEP_PREFETCH_MIN_DISKS = 262144
# disks after a pair's partner j whose position and force _prefetch_state fetches
PREFETCH_DISKS = np.uint64(64)
# the list search's prefetch distances (_prefetch_search)
SEARCH_PREFETCH_DISKS = np.uint64(64)
SEARCH_PREFETCH_PAIRS = np.uint64(256)

# recorder kinds of run_steps (and of _samplers: the whole-configuration ones)
REC_STRESS, REC_DISPLACEMENT, REC_VGRID, REC_MOBILE = 0, 1, 2, 3
# columns of the stress record buffer
REC_STRAIN, REC_TXX, REC_TYY, REC_TXY = 0, 1, 2, 3
# columns of a velocity-grid recorder's geometry (frames' ``geom``): nx, ny, cell sizes, and
# whether the loop keeps the grid's row pair sums (1.0) instead of the grid (0.0)
GEOM_NX, GEOM_NY, GEOM_HX, GEOM_HY, GEOM_PAIR_SUMS = 0, 1, 2, 3, 4


@njit(cache=True, error_model="numpy")
def reduce_tilt(xy, L):
    """Lattice-equivalent tilt in [-L/2, L/2) (L: the length Lx of row a)."""
    xy -= L * math.floor(xy / L + 0.5)
    if xy >= 0.5 * L:
        xy -= L
    elif xy < -0.5 * L:
        xy += L
    return xy


@njit(cache=True, error_model="numpy")
def wrap_positions(pos, Lx, Ly, xy):
    """Wrap Cartesian positions (N, 2) in place into the cell a=(Lx,0), b=(xy,Ly).

    A C-contiguous array goes through :func:`_wrap_flat` (the same bits,
    its divisions 4-wide: 7.5 -> ~4 ms at N = 1e6, paid at every return of
    the driver's compiled loop to ``atoms``).
    """
    if pos.flags.c_contiguous:
        _wrap_flat(np.ascontiguousarray(pos).reshape(-1), Lx, Ly, xy)
        return
    for i in range(pos.shape[0]):
        pos[i, 0], pos[i, 1] = _wrapped(pos[i, 0], pos[i, 1], Lx, Ly, xy)


@njit(cache=True, error_model="numpy", inline="always")
def _wrapped(x, y, Lx, Ly, xy):
    """(x, y) wrapped into the cell a=(Lx,0), b=(xy,Ly); branch-free (selects)."""
    ny = math.floor(y / Ly)
    y = y - ny * Ly
    x = x - ny * xy
    over = y >= Ly          # rounding of a tiny negative y
    y = y - Ly if over else y
    x = x - xy if over else x
    nx = math.floor((x - y / Ly * xy) / Lx)
    return x - nx * Lx, y


@njit(cache=True, error_model="numpy")
def _wrap_flat(pos, Lx, Ly, xy):
    """:func:`wrap_positions` of a flat (2N,) view, unsigned indices: its divisions vectorise
    (10.4 ns per disk at N = 1e6 as the (N, 2) loop)."""
    one = np.uint64(1)
    for i in range(np.uint64(pos.shape[0] // 2)):
        ix = np.uint64(2) * i
        pos[ix], pos[ix + one] = _wrapped(pos[ix], pos[ix + one], Lx, Ly, xy)


@njit(cache=True, error_model="numpy")
def _wrap_flat_moved(pos, Lx, Ly, xy):
    """:func:`_wrap_flat` that stores only the rows the wrap changes (the same bits).

    At a list build most disks are still in the cell: its lines stay
    clean, so the pass is a read at large N (N = 1e6: 4.5 -> 2.8 ns per
    disk from memory; in cache 2.0 -> 2.8 at N = 8192, where it is not
    used).  A zero x is always stored: the wrap can turn x = -0.0 into
    +0.0 (x - 0 xy with xy < 0), which compares equal; y - ny Ly keeps the
    sign of a zero y (ny = 0 then, an integer).
    """
    one = np.uint64(1)
    for i in range(np.uint64(pos.shape[0] // 2)):
        ix = np.uint64(2) * i
        x = pos[ix]
        y = pos[ix + one]
        wx, wy = _wrapped(x, y, Lx, Ly, xy)
        if wx != x or wy != y or x == 0.0:
            pos[ix] = wx
            pos[ix + one] = wy


def cell_grid(Lx, Ly, xy, rcut):
    """Number of cell columns and rows (fractional coordinates) for cut-off rcut.

    A point within rcut of another differs by at most rcut/Ly in fractional y
    and rcut (1 + |xy|/Ly) / Lx in fractional x, so cells that wide guarantee
    that every neighbour lies in the 3 x 3 block.  Fewer than 3 cells in a
    direction means the box is too small for a cell list (brute force).
    """
    ncy = int(math.floor(Ly / rcut))
    ncx = int(math.floor(Lx / (rcut * (1.0 + abs(xy) / Ly))))
    return max(ncx, 1), max(ncy, 1)


_cell_grid_jit = njit(cache=True, error_model="numpy")(cell_grid)


@njit(cache=True, error_model="numpy")
def cell_sort(pos, Lx, Ly, xy, ncx, ncy, key, order, cell_start):
    """Counting sort of particles by cell; ties ordered by ``key`` (unique ints).

    Fills ``order`` (N,) and ``cell_start`` (ncx*ncy + 1,).  The result
    depends only on the cells and the keys, not on the input order, so a
    rebuilt list is the same whatever the history.
    """
    n = pos.shape[0]
    ncell = ncx * ncy
    cell = np.empty(n, np.int64)
    _cells_flat(np.ascontiguousarray(pos).reshape(-1), Lx, Ly, xy, ncx, ncy, cell)
    for c in range(ncell + 1):
        cell_start[c] = 0
    for i in range(n):
        cell_start[cell[i] + 1] += 1
    for c in range(ncell):
        cell_start[c + 1] += cell_start[c]
    fill = cell_start[:ncell].copy()
    for i in range(n):
        c = cell[i]
        order[fill[c]] = i
        fill[c] += 1
    # insertion sort by key inside each cell (a handful of disks per cell)
    for c in range(ncell):
        for a in range(cell_start[c] + 1, cell_start[c + 1]):
            v = order[a]
            kv = key[v]
            b = a - 1
            while b >= cell_start[c] and key[order[b]] > kv:
                order[b + 1] = order[b]
                b -= 1
            order[b + 1] = v



@njit(cache=True, error_model="numpy")
def _cells_flat(pos, Lx, Ly, xy, ncx, ncy, cell):
    """Cell of each disk (flat (2N,) positions; a loop of its own, unsigned indices, so that
    its divisions vectorise: 19.3 -> 13 ns per disk for the whole sort at N = 1e6)."""
    one = np.uint64(1)
    for i in range(np.uint64(cell.shape[0])):
        ix = np.uint64(2) * i
        sy = pos[ix + one] / Ly
        sx = (pos[ix] - sy * xy) / Lx
        cy = np.int64(math.floor(sy * ncy))
        cx = np.int64(math.floor(sx * ncx))
        cy = min(max(cy, 0), ncy - 1)
        cx = min(max(cx, 0), ncx - 1)
        cell[i] = cy * ncx + cx


@njit(cache=True, error_model="numpy")
def band_count(ncy):
    """Bands of cell rows of a list with ``ncy`` rows: 1, or a power of two <= MAX_BANDS.

    At least two rows per band.  A function of the grid alone (not of the
    number of threads), so the pair order, and with it every force, is the
    same whatever the threads.
    """
    nbands = 1
    while nbands < MAX_BANDS and 4 * nbands <= ncy:
        nbands *= 2
    return nbands


@njit(cache=True, error_model="numpy", inline="always")
def _band_of(s, nbands):
    """The band whose pairs come s-th in the list: even bands first, then odd."""
    half = nbands // 2
    if nbands == 1:
        return 0
    return 2 * s if s < half else 2 * (s - half) + 1


@njit(cache=True, error_model="numpy", inline="always")
def _scan(p, cap, a, xi, yi, ri, b0, b1, code, Lx_shift, Ly_shift, pos, radii, skin,
          pi, pj, pcode, psr):
    """Append the pairs (a, b), b0 <= b < b1, closer than R_a + R_b + skin.

    Branch-free: every candidate is written at the next free slot, which
    advances only for a pair (about one candidate in four is one, so a
    branch would mispredict often); past the capacity the writes go to the
    last slot, and the caller grows the arrays and builds again.  So a
    list that fills the arrays exactly may have had its last pair
    overwritten by a later candidate: a list is whole only when its count
    is below ``cap``.  Needs
    cap >= 1.
    """
    x0 = xi + Lx_shift
    y0 = yi + Ly_shift
    last = cap - 1
    for b in range(b0, b1):
        dx = x0 - pos[b, 0]
        dy = y0 - pos[b, 1]
        sr = ri + radii[b]
        cut = sr + skin
        q = min(p, last)
        pi[q] = a
        pj[q] = b
        pcode[q] = code
        psr[q] = sr
        p += dx * dx + dy * dy < cut * cut
    return p


@njit(cache=True, error_model="numpy", inline="always")
def _prefetch_search(pos, radii, pi, pj, pcode, psr, b, p):
    """Prefetch, for the list search, the row above SEARCH_PREFETCH_DISKS disks after its disk
    b and the pair slots SEARCH_PREFETCH_PAIRS after slot p (for a write)."""
    ahead = np.uint64(b) + SEARCH_PREFETCH_DISKS
    _prefetch(pos, np.uint64(2) * ahead)
    _prefetch(radii, ahead)
    q = np.uint64(p) + SEARCH_PREFETCH_PAIRS
    _prefetch_write(pi, q)
    _prefetch_write(pj, q)
    _prefetch_write(pcode, q)
    _prefetch_write(psr, q)


@njit(cache=True, error_model="numpy", inline="always")
def _search_bands(pos, radii, cell_start, ncx, ncy, Lx, Ly, xy, skin, pi, pj, pcode, psr,
                  band_pairs, rows, nbands, s0, s1, p, cap):
    """The pairs of the bands at list positions s0..s1-1 (:func:`build_pairs_cells`), written
    from slot p on and below slot ``cap``; returns the slot after the last pair (past
    ``cap``: the pairs did not fit, and nothing was written at or past ``cap``)."""
    keep_rows = rows.shape[0] >= ncy
    far = pos.shape[0] >= SWEEP_PREFETCH_MIN_DISKS      # below, the prefetches only cost
    own = image_code(0, 0, 1, 1)
    for s in range(s0, s1):
        band_pairs[s] = p
        band = _band_of(s, nbands)
        for cy in range(band * ncy // nbands, (band + 1) * ncy // nbands):
            if keep_rows:
                rows[cy, 0] = p
                rows[cy, 2] = cell_start[cy * ncx]
                rows[cy, 3] = cell_start[(cy + 1) * ncx]
            up = cy + 1
            nb = 0
            if up >= ncy:
                up -= ncy
                nb = -1
            sx_up = nb * xy
            sy_up = nb * Ly
            for cx in range(ncx):
                c = cy * ncx + cx
                cu = up * ncx + cx
                interior = 0 < cx < ncx - 1
                for a in range(cell_start[c], cell_start[c + 1]):
                    if far:
                        _prefetch_search(pos, radii, pi, pj, pcode, psr, cell_start[cu + 1], p)
                    xi = pos[a, 0]
                    yi = pos[a, 1]
                    ri = radii[a]
                    if interior:
                        # own cell (later rows) and (+1,0); then (-1..+1, +1)
                        p = _scan(p, cap, a, xi, yi, ri, a + 1, cell_start[c + 2], own,
                                  0.0, 0.0, pos, radii, skin, pi, pj, pcode, psr)
                        p = _scan(p, cap, a, xi, yi, ri, cell_start[cu - 1], cell_start[cu + 2],
                                  image_code(0, nb, 1, 1), sx_up, sy_up, pos, radii, skin,
                                  pi, pj, pcode, psr)
                        continue
                    p = _scan(p, cap, a, xi, yi, ri, a + 1, cell_start[c + 1], own,
                              0.0, 0.0, pos, radii, skin, pi, pj, pcode, psr)
                    for st in range(4):
                        nx = cx + (1, -1, 0, 1)[st]
                        dy_up = st > 0
                        na = 0
                        if nx >= ncx:
                            nx -= ncx
                            na = -1
                        elif nx < 0:
                            nx += ncx
                            na = 1
                        c2 = (up if dy_up else cy) * ncx + nx
                        bb = nb if dy_up else 0
                        p = _scan(p, cap, a, xi, yi, ri, cell_start[c2], cell_start[c2 + 1],
                                  image_code(na, bb, 1, 1), na * Lx + bb * xy, bb * Ly, pos,
                                  radii, skin, pi, pj, pcode, psr)
            if keep_rows:
                rows[cy, 1] = p
    return p


@njit(cache=True, error_model="numpy")
def build_pairs_cells(pos, radii, cell_start, ncx, ncy, Lx, Ly, xy, skin, pi, pj, pcode, psr,
                      band_pairs, rows):
    """Half list of pairs closer than R_i + R_j + skin, cell-list search.

    Rows of ``pos`` must be sorted by cell (``cell_start`` from
    :func:`cell_sort`); needs ncx >= 3 and ncy >= 3.  The half stencil is the
    cell itself and (+1,0), (-1,+1), (0,+1), (+1,+1); away from the x edges
    the cells of a stencil row are contiguous in memory and are scanned as
    one range (fewer, longer loops).  Rows are visited band by band, even
    bands first (:func:`band_count`); ``band_pairs`` (MAX_BANDS + 1,) gets
    the first pair of each band in list order, then the total (repeated to
    its end).  Within a band pairs come ordered by i.  Images are coded with
    ka = kb = 1 (:func:`image_code`).  If ``rows`` (R, 4) has a row for
    every cell row (R >= ncy), row cy gets (first pair, end of its pairs,
    first disk, end of its disks) (for :func:`fused_step`).  Returns (number
    of pairs found, number of bands, ka, kb); the list is whole only when
    the first is below the capacity (:func:`_scan`: at or past it the
    caller must grow the arrays and search again).
    """
    nbands = band_count(ncy)
    p = _search_bands(pos, radii, cell_start, ncx, ncy, Lx, Ly, xy, skin, pi, pj, pcode, psr,
                      band_pairs, rows, nbands, 0, nbands, 0, pj.shape[0])
    for s in range(nbands, band_pairs.shape[0]):
        band_pairs[s] = p
    return p, nbands, 1, 1


@njit(cache=True, parallel=True, error_model="numpy")
def _search_parts(pos, radii, cell_start, ncx, ncy, Lx, Ly, xy, skin, pi, pj, pcode, psr,
                  band_pairs, rows, nbands, parts, ends):
    """Part t of the list (list positions parts[t]..parts[t+1]-1) searched by thread t into
    its share of the pair arrays, slots t cap / T up to (t + 1) cap / T; ``ends[t]``: the
    slot after its last pair."""
    nparts = parts.shape[0] - 1
    cap = pj.shape[0]
    for t in prange(nparts):
        ends[t] = _search_bands(pos, radii, cell_start, ncx, ncy, Lx, Ly, xy, skin, pi, pj,
                                pcode, psr, band_pairs, rows, nbands, parts[t], parts[t + 1],
                                t * cap // nparts, (t + 1) * cap // nparts)


@njit(cache=True, error_model="numpy")
def build_pairs_cells_threads(pos, radii, cell_start, ncx, ncy, Lx, Ly, xy, skin, pi, pj,
                              pcode, psr, band_pairs, rows, nthreads):
    """:func:`build_pairs_cells` on ``nthreads`` of numba's threads: the same list, bit for bit.

    Thread t searches a part of the list (a run of list positions, the
    bands in list order) into its own share of the pair arrays
    (:func:`_search_parts`); then each part moves down to follow the one
    before it (one copy of the pairs past the first part: ~2 ns per disk
    at N = 8192, against ~15 of search the thread takes off) and its pair
    offsets in ``band_pairs`` and ``rows`` with it.  A part that did not
    fit its share (the arrays have less room to spare than its pairs
    need) makes the whole search run again on one thread, which grows
    the arrays if it must.
    """
    nbands = band_count(ncy)
    nparts = min(nthreads, nbands)
    if nparts < 2:
        return build_pairs_cells(pos, radii, cell_start, ncx, ncy, Lx, Ly, xy, skin, pi, pj,
                                 pcode, psr, band_pairs, rows)
    parts = np.empty(nparts + 1, np.int64)
    for t in range(nparts + 1):
        parts[t] = t * nbands // nparts
    ends = np.empty(nparts, np.int64)
    _search_parts(pos, radii, cell_start, ncx, ncy, Lx, Ly, xy, skin, pi, pj, pcode, psr,
                  band_pairs, rows, nbands, parts, ends)
    cap = pj.shape[0]
    for t in range(nparts):
        if ends[t] >= (t + 1) * cap // nparts:       # (at the end: its last pair may be lost)
            return build_pairs_cells(pos, radii, cell_start, ncx, ncy, Lx, Ly, xy, skin, pi,
                                     pj, pcode, psr, band_pairs, rows)
    keep_rows = rows.shape[0] >= ncy
    p = ends[0]
    for t in range(1, nparts):
        start = t * cap // nparts
        gap = start - p
        for q in range(start, ends[t]):         # down: a slot is read before it is written
            pi[q - gap] = pi[q]
            pj[q - gap] = pj[q]
            pcode[q - gap] = pcode[q]
            psr[q - gap] = psr[q]
        for s in range(parts[t], parts[t + 1]):
            band_pairs[s] -= gap
            if keep_rows:
                band = _band_of(s, nbands)
                for cy in range(band * ncy // nbands, (band + 1) * ncy // nbands):
                    rows[cy, 0] -= gap
                    rows[cy, 1] -= gap
        p += ends[t] - start
    for s in range(nbands, band_pairs.shape[0]):
        band_pairs[s] = p
    return p, nbands, 1, 1


@njit(cache=True, error_model="numpy")
def brute_image_range(radii, Lx, Ly, skin):
    """Image ranges (ka, kb) that the brute-force search must scan."""
    rmax = 0.0
    for i in range(radii.shape[0]):
        rmax = max(rmax, radii[i])
    rcut = 2.0 * rmax + skin
    kb = int(math.ceil(rcut / Ly)) + 1
    ka = int(math.ceil(rcut / Lx)) + (kb + 1) // 2 + 2
    return ka, kb


@njit(cache=True, error_model="numpy")
def build_pairs_brute(pos, radii, Lx, Ly, xy, skin, pi, pj, pcode, psr, band_pairs):
    """Half list by brute force over all pairs and all relevant images.

    For boxes too small for a cell list (L below about three cut-offs); it
    also finds a pair's contacts through several images and a disk's contact
    with its own image.  ``xy`` must be reduced to [-Lx/2, Lx/2).  One band;
    images coded with the ranges ka, kb of :func:`brute_image_range`.
    Returns (number of pairs, 1, ka, kb) (see :func:`build_pairs_cells`).
    """
    n = pos.shape[0]
    cap = pj.shape[0]
    ka, kb = brute_image_range(radii, Lx, Ly, skin)
    if (2 * ka + 1) * (2 * kb + 1) > MAX_CODES:
        raise ValueError("box far smaller than a disk: more images than a pair list codes")
    p = 0
    for i in range(n):
        for j in range(i, n):
            sr = radii[i] + radii[j]
            cut = sr + skin
            dx0 = pos[i, 0] - pos[j, 0]
            dy0 = pos[i, 1] - pos[j, 1]
            for ib in range(-kb, kb + 1):
                for ia in range(-ka, ka + 1):
                    if i == j and (ib < 0 or (ib == 0 and ia <= 0)):
                        continue
                    dx = dx0 + ia * Lx + ib * xy
                    dy = dy0 + ib * Ly
                    if dx * dx + dy * dy < cut * cut:
                        if p < cap:
                            pi[p] = i
                            pj[p] = j
                            pcode[p] = image_code(ia, ib, ka, kb)
                            psr[p] = sr
                        p += 1
    band_pairs[0] = 0
    for s in range(1, band_pairs.shape[0]):
        band_pairs[s] = p
    return p, 1, ka, kb


@njit(cache=True, error_model="numpy", inline="always")
def image_code(na, nb, ka, kb):
    """Code of the image na a + nb b, |na| <= ka, |nb| <= kb (a pair list's ranges)."""
    return (nb + kb) * (2 * ka + 1) + (na + ka)


@njit(cache=True, error_model="numpy")
def image_shifts(ka, kb, Lx, Ly, xy, shift):
    """Flat table of the image shifts: (shift[2c], shift[2c + 1]) = na Lx + nb xy, nb Ly.

    c = :func:`image_code` (na, nb, ka, kb); ``xy`` is the tilt the list's
    images refer to, so the table is made again whenever it changes (every
    step: 2 (2 ka + 1)(2 kb + 1) products, 18 for a cell list).  A pair's
    separation is r_i - r_j plus its code's shift.
    """
    for nb in range(-kb, kb + 1):
        for na in range(-ka, ka + 1):
            c = image_code(na, nb, ka, kb)
            shift[2 * c] = na * Lx + nb * xy
            shift[2 * c + 1] = nb * Ly


@njit(cache=True, error_model="numpy")
def _pair_overlap(pos, pi, pj, pcode, psr, p, shift):
    """Pair p: (i, j, d_x, d_y, |d|, overlap R_i + R_j - |d|) (overlap < 0: apart)."""
    i = pi[p]
    j = pj[p]
    c = 2 * np.int64(pcode[p])
    dx = pos[i, 0] - pos[j, 0] + shift[c]
    dy = pos[i, 1] - pos[j, 1] + shift[c + 1]
    r = math.sqrt(dx * dx + dy * dy)
    return i, j, dx, dy, r, psr[p] - r


@njit(cache=True, error_model="numpy")
def _add_pair_force(forces, i, j, fx, fy):
    """f on i from j, -f on j (Newton's third law)."""
    forces[i, 0] += fx
    forces[i, 1] += fy
    forces[j, 0] -= fx
    forces[j, 1] -= fy


@njit(cache=True, error_model="numpy")
def first_nonfinite(pos):
    """Row of the first particle with a NaN/inf coordinate, else -1."""
    for i in range(pos.shape[0]):
        if not math.isfinite(pos[i, 0] + pos[i, 1]):
            return i
    return -1


def _emit_pair_forces(builder, dx, dy, sr, k, hertzian):
    """LLVM IR of (f_x, f_y) vectors from d_x, d_y, R_i + R_j vectors and the scalar k.

    :func:`_pair_force`'s expressions lane by lane: r = sqrt(dx dx + dy dy),
    d = max(sr - r, 0) (NaN kept, as numba's max), f_r = k d / r (Hertzian:
    k d sqrt(d) / r), f = f_r (dx, dy).
    """
    vt = dx.type
    width = vt.count
    name = f"llvm.sqrt.v{width}f64"
    sqrt = builder.module.globals.get(name) or ir.Function(
        builder.module, ir.FunctionType(vt, [vt]), name)
    i32 = ir.IntType(32)
    r = builder.call(sqrt, [builder.fadd(builder.fmul(dx, dx), builder.fmul(dy, dy))])
    d = builder.fsub(sr, r)
    zero = ir.Constant(vt, [0.0] * width)
    d = builder.select(builder.fcmp_ordered(">", zero, d), zero, d)
    kv = builder.insert_element(ir.Constant(vt, ir.Undefined), k, ir.Constant(i32, 0))
    kv = builder.shuffle_vector(kv, kv, ir.Constant(ir.VectorType(i32, width), [0] * width))
    num = builder.fmul(kv, d)
    if hertzian:
        num = builder.fmul(num, builder.call(sqrt, [d]))
    fr = builder.fdiv(num, r)
    return builder.fmul(fr, dx), builder.fmul(fr, dy)


def _lane_forces(width, hertzian):
    """An intrinsic: the forces of ``width`` pairs at once, as one vector of each quantity.

    ``f(k, sr, dx, dy)`` with tuples of ``width`` floats returns the tuple
    (f_x of each pair, then f_y of each) of :func:`_pair_force`'s expressions
    evaluated lane by lane (:func:`_emit_pair_forces`), for separations
    computed elsewhere (``benchmarks/bench_vector_width.py``).  IEEE sqrt,
    division, products and sums are correctly rounded per lane, so the
    values are the scalar ones bit for bit.

    Why an intrinsic: outside a ``prange`` body LLVM neither loop- nor
    SLP-vectorises a pair loop that stores (it cannot rule out aliasing), and
    the divider-bound sqrt and divide are most of the pair pass; spelling out
    the vector operations (llvmlite IR through numba's public ``intrinsic``)
    gets 4-wide ``vsqrtpd``/``vdivpd`` on one thread without starting numba's
    threading layer.
    """
    lanes = types.UniTuple(types.float64, width)
    result = types.UniTuple(types.float64, 2 * width)

    def typer(typingctx, k, sr, dx, dy):
        if not all(isinstance(a, types.UniTuple) and a.count == width for a in (sr, dx, dy)):
            return None
        return result(types.float64, lanes, lanes, lanes), codegen

    def codegen(context, builder, signature, args):
        kk, sr, dx, dy = args
        vt = ir.VectorType(ir.DoubleType(), width)
        i32 = ir.IntType(32)

        def vector(items):
            v = ir.Constant(vt, ir.Undefined)
            for lane, item in enumerate(items):
                v = builder.insert_element(v, item, ir.Constant(i32, lane))
            return v

        def lanes_of(t):
            return vector([builder.extract_value(t, lane) for lane in range(width)])

        fx, fy = _emit_pair_forces(builder, lanes_of(dx), lanes_of(dy), lanes_of(sr), kk,
                                   hertzian)
        out = context.get_constant_undef(result)
        for lane in range(width):
            idx = ir.Constant(i32, lane)
            out = builder.insert_value(out, builder.extract_element(fx, idx), lane)
            out = builder.insert_value(out, builder.extract_element(fy, idx), width + lane)
        return out

    typer.__name__ = f"_{'hertzian' if hertzian else 'harmonic'}_forces{width}"
    return intrinsic(typer)


_harmonic_forces4 = _lane_forces(4, False)
_hertzian_forces4 = _lane_forces(4, True)


def _emit_pair_separations(builder, p, idat, jdat, cdat, pdat, sdat, rdat):
    """IR for the separations of the listed pairs p..p+3 (shared by the pair step and its bound).

    Loads each pair's i, j (uint32) and image code (uint16), gathers r_i, r_j
    and the image shift from the flat (2N,) positions and the shift table,
    and returns ``(dx, dy, sr, lanes)``: the 4-wide separations r_i - r_j +
    shift, the pairs' R_i + R_j, and per lane ``(i, j, 2 i, 2 j)`` as uint64.
    """
    i64 = ir.IntType(64)
    i32 = ir.IntType(32)
    v2 = ir.VectorType(ir.DoubleType(), 2)
    v4 = ir.VectorType(ir.DoubleType(), 4)
    one64 = ir.Constant(i64, 1)

    def load_at(base, index):
        return builder.load(builder.gep(base, [index], inbounds=True))

    def vec2_at(base, index2):
        ptr = builder.gep(base, [index2], inbounds=True)
        return builder.load(builder.bitcast(ptr, v2.as_pointer()), align=8)

    def shuffle(a, b, mask):
        return builder.shuffle_vector(a, b, ir.Constant(ir.VectorType(i32, len(mask)), mask))

    seps = []
    lanes = []
    for lane in range(4):
        q = builder.add(p, ir.Constant(i64, lane))
        ii = builder.zext(load_at(idat, q), i64)
        jj = builder.zext(load_at(jdat, q), i64)
        cc = builder.zext(load_at(cdat, q), i64)
        i2 = builder.shl(ii, one64)
        j2 = builder.shl(jj, one64)
        ri = vec2_at(pdat, i2)
        rj = vec2_at(pdat, j2)
        sh = vec2_at(sdat, builder.shl(cc, one64))
        seps.append(builder.fadd(builder.fsub(ri, rj), sh))
        lanes.append((ii, jj, i2, j2))
    a = shuffle(seps[0], seps[1], [0, 1, 2, 3])
    b = shuffle(seps[2], seps[3], [0, 1, 2, 3])
    dx = shuffle(a, b, [0, 2, 4, 6])
    dy = shuffle(a, b, [1, 3, 5, 7])
    sr = builder.load(builder.bitcast(builder.gep(rdat, [p], inbounds=True), v4.as_pointer()),
                      align=8)
    return dx, dy, sr, lanes


def _pair_step4(hertzian, virial=False):
    """An intrinsic: the whole pair-pass step of pairs p..p+3, as LLVM vector IR.

    ``f(forces, pos, pi, pj, pcode, psr, p, shift, k)`` (flat (2N,)
    ``forces`` and ``pos``, pair arrays and the flat shift table as in
    :func:`run_steps`, ``p`` an unsigned pair index) loads each pair's
    (x_i, y_i), (x_j, y_j) and image shift as one 2-wide load each, forms
    d = (r_i - r_j) + shift 2-wide (the operations of
    :func:`_pair_separation`), transposes the four separations into d_x and
    d_y vectors, loads the four R_i + R_j, computes the forces 4-wide as
    :func:`_lane_forces` does, and scatters each pair's (f_x, f_y) in pair
    order as one 2-wide read-modify-write on i, then on j.  Per element the
    operations are those of the scalar pass, so the forces are
    bit-identical; per pair it issues about half the instructions (loads,
    scatter updates and the separation maths go two or four at a time),
    which is what bounds the scalar pass.  Memory accesses stay in program
    order (LLVM cannot prove that ``forces`` and ``pos`` do not alias, and
    need not).

    With ``virial`` (sampled steps) the intrinsic is instead
    ``f(forces, pos, pi, pj, pcode, psr, lo, end, shift, k)``: the same step
    for the groups p = lo, lo + 4, ... < end (end - lo a multiple of 4) as
    one LLVM loop, the products of :func:`_virial_add` (f_x d_x, f_y d_y,
    (f_x d_y + f_y d_x) / 2) summed 4-wide in vector registers: pair
    lo + 4 m + l into lane l, in pair order.  It returns the 12 lane sums
    (4 of tau_xx, then of tau_yy, then of tau_xy).  Summed through scalars,
    pair by pair, the virial cost a shuffle per term (~60 % of the pass).
    """
    terms = types.UniTuple(types.float64, 12)

    if virial:
        def typer(typingctx, forces, pos, pi, pj, pcode, psr, p, end, shift, k):
            return terms(forces, pos, pi, pj, pcode, psr, p, end, shift, k), codegen
    else:
        def typer(typingctx, forces, pos, pi, pj, pcode, psr, p, shift, k):
            return types.none(forces, pos, pi, pj, pcode, psr, p, shift, k), codegen

    def codegen(context, builder, signature, args):
        p, k = args[6], args[-1]
        t = signature.args
        dbl = ir.DoubleType()
        i32 = ir.IntType(32)
        i64 = ir.IntType(64)
        v2 = ir.VectorType(dbl, 2)
        v4 = ir.VectorType(dbl, 4)

        def data(ty, val):
            return context.make_array(ty)(context, builder, value=val).data

        fdat, pdat, idat, jdat, cdat, rdat = (data(ty, v) for ty, v in zip(t[:6], args[:6]))
        sdat = data(t[-2], args[-2])

        def c32(x):
            return ir.Constant(i32, x)

        def shuffle(a, b, mask):
            return builder.shuffle_vector(a, b, ir.Constant(ir.VectorType(i32, len(mask)), mask))

        def vec2_at(base, index2):
            ptr = builder.gep(base, [index2], inbounds=True)
            return ptr, builder.load(builder.bitcast(ptr, v2.as_pointer()), align=8)

        def group(p):
            """The step of pairs p..p+3; returns their (f_x, f_y, d_x, d_y) vectors."""
            dx, dy, sr, lanes = _emit_pair_separations(builder, p, idat, jdat, cdat, pdat,
                                                       sdat, rdat)
            fx, fy = _emit_pair_forces(builder, dx, dy, sr, k, hertzian)
            for lane, (_, _, i, j) in enumerate(lanes):
                f = shuffle(fx, fy, [lane, lane + 4])
                ptr, fi = vec2_at(fdat, i)
                builder.store(builder.fadd(fi, f), builder.bitcast(ptr, v2.as_pointer()), align=8)
                ptr, fj = vec2_at(fdat, j)
                builder.store(builder.fsub(fj, f), builder.bitcast(ptr, v2.as_pointer()), align=8)
            return fx, fy, dx, dy

        if not virial:
            group(p)
            return context.get_dummy_value()
        end = args[7]
        zero = ir.Constant(v4, [0.0] * 4)
        half = ir.Constant(v4, [0.5] * 4)
        entry = builder.block
        loop = builder.append_basic_block("virial.loop")
        done = builder.append_basic_block("virial.done")
        builder.cbranch(builder.icmp_unsigned("<", p, end), loop, done)
        builder.position_at_end(loop)
        q = builder.phi(i64)
        sums = [builder.phi(v4) for _ in range(3)]
        q.add_incoming(p, entry)
        for v in sums:
            v.add_incoming(zero, entry)
        fx, fy, dx, dy = group(q)
        parts = (builder.fmul(fx, dx), builder.fmul(fy, dy),
                 builder.fmul(half, builder.fadd(builder.fmul(fx, dy), builder.fmul(fy, dx))))
        new = [builder.fadd(v, part) for v, part in zip(sums, parts)]
        qnext = builder.add(q, ir.Constant(i64, 4))
        body_end = builder.block
        q.add_incoming(qnext, body_end)
        for v, n in zip(sums, new):
            v.add_incoming(n, body_end)
        builder.cbranch(builder.icmp_unsigned("<", qnext, end), loop, done)
        builder.position_at_end(done)
        totals = [builder.phi(v4) for _ in range(3)]
        out = context.get_constant_undef(terms)
        for a, (total, n) in enumerate(zip(totals, new)):
            total.add_incoming(zero, entry)
            total.add_incoming(n, body_end)
            for lane in range(4):
                out = builder.insert_value(out, builder.extract_element(total, c32(lane)), 4 * a + lane)
        return out

    typer.__name__ = f"_{'hertzian' if hertzian else 'harmonic'}_{'range4_virial' if virial else 'step4'}"
    return intrinsic(typer)


_harmonic_step4 = _pair_step4(False)
_hertzian_step4 = _pair_step4(True)
_harmonic_range4_virial = _pair_step4(False, virial=True)
_hertzian_range4_virial = _pair_step4(True, virial=True)


def _bound_step4(hertzian):
    """An intrinsic: the Gershgorin row bounds of pairs p..p+3, as LLVM vector IR.

    ``f(rowsum, pos, pi, pj, pcode, psr, p, shift, k)`` (flat (2N,) ``pos``,
    C-contiguous (N,) ``rowsum``): the loads and separations of
    :func:`_pair_step4`, then per lane the operations of :func:`gershgorin`'s
    scalar loop, 4-wide (r, d = max(R_i + R_j - r, 0), the harmonic bound
    max(k, k d / r) or the Hertzian max(1.5 k sqrt(d), k (d sqrt(d)) / r),
    zero out of contact or for a disk and its own image), added to rows i and
    j pair by pair in pair order: the same bits as the scalar loop, with its
    sqrt and divide (what bounds it) four at a time.
    """
    def typer(typingctx, rowsum, pos, pi, pj, pcode, psr, p, shift, k):
        return types.none(rowsum, pos, pi, pj, pcode, psr, p, shift, k), codegen

    def codegen(context, builder, signature, args):
        p, k = args[6], args[8]
        t = signature.args
        dbl = ir.DoubleType()
        i32 = ir.IntType(32)
        v4 = ir.VectorType(dbl, 4)

        def data(ty, val):
            return context.make_array(ty)(context, builder, value=val).data

        wdat, pdat, idat, jdat, cdat, rdat = (data(ty, v) for ty, v in zip(t[:6], args[:6]))
        sdat = data(t[7], args[7])

        def shuffle(a, b, mask):
            return builder.shuffle_vector(a, b, ir.Constant(ir.VectorType(i32, len(mask)), mask))

        dx, dy, sr, lanes = _emit_pair_separations(builder, p, idat, jdat, cdat, pdat, sdat,
                                                   rdat)
        sqrt = builder.module.globals.get("llvm.sqrt.v4f64") or ir.Function(
            builder.module, ir.FunctionType(v4, [v4]), "llvm.sqrt.v4f64")
        r = builder.call(sqrt, [builder.fadd(builder.fmul(dx, dx), builder.fmul(dy, dy))])
        zero = ir.Constant(v4, [0.0] * 4)
        d = builder.fsub(sr, r)
        d = builder.select(builder.fcmp_ordered(">", zero, d), zero, d)       # max(d, 0.0)
        kv = builder.insert_element(ir.Constant(v4, ir.Undefined), k, ir.Constant(i32, 0))
        kv = shuffle(kv, kv, [0, 0, 0, 0])
        if hertzian:
            sd = builder.call(sqrt, [d])
            first = builder.fmul(builder.fmul(ir.Constant(v4, [1.5] * 4), kv), sd)
            second = builder.fdiv(builder.fmul(kv, builder.fmul(d, sd)), r)
        else:
            first = kv
            second = builder.fdiv(builder.fmul(kv, d), r)
        kc = builder.select(builder.fcmp_ordered(">", second, first), second, first)  # max
        kc = builder.select(builder.fcmp_ordered(">", d, zero), kc, zero)
        for lane, (ii, jj, _, _) in enumerate(lanes):
            x = builder.extract_element(kc, ir.Constant(i32, lane))
            x = builder.select(builder.icmp_unsigned("!=", ii, jj), x, ir.Constant(dbl, 0.0))
            for row in (ii, jj):
                ptr = builder.gep(wdat, [row], inbounds=True)
                builder.store(builder.fadd(builder.load(ptr), x), ptr)
        return context.get_dummy_value()

    typer.__name__ = f"_{'hertzian' if hertzian else 'harmonic'}_bound4"
    return intrinsic(typer)


_harmonic_bound4 = _bound_step4(False)
_hertzian_bound4 = _bound_step4(True)


def _prefetcher(write):
    """An intrinsic ``f(array, index)``: hint the cache to fetch ``array[index]``, for a read
    or (``write``) a write (no load: an index past the end is harmless)."""
    def prefetch(typingctx, array, index):
        def codegen(context, builder, signature, args):
            data = context.make_array(signature.args[0])(context, builder, value=args[0]).data
            ptr = builder.bitcast(builder.gep(data, [args[1]]), ir.IntType(8).as_pointer())
            i32 = ir.IntType(32)
            fn = builder.module.globals.get("llvm.prefetch.p0") or ir.Function(
                builder.module, ir.FunctionType(ir.VoidType(), [ptr.type, i32, i32, i32]),
                "llvm.prefetch.p0")
            builder.call(fn, [ptr, ir.Constant(i32, int(write)), ir.Constant(i32, 3),
                              ir.Constant(i32, 1)])
            return context.get_dummy_value()
        return types.none(array, index), codegen
    prefetch.__name__ = "_prefetch_write" if write else "_prefetch"
    return intrinsic(prefetch)


_prefetch = _prefetcher(False)
_prefetch_write = _prefetcher(True)


@njit(cache=True, error_model="numpy", inline="always")
def _prefetch_pairs(pi, pj, pcode, psr, p, ahead):
    """Prefetch the pair records ``ahead`` pairs after pair p (at large N; likely why it pays:
    the hardware prefetchers stop at each 4 KiB page of each of the four streams)."""
    q = p + ahead
    _prefetch(psr, q)
    _prefetch(pi, q)
    _prefetch(pj, q)
    _prefetch(pcode, q)


@njit(cache=True, error_model="numpy", inline="always")
def _prefetch_state(pos, forces, du, pi, pj, p):
    """Prefetch the disk state the one-sweep step will need after pair p, at large N.

    The displacement ``du`` of the pair's disk i, for a write: the move of
    the batch right after its pairs reads and writes it (pairs come ordered
    by i within a band).  And the position and, for a write, the force of
    the disk PREFETCH_DISKS after its partner j: the partners of a row's
    disks run through the row above in order, whose state this sweep reads
    first there (a prefetch of j itself comes too late; 48 to 192 disks
    ahead gave the same).
    """
    two = np.uint64(2)
    _prefetch_write(du, two * np.uint64(pi[p]))
    ahead = two * (np.uint64(pj[p]) + PREFETCH_DISKS)
    _prefetch(pos, ahead)
    _prefetch_write(forces, ahead)


@njit(cache=True, error_model="numpy", inline="always")
def _virial_add(t, fx, fy, dx, dy):
    """(tau_xx, tau_yy, tau_xy) plus one pair's f_a d_b terms."""
    return (t[0] + fx * dx, t[1] + fy * dy, t[2] + 0.5 * (fx * dy + fy * dx))


@njit(cache=True, error_model="numpy", inline="always")
def _virial_of_lanes(lanes):
    """(tau_xx, tau_yy, tau_xy) of the lane sums of a virial range (:func:`_pair_step4`): ((l0 + l1) + l2) + l3."""
    return (((lanes[0] + lanes[1]) + lanes[2]) + lanes[3],
            ((lanes[4] + lanes[5]) + lanes[6]) + lanes[7],
            ((lanes[8] + lanes[9]) + lanes[10]) + lanes[11])


@njit(cache=True, error_model="numpy", inline="always")
def _pair_range(pos, forces, pi, pj, pcode, psr, lo, hi, shift, k, alpha, virial):
    """Pair forces of pairs lo..hi-1 scattered in pair order; their virial sums if ``virial``.

    Harmonic and Hertzian contacts take the pairs four at a time: each
    group is one :func:`_pair_step4` (loads, separations, forces and
    scatter as vector IR); on sampled steps one loop of such groups that
    also sums the virial 4-wide (pair lo + 4 m + l into lane l, the lanes
    then added ((0 + 1) + 2) + 3), the remaining pairs added in order.  The
    grouping does not change a bit of the forces (per lane the scalar
    operations); the virial's order is fixed for a band whatever the number
    of threads, and equals the plain pair-order sum to rounding.  Other
    exponents (a pow per pair) stay scalar.  The one-sweep step has its own
    loop (:func:`_sweep_pairs`).
    """
    one = np.uint64(1)
    four = np.uint64(4)
    end4 = lo + (hi - lo) // four * four
    t = (0.0, 0.0, 0.0)
    start = end4
    # one loop per law and per virial flag (a test inside costs)
    if alpha == 2.0 and virial:
        t = _virial_of_lanes(_harmonic_range4_virial(forces, pos, pi, pj, pcode, psr, lo, end4,
                                                       shift, k))
    elif alpha == 2.0:
        for p in range(lo, end4, four):
            _harmonic_step4(forces, pos, pi, pj, pcode, psr, p, shift, k)
    elif alpha == 2.5 and virial:
        t = _virial_of_lanes(_hertzian_range4_virial(forces, pos, pi, pj, pcode, psr, lo, end4,
                                                       shift, k))
    elif alpha == 2.5:
        for p in range(lo, end4, four):
            _hertzian_step4(forces, pos, pi, pj, pcode, psr, p, shift, k)
    else:
        start = lo
    for p in range(start, hi):
        fx, fy = _pair_force(pos, pi, pj, pcode, psr, p, shift, k, alpha, alpha == 2.5,
                             alpha - 1.0)
        _scatter_one(forces, pi, pj, p, fx, fy, one)
        if virial:
            dx, dy = _pair_separation(pos, pi, pj, pcode, p, shift)
            t = _virial_add(t, fx, fy, dx, dy)
    return t


@njit(cache=True, error_model="numpy", inline="always")
def _sweep_pairs(pos, forces, du, pi, pj, pcode, psr, lo, hi, shift, k, alpha, prefetch_state):
    """:func:`_pair_range` of pairs lo..hi-1 for the one-sweep step (no virial): the same bits.

    The pair records PREFETCH_PAIRS ahead (PREFETCH_PAIRS_FAR with
    ``prefetch_state``) are prefetched: at N = 1e6 that took 14% off the
    sweep (13.5 -> 11.5 ns CPU per disk, load ~8; 5% at 65536), but it cost
    8% in the pass of the N = 8192 two-pass step, whose list is in L2.  With
    ``prefetch_state`` so is the disk state that the sweep reaches next
    (:func:`_prefetch_state`): at N = 1e6 the du stream cost the sweep ~1.6
    ns per disk and the state of the row above ~2.4 (0.4 and ~0 at 8192);
    these prefetches and the farther pair records took ~1.8 off it (10.8 ->
    9.0 ns CPU per disk), but they cost ~0.2 at N = 8192 and 131072, where
    the state is in cache (:func:`_fused_bands`).
    """
    four = np.uint64(4)
    end4 = lo + (hi - lo) // four * four
    start = end4
    ahead = PREFETCH_PAIRS_FAR if prefetch_state else PREFETCH_PAIRS
    # one loop per law, as in _pair_range (a test inside costs)
    if alpha == 2.0:
        for p in range(lo, end4, four):
            _prefetch_pairs(pi, pj, pcode, psr, p, ahead)
            if prefetch_state:
                _prefetch_state(pos, forces, du, pi, pj, p)
            _harmonic_step4(forces, pos, pi, pj, pcode, psr, p, shift, k)
    elif alpha == 2.5:
        for p in range(lo, end4, four):
            _prefetch_pairs(pi, pj, pcode, psr, p, ahead)
            if prefetch_state:
                _prefetch_state(pos, forces, du, pi, pj, p)
            _hertzian_step4(forces, pos, pi, pj, pcode, psr, p, shift, k)
    else:
        start = lo
    # the pairs after the last group, or all of them for other exponents
    _pair_range(pos, forces, pi, pj, pcode, psr, start, hi, shift, k, alpha, False)


# not inlined: a call from the prange bodies of pair_forces_threads (numba's parfor
# analysis fails on this code inlined there, and the vector IR needs no aliasing proof)
@njit(cache=True, error_model="numpy")
def _pair_bands(pos, forces, pi, pj, pcode, psr, band_pairs, s0, s1, shift, k, alpha,
                vir, virial):
    """:func:`_pair_range` of the bands s0..s1-1 (in list order); band s's virial into vir[s]."""
    for s in range(s0, s1):
        t = _pair_range(pos, forces, pi, pj, pcode, psr, np.uint64(band_pairs[s]),
                        np.uint64(band_pairs[s + 1]), shift, k, alpha, virial)
        if virial:
            vir[s, 0], vir[s, 1], vir[s, 2] = t


@njit(cache=True, error_model="numpy")
def pair_forces_serial(pos, forces, pi, pj, pcode, psr, band_pairs, nbands, shift, k,
                       alpha, vir, virial):
    """One-thread pair pass without a parallel region: the pair forces, scattered in list order.

    ``pos`` and ``forces`` are flat (2N,) views; ``band_pairs`` and
    ``nbands`` as :func:`build_pairs_cells` made them; ``vir`` (MAX_BANDS, 3)
    gets each band's virial sums tau_ab = sum f_ij,a d_ij,b when ``virial``.
    No prange: a process that only ever runs one thread never starts
    numba's OpenMP layer, which does not survive fork().  Same bits as
    :func:`pair_forces_threads` on any number of threads.
    """
    _pair_bands(pos, forces, pi, pj, pcode, psr, band_pairs, 0, nbands, shift, k,
                alpha, vir, virial)


@njit(cache=True, error_model="numpy")
def _thread_splits(band_pairs, s0, s1, nthreads, splits):
    """Cut bands s0..s1-1 into ``nthreads`` runs of about equal pair counts (``splits``).

    Each cut is the band boundary nearest its share of the pairs: the
    first boundary at or past it gave the first thread of two five of the
    eight even bands at N = 8192 and 65536 (62 % of the pairs; the step
    waited for it, docs/simulate.md, ninth round).  Which thread takes a
    band changes no result.
    """
    lo = band_pairs[s0]
    total = band_pairs[s1] - lo
    splits[0] = s0
    s = s0
    for t in range(1, nthreads):
        target = lo + total * t // nthreads
        while s < s1 and band_pairs[s] < target:
            s += 1
        if s > splits[t - 1] and target - band_pairs[s - 1] < band_pairs[s] - target:
            s -= 1
        splits[t] = s
    splits[nthreads] = s1


@njit(cache=True, parallel=True, error_model="numpy")
def pair_forces_threads(pos, forces, pi, pj, pcode, psr, band_pairs, nbands, shift, k,
                        alpha, vir, virial, splits):
    """The pair pass on numba's threads: the even bands, then the odd bands, each split by thread.

    Two parallel regions; in each, the bands of one parity share no disk
    (see the module notes), so the threads scatter straight into
    ``forces`` without conflicts, every disk getting its pair forces in
    list order: the same bits as :func:`pair_forces_serial`.  ``splits``
    (2, nthreads + 1) is scratch.
    """
    nthreads = splits.shape[1] - 1
    half = (nbands + 1) // 2
    _thread_splits(band_pairs, 0, half, nthreads, splits[0])
    _thread_splits(band_pairs, half, nbands, nthreads, splits[1])
    for t in prange(nthreads):
        _pair_bands(pos, forces, pi, pj, pcode, psr, band_pairs, splits[0, t],
                    splits[0, t + 1], shift, k, alpha, vir, virial)
    for t in prange(nthreads):
        _pair_bands(pos, forces, pi, pj, pcode, psr, band_pairs, splits[1, t],
                    splits[1, t + 1], shift, k, alpha, vir, virial)


@njit(cache=True, error_model="numpy", inline="always")
def _scatter_one(forces, pi, pj, p, fx, fy, one):
    """forces_i += f, forces_j -= f for pair p (flat (2N,) forces)."""
    i = np.uint64(2) * np.uint64(pi[p])
    j = np.uint64(2) * np.uint64(pj[p])
    forces[i] += fx
    forces[i + one] += fy
    forces[j] -= fx
    forces[j + one] -= fy


@njit(cache=True, error_model="numpy", inline="always")
def _pair_separation(pos, pi, pj, pcode, p, shift):
    """d_ij = r_i - r_j + shift of its image code, pair p, from the flat (2N,) positions."""
    one = np.uint64(1)
    i = np.uint64(2) * np.uint64(pi[p])
    j = np.uint64(2) * np.uint64(pj[p])
    c = np.uint64(2) * np.uint64(pcode[p])
    dx = pos[i] - pos[j] + shift[c]
    dy = pos[i + one] - pos[j + one] + shift[c + one]
    return dx, dy


@njit(cache=True, error_model="numpy", inline="always")
def _pair_force(pos, pi, pj, pcode, psr, p, shift, k, alpha, hertzian, am1):
    """(f_x, f_y) of pair p (zero out of contact; branch-free)."""
    dx, dy = _pair_separation(pos, pi, pj, pcode, p, shift)
    r = math.sqrt(dx * dx + dy * dy)
    d = max(psr[p] - r, 0.0)
    if alpha == 2.0:
        fr = k * d / r
    elif hertzian:
        fr = k * d * math.sqrt(d) / r      # d**1.5 by sqrt: a pow call costs ~5x more
    else:
        fr = k * d ** am1 / r
    return fr * dx, fr * dy


@njit(cache=True, parallel=True, error_model="numpy")
def move(pos, forces, du, c, dstrain, lim2, far2, counts):
    """Move every particle by its force, clear the forces, count the Verlet test.

    Arrays are flat (2N,) views of the (N, 2) ones: with (N, 2) indexing the
    row stride is a run-time value and LLVM does not vectorise the stores.
    r += c F + dstrain y e_x, the non-affine displacement since the list
    build du += c F (the total is the build's value plus du: one array fewer
    to stream than a running total and its value at the build).  Per
    block (row of ``counts``, (nblock, >= 3)): the number of particles whose
    displacement since the list build du has |du|^2 >= far2, the number
    whose step was not below sqrt(lim2) or whose new position is not finite,
    and the largest such index (-1: none).  Counts and an integer max, not a
    float max, so the loop vectorises (prange body, unsigned bounds).
    """
    nblock = counts.shape[0]
    n = np.uint64(pos.shape[0] // 2)
    for b in prange(nblock):
        lo = n * np.uint64(b) // np.uint64(nblock)
        hi = n * np.uint64(b + 1) // np.uint64(nblock)
        counts[b, 0], counts[b, 1], counts[b, 2] = _move_range(pos, forces, du, c, dstrain,
                                                               lim2, far2, lo, hi)


@njit(cache=True, error_model="numpy")
def move_serial(pos, forces, du, c, dstrain, lim2, far2, counts):
    """:func:`move` without a parallel region (one thread; see :func:`pair_forces_serial`)."""
    counts[0, 0], counts[0, 1], counts[0, 2] = _move_range(pos, forces, du, c, dstrain, lim2,
                                                           far2, np.uint64(0),
                                                           np.uint64(pos.shape[0] // 2))


@njit(cache=True, error_model="numpy", inline="always")
def _move_range(pos, forces, du, c, dstrain, lim2, far2, lo, hi):
    """The move of particles lo..hi-1; returns (n far, n bad, worst bad index or -1)."""
    one = np.uint64(1)
    nfar = 0
    nbad = 0
    worst = 0
    for i in range(lo, hi):
        ix = np.uint64(2) * i
        iy = ix + one
        ux = c * forces[ix]
        uy = c * forces[iy]
        forces[ix] = 0.0
        forces[iy] = 0.0
        x = pos[ix] + (ux + dstrain * pos[iy])
        y = pos[iy] + uy
        pos[ix] = x
        pos[iy] = y
        ex = du[ix] + ux
        ey = du[iy] + uy
        du[ix] = ex
        du[iy] = ey
        nfar += np.int64(ex * ex + ey * ey >= far2)
        # 0 * (x + y) is NaN exactly when a coordinate is NaN/inf: one test
        bad = np.int64(not ux * ux + uy * uy + 0.0 * (x + y) < lim2)
        nbad += bad
        worst = max(worst, bad * np.int64(i + one))    # a product: a select would not vectorise
    return nfar, nbad, worst - 1


@njit(cache=True, error_model="numpy", inline="always")
def _move_disks(pos, forces, du, c, dstrain, lim2, far2, lo, hi, counts, t):
    """:func:`_move_range` of disks lo..hi-1, its counts added to ``counts[t]``."""
    nfar, nbad, worst = _move_range(pos, forces, du, c, dstrain, lim2, far2,
                                    np.uint64(lo), np.uint64(hi))
    counts[t, 0] += nfar
    counts[t, 1] += nbad
    counts[t, 2] = max(counts[t, 2], worst)


@njit(cache=True, error_model="numpy", inline="always")
def _fused_bands_of(pos, forces, du, pi, pj, pcode, psr, rows, nrows, nbands, s0, s1, shift,
                    k, alpha, c, dstrain, lim2, far2, counts, t, prefetch_state):
    """Bands s0..s1-1 of a fused step: the pairs of a few rows, then the move of those rows.

    A disk row is finished, and no later pair reads it, once the pairs of
    its own row are done, except the first row of an even band, which the
    pairs of the band below (odd, later in the list; the last band for band
    0) still reach: that row moves right after that band.  Rows go in
    batches of about SWEEP_BATCH disks (pairs of consecutive rows of a band
    are consecutive in the list), small enough to stay in cache, large
    enough that the move's loop is long.
    """
    for s in range(s0, s1):
        band = _band_of(s, nbands)
        r0 = band * nrows // nbands
        r1 = (band + 1) * nrows // nbands
        cy = r0
        while cy < r1:
            end = cy + 1
            while end < r1 and rows[end - 1, 3] - rows[cy, 2] < SWEEP_BATCH:
                end += 1
            _sweep_pairs(pos, forces, du, pi, pj, pcode, psr, np.uint64(rows[cy, 0]),
                         np.uint64(rows[end - 1, 1]), shift, k, alpha, prefetch_state)
            first = cy + 1 if cy == r0 and band % 2 == 0 else cy
            if first < end:
                _move_disks(pos, forces, du, c, dstrain, lim2, far2, rows[first, 2],
                            rows[end - 1, 3], counts, t)
            cy = end
        above = (band + 1) % nbands
        if above % 2 == 0:
            row = above * nrows // nbands
            _move_disks(pos, forces, du, c, dstrain, lim2, far2, rows[row, 2],
                        rows[row, 3], counts, t)


# Two compiled copies of _fused_bands_of, ``prefetch_state`` a constant in each (with a
# run-time flag inside its loops a variant of the sweep compiled ~1 ns per disk slower at
# N = 8192).  Not inlined: called from the prange bodies of fused_steps_threads (see
# _pair_bands).
@njit(cache=True, error_model="numpy")
def _fused_bands_plain(pos, forces, du, pi, pj, pcode, psr, rows, nrows, nbands, s0, s1, shift,
                       k, alpha, c, dstrain, lim2, far2, counts, t):
    """:func:`_fused_bands_of` without prefetching the disk state."""
    _fused_bands_of(pos, forces, du, pi, pj, pcode, psr, rows, nrows, nbands, s0, s1, shift,
                    k, alpha, c, dstrain, lim2, far2, counts, t, False)


@njit(cache=True, error_model="numpy")
def _fused_bands_prefetch(pos, forces, du, pi, pj, pcode, psr, rows, nrows, nbands, s0, s1,
                          shift, k, alpha, c, dstrain, lim2, far2, counts, t):
    """:func:`_fused_bands_of` prefetching the disk state (:func:`_prefetch_state`)."""
    _fused_bands_of(pos, forces, du, pi, pj, pcode, psr, rows, nrows, nbands, s0, s1, shift,
                    k, alpha, c, dstrain, lim2, far2, counts, t, True)


@njit(cache=True, error_model="numpy", inline="always")
def _fused_bands(pos, forces, du, pi, pj, pcode, psr, rows, nrows, nbands, s0, s1, shift,
                 k, alpha, c, dstrain, lim2, far2, counts, t):
    """:func:`_fused_bands_of`, prefetching the disk state from SWEEP_PREFETCH_MIN_DISKS disks."""
    if du.shape[0] >= 2 * SWEEP_PREFETCH_MIN_DISKS:
        _fused_bands_prefetch(pos, forces, du, pi, pj, pcode, psr, rows, nrows, nbands, s0,
                              s1, shift, k, alpha, c, dstrain, lim2, far2, counts, t)
    else:
        _fused_bands_plain(pos, forces, du, pi, pj, pcode, psr, rows, nrows, nbands, s0, s1,
                           shift, k, alpha, c, dstrain, lim2, far2, counts, t)


@njit(cache=True, error_model="numpy", inline="always")
def _clear_counts(counts):
    for t in range(counts.shape[0]):
        counts[t, 0] = 0
        counts[t, 1] = 0
        counts[t, 2] = -1


@njit(cache=True, error_model="numpy")
def fused_step(pos, forces, du, pi, pj, pcode, psr, rows, nrows, nbands, shift, k, alpha,
               c, dstrain, lim2, far2, counts):
    """Pair forces and move of one step in one sweep (one thread, no parallel region).

    The same bits as :func:`pair_forces_serial` followed by
    :func:`move_serial`: every disk moves after the last pair that reads
    or adds to it (:func:`_fused_bands`), so at large N its position and
    force are still in cache when it moves, and the move does not stream
    the state from memory a second time.  Only for steps without samples
    (the samples need the forces and positions of the configuration before
    the move) and for lists of cell rows (``nrows`` > 0).  ``counts`` (1, 3)
    as for :func:`move_serial`.
    """
    _clear_counts(counts)
    _fused_bands(pos, forces, du, pi, pj, pcode, psr, rows, nrows, nbands, 0, nbands,
                 shift, k, alpha, c, dstrain, lim2, far2, counts, 0)


def _flag_pointer(context, builder, signature, args):
    """Pointer to element args[1] of the int64 array args[0] (the flag intrinsics)."""
    data = context.make_array(signature.args[0])(context, builder, value=args[0]).data
    return builder.gep(data, [args[1]])


def _flag_args(flags, index):
    """Whether the flag intrinsics take these types: a contiguous int64 vector, an integer."""
    return (isinstance(flags, types.Array) and flags.dtype == types.int64 and flags.ndim == 1
            and flags.layout == "C" and isinstance(index, types.Integer))


def _flag_values(context, builder, signature, args):
    """The int64 values args[2:] of a flag intrinsic (cast from their integer types)."""
    return [context.cast(builder, v, t, types.int64)
            for v, t in zip(args[2:], signature.args[2:])]


@intrinsic
def _compare_swap(typingctx, flags, index, expected, new):
    """flags[index] expected -> new if it holds ``expected`` (atomic); True if this call did it."""
    def codegen(context, builder, signature, args):
        old, value = _flag_values(context, builder, signature, args)
        swapped = builder.cmpxchg(_flag_pointer(context, builder, signature, args), old, value,
                                  "acq_rel", "acquire")
        return builder.extract_value(swapped, 1)
    if not (_flag_args(flags, index) and isinstance(expected, types.Integer)
            and isinstance(new, types.Integer)):
        return None
    return types.boolean(flags, index, expected, new), codegen


@intrinsic
def _store_release(typingctx, flags, index, value):
    """flags[index] = value, a release store: what this thread wrote before is seen with it."""
    def codegen(context, builder, signature, args):
        builder.store_atomic(_flag_values(context, builder, signature, args)[0],
                             _flag_pointer(context, builder, signature, args), "release", 8)
        return context.get_dummy_value()
    if not (_flag_args(flags, index) and isinstance(value, types.Integer)):
        return None
    return types.none(flags, index, value), codegen


@intrinsic
def _flag(typingctx, flags, index):
    """flags[index], an acquire load: what the publishing thread wrote before is seen after."""
    def codegen(context, builder, signature, args):
        return builder.load_atomic(_flag_pointer(context, builder, signature, args), "acquire", 8)
    if not _flag_args(flags, index):
        return None
    return types.int64(flags, index), codegen


# A flag of a task done once per step s counts up and is never reset: 2 s nobody took it in
# step s, 2 s + 1 a thread has, 2 s + 2 done (and free for step s + 1).
# Task u's flag is flags[u * FLAG_STRIDE].
@njit(cache=True, error_model="numpy", inline="always")
def _claim(flags, index, step):
    """Take task ``index`` of step ``step`` if nobody has; True if this call took it."""
    return _compare_swap(flags, index * FLAG_STRIDE, 2 * step, 2 * step + 1)


@njit(cache=True, error_model="numpy", inline="always")
def _publish(flags, index, step):
    """Task ``index`` of step ``step`` done: what this thread wrote for it is seen with it."""
    _store_release(flags, index * FLAG_STRIDE, 2 * step + 2)


@njit(cache=True, error_model="numpy", inline="always")
def _is_done(flags, index, step):
    """Whether task ``index`` of step ``step`` is done (and what its thread wrote is seen)."""
    return _flag(flags, index * FLAG_STRIDE) >= 2 * step + 2


@njit(cache=True, error_model="numpy", inline="always")
def _is_free(flags, index, step):
    """Whether nobody has taken task ``index`` of step ``step`` yet (a hint: claim to know)."""
    return _flag(flags, index * FLAG_STRIDE) == 2 * step


def flag_slots(ntasks):
    """A zeroed flag vector for ``ntasks`` tasks (:func:`_claim`)."""
    return np.zeros(max(1, ntasks) * FLAG_STRIDE, np.int64)


@njit(cache=True, error_model="numpy", inline="always")
def _position_of_band(b, nbands):
    """Where band b's pairs come in the list (even bands, then odd; inverse of :func:`_band_of`)."""
    return b // 2 if b % 2 == 0 else nbands // 2 + b // 2


@njit(cache=True, error_model="numpy", inline="always")
def _pairs_of_band(band_pairs, b, nbands):
    """Pairs of band b."""
    s = _position_of_band(b, nbands)
    return band_pairs[s + 1] - band_pairs[s]


@njit(cache=True, error_model="numpy")
def _owner_cuts(band_pairs, nbands, nruns, cuts):
    """Cut bands 0..nbands-1 into ``nruns`` runs of whole band pairs of about equal pair counts.

    ``cuts[u]`` is the first band of run u (even; ``cuts[nruns]`` =
    nbands), each cut the even boundary nearest its share of the pairs,
    every run at least two bands (``nruns`` <= nbands / 2).
    """
    total = band_pairs[nbands] - band_pairs[0]
    cuts[0] = 0
    b = 0
    below = 0                   # pairs of the bands below b
    for u in range(1, nruns):
        target = total * u // nruns
        while b < cuts[u - 1] + 2:
            below += _pairs_of_band(band_pairs, b, nbands) + _pairs_of_band(band_pairs, b + 1,
                                                                            nbands)
            b += 2
        while b + 2 <= nbands - 2 * (nruns - u):
            past = below + _pairs_of_band(band_pairs, b, nbands) + \
                _pairs_of_band(band_pairs, b + 1, nbands)
            if past <= target or past - target < target - below:
                below = past
                b += 2
            if past >= target:
                break
        cuts[u] = b
    cuts[nruns] = nbands


@njit(cache=True, error_model="numpy", inline="always")
def _sweep_band(pos, forces, du, pi, pj, pcode, psr, rows, nrows, nbands, b, shift, k, alpha, c,
                dstrain, lim2, far2, counts, t):
    """:func:`_fused_bands` of band b alone (its pairs and the moves after them)."""
    s = _position_of_band(b, nbands)
    _fused_bands(pos, forces, du, pi, pj, pcode, psr, rows, nrows, nbands, s, s + 1, shift, k,
                 alpha, c, dstrain, lim2, far2, counts, t)


@njit(cache=True, error_model="numpy")
def _first_band_done(pos, forces, du, pi, pj, pcode, psr, rows, nrows, nbands, shift, k, alpha,
                     c, dstrain, lim2, far2, counts, t, cuts, claims, u, step):
    """Make sure the first band of run u is done: sweep it here if no thread has, else wait.

    Its state in ``claims`` (:func:`_claim`): 2 step nobody took it,
    2 step + 1 a thread sweeps it, 2 step + 2 done.  A thread waits only
    for a band another thread took: an even band, which waits for nothing,
    so however the threads are scheduled (even one after the other on one
    thread) nothing deadlocks.
    """
    if _claim(claims, u, step):
        _sweep_band(pos, forces, du, pi, pj, pcode, psr, rows, nrows, nbands, cuts[u], shift, k,
                    alpha, c, dstrain, lim2, far2, counts, t)
        _publish(claims, u, step)
    else:
        while not _is_done(claims, u, step):
            pass


@njit(cache=True, error_model="numpy")
def _sweep_run(pos, forces, du, pi, pj, pcode, psr, rows, nrows, nbands, shift, k, alpha, c,
               dstrain, lim2, far2, counts, t, nruns, cuts, claims, step):
    """Run t's bands cuts[t]..cuts[t+1]-1 of a step: its even bands, then its odd bands.

    A pair of band b touches band b and the first row of band b + 1, and
    a disk gets its pair forces in list order (even bands, then odd): so an
    odd band b waits for bands b - 1 and b + 1, and that is all.  Those are
    this run's even bands, swept first, except the first band of this run
    (b - 1) and of the next (b + 1 = cuts[t + 1], band 0 for the last run),
    which the threads hand over through ``claims``
    (:func:`_first_band_done`; ``step`` counts the steps since ``claims``
    was cleared).  The first band of a run is swept first in it, so a wait
    for it is short.  Its counts go to ``counts[t]``.
    """
    if t >= nruns:
        return
    b0 = cuts[t]
    b1 = cuts[t + 1]
    _first_band_done(pos, forces, du, pi, pj, pcode, psr, rows, nrows, nbands, shift, k, alpha,
                     c, dstrain, lim2, far2, counts, t, cuts, claims, t, step)
    for b in range(b0 + 2, b1, 2):
        _sweep_band(pos, forces, du, pi, pj, pcode, psr, rows, nrows, nbands, b, shift, k, alpha,
                    c, dstrain, lim2, far2, counts, t)
    for b in range(b0 + 1, b1, 2):
        if b + 1 == b1:
            _first_band_done(pos, forces, du, pi, pj, pcode, psr, rows, nrows, nbands, shift, k,
                             alpha, c, dstrain, lim2, far2, counts, t, cuts, claims,
                             (t + 1) % nruns, step)
        _sweep_band(pos, forces, du, pi, pj, pcode, psr, rows, nrows, nbands, b, shift, k, alpha,
                    c, dstrain, lim2, far2, counts, t)


@njit(cache=True, error_model="numpy", inline="always")
def _start_runs(band_pairs, nbands, most, cuts, claims):
    """Runs of a threaded step (min(most, nbands / 2)); their cuts, their claims cleared.

    ``cuts`` needs runs + 1 entries, ``claims`` runs flags (:func:`flag_slots`).
    """
    nruns = min(most, nbands // 2)
    _owner_cuts(band_pairs, nbands, nruns, cuts)
    for u in range(nruns):
        claims[u * FLAG_STRIDE] = 0
    return nruns


@njit(cache=True, error_model="numpy")
def fused_step_threads(pos, forces, du, pi, pj, pcode, psr, band_pairs, rows, nrows,
                       nbands, shift, k, alpha, c, dstrain, lim2, far2, counts, splits):
    """:func:`fused_step` on numba's threads: one step of :func:`fused_steps_threads`.

    Each thread takes a run of bands (cut at even bands by pair count) and
    sweeps its even bands, then its odd bands (:func:`_sweep_run`); the
    only bands two threads depend on are the first band of each run,
    handed over by atomic flags.  Every disk gets its pair forces in list
    order and moves after the last pair that reaches it, so the bits are
    those of :func:`fused_step`.  ``counts`` (nthreads, >= 3): the runs'
    counts, summed into the rows by run modulo nthreads; ``splits`` (>= 1,
    nthreads + 1) gives the thread count.  The loop takes its steps in
    regions of several (:func:`run_steps`); this one-step form is the
    reference of the tests and benchmarks.
    """
    nthreads = splits.shape[1] - 1
    _clear_counts(counts)
    if nbands < 2:
        _fused_bands(pos, forces, du, pi, pj, pcode, psr, rows, nrows, nbands, 0, nbands, shift,
                     k, alpha, c, dstrain, lim2, far2, counts, 0)
        return
    ring = np.empty((1, MAX_RUNS, counts.shape[1]), np.int64)
    far2s = np.full(1, far2)
    fused_steps_threads(1, pos, forces, du, pi, pj, pcode, psr, band_pairs, rows, nrows,
                        nbands, shift.reshape((1, shift.shape[0])), k, alpha, c, dstrain, lim2,
                        far2s, ring, np.zeros((3, MAX_RUNS * FLAG_STRIDE), np.int64), nthreads)
    for u in range(MAX_RUNS):
        t = u % nthreads
        counts[t, 0] += ring[0, u, 0]
        counts[t, 1] += ring[0, u, 1]
        counts[t, 2] = max(counts[t, 2], ring[0, u, 2])


@njit(cache=True, error_model="numpy", inline="always")
def _halts(counts, nruns):
    """Whether the step of these counts ends a region: a disk far (a list build is due) or lost."""
    for u in range(nruns):
        if counts[u, 0] > 0 or counts[u, 2] >= 0:
            return True
    return False


@njit(cache=True, error_model="numpy")
def _steps_of_thread(t, nthreads, nsteps, nruns, pos, forces, du, pi, pj, pcode, psr, rows,
                     nrows, nbands, shifts, k, alpha, c, dstrain, lim2, far2s, ring, cuts, tasks,
                     claims):
    """Thread t's part of :func:`fused_steps_threads`: in each step its own runs, then any left.

    Step s starts once every run of step s - 1 is done (``tasks``,
    :func:`_claim`), and not at all when step s - 1 ended the region
    (:func:`_halts` of its counts ``ring[s - 1]``, which no thread writes
    again: every thread decides alike).  Then the thread takes its own runs
    (t nruns / nthreads up to (t + 1) nruns / nthreads, in order), so that
    each thread keeps its bands in its cache, and then every run nobody has
    taken yet, from the last one down (the owner of those works upwards):
    a slower thread (a busy core), one that came late, or a pool with
    fewer threads than ``prange`` iterations (which then run one after
    another) leaves nothing undone and holds up the others for at most
    the run it sweeps.  A thread waits only for runs of step s - 1, every
    one of which it tried to take itself, so only for runs other threads
    are sweeping, and a run waits only for a first band
    (:func:`_first_band_done`): no schedule deadlocks.
    """
    own0 = t * nruns // nthreads
    own1 = (t + 1) * nruns // nthreads
    for s in range(nsteps):
        if s > 0:
            for u in range(nruns):
                while not _is_done(tasks, u, s - 1):
                    pass
            if _halts(ring[s - 1], nruns):
                return
        nown = own1 - own0
        for v in range(nown + nruns):
            # own runs in order, then all the runs from the last one down
            u = own0 + v if v < nown else nruns - 1 - (v - nown)
            if _is_free(tasks, u, s) and _claim(tasks, u, s):
                _sweep_run(pos, forces, du, pi, pj, pcode, psr, rows, nrows, nbands, shifts[s], k,
                           alpha, c, dstrain, lim2, far2s[s], ring[s], u, nruns, cuts, claims, s)
                _publish(tasks, u, s)


@njit(cache=True, parallel=True, error_model="numpy")
def fused_steps_threads(nsteps, pos, forces, du, pi, pj, pcode, psr, band_pairs, rows, nrows,
                        nbands, shifts, k, alpha, c, dstrain, lim2, far2s, ring, splits, nthreads):
    """Up to ``nsteps`` threaded one-sweep steps (:func:`_sweep_run`) in one parallel region.

    Step s (0-based) uses the image shifts ``shifts[s]`` and the Verlet
    bound ``far2s[s]`` and counts into ``ring[s]`` ((MAX_RUNS, >= 3) per
    step, a row per run); the steps end after the first step in which a
    disk got far (a list build is due) or was lost (:func:`_halts`).  A
    step is cut into up to RUNS_PER_THREAD runs of bands per thread
    (:func:`_steps_of_thread`: a thread that is done with its own takes
    the others' nobody has started).
    Returns the steps taken.  The threads meet between steps through flags
    (:func:`_steps_of_thread`) instead of the end of a parallel region:
    one fork and join of numba's threads per region, not per step
    (about 2 us, 0.25-0.35 ns per disk at N = 8192).  The bits are those
    of as many calls of :func:`fused_step`.  ``splits`` (3, MAX_RUNS
    FLAG_STRIDE): the runs' cuts, the first bands' claims and the runs'
    tasks.  ``nthreads``: the ``prange`` iterations.  Needs ``nbands`` >= 2.
    """
    cuts = splits[0]
    claims = splits[1]
    tasks = splits[2]
    nruns = _start_runs(band_pairs, nbands, RUNS_PER_THREAD * nthreads, cuts, claims)
    for u in range(nruns):
        tasks[u * FLAG_STRIDE] = 0
    for s in range(nsteps):
        _clear_counts(ring[s])
    for t in prange(nthreads):
        _steps_of_thread(t, nthreads, nsteps, nruns, pos, forces, du, pi, pj, pcode, psr, rows,
                         nrows, nbands, shifts, k, alpha, c, dstrain, lim2, far2s, ring, cuts,
                         tasks, claims)
    for s in range(nsteps):
        if _halts(ring[s], nruns):
            return s + 1
    return nsteps


@njit(cache=True, error_model="numpy")
def pair_observables(pos, pi, pj, pcode, psr, npairs, shift, k, alpha,
                     forces, contact_numbers, contacts, list_contacts):
    """Energy, forces, virial and contacts of a pair list.

    Fills ``forces`` (N, 2, zeroed here), ``contact_numbers`` (N,) and the
    first rows of ``contacts`` (npairs, 2) with the pairs in contact (if
    ``list_contacts``).
    Returns ``(energy, tau_xx, tau_yy, tau_xy, ncontacts)`` with
    tau_ab = sum over pairs of f_ij,a d_ij,b (not yet divided by the area).
    """
    n = pos.shape[0]
    for i in range(n):
        forces[i, 0] = 0.0
        forces[i, 1] = 0.0
        contact_numbers[i] = 0
    energy = 0.0
    txx = 0.0
    tyy = 0.0
    txy = 0.0
    m = 0
    am1 = alpha - 1.0
    for p in range(npairs):
        i, j, dx, dy, r, d = _pair_overlap(pos, pi, pj, pcode, psr, p, shift)
        if d > 0.0:
            fm = k * d ** am1
            energy += fm * d / alpha
            fr = fm / r
            fx = fr * dx
            fy = fr * dy
            _add_pair_force(forces, i, j, fx, fy)
            txx += fx * dx
            tyy += fy * dy
            txy += 0.5 * (fx * dy + fy * dx)
            contact_numbers[i] += 1
            contact_numbers[j] += 1
            if list_contacts and i != j:
                contacts[m, 0] = i
                contacts[m, 1] = j
                m += 1
    return energy, txx, tyy, txy, m


@njit(cache=True, error_model="numpy")
def hessian_times(pos, pi, pj, pcode, psr, npairs, shift, k, alpha, v, out):
    """out = H v, H the Hessian of the contact energy (2N x 2N, as (N, 2))."""
    n = pos.shape[0]
    for i in range(n):
        out[i, 0] = 0.0
        out[i, 1] = 0.0
    am1 = alpha - 1.0
    for p in range(npairs):
        i, j, dx, dy, r, d = _pair_overlap(pos, pi, pj, pcode, psr, p, shift)
        if d > 0.0 and i != j:
            kn = k * am1 * d ** (alpha - 2.0)
            kt = -k * d ** am1 / r
            ux = dx / r
            uy = dy / r
            wx = v[i, 0] - v[j, 0]
            wy = v[i, 1] - v[j, 1]
            wn = wx * ux + wy * uy
            hx = kt * wx + (kn - kt) * wn * ux
            hy = kt * wy + (kn - kt) * wn * uy
            _add_pair_force(out, i, j, hx, hy)


@njit(cache=True, error_model="numpy", inline="always")
def _add_row_bound(rowsum, i, j, kc, active):
    """Add the contact stiffness bound kc to rows i and j if ``active`` (else 0)."""
    kc = kc if active else 0.0
    rowsum[i] += kc
    rowsum[j] += kc


@njit(cache=True, error_model="numpy", inline="always")
def _prefetch_bound(flat, rowsum, pi, pj, pcode, psr, p):
    """Prefetch, for the Gershgorin bound, the pair records PREFETCH_PAIRS_FAR after pair p and
    the position and (for a write) row sum of the disk PREFETCH_DISKS after its partner j
    (the sweep's pattern, :func:`_prefetch_state`)."""
    _prefetch_pairs(pi, pj, pcode, psr, p, PREFETCH_PAIRS_FAR)
    ahead = np.uint64(pj[p]) + PREFETCH_DISKS
    _prefetch(flat, np.uint64(2) * ahead)
    _prefetch_write(rowsum, ahead)


@njit(cache=True, error_model="numpy", inline="always")
def _bound_groups(rows, flat, pi, pj, pcode, psr, end, shift, k, alpha, prefetch):
    """The Gershgorin row sums of pairs 0 <= p < end (a multiple of 4), four at a time,
    prefetching (:func:`_prefetch_bound`) if ``prefetch`` (a constant at each call)."""
    for p in range(np.uint64(0), np.uint64(end), np.uint64(4)):
        if prefetch:
            _prefetch_bound(flat, rows, pi, pj, pcode, psr, p)
        if alpha == 2.0:
            _harmonic_bound4(rows, flat, pi, pj, pcode, psr, p, shift, k)
        else:
            _hertzian_bound4(rows, flat, pi, pj, pcode, psr, p, shift, k)


@njit(cache=True, error_model="numpy")
def gershgorin(pos, pi, pj, pcode, psr, npairs, shift, k, alpha, rowsum):
    """Upper bound of the largest Hessian eigenvalue (block Gershgorin), k / d0^2.

    lambda_max <= max_i 2 sum_{contacts c of i} max(kn_c, |kt_c|), with
    kn = (alpha-1) k delta^(alpha-2), kt = -k delta^(alpha-1) / r.
    ``rowsum`` (N,) gets the row sums.  Coincident centres give inf.
    """
    n = pos.shape[0]
    rows = np.ascontiguousarray(rowsum)        # itself when contiguous (the vector groups)
    for i in range(n):
        rows[i] = 0.0
    am1 = alpha - 1.0
    # one loop per law, without pow for harmonic and Hertzian contacts (a pow call per
    # pair made this bound cost as much as the rest of a list build); branch-free: a
    # pair out of contact or with its own image adds 0
    # harmonic and Hertzian: groups of four pairs as vector IR (_bound_step4), the same bits
    start = 0
    if alpha == 2.0 or alpha == 2.5:
        flat = np.ascontiguousarray(pos).reshape(-1)
        start = npairs // 4 * 4
        # two copies of the loop (a flag tested inside cost ~0.7 ns per disk at N = 8192)
        if n >= SWEEP_PREFETCH_MIN_DISKS:
            _bound_groups(rows, flat, pi, pj, pcode, psr, start, shift, k, alpha, True)
        else:
            _bound_groups(rows, flat, pi, pj, pcode, psr, start, shift, k, alpha, False)
    if alpha == 2.0:
        for p in range(start, npairs):
            i, j, dx, dy, r, d = _pair_overlap(pos, pi, pj, pcode, psr, p, shift)
            d = max(d, 0.0)
            _add_row_bound(rows, i, j, max(k, k * d / r), d > 0.0 and i != j)
    elif alpha == 2.5:
        for p in range(start, npairs):
            i, j, dx, dy, r, d = _pair_overlap(pos, pi, pj, pcode, psr, p, shift)
            d = max(d, 0.0)
            sd = math.sqrt(d)
            _add_row_bound(rows, i, j, max(1.5 * k * sd, k * (d * sd) / r),
                           d > 0.0 and i != j)
    else:
        for p in range(npairs):
            i, j, dx, dy, r, d = _pair_overlap(pos, pi, pj, pcode, psr, p, shift)
            if d > 0.0 and i != j:
                _add_row_bound(rows, i, j, max(am1 * k * d ** (alpha - 2.0),
                                                 k * d ** am1 / r), True)
    if not rowsum.flags.c_contiguous:
        rowsum[:] = rows
    top = 0.0
    for i in range(n):
        top = max(top, rows[i])
    return 2.0 * top


@njit(cache=True, error_model="numpy")
def _fold_displacement(base, du):
    """base += du, du = 0: the displacement since the build joins the total at a build."""
    for i in range(base.shape[0]):
        base[i, 0] += du[i, 0]
        base[i, 1] += du[i, 1]
        du[i, 0] = 0.0
        du[i, 1] = 0.0


@njit(cache=True, error_model="numpy")
def scatter_rows(a, perm, out):
    """out[perm[i]] = a[i] for the rows of (N, 2) arrays: the state back in the atoms' order.

    At N = 1e6 numpy's ``out[perm] = a`` took 16 ms, this loop ~3.5 (the
    driver does it at every return to ``atoms``).
    """
    for i in range(perm.shape[0]):
        o = perm[i]
        out[o, 0] = a[i, 0]
        out[o, 1] = a[i, 1]


@njit(cache=True, error_model="numpy")
def _permute_state(order, pos, base, du, radii, perm, pos_out, base_out, radii_out, perm_out):
    """Row i of the ``*_out`` arrays = row ``order[i]`` of pos, base + du, radii, perm; du = 0.

    One pass reads each old array once and writes each new one once (~128
    bytes per disk; the in-place permutation through a scratch array moved
    ~224).  base_out = base + du: the total non-affine displacement at the
    build (du: since the last one, zero from here).
    """
    for i in range(order.shape[0]):
        o = order[i]
        pos_out[i, 0] = pos[o, 0]
        pos_out[i, 1] = pos[o, 1]
        base_out[i, 0] = base[o, 0] + du[o, 0]
        base_out[i, 1] = base[o, 1] + du[o, 1]
        radii_out[i] = radii[o]
        perm_out[i] = perm[o]
    du[:] = 0.0


@njit(cache=True, error_model="numpy")
def rebuild(pos, base, du, radii, perm, pos_out, base_out, radii_out, perm_out, iscr,
            cell_start_buf, Lx, Ly, xy, skin, pi, pj, pcode, psr, band_pairs, rows, threads=1):
    """Wrap, reduce the tilt, sort particles by cell, rebuild the pair list.

    The non-affine displacement since the last build ``du`` joins the total
    at that build (base + du; du = 0).  With a cell list the state is
    written in cell order (ties by original id, so the order does not
    depend on the history) into ``pos_out``, ``base_out``, ``radii_out``,
    ``perm_out``, which then hold it (the caller swaps them with pos, base,
    radii, perm; ``iscr`` is scratch); with a brute-force list (box under
    3 cells a side) pos and base are updated in place.  Returns (npairs
    found, number of bands, image ranges ka, kb, number of cell rows in
    ``rows`` (0: none, brute-force list or too few rows), reduced tilt,
    whether the state moved to the ``*_out`` arrays); npairs >= capacity
    means: grow the pair arrays and repeat.  With ``threads`` > 1 the cell
    list's search runs on that many of numba's threads
    (:func:`build_pairs_cells_threads`: the same list).
    """
    n = pos.shape[0]
    xy = reduce_tilt(xy, Lx)
    if n >= SWEEP_PREFETCH_MIN_DISKS:
        _wrap_flat_moved(pos.reshape(-1), Lx, Ly, xy)
    else:
        _wrap_flat(pos.reshape(-1), Lx, Ly, xy)
    rmax = 0.0
    for i in range(n):
        rmax = max(rmax, radii[i])
    ncx, ncy = _cell_grid_jit(Lx, Ly, xy, 2.0 * rmax + skin)
    if ncx < 3 or ncy < 3:
        _fold_displacement(base, du)
        npairs, nbands, ka, kb = build_pairs_brute(pos, radii, Lx, Ly, xy, skin, pi, pj, pcode,
                                                   psr, band_pairs)
        return npairs, nbands, ka, kb, 0, xy, False
    ncell = ncx * ncy
    cell_start = cell_start_buf[:ncell + 1] if cell_start_buf.shape[0] > ncell \
        else np.empty(ncell + 1, np.int64)
    order = iscr[:n]
    cell_sort(pos, Lx, Ly, xy, ncx, ncy, perm, order, cell_start)
    _permute_state(order, pos, base, du, radii, perm, pos_out, base_out, radii_out, perm_out)
    if threads > 1:
        npairs, nbands, ka, kb = build_pairs_cells_threads(pos_out, radii_out, cell_start, ncx,
                                                           ncy, Lx, Ly, xy, skin, pi, pj, pcode,
                                                           psr, band_pairs, rows, threads)
    else:
        npairs, nbands, ka, kb = build_pairs_cells(pos_out, radii_out, cell_start, ncx, ncy,
                                                   Lx, Ly, xy, skin, pi, pj, pcode, psr,
                                                   band_pairs, rows)
    return npairs, nbands, ka, kb, ncy if rows.shape[0] >= ncy else 0, xy, True


@njit(cache=True, error_model="numpy")
def _displacement_row(out, base, du, inv):
    """One displacement sample base + du, component-major in the atoms' order: ``out`` (2, N) x and y, or (1, N) y only.

    Gathered through ``inv`` (row of each atom): sequential writes, twice as
    fast as scattering through ``perm`` at N = 8192.
    """
    if out.shape[0] == 2:
        for o in range(inv.shape[0]):
            i = inv[o]
            out[0, o] = base[i, 0] + du[i, 0]
            out[1, o] = base[i, 1] + du[i, 1]
    else:
        for o in range(inv.shape[0]):
            i = inv[o]
            out[0, o] = base[i, 1] + du[i, 1]


@njit(cache=True, error_model="numpy")
def _inverse_order(perm, inv, stamp, builds):
    """``inv[perm[i]] = i``, unless already done since list build number ``builds`` (``stamp``)."""
    if stamp[0] != builds:
        for i in range(perm.shape[0]):
            inv[perm[i]] = i
        stamp[0] = builds


@njit(cache=True, error_model="numpy")
def _due_recorders(g, rec_kind, rec_interval, rec_next):
    """Bit masks (stress, displacement, whole-configuration) of the recorders due at step g; advances them."""
    smask = 0
    dmask = 0
    fmask = 0
    for r in range(rec_kind.shape[0]):
        if rec_next[r] == g:
            rec_next[r] += rec_interval[r]
            if rec_kind[r] == REC_STRESS:
                smask |= 1 << r
            elif rec_kind[r] == REC_DISPLACEMENT:
                dmask |= 1 << r
            else:
                fmask |= 1 << r
    return smask, dmask, fmask


@njit(cache=True, error_model="numpy")
def run_steps(nsteps, step0, pos_buf, base_buf, du, forces, radii_buf, perm_buf, iscr,
              cell_start_buf,
              pi, pj, pcode, psr, band_pairs, rows, shift, splits, counts, fstate, istate,
              Lx, Ly, k, alpha, dt, eta, rate, skin, srmax, check, sweep, leave_last,
              rec_kind, rec_interval, rec_next, rec_fill, rs_steps, rs_mask, rs_vals,
              rd_steps, rd_mask, rd_strain, rd_vals, frames, vir):
    """Advance the overdamped Lees-Edwards dynamics by up to ``nsteps`` steps.

    One step (forward Euler, forces at the start of the step):

        r_i += dt * (rate * y_i e_x + F_i / eta);   xy += rate * dt * Ly

    with the pair list rebuilt before the force evaluation whenever the
    Verlet criterion 2 max|du| + |d gamma| (srmax + skin) < skin failed
    (du: non-affine displacement since the last build; d gamma: strain since).
    Positions, displacement at the last build, radii and original ids are
    row ``istate[PARITY]`` of ``pos_buf`` (2, N, 2), ``base_buf`` (2, N, 2),
    ``radii_buf`` (2, N), ``perm_buf`` (2, N): a list build writes them in
    the new cell order into the other row and flips ``istate[PARITY]``.
    A pair out of the list was farther than R_i + R_j + skin at the build;
    its separation has since changed by at most that bound, so it cannot touch.

    The forces of a configuration are evaluated right after the move that
    made it (``istate[FORCES_VALID]``), so a call ends with the forces, and
    the samples, of its last configuration: the call first makes the forces
    of the current configuration (step ``step0``) valid, then takes up to
    ``nsteps`` steps.  ``nsteps = 0`` only does the first part.  Forces are a
    function of the positions and the list, so re-evaluating them (after a
    resume) gives the same bits.

    Recorders r (``rec_kind``, ``rec_interval``, ``rec_next``: next due
    step, advanced here) sample step g when ``rec_next[r] == g``: stress
    rows (strain, tau_xx, tau_yy, tau_xy) go to ``rs_vals`` with the step
    and the mask of due recorders; displacement rows (strain, the non-affine
    displacement base + du in original order, component-major: ``rd_vals``
    (rows, 2, N) x and y or (rows, 1, N) y only) to ``rd_*``.  ``rec_fill``
    counts the rows written; when
    a buffer is full the call returns STATUS_RECORDS after that sample.
    Whole-configuration recorders get their rows from
    :func:`sample_frames` (buffers ``frames``).

    One step is a pass over the pairs, its forces scattered in list order,
    and a vectorised move.  With one block (``counts.shape[0] == 1``) both
    are serial kernels (:func:`pair_forces_serial`, its sqrt and divide
    4-wide, and :func:`move_serial`), which never start numba's threading
    layer; with several, :func:`pair_forces_threads` (even bands, then odd
    bands, split between the threads) and :func:`move` run on one numba
    thread per block.  The result does not depend on the number of blocks
    or threads, bit for bit.  ``counts`` (nblock, >= 3), ``splits`` (2,
    nblock + 1) and ``vir`` (MAX_BANDS, 3) are scratch; ``band_pairs``
    (MAX_BANDS + 1,) and ``rows`` (R, 4) belong to the list.

    With ``sweep``, a step whose configuration has nothing to sample (and
    not the last of the call) is one sweep over the cell rows
    (:func:`fused_step`, :func:`fused_step_threads`: each row's pairs, then
    its move), the same bits as the pass and the move; on several threads
    the steps up to the next sample, the call's last step or
    STEPS_PER_REGION are one parallel region (:func:`fused_steps_threads`),
    which ends early after a step that makes a list build due.  List
    builds search on the threads (``rebuild(..., threads)``).

    With ``leave_last`` a call that took all its ``nsteps`` (> 0) steps
    returns without evaluating the forces of its last configuration
    (``istate[FORCES_VALID]`` stays 0): the next call evaluates them, in its
    first sweep when that configuration has nothing to sample, instead of a
    pair pass here and a move alone there (the driver's calls in the middle
    of a run, every 20 steps at N = 1e6).  Forces, samples and list builds
    are those of one long call, bit for bit.

    With ``check``, every list build also bounds the largest Hessian
    eigenvalue (Gershgorin); if dt lambda / eta >= 2 may hold and the skip
    counter ``istate[CHECK_SKIP]`` is 0, the call returns STATUS_CHECK right
    after the build, before the force evaluation, for the caller to verify.

    Returns (status, steps_done, worst_particle).  After STATUS_OVERFLOW,
    STATUS_CHECK and STATUS_RECORDS the call can simply be repeated (with
    larger pair arrays, after the check, after draining the buffers).
    STATUS_BAD_POSITION: row ``worst`` had a NaN/inf position at a list build.
    """
    parity = istate[PARITY]
    pos = pos_buf[parity]
    base = base_buf[parity]
    radii = radii_buf[parity]
    perm = perm_buf[parity]
    n = pos.shape[0]
    xy = fstate[XY]
    strain = fstate[STRAIN]
    dstrain = rate * dt
    dxy = rate * dt * Ly
    c = dt / eta
    lim2 = srmax * srmax
    pos_flat = pos.reshape(-1)
    forces_flat = forces.reshape(-1)
    du_flat = du.reshape(-1)
    # scratch of the threads' regions of several steps (fused_steps_threads)
    nregion = STEPS_PER_REGION if counts.shape[0] > 1 and sweep else 0
    ring = np.empty((nregion, MAX_RUNS, counts.shape[1]), np.int64)
    shifts = np.empty((nregion, shift.shape[0]), np.float64)
    far2s = np.empty(nregion, np.float64)
    region_splits = np.zeros((3, MAX_RUNS * FLAG_STRIDE if nregion > 0 else 0), np.int64)
    done = 0
    while True:
        moved = False
        last = counts
        nmoved = 1
        if istate[FORCES_VALID] == 0:
            if leave_last and done == nsteps and done > 0:
                return STATUS_OK, done, -1
            if istate[NEED_REBUILD] != 0:
                bad = first_nonfinite(pos)
                if bad >= 0:
                    return STATUS_BAD_POSITION, done, bad
                other = 1 - parity
                npairs, nbands, ka, kb, nrows, xy, swapped = rebuild(
                    pos, base, du, radii, perm, pos_buf[other], base_buf[other],
                    radii_buf[other], perm_buf[other], iscr, cell_start_buf, Lx, Ly, xy, skin,
                    pi, pj, pcode, psr, band_pairs, rows, counts.shape[0])
                if swapped:
                    parity = other
                    istate[PARITY] = parity
                    pos = pos_buf[parity]
                    base = base_buf[parity]
                    radii = radii_buf[parity]
                    perm = perm_buf[parity]
                    pos_flat = pos.reshape(-1)
                fstate[XY] = xy
                if npairs >= pj.shape[0]:
                    # (a list that fills the arrays may have lost its last pair: _scan)
                    istate[NEEDED] = npairs + 1
                    return STATUS_OVERFLOW, done, -1
                istate[NPAIRS] = npairs
                istate[NBANDS] = nbands
                istate[IMAGE_KA] = ka
                istate[IMAGE_KB] = kb
                istate[NROWS] = nrows
                istate[NEED_REBUILD] = 0
                istate[NREBUILDS] += 1
                fstate[STRAIN_REF] = strain
                if check:
                    if istate[CHECK_SKIP] > 0:
                        istate[CHECK_SKIP] -= 1
                    else:
                        image_shifts(ka, kb, Lx, Ly, xy, shift)
                        # the buffer the state left is the row sums' scratch
                        if dt * gershgorin(pos, pi, pj, pcode, psr, npairs, shift, k, alpha,
                                           pos_buf[1 - parity].reshape(-1)[:n]) >= 2.0 * eta:
                            return STATUS_CHECK, done, -1
            npairs = istate[NPAIRS]
            nbands = istate[NBANDS]
            nrows = istate[NROWS]
            g = step0 + done
            smask, dmask, fmask = _due_recorders(g, rec_kind, rec_interval, rec_next)
            image_shifts(istate[IMAGE_KA], istate[IMAGE_KB], Lx, Ly, xy, shift)
            if sweep and done < nsteps and smask == 0 and dmask == 0 and fmask == 0 and nrows > 0:
                # nothing to sample at this configuration: its forces and the move in one sweep
                far2 = _far2(skin, strain + dstrain - fstate[STRAIN_REF], srmax)
                if counts.shape[0] == 1 or nbands < 2:
                    # (one band: nothing for a second thread)
                    fused_step(pos_flat, forces_flat, du_flat, pi, pj, pcode, psr,
                               rows, nrows, nbands, shift, k, alpha, c, dstrain, lim2, far2,
                               counts)
                else:
                    # the steps up to the next sample or the end of the call in one region
                    m = min(nsteps - done, nregion, _steps_to_sample(g, rec_next))
                    x = xy
                    e = strain
                    for r in range(m):
                        image_shifts(istate[IMAGE_KA], istate[IMAGE_KB], Lx, Ly, x, shifts[r])
                        far2s[r] = _far2(skin, e + dstrain - fstate[STRAIN_REF], srmax)
                        x += dxy
                        e += dstrain
                    nmoved = fused_steps_threads(m, pos_flat, forces_flat, du_flat, pi, pj,
                                                 pcode, psr, band_pairs, rows, nrows, nbands,
                                                 shifts, k, alpha, c, dstrain, lim2, far2s,
                                                 ring, region_splits, counts.shape[0])
                    last = ring[nmoved - 1]
                moved = True
            else:
                if counts.shape[0] == 1:
                    pair_forces_serial(pos_flat, forces_flat, pi, pj, pcode, psr, band_pairs,
                                       nbands, shift, k, alpha, vir, smask != 0)
                else:
                    pair_forces_threads(pos_flat, forces_flat, pi, pj, pcode, psr, band_pairs,
                                        nbands, shift, k, alpha, vir, smask != 0, splits)
                istate[FORCES_VALID] = 1
                if _record_samples(g, smask, dmask, fmask, strain, xy, Lx, Ly, eta, pos, forces,
                                   base, du, perm, istate[NREBUILDS], pi, pj, pcode, psr,
                                   npairs, shift, nbands, vir, rec_kind, rec_fill, rs_steps,
                                   rs_mask, rs_vals, rd_steps, rd_mask, rd_strain, rd_vals,
                                   frames):
                    return STATUS_RECORDS, done, -1
        if not moved:
            if done == nsteps:
                return STATUS_OK, done, -1
            far2 = _far2(skin, strain + dstrain - fstate[STRAIN_REF], srmax)
            if counts.shape[0] == 1:
                move_serial(pos_flat, forces_flat, du_flat, c, dstrain, lim2, far2,
                            counts)
            else:
                move(pos_flat, forces_flat, du_flat, c, dstrain, lim2, far2, counts)
        istate[FORCES_VALID] = 0
        for r in range(nmoved):
            done += 1
            xy += dxy
            strain += dstrain
        fstate[XY] = xy
        fstate[STRAIN] = strain
        nfar = 0
        bad = -1
        for t in range(last.shape[0]):
            nfar += last[t, 0]
            bad = max(bad, last[t, 2])
        if bad >= 0:
            if math.isfinite(pos[bad, 0] + pos[bad, 1] + du[bad, 0] + du[bad, 1]):
                return STATUS_RUNAWAY, done, bad
            return STATUS_NONFINITE, done, bad
        if nfar > 0:
            istate[NEED_REBUILD] = 1


@njit(cache=True, error_model="numpy")
def _steps_to_sample(g, rec_next):
    """Configurations g, g + 1, ... before the next one a recorder samples (from g + 1 on)."""
    m = 1 << 62
    for r in range(rec_next.shape[0]):
        if rec_next[r] > g:
            m = min(m, rec_next[r] - g)
    return m


@njit(cache=True, error_model="numpy")
def _far2(skin, dgamma, srmax):
    """far^2 of the Verlet criterion 2 |du| + |d gamma| (srmax + skin) < skin: a disk is far
    when |du|^2 >= far2 (du: its non-affine displacement since the build, d gamma: the strain
    since; far2 = 0 when the strain alone used up the skin)."""
    far = 0.5 * (skin - abs(dgamma) * (srmax + skin))
    return far * far if far > 0.0 else 0.0


@njit(cache=True, error_model="numpy")
def _record_samples(g, smask, dmask, fmask, strain, xy, Lx, Ly, eta, pos, forces, base, du, perm,
                    builds, pi, pj, pcode, psr, npairs, shift, nbands, vir, rec_kind, rec_fill,
                    rs_steps, rs_mask, rs_vals, rd_steps, rd_mask, rd_strain, rd_vals, frames):
    """Rows of the recorders due at step g (masks of :func:`_due_recorders`); True when a
    buffer is full.  ``builds``: the list builds so far (the atoms' rows change only there)."""
    full = False
    if smask != 0:
        txx = 0.0
        tyy = 0.0
        txy = 0.0
        for t in range(nbands):            # the bands' sums in list order: any thread count
            txx += vir[t, 0]
            tyy += vir[t, 1]
            txy += vir[t, 2]
        row = rec_fill[REC_STRESS]
        rs_steps[row] = g
        rs_mask[row] = smask
        rs_vals[row, REC_STRAIN] = strain
        rs_vals[row, REC_TXX] = txx
        rs_vals[row, REC_TYY] = tyy
        rs_vals[row, REC_TXY] = txy
        rec_fill[REC_STRESS] = row + 1
        full = row + 1 == rs_steps.shape[0]
    if dmask != 0:
        row = rec_fill[REC_DISPLACEMENT]
        rd_steps[row] = g
        rd_mask[row] = dmask
        rd_strain[row] = strain
        inv = frames[-2][0]            # (scratch: the atoms' rows; perm changes at builds only)
        _inverse_order(perm, inv, frames[-1], builds)      # (the last two: scratch, inv_stamp)
        _displacement_row(rd_vals[row], base, du, inv)
        rec_fill[REC_DISPLACEMENT] = row + 1
        full = full or row + 1 == rd_steps.shape[0]
    if fmask != 0:
        full = sample_frames(fmask, g, strain, xy, Lx, Ly, eta, pos, forces, perm, builds, pi,
                             pj, pcode, psr, npairs, shift, rec_kind, rec_fill, frames) or full
    return full


def set_threads(threads):
    """Set numba's thread count; returns the previous one (for scoped use)."""
    previous = numba.get_num_threads()
    numba.set_num_threads(max(1, min(int(threads), numba.config.NUMBA_NUM_THREADS)))
    return previous


# ---------------------------------------------------------------------------- whole-configuration samplers
# Compiled samplers of whole-configuration observables, called by :func:`._kernels.run_steps`.
#
# At a step where a ``"velocity_grid"`` or ``"mobile"`` recorder is due, the
# step loop calls :func:`sample_frames` with the forces of that configuration
# (velocities F/eta, as :meth:`OverdampedShear.frame` gives them) and the pair
# list, and these functions write one row per due recorder into the buffers of
# :class:`.recording.Recordings`, so that no frame is built in Python:
#
# ``"velocity_grid"``
#     the transverse velocities v_y and the particle counts binned on a grid
#     of ``nx x ny`` cells shifted by a per-sample offset (the inputs of the
#     grid estimator of C(x), :func:`shearjam.analysis.correlation.grid_pair_sums`),
#     and sum v_y^2; or (``pair_sums``) only the folded row pair sums of those two
#     fields (:func:`_grid_pair_sums`; binned into a few scratch grids, summed
#     a few samples at a time: :func:`flush_pair_sums`);
# ``"mobile"``
#     the mobile particles (|F/eta| above a speed), their clusters over the
#     contacts (union-find; labels numbered by the smallest particle id of each
#     cluster, as ``scipy.sparse.csgraph.connected_components`` numbers them),
#     the cluster-size histogram and the wrapped positions (for a snapshot).
#
# Particles are visited in their original order and positions are wrapped
# into the cell of the reduced tilt exactly as the driver's frames are, so the
# rows equal what the Python estimators compute from ``frame()`` to rounding.
# The buffers come as one tuple (``frames`` of :func:`sample_frames`), in the
# order of :data:`.recording.FRAME_BUFFERS`.


@njit(cache=True, error_model="numpy")
def _find(parent, a):
    """Root of a in the union-find forest ``parent`` (path halving)."""
    while parent[a] != a:
        parent[a] = parent[parent[a]]
        a = parent[a]
    return a


@njit(cache=True, error_model="numpy")
def _velocity_grid(r, geom, offsets, cursor, wrapped, inv, forces, eta, Lx, Ly, xyd, g):
    """Bin v_y and counts of recorder r's next sample into ``g`` (2, >= nx ny); returns sum v_y^2.

    The cells are floors of quotients by the reciprocals of the cell sizes;
    :func:`_floor_quotient` divides where a quotient is within 1e-9 of an
    integer, but LLVM computes that division for every disk (two divisions
    a disk, ~1/4 of the binning's time), so here the margin is only tested
    (:func:`_floor_near`) and a sample with any quotient that close (~4e-6
    of the samples at N = 1024) is binned again by :func:`_velocity_grid_exact`,
    the function this one equals bit for bit.
    """
    n = wrapped.shape[0]
    nx = int(geom[r, 0])
    ny = int(geom[r, 1])
    hx = geom[r, 2]
    hy = geom[r, 3]
    c = cursor[r]
    ox = offsets[r, c, 0] * hx
    oy = offsets[r, c, 1] * hy
    iLx = 1.0 / Lx
    iLy = 1.0 / Ly
    ihx = 1.0 / hx
    ihy = 1.0 / hy
    for q in range(nx * ny):
        g[0, q] = 0.0
        g[1, q] = 0.0
    s = 0.0
    near = False
    for o in range(n):
        x, y = _wrap_point(wrapped[o, 0] + ox, wrapped[o, 1] + oy, Lx, Ly, xyd, iLx, iLy)
        # x % Lx (Python's modulo) without the fmod call: exact for -Lx <= x < 2 Lx
        if x < 0.0:
            x = x + Lx if x >= -Lx else x % Lx
        elif x >= Lx:
            x = x - Lx if x < 2.0 * Lx else x % Lx
        fy, near_y = _floor_near(y, ihy)
        fx, near_x = _floor_near(x, ihx)
        near = near | near_y | near_x
        cell = _cell_index(fy, ny) * nx + _cell_index(fx, nx)
        f = forces[inv[o], 1]
        vy = f if eta == 1.0 else f / eta
        g[0, cell] += vy
        g[1, cell] += 1.0
        s += vy * vy
    if near:
        return _velocity_grid_exact(r, geom, offsets, cursor, wrapped, inv, forces, eta, Lx, Ly,
                                    xyd, g)
    cursor[r] = c + 1
    return s


@njit(cache=True, error_model="numpy")
def _velocity_grid_exact(r, geom, offsets, cursor, wrapped, inv, forces, eta, Lx, Ly, xyd, g):
    """:func:`_velocity_grid` with every quotient near an integer divided (:func:`_floor_quotient`)."""
    n = wrapped.shape[0]
    nx = int(geom[r, 0])
    ny = int(geom[r, 1])
    hx = geom[r, 2]
    hy = geom[r, 3]
    c = cursor[r]
    cursor[r] = c + 1
    ox = offsets[r, c, 0] * hx
    oy = offsets[r, c, 1] * hy
    iLx = 1.0 / Lx
    iLy = 1.0 / Ly
    ihx = 1.0 / hx
    ihy = 1.0 / hy
    for q in range(nx * ny):
        g[0, q] = 0.0
        g[1, q] = 0.0
    s = 0.0
    for o in range(n):
        x, y = _wrap_point(wrapped[o, 0] + ox, wrapped[o, 1] + oy, Lx, Ly, xyd, iLx, iLy)
        if x < 0.0:
            x = x + Lx if x >= -Lx else x % Lx
        elif x >= Lx:
            x = x - Lx if x < 2.0 * Lx else x % Lx
        cell = (_cell_index(_floor_quotient(y, hy, ihy), ny) * nx
                + _cell_index(_floor_quotient(x, hx, ihx), nx))
        f = forces[inv[o], 1]
        vy = f if eta == 1.0 else f / eta
        g[0, cell] += vy
        g[1, cell] += 1.0
        s += vy * vy
    return s


@njit(cache=True, error_model="numpy", inline="always")
def _cell_index(f, n):
    """``int(f) % n`` (Python's modulo) of an integral float ``f``, without the integer division for 0 <= f < n."""
    c = int(f)
    if c < 0 or c >= n:
        c %= n
    return c


#: Relative margin of the samplers' short cuts, far above their rounding: a quotient this close
#: to an integer is divided exactly (_floor_quotient), a point this close to the cell's edge is
#: wrapped in full (_wrap_point), a speed this close to the mobile threshold takes hypot (_mobile).
_MARGIN = 1e-9


@njit(cache=True, error_model="numpy", inline="always")
def _floor_quotient(a, b, inv_b):
    """``floor(a / b)`` by the reciprocal ``inv_b = 1 / b``, dividing only near an integer.

    a * inv_b differs from the rounded a / b by a few ulps, so their floors
    differ only within ~1e-15 of an integer; there (within 1e-9) the
    division is done: the result is floor(a / b) exactly, for any a.
    """
    q = a * inv_b
    f = math.floor(q)
    if q - f < _MARGIN or q - f > 1.0 - _MARGIN:
        f = math.floor(a / b)
    return f


@njit(cache=True, error_model="numpy", inline="always")
def _floor_near(a, inv_b):
    """``(floor(a * inv_b), near)``: the floor of :func:`_floor_quotient` unless ``near``
    (the product within its margin of an integer, where that function divides)."""
    q = a * inv_b
    f = math.floor(q)
    d = q - f
    return f, (d < _MARGIN) | (d > 1.0 - _MARGIN)


@njit(cache=True, error_model="numpy", inline="always")
def _wrap_point(x, y, Lx, Ly, xy, iLx, iLy):
    """:func:`wrap_positions` of one point, the same bits, without its divisions for a point inside the cell.

    Inside the cell (0 <= y < Ly and 0 <= (x - y xy / Ly) / Lx < 1) the wrap
    moves nothing: the floors are 0 and x - 0 xy is returned (its bits).
    The test uses the reciprocals ``iLx``, ``iLy``, with a margin of 1e-9
    (far above their rounding); a point near an edge, or outside, takes
    the full wrap.
    """
    if 0.0 <= y < Ly:
        u = (x - y * iLy * xy) * iLx
        if _MARGIN < u < 1.0 - _MARGIN:
            return x - 0.0 * xy, y
    ny = math.floor(y / Ly)
    y = y - ny * Ly
    x = x - ny * xy
    if y >= Ly:      # rounding of a tiny negative y
        y -= Ly
        x -= xy
    nx = math.floor((x - y / Ly * xy) / Lx)
    return x - nx * Lx, y


@njit(cache=True, error_model="numpy")
def _mobile(r, row, speed, inv, forces, eta, pos, pi, pj, pcode, psr, npairs, perm, shift,
            scratch, labels, hist):
    """Mobile particles of recorder r, their clusters and size histogram into row ``row``."""
    n = inv.shape[0]
    parent = scratch[1]
    rank_of = scratch[2]
    size = scratch[3]
    lab = labels[row]
    count = 0
    # |v| > speed decided on |v|^2 away from the threshold (hypot is a library call); within
    # 1e-9 of it, or where |v|^2 may have under- or overflowed, by hypot: the same decisions
    s2 = speed[r] * speed[r]
    above = s2 * (1.0 + _MARGIN)
    below = s2 * (1.0 - _MARGIN)
    for o in range(n):
        i = inv[o]
        vx = forces[i, 0] if eta == 1.0 else forces[i, 0] / eta
        vy = forces[i, 1] if eta == 1.0 else forces[i, 1] / eta
        h2 = vx * vx + vy * vy
        if above < h2 < math.inf:
            mobile = True
        elif 1e-280 < h2 < below:
            mobile = False
        else:
            mobile = math.hypot(vx, vy) > speed[r]
        lab[o] = 1 if mobile else -1
        count += mobile
        parent[o] = o
        rank_of[o] = -1
    for p in range(npairs):
        # only pairs of two mobile disks join clusters: test that before the overlap's sqrt
        a = perm[pi[p]]
        b = perm[pj[p]]
        if lab[a] > 0 and lab[b] > 0:
            _, _, _, _, _, d = _pair_overlap(pos, pi, pj, pcode, psr, p, shift)
            if d > 0.0:
                ra = _find(parent, a)
                rb = _find(parent, b)
                if ra < rb:
                    parent[rb] = ra
                elif rb < ra:
                    parent[ra] = rb
    # roots are the smallest member of each cluster: number clusters in order of it
    nclusters = 0
    for o in range(n):
        if lab[o] > 0:
            root = _find(parent, o)
            if rank_of[root] < 0:
                rank_of[root] = nclusters
                size[nclusters] = 0
                nclusters += 1
            lab[o] = rank_of[root]
            size[lab[o]] += 1
    h = hist[row]
    for s in range(n + 1):
        h[s] = 0
    for c in range(nclusters):
        h[size[c]] += 1
    return count


@njit(cache=True, error_model="numpy")
def sample_frames(fmask, g, strain, xy, Lx, Ly, eta, pos, forces, perm, builds, pi, pj, pcode,
                  psr, npairs, shift, rec_kind, rec_fill, frames):
    """Rows of the ``"velocity_grid"`` and ``"mobile"`` recorders due at step g (bits of ``fmask``).

    ``builds``: the list builds so far (the inverse of ``perm`` is made again only after one).

    Returns True when a buffer has no room left for another sample of every
    recorder of its kind (the caller then returns STATUS_RECORDS).
    """
    (geom, offsets, cursor, vg_steps, vg_rec, vg_strain, vg_sumsq, vg_grid, vg_pairs, vg_scratch,
     vg_pending, pair_ext64, pair_ext32, pair_total,
     speed, mb_steps, mb_rec, mb_strain, mb_xy, mb_count, mb_hist, mb_labels, mb_pos,
     wrapped, scratch, inv_stamp) = frames
    n = pos.shape[0]
    inv = scratch[0]
    _inverse_order(perm, inv, inv_stamp, builds)
    xyd = reduce_tilt(xy, Lx)
    iLx = 1.0 / Lx
    iLy = 1.0 / Ly
    # the frame's positions: original order, wrapped into the cell of the reduced tilt
    for o in range(n):
        i = inv[o]
        wrapped[o, 0], wrapped[o, 1] = _wrap_point(pos[i, 0], pos[i, 1], Lx, Ly, xyd, iLx, iLy)
    n_grid = 0
    n_mobile = 0
    for r in range(rec_kind.shape[0]):
        kind = rec_kind[r]
        if kind == REC_VGRID:
            n_grid += 1
        elif kind == REC_MOBILE:
            n_mobile += 1
        if (fmask >> r) & 1 == 0:
            continue
        if kind == REC_VGRID:
            row = rec_fill[REC_VGRID]
            vg_steps[row] = g
            vg_rec[row] = r
            vg_strain[row] = strain
            if geom[r, GEOM_PAIR_SUMS] != 0.0:
                # only the grid's row pair sums are kept (2 (nx // 2 + 1) numbers a sample, not
                # 2 nx ny cells of a cold row); grids wait in a few cache-resident slots and
                # are summed together (one sum at a time between steps cost ~1.6x as much)
                q = vg_pending[0]
                vg_sumsq[row] = _velocity_grid(r, geom, offsets, cursor, wrapped, inv, forces,
                                               eta, Lx, Ly, xyd, vg_scratch[q])
                vg_pending[1 + q] = row
                vg_pending[0] = q + 1
                if q + 1 == vg_scratch.shape[0]:
                    flush_pair_sums(geom, vg_rec, vg_pairs, vg_scratch, vg_pending, pair_ext64,
                                    pair_ext32, pair_total)
            else:
                vg_sumsq[row] = _velocity_grid(r, geom, offsets, cursor, wrapped, inv, forces,
                                               eta, Lx, Ly, xyd, vg_grid[row])
            rec_fill[REC_VGRID] = row + 1
        elif kind == REC_MOBILE:
            row = rec_fill[REC_MOBILE]
            mb_steps[row] = g
            mb_rec[row] = r
            mb_strain[row] = strain
            mb_xy[row] = xyd
            mb_count[row] = _mobile(r, row, speed, inv, forces, eta, pos, pi, pj, pcode, psr,
                                    npairs, perm, shift, scratch, mb_labels, mb_hist)
            for o in range(n):
                mb_pos[row, o, 0] = wrapped[o, 0]
                mb_pos[row, o, 1] = wrapped[o, 1]
            rec_fill[REC_MOBILE] = row + 1
    return ((n_grid > 0 and rec_fill[REC_VGRID] + n_grid > vg_steps.shape[0])
            or (n_mobile > 0 and rec_fill[REC_MOBILE] + n_mobile > mb_steps.shape[0])
            or (n_grid > 0 and _offsets_left(cursor, rec_kind, offsets.shape[1]) < 1))


@njit(cache=True, error_model="numpy")
def _grid_pair_sums(nx, ny, grid, pairs, ext64, ext32, total):
    """Folded row pair sums (self pairs included) of the v_y and count fields of ``grid`` (2, >= nx ny)
    into ``pairs[0]`` and ``pairs[1]`` (>= nx // 2 + 1 each): what the analysis makes of the grid
    (:func:`field_pair_sums`, the count field as counts), bit for bit."""
    cells = nx * ny
    lags = nx // 2 + 1
    field_pair_sums(grid[0, :cells].reshape((ny, nx)), pairs[0, :lags], False, ext64, ext32, total)
    field_pair_sums(grid[1, :cells].reshape((ny, nx)), pairs[1, :lags], True, ext64, ext32, total)


@njit(cache=True, error_model="numpy")
def flush_pair_sums(geom, vg_rec, vg_pairs, vg_scratch, vg_pending, ext64, ext32, total):
    """The row pair sums of the grids waiting in ``vg_scratch`` into their rows of ``vg_pairs``.

    ``vg_pending``: their number, then their rows (the grid of slot q is row
    ``vg_pending[1 + q]``'s, of recorder ``vg_rec[row]``).  Called by
    :func:`sample_frames` when every slot is taken and by the caller before
    it reads ``vg_pairs`` (:meth:`.recording.Recordings.drain`).
    """
    for q in range(vg_pending[0]):
        row = vg_pending[1 + q]
        r = vg_rec[row]
        _grid_pair_sums(int(geom[r, GEOM_NX]), int(geom[r, GEOM_NY]), vg_scratch[q], vg_pairs[row],
                        ext64, ext32, total)
    vg_pending[0] = 0


@njit(cache=True, error_model="numpy")
def _offsets_left(cursor, rec_kind, capacity):
    """Fewest offsets left to any velocity-grid recorder."""
    left = capacity
    for r in range(rec_kind.shape[0]):
        if rec_kind[r] == REC_VGRID:
            left = min(left, capacity - cursor[r])
    return left


# ---------------------------------------------------------------------------- estimators' inner loops
# The compiled inner loops of two estimators of shearjam.analysis (re-exported, with their
# plain-Python references and notes, by shearjam/analysis/_vectorised.py): the MSD's ring
# update and C(x)'s row pair sums.  They live in this file because the step loop sums C(x)'s
# row pairs of each velocity-grid sample itself (:func:`_grid_pair_sums`, called by
# :func:`sample_frames`) with the function the analysis uses on stored grids
# (:func:`field_pair_sums`), and numba's cache of a function notices edits of its own file
# only: compiled code here must not call compiled code (or intrinsics, or their IR helpers)
# of another file.  The Python functions below are what numba compiles here (the
# ``level_sums`` overloads, ``ring_update``).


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
def _frame_sums(field, ext_a, ext_b, total):
    """Unfolded sums R[k] of one field (ny, nx) into ``total`` (float64, a whole number of lag blocks)."""
    ny, nx = field.shape
    total[:] = 0.0
    for r in range(0, ny, 2):
        _continue_row(field[r], ext_a)
        if r + 1 < ny:
            _continue_row(field[r + 1], ext_b)
        else:
            ext_b[:] = 0.0            # (an odd last row: its partner adds zeros)
        for b in range(total.shape[0] // _BLOCK):
            _lag_block(ext_a, ext_b, nx, b * _BLOCK, total)


@njit(cache=True, nogil=True)
def _exact_in_float32(field):
    """Whether the field (ny, nx) holds non-negative integers whose row totals stay below 4096.

    Then every product and partial sum of a row is an integer below 2^24,
    exact in float32, and the float32 sums are the float64 ones.
    """
    for r in range(field.shape[0]):
        row_total = 0.0
        bad = False
        for c in range(field.shape[1]):
            x = field[r, c]
            bad |= not (x >= 0.0 and x == np.floor(x))
            row_total += x
        if bad or not row_total < _FLOAT32_ROW_TOTAL:
            return False
    return True


@njit(cache=True, nogil=True)
def pair_sum_widths(nx):
    """``(lags, width, total)``: the scratch of :func:`field_pair_sums` for rows of ``nx`` cells.

    ``lags = nx // 2 + 1`` folded sums; the periodic rows of ``width``
    cells (float64 and float32, two of each) and ``total`` float64 sums.
    """
    lags = nx // 2 + 1
    nblocks = (lags + _BLOCK - 1) // _BLOCK
    return lags, nx + nblocks * _BLOCK, nblocks * _BLOCK


@njit(cache=True, nogil=True)
def field_pair_sums(field, out, counts, ext64, ext32, total):
    """Folded row pair sums ``out`` (nx // 2 + 1,) of one field (ny, nx) (see the notes above).

    Per lag: each row's sum along ``c`` in order (fused multiply-adds), the
    rows' sums added in row order.  ``counts``: the field holds particle
    counts; one that is exact in float32 (:func:`_exact_in_float32`) with
    rows of at least ``_FLOAT32_MIN_ROW`` cells is summed in float32, twice
    the lanes a register, with the same (exact) sums.  ``ext64`` (2, >= width)
    float64, ``ext32`` (2, >= width) float32 and ``total`` (>= total,) are
    scratch (:func:`pair_sum_widths`).  The step loop calls this on its
    velocity grid (:func:`_grid_pair_sums`), :func:`row_pair_sums` on
    stored fields: one function, the same sums.
    """
    nx = field.shape[1]
    lags = out.shape[0]
    nblocks = (lags + _BLOCK - 1) // _BLOCK
    width = nx + nblocks * _BLOCK
    sums = total[:nblocks * _BLOCK]
    if counts and nx >= _FLOAT32_MIN_ROW and _exact_in_float32(field):
        _frame_sums(field, ext32[0, :width], ext32[1, :width], sums)
    else:
        _frame_sums(field, ext64[0, :width], ext64[1, :width], sums)
    for k in range(lags):
        out[k] = sums[k] if (k == 0 or 2 * k == nx) else 2.0 * sums[k]


@njit(cache=True, nogil=True)
def row_pair_sums(fields, out, counts=False):
    """Folded row pair sums ``out`` (F, nx // 2 + 1) of the fields (F, ny, nx): :func:`field_pair_sums` of each."""
    _, _, nx = fields.shape
    _, width, sums = pair_sum_widths(nx)
    ext64 = np.empty((2, width))
    ext32 = np.empty((2, width), np.float32)
    total = np.zeros(sums)
    for f in range(fields.shape[0]):
        field_pair_sums(fields[f], out[f], counts, ext64, ext32, total)


ring_update = njit(cache=True, nogil=True)(ring_update_py)
