"""The cheap paths of a scene's observers give the numbers of the plain ones.

Lent (``borrow=True``) and y-only displacement records, convergence records
split at their strains, block sums added a batch at a time, C(x)'s transforms
a few frames at a time: each is checked against the code path it replaces.
"""

from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from shearjam.analysis import FlowCurve, MobileClusters, TransverseMSD, VelocityCorrelation
from shearjam.analysis.blocks import BlockSums
from shearjam.analysis.correlation import binned_pair_sums
from shearjam.analysis.sampling import attach
from shearjam.errors import InputError
from shearjam.simulate import OverdampedShear, SoftDisks, random_packing

RATE = 1e-2


def _driver(n=96, seed=4, rate=RATE):
    atoms = random_packing(n, 0.85, seed=seed)
    atoms.calc = SoftDisks()
    OverdampedShear(atoms, 0.0, dt=0.1).run(200)
    atoms.info["shear_strain"] = 0.0
    dyn = OverdampedShear(atoms, rate, dt=0.1)
    dyn.run(33)                      # off the sampling grid
    return dyn


def test_lent_and_y_only_displacements_equal_the_copied_rows():
    dyn = _driver()
    copied, lent, y_only = [], [], []
    dyn.record("nonaffine_displacement", 3, copied.append, batch=5)
    # a lent batch is valid only during the call: keep copies of what it held
    dyn.record("nonaffine_displacement", 3, lambda b: lent.append((b.steps.copy(), b.values.copy())),
               batch=5, borrow=True)
    dyn.record("nonaffine_displacement", 3,
               lambda b: y_only.append((b.steps.copy(), b.values.copy(), b.meta["components"])),
               batch=4, borrow=True, components="y")
    dyn.run(100)
    dyn.run(62)                      # to step 195, a sampled step
    steps = np.concatenate([b.steps for b in copied])
    values = np.concatenate([b.values for b in copied])
    assert values.shape[1:] == (96, 2) and len(steps) == 54
    np.testing.assert_array_equal(np.concatenate([s for s, _ in lent]), steps)
    np.testing.assert_array_equal(np.concatenate([v for _, v in lent]), values)
    np.testing.assert_array_equal(np.concatenate([s for s, _, _ in y_only]), steps)
    np.testing.assert_array_equal(np.concatenate([v for _, v, _ in y_only]), values[:, :, 1:])
    assert all(len(s) <= 4 for s, _, _ in y_only) and {c for _, _, c in y_only} == {"y"}
    # the last sample equals the driver's own displacement at that step
    np.testing.assert_array_equal(values[-1], dyn.nonaffine_displacement)


def test_y_only_alone_and_bad_components():
    dyn = _driver()
    got = []
    dyn.record("nonaffine_displacement", 7, lambda b: got.append(b.values[:, :, 0].copy()),
               borrow=True, components="y")
    dyn.run(72)                      # to step 105, a sampled step
    assert np.concatenate(got).shape == (11, 96)
    np.testing.assert_array_equal(got[-1][-1], dyn.nonaffine_displacement[:, 1])
    with pytest.raises(InputError, match="components"):
        dyn.record("nonaffine_displacement", 7, print, components="z")
    with pytest.raises(InputError, match="options"):
        dyn.record("stress", 7, print, components="y")


FAST = 5e-2                  # 0.005 strain a step: records up to a steady strain of 8 in 2400 steps
INTERVALS = {"msd": 2, "stress": 2, "corr": 10, "mobile": 7}


def _wired(compiled):
    dyn = _driver(rate=FAST)
    accs = {"msd": TransverseMSD(rate=FAST, discard_strain=0.5, window=(0.1, 2.0), lags_per_level=8),
            "stress": FlowCurve(rate=FAST, discard_strain=0.5),
            "corr": VelocityCorrelation(rate=FAST, discard_strain=0.5, seed=2),
            "mobile": MobileClusters(FAST, discard_strain=0.5, threshold=1.0)}
    attach(dyn, accs, INTERVALS, compiled=compiled)
    dyn.run(1300)
    dyn.run(1101)
    dyn.flush_records()
    return accs


