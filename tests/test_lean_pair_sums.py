"""C(x)'s row pair sums made inside the compiled loop give the numbers before them (issue 8).

The loop bins each velocity-grid sample into a few scratch grids and keeps only their folded
row pair sums (``record("velocity_grid", ..., pair_sums=True)``), made by the function the
analysis applies to stored grids (``_kernels.field_pair_sums``, re-exported as
``analysis._vectorised.row_pair_sums``).  Checked here: those sums are the sums of the grids
the loop records without the option, bit for bit (grids of float64 and float32 count rows,
several recorders, batches that end with grids waiting to be summed); a real run of the four
observables, and its resume from a checkpoint, reports every scalar and convergence row of the
code before (frozen below: grids recorded, their pair sums made in Python); rows too long to
sum directly still take the grids and the FFTs.
"""

import numpy as np
import pytest

from shearjam.analysis import VelocityCorrelation, correlation
from shearjam.analysis._vectorised import row_pair_sums, row_pair_sums_py
from shearjam.analysis.sampling import attach
from shearjam.errors import InputError
from shearjam.simulate import OverdampedShear, recording

from test_lean_records import _run_all_four, start_state  # noqa: F401  (its fixture and scene)
from test_lean_samples import _frozen_consume_batch, _frozen_record_options, assert_same_runs


def _offsets(seed):
    """An ``offsets`` callable of fixed fractions (the same for every recorder that gets one)."""
    table = np.random.default_rng(seed).uniform(0.0, 1.0, (4000, 2))
    taken = [0]

    def peek(k):
        return table[taken[0]:taken[0] + k].copy()

    def take(batch):
        taken[0] += len(batch)
    return peek, take


def _record_both(dyn, grid, interval, batch, seed):
    """Two recorders of one grid and offsets: one keeps the grids, one their pair sums."""
    peek, take = _offsets(seed)
    grids, sums = [], []

    def keep_grid(b):
        grids.append((b.steps.copy(), b.grid.copy(), b.sumsq.copy(), b.offsets.copy()))

    def keep_sums(b):
        sums.append((b.steps.copy(), b.pair_sums.copy(), b.sumsq.copy(), b.offsets.copy(),
                     b.meta["particles"]))
        take(b)
    dyn.record("velocity_grid", interval, keep_grid, batch=batch, grid=grid, offsets=peek)
    dyn.record("velocity_grid", interval, keep_sums, batch=batch, grid=grid, offsets=peek,
               pair_sums=True, borrow=True)
    return grids, sums


def test_in_loop_pair_sums_are_the_recorded_grids_sums_bit_for_bit(start_state):
    dyn = OverdampedShear.from_state_dict(start_state)
    n = len(dyn.atoms)
    # rows of 38 cells (float64 counts), of 96 (counts in float32: exact), an odd number of rows;
    # batches of 5 and 11 samples: every drain finds grids waiting in the 8 slots
    cases = [((38, 19), 3, 5, 1), ((96, 7), 7, 11, 2), ((4, 1), 2, 64, 3)]
    kept = [(grid,) + _record_both(dyn, grid, interval, batch, seed) for grid, interval, batch, seed in cases]
    dyn.run(300)
    dyn.run(101)
    dyn.flush_records()
    for grid, grids, sums in kept:
        nx, ny = grid
        steps_g = np.concatenate([g[0] for g in grids])
        steps_s = np.concatenate([s[0] for s in sums])
        np.testing.assert_array_equal(steps_g, steps_s)
        assert steps_s.size > 50
        field = np.concatenate([g[1] for g in grids])            # (B, 2, ny, nx)
        expected = np.empty((field.shape[0], 2, nx // 2 + 1))
        row_pair_sums(field[:, 0], expected[:, 0], False)
        row_pair_sums(field[:, 1], expected[:, 1], True)
        got = np.concatenate([s[1] for s in sums])
        assert got.shape == expected.shape
        assert got.tobytes() == expected.tobytes(), grid
        assert np.concatenate([s[2] for s in sums]).tobytes() == np.concatenate([g[2] for g in grids]).tobytes()
        assert np.concatenate([s[3] for s in sums]).tobytes() == np.concatenate([g[3] for g in grids]).tobytes()
        assert {s[4] for s in sums} == {n} and np.all(field[:, 1].sum(axis=(1, 2)) == n)
        # and they are the plain pair sums, to rounding (the counts exactly)
        plain = np.empty((3, nx // 2 + 1))
        row_pair_sums_py(field[:3, 1], plain)
        np.testing.assert_array_equal(got[:3, 1], plain)
        row_pair_sums_py(field[:3, 0], plain)
        np.testing.assert_allclose(got[:3, 0], plain, rtol=1e-12, atol=1e-12 * np.abs(plain).max())


def test_a_run_of_the_four_observables_and_its_resume_report_the_numbers_before(start_state, monkeypatch):
    asked = []
    options = VelocityCorrelation.record_options

    def spy(self, box):
        asked.append(options(self, box))
        return asked[-1]
    monkeypatch.setattr(VelocityCorrelation, "record_options", spy)
    new = _run_all_four(start_state, 2)
    resumed = _run_all_four(start_state, 2, resume_at=903)
    assert asked and all(o["pair_sums"] for o in asked)          # the loop made the sums
    with monkeypatch.context() as patch:
        patch.setattr(VelocityCorrelation, "record_options", _frozen_record_options)
        patch.setattr(VelocityCorrelation, "_consume_batch", _frozen_consume_batch)
        old = _run_all_four(start_state, 2)
    assert_same_runs(new, old)
    assert_same_runs(resumed, old)


def test_rows_too_long_to_sum_directly_keep_the_grids_and_the_transforms(monkeypatch):
    from test_simulate_frame_records import _driver
    monkeypatch.setattr(correlation, "_DIRECT_LAGS", 8)        # these rows have 18 + 1 lags
    results = {}
    for compiled in (False, True):
        dyn = _driver()
        acc = VelocityCorrelation(rate=1e-2, discard_strain=0.0, seed=5)
        assert acc.record_options((dyn.atoms.cell[0, 0], dyn.atoms.cell[1, 1], 0.0))["pair_sums"] is False
        seen = []
        batch_of = acc.update_batch
        acc.update_batch = lambda b: (seen.append(hasattr(b, "grid") and not hasattr(b, "pair_sums")),
                                      batch_of(b))
        how = attach(dyn, {"corr": acc}, {"corr": 10}, compiled=compiled)
        assert set(how.values()) == {"record" if compiled else "frame"}
        dyn.run(900)
        dyn.flush_records()
        assert all(seen) and (bool(seen) == compiled)
        results[compiled] = acc.result()
    a, b = results[False], results[True]
    for key, value in a.scalars().items():
        assert value == pytest.approx(b.scalars()[key], rel=1e-12, abs=1e-15, nan_ok=True), key
    np.testing.assert_allclose(a.table["C_norm"], b.table["C_norm"], rtol=1e-12, atol=1e-15)


def test_pair_sums_option_is_checked():
    with pytest.raises(InputError, match="pair_sums must be True or False"):
        recording.check_record_args("velocity_grid", 1, print, 1,
                                    {"grid": (4, 2), "offsets": lambda k: np.zeros((k, 2)),
                                     "pair_sums": "yes"})
    _, _, _, options = recording.check_record_args("velocity_grid", 1, print, 1,
                                                   {"grid": (4, 2), "offsets": lambda k: np.zeros((k, 2))})
    assert options["pair_sums"] is False
