"""The threaded step: its cuts between threads, and its bits on every schedule of the threads."""

import os
import subprocess
import sys

import numpy as np

from shearjam.simulate import _kernels as K


def _band_pairs(counts):
    """band_pairs (list positions: even bands, then odd) of bands with these pair counts."""
    nbands = len(counts)
    order = list(range(0, nbands, 2)) + list(range(1, nbands, 2))
    return np.concatenate([[0], np.cumsum([counts[b] for b in order])]).astype(np.int64)


def test_thread_splits_cut_at_the_band_boundary_nearest_each_share():
    # four bands of 1354, 1196, 1165, 1374 pairs then four more (N = 8192's even bands): the
    # cut at half the pairs is after the fourth band (5089 of 10244), not after the fifth
    counts = [1354, 1196, 1165, 1374, 1298, 1288, 1365, 1204]
    bp = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    splits = np.zeros(3, np.int64)
    K._thread_splits(bp, 0, 8, 2, splits)
    assert splits.tolist() == [0, 4, 8]
    rng = np.random.default_rng(1)
    for _ in range(200):
        nb = int(rng.integers(1, 9))
        bp = np.concatenate([[0], np.cumsum(rng.integers(0, 50, nb))]).astype(np.int64)
        for threads in (2, 3, 5):
            splits = np.zeros(threads + 1, np.int64)
            K._thread_splits(bp, 0, nb, threads, splits)
            assert splits[0] == 0 and splits[-1] == nb and np.all(np.diff(splits) >= 0)
            for t in range(1, threads):
                target = bp[nb] * t // threads
                # no boundary the cut may take (between its neighbours) is nearer the share
                allowed = range(splits[t - 1], splits[t + 1] + 1)
                assert abs(bp[splits[t]] - target) <= min(abs(bp[s] - target) for s in allowed)


