"""The driver's work around the compiled steps: the one-thread sweep by default, no
conversion back to atoms by a call that moved nothing, the cheap finiteness test."""

import inspect
import pickle

import numpy as np
import pytest

from shearjam import OverdampedShear, SoftDisks, random_packing
from shearjam.errors import InputError
from shearjam.simulate import _kernels as K
from shearjam.simulate import driver
from shearjam.system import check_finite_positions
from test_simulate_kernel_records import DISP, STRESS, _series


def _spy_run_steps(monkeypatch):
    """Record the ``sweep`` argument of every compiled call that takes steps."""
    calls = []
    real = K.run_steps
    at = list(inspect.signature(real.py_func).parameters).index("sweep")

    def spy(*args):
        if args[0] > 0:
            calls.append(bool(args[at]))
        return real(*args)
    monkeypatch.setattr(K, "run_steps", spy)
    return calls


def _sampled_run(atoms, alpha, steps):
    """Positions, displacement, stress and displacement series of a run (samples every 7)."""
    a = atoms.copy()
    a.calc = SoftDisks(alpha=alpha)
    dyn = OverdampedShear(a, 3e-2)
    stress, disp = [], []
    dyn.record("stress", 7, stress.append, batch=16)
    dyn.record("nonaffine_displacement", 7, disp.append, batch=16)
    dyn.run(steps // 2)
    dyn.run(steps - steps // 2)
    return dyn, stress, disp


@pytest.mark.parametrize("alpha", [2.0, 2.5])
def test_one_thread_sweeps_small_lists_by_default_with_the_two_passes_bits(alpha, monkeypatch):
    # the sweep is the cheaper step at every N measured: the driver sweeps any list with cell
    # rows on one thread; its positions and series must be the two passes' bit for bit
    atoms = random_packing(256, 0.88, seed=5)
    calls = _spy_run_steps(monkeypatch)
    swept, s1, d1 = _sampled_run(atoms, alpha, 160)
    assert calls and all(calls) and int(swept._state.istate[K.NROWS]) > 0
    assert swept.n_rebuilds >= 3
    calls.clear()
    monkeypatch.setattr(driver, "_SWEEP_MIN_DISKS", 10 ** 9)       # two passes a step
    passes, s2, d2 = _sampled_run(atoms, alpha, 160)
    assert calls and not any(calls)
    assert np.array_equal(swept.atoms.positions, passes.atoms.positions)
    assert np.array_equal(swept.nonaffine_displacement, passes.nonaffine_displacement)
    a, b = _series(s1, STRESS), _series(s2, STRESS)
    assert len(a["steps"]) == 23 and all(np.array_equal(a[k], b[k]) for k in STRESS)
    a, b = _series(d1, DISP), _series(d2, DISP)
    assert all(np.array_equal(a[k], b[k]) for k in DISP)


def test_a_call_that_moves_nothing_leaves_atoms_alone_and_changes_no_bit(monkeypatch):
    atoms = random_packing(300, 0.88, seed=2)
    atoms.calc = SoftDisks()
    long = OverdampedShear(atoms.copy(), 3e-2)
    long.atoms.calc = SoftDisks()
    long.run(90)
    dyn = OverdampedShear(atoms.copy(), 3e-2)
    dyn.atoms.calc = SoftDisks()
    syncs = []
    real = dyn._sync_atoms
    monkeypatch.setattr(dyn, "_sync_atoms", lambda: (syncs.append(dyn.nsteps), real()))
    dyn.run(0)                         # a new state, synced when made, then its first build
    assert syncs == [0, 0] and dyn.n_rebuilds == 1
    dyn.run(30)
    before = dyn.atoms.positions.copy(), dyn.atoms.cell.array.copy(), dict(dyn.atoms.info)
    syncs.clear()
    dyn.run(0)                         # forces valid, no build due: nothing to write back
    assert syncs == []
    assert np.array_equal(dyn.atoms.positions, before[0])
    assert np.array_equal(dyn.atoms.cell.array, before[1]) and dyn.atoms.info == before[2]
    dyn.run(30)
    resumed = OverdampedShear.from_state_dict(pickle.loads(pickle.dumps(dyn.state_dict())))
    resumed.run(0)                     # forces not saved: evaluated again, state unchanged
    resumed.run(30)
    assert np.array_equal(resumed.atoms.positions, long.atoms.positions)
    assert np.array_equal(resumed.nonaffine_displacement, long.nonaffine_displacement)
    assert resumed.atoms.cell.array[1, 0] == long.atoms.cell.array[1, 0]


def test_finiteness_test_checks_x_and_y_only_and_names_the_first_bad_disk():
    atoms = random_packing(40, 0.8, seed=1)
    positions = atoms.positions.copy()
    positions[3, 2] = np.nan                   # z plays no part in the 2-d model
    atoms.positions = positions
    check_finite_positions(atoms)
    positions[7, 1] = np.inf
    positions[9, 0] = np.nan
    atoms.positions = positions
    with pytest.raises(InputError, match=r"disk 7 has a non-finite position .*\(2 disk"):
        check_finite_positions(atoms)