def test_convergence_records_fall_at_their_strains_whatever_the_batching():
    """The compiled records (lent, batched) give the frame path's convergence rows, not batch ends."""
    by_frame, by_record = _wired(False), _wired(True)
    for name in by_frame:
        a, b = by_frame[name].result(), by_record[name].result()
        assert a.scalars() == pytest.approx(b.scalars(), rel=1e-12, abs=1e-15, nan_ok=True), name
        ca, cb = (r.convergence.drop(columns="wall_s") for r in (a, b))
        pd.testing.assert_frame_equal(ca, cb, rtol=1e-12, atol=1e-15)
        strains = np.unique(ca.strain.to_numpy())[:-1]        # (the last row is the result's)
        # the record at 0.5, 1, 2, 4, 8 steady strain is taken at the first sample past it
        spacing = INTERVALS[name] * FAST * 0.1
        targets = 0.5 * 2.0 ** np.arange(5)
        assert strains.size == targets.size, (name, strains)
        assert np.all((strains >= targets - 1e-9) & (strains < targets + spacing)), (name, strains)


def test_block_rows_equal_adds_one_by_one():
    rng = np.random.default_rng(3)
    values = rng.normal(size=(150, 3, 5))
    one, rows = BlockSums((3, 5), max_blocks=8), BlockSums((3, 5), max_blocks=8)
    for k, v in enumerate(values):
        one.add(k, v, counts=1.0)
    for lo, hi in ((0, 3), (3, 40), (40, 41), (41, 150)):      # across several merges
        rows.add_rows(lo, values[lo:hi], counts=1.0)
    assert one.block_length == rows.block_length == 32
    np.testing.assert_array_equal(one.sums, rows.sums)
    np.testing.assert_array_equal(one.counts, rows.counts)


def test_pair_sums_of_a_batch_equal_those_frame_by_frame():
    """The transforms go a few frames at a time: each frame's sums are those of its own transform."""
    rng = np.random.default_rng(5)
    ny, nx, frames = 40, 90, 23          # 40 x 90 x 8 bytes: 8 frames per transform
    v = rng.normal(size=(frames, ny, nx))
    n = rng.integers(0, 3, size=(frames, ny, nx)).astype(float)
    sumsq = (v * v).sum(axis=(1, 2))
    sv, sn = binned_pair_sums(v, n, sumsq, 100.0)
    for f in range(frames):
        one_v, one_n = binned_pair_sums(v[f], n[f], sumsq[f], 100.0)
        np.testing.assert_allclose(sv[f], one_v, rtol=0, atol=1e-12 * sumsq[f])
        np.testing.assert_array_equal(sn[f], one_n)           # integer counts: exact
    whole_v, _ = binned_pair_sums(v[None], n[None], sumsq[:1], 100.0)      # a leading axis of one
    np.testing.assert_array_equal(whole_v[0, 0], sv[0])


def test_record_split_when_a_record_is_too_early():
    """A record that cannot be made yet is tried again later, and the batch is consumed whole."""
    acc = FlowCurve(discard_strain=0.0)
    calls = []
    acc._record_scalars = lambda: calls.append(len(acc._table())) or (_ for _ in ()).throw(InputError("early"))
    batch = SimpleNamespace(steps=np.arange(60), strain=0.02 * np.arange(60), time=0.2 * np.arange(60),
                            pressure=np.ones(60), shear_stress=np.zeros(60))
    acc.update_batch(batch)
    # due at strain 0.5 (sample 25): tried there, failed, the rest taken at once and tried at its end
    assert calls == [26, 60] and len(acc._table()) == 60