def test_owner_cuts_are_even_runs_of_about_equal_pairs():
    rng = np.random.default_rng(2)
    for nbands in (2, 4, 8, 16):
        for _ in range(100):
            counts = rng.integers(0, 200, nbands)
            bp = _band_pairs(counts)
            for nthreads in (1, 2, 3, 4, 16):
                cuts = np.zeros(nthreads + 1, np.int64)
                claims = np.ones(nthreads * K.FLAG_STRIDE, np.int64)
                nruns = K._start_runs(bp, nbands, nthreads, cuts, claims)
                assert nruns == min(nthreads, nbands // 2)
                c = cuts[:nruns + 1]
                assert c[0] == 0 and c[-1] == nbands and np.all(c % 2 == 0)
                assert np.all(np.diff(c) >= 2) and np.all(claims[::K.FLAG_STRIDE][:nruns] == 0)
                prefix = np.concatenate([[0], np.cumsum(counts)])
                for u in range(1, nruns):
                    target = prefix[-1] * u // nruns
                    allowed = range(c[u - 1] + 2, c[u + 1] - 1, 2)
                    assert abs(prefix[c[u]] - target) <= min(abs(prefix[e] - target)
                                                             for e in allowed)
    # N = 8192's bands (16): two runs of eight bands, 10156 and 10318 pairs
    counts = [1354, 1125, 1196, 1188, 1165, 1368, 1374, 1386, 1298, 1235, 1288, 1359, 1365,
              1329, 1204, 1240]
    cuts = np.zeros(3, np.int64)
    assert K._start_runs(_band_pairs(counts), 16, 2, cuts, K.flag_slots(2)) == 2
    assert cuts.tolist() == [0, 8, 16]


_SCHEDULES_AGREE = r"""
import numpy as np
from shearjam import random_packing
from shearjam.simulate import OverdampedShear, _kernels as K
from shearjam.system import get_box

atoms = random_packing(2400, 0.9, seed=5)
dyn = OverdampedShear(atoms, 1e-3)
dyn.run(3)
st = dyn._state
Lx, Ly, _ = get_box(atoms)
m, nbands, nrows = (int(st.istate[x]) for x in (K.NPAIRS, K.NBANDS, K.NROWS))
assert nbands == 16 and nrows > 0, (nbands, nrows)
pairs = tuple(a[:m] for a in st.pairs)
shift = st.pair_list(Lx, Ly).shifts()
law = (1.3, 2.0, 0.1, 1e-4, 4.0, 1e-6)


def fresh_state():
    return [a.reshape(-1).copy() for a in (st.pos, st.forces * 0.0, st.du)]


def by_hand(alpha, threads, order, preset=None):
    # the threads of fused_step_threads run one after another on this thread, in ``order``;
    # ``preset``: (run, state) forced into that run's claim before the first, undone after it
    state = fresh_state()
    counts = np.zeros((threads, 3), np.int64)
    K._clear_counts(counts)
    cuts = np.zeros(threads + 1, np.int64)
    claims = K.flag_slots(threads)
    nruns = K._start_runs(st.band_pairs, nbands, threads, cuts, claims)
    for step, t in enumerate(order):
        if preset is not None and step == 0:
            claims[preset[0] * K.FLAG_STRIDE] = preset[1]
        K._sweep_run(*state, *pairs, st.rows, nrows, nbands, shift, law[0], alpha, *law[2:],
                     counts, t, nruns, cuts, claims, 0)
        if preset is not None and step == 0:
            claims[preset[0] * K.FLAG_STRIDE] = 0
    return state, counts


for alpha in (2.0, 2.5):
    ref = fresh_state()
    c1 = np.zeros((1, 3), np.int64)
    K.fused_step(*ref, *pairs, st.rows, nrows, nbands, shift, law[0], alpha, *law[2:], c1)
    assert c1[0, 0] > 0 and c1[0, 2] == -1

    def same(state, counts, what):
        assert all(np.array_equal(a, b) for a, b in zip(ref, state)), what
        assert counts[:, 0].sum() == c1[0, 0] and counts[:, 2].max() == -1, what

    # on the pool's threads, and with fewer pool threads than runs (the iterations of the
    # prange then run one after another: a wait for a band nobody took would never end)
    for pool, threads in ((2, 2), (2, 3), (2, 8), (1, 2), (1, 8)):
        K.set_threads(pool)
        state = fresh_state()
        counts = np.zeros((threads, 3), np.int64)
        splits = np.zeros((2, threads + 1), np.int64)
        K.fused_step_threads(*state, *pairs, st.band_pairs, st.rows, nrows, nbands, shift,
                             law[0], alpha, *law[2:], counts, splits)
        same(state, counts, (alpha, pool, threads))
    # every order of the runs on one thread (a later run takes the first band of the next)
    for threads, order in ((2, [0, 1]), (2, [1, 0]), (8, [7, 6, 5, 4, 3, 2, 1, 0]),
                           (8, [5, 1, 7, 3, 0, 6, 2, 4]), (3, [2, 0, 1])):
        same(*by_hand(alpha, threads, order), (alpha, threads, order))
    # the mutation the claims prevent: run 0, told that run 1's first band b is done, sweeps
    # band b - 1 before it (and moves the first row of b, which b's pairs then read)
    broken, _ = by_hand(alpha, 2, [0, 1], preset=(1, 2))
    assert not all(np.array_equal(a, b) for a, b in zip(ref, broken)), alpha

# several steps in one region (fused_steps_threads) against as many one-thread steps, each
# step with its own image shifts (the tilt moves on) and Verlet bound; ``halt``: the step
# whose bound is 0 (every disk far: a list build is due), after which the region must end
ka, kb = int(st.istate[K.IMAGE_KA]), int(st.istate[K.IMAGE_KB])
xy0 = float(st.fstate[K.XY])
m = 7
shifts = np.zeros((m, shift.shape[0]))
for s in range(m):
    K.image_shifts(ka, kb, Lx, Ly, xy0 + 0.01 * s, shifts[s])
far2s = np.full(m, 1e300)          # no disk far


def one_thread_steps(alpha, steps, far2s):
    ref = fresh_state()
    c1 = np.zeros((1, 3), np.int64)
    for s in range(steps):
        K.fused_step(*ref, *pairs, st.rows, nrows, nbands, shifts[s], law[0], alpha, *law[2:5],
                     far2s[s], c1)
    return ref, c1


def region_state(taken, state, ring, what):
    assert all(np.array_equal(a, b) for a, b in zip(ref, state)), what
    last = ring[taken - 1]
    assert last[:, 0].sum() == c1[0, 0] and last[:, 2].max() == -1, what


def region_scratch():
    return np.zeros((m, K.MAX_RUNS, 16), np.int64), np.zeros((3, K.MAX_RUNS * K.FLAG_STRIDE),
                                                               np.int64)


def by_hand_region(alpha, threads, order, far2s):
    # the prange iterations one after another on this thread: the first does its own runs,
    # then every other run, of every step; the others find them done
    state = fresh_state()
    ring, splits = region_scratch()
    nruns = K._start_runs(st.band_pairs, nbands, K.RUNS_PER_THREAD * threads, splits[0],
                          splits[1])
    assert nruns == min(nbands // 2, K.RUNS_PER_THREAD * threads)
    for s in range(m):
        K._clear_counts(ring[s])
    for t in order:
        K._steps_of_thread(t, threads, m, nruns, *state, *pairs, st.rows, nrows, nbands, shifts,
                           law[0], alpha, *law[2:5], far2s, ring, splits[0], splits[2],
                           splits[1])
    return state, ring


for alpha in (2.0, 2.5):
    for halt in (None, 0, 3, m - 1):
        f2 = far2s.copy()
        if halt is not None:
            f2[halt] = 0.0
        taken_ref = m if halt is None else halt + 1
        ref, c1 = one_thread_steps(alpha, taken_ref, f2)
        assert (c1[0, 0] > 0) == (halt is not None), (alpha, halt)
        for pool, threads in ((2, 2), (2, 3), (2, 8), (1, 2), (1, 8)):
            K.set_threads(pool)
            state = fresh_state()
            ring, splits = region_scratch()
            taken = K.fused_steps_threads(m, *state, *pairs, st.band_pairs, st.rows, nrows,
                                          nbands, shifts, law[0], alpha, *law[2:5], f2, ring,
                                          splits, threads)
            assert taken == taken_ref, (alpha, halt, pool, threads, taken)
            region_state(taken, state, ring, (alpha, halt, pool, threads))
        for threads, order in ((2, [0, 1]), (2, [1, 0]), (3, [2, 0, 1]), (1, [0]),
                               (8, [5, 2, 7, 0, 1, 3, 4, 6])):
            state, ring = by_hand_region(alpha, threads, order, f2)
            region_state(taken_ref, state, ring, (alpha, halt, threads, order))
    # a region that did not end at the halting step would have taken one step more
    ref, c1 = one_thread_steps(alpha, 2, far2s)
    f2 = far2s.copy()
    f2[1] = 0.0
    state, _ = by_hand_region(alpha, 2, [0, 1], f2)
    longer, _ = one_thread_steps(alpha, 3, f2)
    assert not all(np.array_equal(a, b) for a, b in zip(longer, state))
print("agree")
"""


def _agrees_in_a_child(script):
    # in a child process: a prange starts numba's OpenMP layer, which the fork test needs
    # this process free of; a deadlock would end in the timeout
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env = dict(os.environ, PYTHONPATH=root + os.pathsep + os.environ.get("PYTHONPATH", ""))
    out = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0 and out.stdout.strip() == "agree", out.stderr[-2000:]


def test_threaded_step_is_the_one_thread_step_on_every_schedule():
    _agrees_in_a_child(_SCHEDULES_AGREE)


_SEARCHES_AGREE = r"""
import numpy as np
from shearjam import random_packing
from shearjam.simulate import OverdampedShear, _kernels as K
from shearjam.system import get_box

atoms = random_packing(3000, 0.86, seed=6)
atoms.set_array("radius", np.random.default_rng(3).uniform(0.5, 0.7, len(atoms)))
dyn = OverdampedShear(atoms, 1e-3)
dyn.run(30)
st = dyn._state
Lx, Ly, _ = get_box(atoms)
xy = float(st.fstate[K.XY])
skin = dyn.skin
ncx, ncy = K._cell_grid_jit(Lx, Ly, xy, 2.0 * st.radii.max() + skin)
cell_start = np.empty(ncx * ncy + 1, np.int64)
order = np.empty(len(st.perm), np.int64)
K.cell_sort(st.pos, Lx, Ly, xy, ncx, ncy, st.perm, order, cell_start)
pos, radii = st.pos[order].copy(), st.radii[order].copy()


def search(threads, capacity):
    pairs = [np.full(capacity, 7, a.dtype) for a in st.pairs]
    band_pairs = np.zeros_like(st.band_pairs)
    rows = np.full((ncy, 4), -5, np.int64)
    if threads == 0:
        out = K.build_pairs_cells(pos, radii, cell_start, ncx, ncy, Lx, Ly, xy, skin, *pairs,
                                  band_pairs, rows)
    else:
        out = K.build_pairs_cells_threads(pos, radii, cell_start, ncx, ncy, Lx, Ly, xy, skin,
                                          *pairs, band_pairs, rows, threads)
    m = out[0]
    return out, [a[:m] for a in pairs], band_pairs, rows


ref_out, ref_pairs, ref_bands, ref_rows = search(0, 4 * len(pos))
m = ref_out[0]
assert ref_out[1] == 16 and m > 2 * len(pos), ref_out
for pool, threads in ((2, 2), (2, 3), (2, 8), (1, 2), (1, 16), (2, 40)):
    K.set_threads(pool)
    # room to spare; just enough for one thread (a part overflows its share: one thread
    # searches again); too little (the count at or past the capacity, as on one thread:
    # arrays the list fills exactly may have lost its last pair, so they count as too small)
    for capacity in (4 * len(pos), m + 1, m, m - 10):
        out, pairs, bands, rows = search(threads, capacity)
        what = (pool, threads, capacity)
        if capacity <= m:
            assert out[0] == m, what
            continue
        assert out == ref_out, what
        assert all(np.array_equal(a, b) for a, b in zip(ref_pairs, pairs)), what
        assert np.array_equal(ref_bands, bands) and np.array_equal(ref_rows, rows), what
print("agree")
"""


def test_threaded_list_search_is_the_one_thread_search():
    _agrees_in_a_child(_SEARCHES_AGREE)