def test_generic_path_takes_the_same_record_options():
    """A driver without the compiled loop records y-only, lent batches in Python: same numbers."""
    results = []
    for compiled in (False, True):
        atoms = _driver(n=48).atoms
        dyn = OverdampedShear(atoms, RATE, dt=0.1, fast=False)
        accs = {"msd": TransverseMSD(rate=RATE, discard_strain=0.0, window=(0.01, 0.2), lags_per_level=4),
                "stress": FlowCurve(rate=RATE, discard_strain=0.0)}
        how = attach(dyn, accs, {"msd": 3, "stress": 5}, compiled=compiled)
        assert set(how.values()) == {"record" if compiled else "frame"}
        dyn.run(400)
        results.append({name: acc.result() for name, acc in accs.items()})
    for name in results[0]:
        a, b = results[0][name], results[1][name]
        assert a.scalars() == pytest.approx(b.scalars(), rel=1e-12, abs=1e-15, nan_ok=True), name
        pd.testing.assert_frame_equal(a.to_frame(), b.to_frame(), rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("m", [16, 5])
def test_compiled_ring_update_equals_the_python_loop_bit_for_bit(m):
    """The 16-slot ring pass (vector registers, two samples a pass) is the plain loop's numbers.

    The reference is fed one sample a call, so it never pairs samples.
    """
    from shearjam.analysis._vectorised import ring_update as _ring_update, ring_update_py as _ring_update_py
    rng = np.random.default_rng(11)
    n, frames = 37, 3 * m * m + 5          # three levels, an odd particle count
    ys = np.cumsum(rng.normal(size=(frames, n)), axis=0)
    out = []
    for update, size_of_call in ((_ring_update, 23), (_ring_update_py, 1)):
        buffers, filled = np.zeros((3, n, m)), np.zeros(16, np.int64)
        size = frames * (m - 1) * 2 + (m - 1) * 16
        origins, columns, values = np.empty(size, np.int64), np.empty(size, np.int64), np.empty(size)
        rows = []
        for lo in range(0, frames, size_of_call):      # (23: batches that cross level boundaries)
            count = update(buffers, filled, lo, ys[lo:lo + size_of_call], m, origins, columns, values)
            rows.append((origins[:count].copy(), columns[:count].copy(), values[:count].copy()))
        out.append((buffers, filled, [np.concatenate(r) for r in zip(*rows)]))
    np.testing.assert_array_equal(out[0][0], out[1][0])
    np.testing.assert_array_equal(out[0][1], out[1][1])
    for x, y in zip(out[0][2], out[1][2]):
        np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize("ny, nx", [(31, 63), (9, 64), (89, 177), (3, 5), (1, 4)])
def test_direct_row_pair_sums_equal_the_transforms_to_rounding(ny, nx):
    """C(x)'s row pair sums summed directly are the FFT's: counts exact integers, velocities to rounding."""
    from shearjam.analysis import correlation
    from shearjam.analysis._vectorised import row_pair_sums_py
    rng = np.random.default_rng(nx)
    v = rng.normal(size=(4, ny, nx))
    n = rng.integers(0, 4, size=(4, ny, nx)).astype(float)
    fft = [correlation._fold(correlation._row_power_sums(f), nx) for f in (v, n)]
    direct = [correlation._direct_pair_sums(v), correlation._direct_pair_sums(n, counts=True)]
    np.testing.assert_array_equal(direct[1], correlation._direct_pair_sums(n))     # float32: exact
    scale = np.abs(fft[0]).max()
    np.testing.assert_allclose(direct[0], fft[0], rtol=0, atol=1e-13 * scale)
    np.testing.assert_array_equal(direct[1], np.round(fft[1]))        # integer counts: exact
    reference = np.empty_like(direct[0])
    row_pair_sums_py(v, reference)                 # the plain loops (one product, one sum per term)
    np.testing.assert_allclose(direct[0], reference, rtol=0, atol=1e-13 * scale)
    # a strided batch (a view of the recorder's (B, 2, ny, nx) buffer) gives the same sums
    both = np.stack([v, n], axis=1)
    np.testing.assert_array_equal(correlation._direct_pair_sums(both[:, 0]), direct[0])


def test_fast_wrap_and_floor_quotient_are_the_exact_ones_bit_for_bit():
    """The grid sampler's division-free wrap of a point inside the cell and its floors by reciprocal."""
    from numba import njit
    from shearjam.simulate import _kernels as K

    @njit
    def fast(points, Lx, Ly, xy, h):
        out = np.empty_like(points)
        cells = np.empty(points.shape, np.int64)
        for i in range(points.shape[0]):
            x, y = K._wrap_point(points[i, 0], points[i, 1], Lx, Ly, xy, 1.0 / Lx, 1.0 / Ly)
            out[i, 0], out[i, 1] = x, y
            cells[i, 0] = K._floor_quotient(points[i, 0], h, 1.0 / h)
            cells[i, 1] = K._floor_quotient(points[i, 1], h, 1.0 / h)
        return out, cells

    rng = np.random.default_rng(2)
    lx, ly, h = 31.36930433493474, 31.36930433493474, 31.36930433493474 / 63
    for xy in (0.0, 7.3, -15.6, lx / 2):
        inside = rng.uniform(0, 1, (20000, 2)) * [lx, ly]
        inside[:, 0] += inside[:, 1] / ly * xy
        k = rng.integers(-2, 3, (4000, 2)).astype(float)        # on and next to the cell's edges
        edges = np.stack([k[:, 0] * lx + k[:, 1] * xy, k[:, 1] * ly], axis=1)
        edges += rng.integers(-2, 3, edges.shape) * np.spacing(np.abs(edges) + 1.0)
        grid = rng.integers(-70, 140, (4000, 2)) * h               # multiples of the cell size
        points = np.concatenate([inside, rng.uniform(-2 * lx, 3 * lx, (4000, 2)), edges, grid,
                                 np.nextafter(grid, -np.inf), [[-0.0, 0.0], [0.0, -0.0]]])
        got, cells = fast(points, lx, ly, xy, h)
        want = points.copy()
        K.wrap_positions(want, lx, ly, xy)
        np.testing.assert_array_equal(got.view(np.int64), want.view(np.int64))
        np.testing.assert_array_equal(cells, np.floor(points / h).astype(np.int64))


@pytest.mark.parametrize("speed", [0.0, 0.37, 1e-300])
def test_mobile_threshold_decided_as_hypot_at_and_next_to_it(speed):
    """The mobile sampler's |v|^2 short cut gives hypot's decisions, at the threshold and beyond the float range."""
    from shearjam.simulate import _kernels as K
    rng = np.random.default_rng(7)
    angle = rng.uniform(0, 2 * np.pi, 4000)
    scale = np.concatenate([np.full(1000, speed), np.nextafter(np.full(1000, speed), np.inf),
                            np.nextafter(np.full(1000, speed), -np.inf), rng.uniform(0, 2 * speed + 1, 1000)])
    forces = np.stack([scale * np.cos(angle), scale * np.sin(angle)], axis=1)
    forces = np.concatenate([forces, [[0.0, 0.0], [1e-170, 0.0], [0.0, -1e-200], [1e200, 1e200],
                                      [-1e155, 3e154]]])
    n = forces.shape[0]
    for eta in (1.0, 0.7):
        labels, hist = np.empty((1, n), np.int64), np.empty((1, n + 1), np.int64)
        count = K._mobile(0, 0, np.array([speed]), np.arange(n), forces, eta, np.zeros((n, 2)),
                          np.zeros(1, np.uint32), np.zeros(1, np.uint32), np.zeros(1, np.uint16),
                          np.zeros(1), 0, np.arange(n), np.zeros(2), np.zeros((4, n), np.int64),
                          labels, hist)
        want = np.hypot(forces[:, 0] / eta, forces[:, 1] / eta) > speed
        np.testing.assert_array_equal(labels[0] >= 0, want)
        assert count == want.sum()
