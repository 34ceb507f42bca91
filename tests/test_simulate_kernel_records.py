"""The compiled loop: NaN/inf positions stop it; samples recorded inside it (``record``)."""

import pickle

import numpy as np
import pytest

from shearjam import OverdampedShear, SoftDisks
from shearjam.errors import InputError, NumericalInstabilityError, ShearjamError
from shearjam.simulate import _kernels as K
from test_simulate_driver import fresh, relaxed


# ---------------------------------------------------------------- non-finite positions
@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_position_stops_the_compiled_loop(bad):
    atoms = relaxed(32, 0.88, seed=2, steps=20)
    dyn = OverdampedShear(atoms, 1e-2)
    assert dyn.fast
    pos = atoms.positions.copy()
    pos[3, 0] = bad
    atoms.positions = pos
    with pytest.raises(ShearjamError, match=r"disk 3 has a non-finite position"):
        dyn.run(100)


def test_non_finite_position_in_the_loop_state_names_disk_and_step():
    # what the loop itself finds at a list build (run() also refuses such atoms up front)
    atoms = relaxed(32, 0.88, seed=2, steps=20)
    dyn = OverdampedShear(atoms, 1e-2)
    dyn.run(30)
    st = dyn._state
    row = int(np.flatnonzero(st.perm == 7)[0])
    st.pos[row, 1] = np.nan
    st.istate[K.NEED_REBUILD] = 1
    st.istate[K.FORCES_VALID] = 0
    with pytest.raises(NumericalInstabilityError, match=r"disk 7 has a non-finite position.* "
                                                        r"step 30") as err:
        dyn._advance_fast(10)
    assert err.value.step == 30 and err.value.cause == "non-finite position"


def test_non_finite_force_inside_the_loop_names_the_disk():
    # coincident centres (not refused with check_stability=False) give a 0/0 force direction
    atoms = relaxed(32, 0.88, seed=2, steps=20)
    pos = atoms.positions.copy()
    pos[5] = pos[4]
    atoms.positions = pos
    dyn = OverdampedShear(atoms, 1e-2, check_stability=False)
    with pytest.raises(NumericalInstabilityError, match=r"non-finite force on disk [45] "):
        dyn.run(100)


# ---------------------------------------------------------------- recording
def _series(batches, names):
    return {name: np.concatenate([getattr(b, name) for b in batches]) for name in names}


STRESS = ("steps", "strain", "time", "pressure", "shear_stress")
DISP = ("steps", "strain", "time", "values")


def _recorded(atoms, steps, interval, batch, runs=1, **kw):
    """Stress and displacement batches of a driver on a copy of ``atoms``."""
    dyn = OverdampedShear(fresh(atoms), 0.05, **kw)
    stress, disp = [], []
    dyn.record("stress", interval, stress.append, batch=batch)
    dyn.record("nonaffine_displacement", interval, disp.append, batch=batch)
    for _ in range(runs):
        dyn.run(steps // runs)
    return dyn, stress, disp


def _reference(atoms, steps, interval, **kw):
    """The same quantities from frame(), through a Python observer."""
    dyn = OverdampedShear(fresh(atoms), 0.05, **kw)
    frames = []
    dyn.attach(lambda: frames.append(dyn.frame(("pressure", "shear_stress",
                                                "nonaffine_displacement"))), interval=interval)
    dyn.run(steps)
    return frames


@pytest.mark.parametrize("alpha", [2.0, 2.5])
def test_recorded_samples_equal_frames_across_tilt_remaps(alpha):
    atoms = relaxed(64, 0.9, seed=4, steps=100, tilt=0.4)
    atoms.calc = SoftDisks(alpha=alpha)
    steps, interval = 240, 7
    dyn, stress, disp = _recorded(atoms, steps, interval, batch=5)
    assert dyn.strain > 1.0                              # past the remaps at 0.1 and 0.6
    frames = _reference(atoms, steps, interval)
    expected_steps = np.arange(0, steps + 1, interval)
    s = _series(stress, STRESS)
    d = _series(disp, DISP)
    assert [len(b) for b in stress[:-1]] == [5] * (len(stress) - 1)    # full batches, then a flush
    for series in (s, d):
        assert series["steps"].dtype == np.int64
        np.testing.assert_array_equal(series["steps"], expected_steps)
        np.testing.assert_array_equal(series["strain"], [f.strain for f in frames])
        np.testing.assert_array_equal(series["time"], [f.time for f in frames])
    p = np.array([f.pressure for f in frames])
    sigma = np.array([f.shear_stress for f in frames])
    assert np.ptp(sigma) > 1e-3                          # the stress does change
    np.testing.assert_allclose(s["pressure"], p, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(s["shear_stress"], sigma, rtol=1e-12, atol=1e-15)
    assert d["values"].shape == (len(expected_steps), 64, 2)
    np.testing.assert_array_equal(d["values"], [f.nonaffine_displacement for f in frames])


def test_generic_path_records_the_same_samples():
    atoms = relaxed(64, 0.9, seed=4, steps=100, tilt=0.4)
    _, fs, fd = _recorded(atoms, 120, 6, batch=4)
    _, gs, gd = _recorded(atoms, 120, 6, batch=4, fast=False)
    assert [len(b) for b in gs] == [len(b) for b in fs]
    f, g = _series(fs, STRESS), _series(gs, STRESS)
    np.testing.assert_array_equal(g["steps"], f["steps"])
    np.testing.assert_allclose(g["pressure"], f["pressure"], rtol=1e-10)
    np.testing.assert_allclose(g["shear_stress"], f["shear_stress"], rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(_series(gd, DISP)["values"], _series(fd, DISP)["values"],
                               rtol=0, atol=1e-11)


@pytest.mark.parametrize("fast", [True, False])
def test_last_step_of_a_run_is_delivered_by_its_end_and_never_twice(fast):
    atoms = relaxed(32, 0.88, seed=1, steps=20)
    dyn = OverdampedShear(atoms, 1e-2, fast=fast)
    got = []
    dyn.record("stress", 5, lambda b: got.extend(b.steps), batch=100)
    dyn.run(20)
    assert got == [0, 5, 10, 15, 20]
    dyn.run(12)
    dyn.run(0)
    dyn.run(3)
    assert got == [0, 5, 10, 15, 20, 25, 30, 35]
    late = []
    dyn.record("stress", 4, lambda b: late.extend(b.steps))     # registered at step 35
    dyn.run(5)
    assert late == [36, 40]


@pytest.mark.parametrize("fast", [True, False])
def test_samples_are_flushed_before_python_observers(fast):
    atoms = relaxed(32, 0.88, seed=1, steps=20)
    dyn = OverdampedShear(atoms, 1e-2, fast=fast)
    events = []
    dyn.record("nonaffine_displacement", 3, lambda b: events.extend(("record", s) for s in b.steps),
               batch=1000)
    dyn.attach(lambda: events.append(("observer", dyn.nsteps)), interval=10)
    dyn.run(25)
    observed = [step for what, step in events if what == "observer"]
    assert observed == [0, 10, 20]
    for idx, (what, step) in enumerate(events):
        if what == "observer":      # exactly the samples of steps up to this one came before
            assert {s for w, s in events[:idx] if w == "record"} == set(range(0, step + 1, 3))
    assert [s for w, s in events if w == "record"] == list(range(0, 25, 3))


def test_checkpoint_flushes_and_resume_continues_bit_identically():
    atoms = relaxed(64, 0.88, seed=6, steps=50)
    straight, s_stress, s_disp = _recorded(atoms, 200, 9, batch=1000)

    first = OverdampedShear(fresh(atoms), 0.05)
    stress, disp = [], []
    first.record("stress", 9, stress.append, batch=1000)
    first.record("nonaffine_displacement", 9, disp.append, batch=1000)
    first.run(99)                          # 99 = 11 * 9: a sample at the run's last step
    state = pickle.loads(pickle.dumps(first.state_dict()))
    assert _series(stress, STRESS)["steps"][-1] == 99
    resumed = OverdampedShear.from_state_dict(state)
    resumed.record("stress", 9, stress.append, batch=1000)
    resumed.record("nonaffine_displacement", 9, disp.append, batch=1000)
    resumed.run(101)
    assert np.array_equal(resumed.atoms.positions, straight.atoms.positions)
    for a, b, names in ((stress, s_stress, STRESS), (disp, s_disp, DISP)):
        a, b = _series(a, names), _series(b, names)
        for name in names:
            assert np.array_equal(a[name], b[name]), name


def test_recording_does_not_change_the_trajectory():
    atoms = relaxed(64, 0.88, seed=6, steps=50)
    plain = OverdampedShear(fresh(atoms), 0.05)
    plain.run(150)
    recorded, _, _ = _recorded(atoms, 150, 4, batch=7)
    assert np.array_equal(plain.atoms.positions, recorded.atoms.positions)
    assert plain.n_rebuilds == recorded.n_rebuilds


def test_flush_records_and_bad_arguments():
    atoms = relaxed(32, 0.88, seed=1, steps=20)
    dyn = OverdampedShear(atoms, 1e-2)
    got = []
    dyn.record("stress", 2, got.append, batch=50)
    dyn.irun(10).__next__()          # a generator stopped early delivers nothing yet
    assert got == []
    dyn.flush_records()
    assert [list(b.steps) for b in got] == [[0]]
    assert set(got[0].to_dict()) == {"kind", "steps", "strain", "time", "pressure", "shear_stress"}
    for args, match in [(("energy", 1, print), "record kind"), (("stress", 0, print), "interval"),
                        (("stress", 1, None), "callable")]:
        with pytest.raises(InputError, match=match):
            dyn.record(*args)
    with pytest.raises(InputError, match="batch"):
        dyn.record("stress", 1, print, batch=0)


# ---------------------------------------------------------------- threads
def test_thread_count_follows_size_and_load():
    from shearjam.simulate.driver import _MIN_DISKS_PER_THREAD, _threads_for
    import numba
    pool = numba.config.NUMBA_NUM_THREADS
    big = 64 * _MIN_DISKS_PER_THREAD
    assert _threads_for(1, big, load=0.0, cores=8) == 1
    assert _threads_for(2, _MIN_DISKS_PER_THREAD - 1, load=0.0, cores=8) == 1
    assert _threads_for(2, big, load=0.0, cores=8) == min(2, pool)
    assert _threads_for(2, big, load=2.5, cores=8, own=2) == min(2, pool)   # our own 2 + a little
    assert _threads_for(2, big, load=9.0, cores=8, own=2) == 1              # a busy machine
    assert _threads_for(2, big, load=1.8, cores=2) == 1         # others' load leaves no free core


def _allow_two_threads(monkeypatch, min_disks):
    """Let the driver take two threads from ``min_disks`` disks per thread, whatever the load."""
    import numba
    from shearjam.simulate import driver
    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("numba has one thread only")
    monkeypatch.setattr(driver, "_MIN_DISKS_PER_THREAD", min_disks)
    monkeypatch.setattr(driver.os, "getloadavg", lambda: (0.0, 0.0, 0.0))
    return driver


def test_threaded_loop_is_bit_identical_to_one_thread(monkeypatch):
    driver = _allow_two_threads(monkeypatch, 16)         # use threads at this size
    atoms = relaxed(256, 0.88, seed=8, steps=20)
    one, s1, _ = _recorded(atoms, 200, 10, batch=100)
    two, s2, _ = _recorded(atoms, 200, 10, batch=100, threads=2)
    assert driver._threads_for(2, 256) == 2
    assert np.array_equal(one.atoms.positions, two.atoms.positions)
    assert np.array_equal(one.nonaffine_displacement, two.nonaffine_displacement)
    a, b = _series(s1, STRESS), _series(s2, STRESS)
    assert np.array_equal(a["pressure"], b["pressure"])          # per-band sums, in list order


def test_threads_on_a_list_of_one_band_take_the_one_thread_sweep(monkeypatch):
    # one band of cell rows: nothing for a second thread, the loop sweeps it on one
    driver = _allow_two_threads(monkeypatch, 1)
    atoms = relaxed(32, 0.88, seed=32, steps=20)
    one, two = (OverdampedShear(fresh(atoms), 3e-2, threads=t) for t in (1, 2))
    one.run(400)
    two.run(400)
    assert two._threads_used == 2 and int(two._state.istate[K.NBANDS]) == 1
    assert int(two._state.istate[K.NROWS]) > 0 and one.n_rebuilds == two.n_rebuilds >= 3
    assert np.array_equal(one.atoms.positions, two.atoms.positions)
    assert np.array_equal(one.nonaffine_displacement, two.nonaffine_displacement)


def test_threaded_regions_of_many_steps_are_bit_identical_to_one_thread(monkeypatch):
    # no recorder: the threads take the steps between list builds in regions of up to
    # STEPS_PER_REGION steps, each region ending at the step after which a build is due
    driver = _allow_two_threads(monkeypatch, 16)
    atoms = relaxed(1024, 0.88, seed=9, steps=20)
    runs = []
    for threads in (1, 2):
        dyn = OverdampedShear(fresh(atoms), 2e-3, threads=threads)
        dyn.run(300)            # more than a region, then a call ending inside one
        dyn.run(K.STEPS_PER_REGION + 37)
        runs.append(dyn)
    one, two = runs
    assert two._threads_used == 2 and int(two._state.istate[K.NBANDS]) >= 4
    assert one.n_rebuilds == two.n_rebuilds >= 4
    assert one.nsteps == two.nsteps == 300 + K.STEPS_PER_REGION + 37
    assert np.array_equal(one.atoms.positions, two.atoms.positions)
    assert np.array_equal(one.nonaffine_displacement, two.nonaffine_displacement)
    assert one.atoms.cell.tolist() == two.atoms.cell.tolist()


@pytest.mark.parametrize("n", [32, 64, 256])
def test_one_sweep_step_is_bit_identical_to_the_two_passes(n, monkeypatch):
    # a stress sample at every step keeps the loop on the pass-then-move path; without
    # samples it moves each finished cell row inside the pair sweep (1, 2 and 4 bands here)
    from shearjam.simulate import driver
    monkeypatch.setattr(driver, "_SWEEP_MIN_DISKS", 16)
    atoms = relaxed(n, 0.88, seed=n, steps=20)
    bare = OverdampedShear(fresh(atoms), 3e-2)
    sampled = OverdampedShear(fresh(atoms), 3e-2)
    sampled.record("stress", 1, lambda batch: None)
    bare.run(400)
    sampled.run(400)
    st = bare._state
    assert st.istate[K.NROWS] > 0 and bare.n_rebuilds == sampled.n_rebuilds >= 3
    assert int(st.istate[K.NBANDS]) == {32: 1, 64: 2, 256: 4}[n]
    assert np.array_equal(bare.atoms.positions, sampled.atoms.positions)
    assert np.array_equal(bare.nonaffine_displacement, sampled.nonaffine_displacement)


def test_state_with_the_float64_pair_records_still_resumes():
    # a state saved before the pair records were compacted (i, j, ox, nb, R_i + R_j, no
    # bands or rows; nad and its value at the build ref) resumes on the same list; only the
    # image shifts and the displacement round differently
    atoms = relaxed(256, 0.88, seed=3, steps=20)
    first = OverdampedShear(fresh(atoms), 3e-2)
    first.run(100)
    state = pickle.loads(pickle.dumps(first.state_dict()))
    old = pickle.loads(pickle.dumps(state))
    fast = old["fast_state"]
    i, j, code, sr = fast.pop("pairs")
    st = first._state
    ka, kb = int(st.istate[K.IMAGE_KA]), int(st.istate[K.IMAGE_KB])
    na = code.astype(np.int64) % (2 * ka + 1) - ka
    nb = code.astype(np.int64) // (2 * ka + 1) - kb
    fast["pairs"] = (i.astype(np.int32), j.astype(np.int32), na * first.atoms.cell[0, 0],
                     nb.astype(np.float64), sr)
    for key in ("band_pairs", "rows"):
        fast.pop(key)
    base, du = fast.pop("base"), fast.pop("du")      # then: a running total and its build value
    fast["nad"], fast["ref"] = base + du, base
    fast["istate"] = fast["istate"][:6]
    new, legacy = OverdampedShear.from_state_dict(state), OverdampedShear.from_state_dict(old)
    new.run(300)
    legacy.run(300)
    assert legacy.nsteps == new.nsteps == 400 and legacy.n_rebuilds >= 2
    assert np.abs(legacy.atoms.positions - new.atoms.positions).max() < 1e-11
    assert np.abs(legacy.nonaffine_displacement - new.nonaffine_displacement).max() < 1e-11
    assert legacy._state.istate[K.NROWS] > 0          # the first build made bands and rows


def _strain_after_50_steps(seed):
    from shearjam import random_packing
    dyn = OverdampedShear(random_packing(64, 0.9, seed=seed), 1e-2)
    dyn.run(50)
    return dyn.strain


def test_one_thread_loop_leaves_the_process_safe_to_fork():
    # numba's OpenMP layer, once started, kills a forked child that uses it; the one-thread
    # loop must not start it (fork is the default start method of multiprocessing on Linux)
    import multiprocessing
    if "fork" not in multiprocessing.get_all_start_methods():
        pytest.skip("no fork on this platform")
    _strain_after_50_steps(0)
    with multiprocessing.get_context("fork").Pool(1) as pool:
        assert pool.map_async(_strain_after_50_steps, [1]).get(timeout=60) == [pytest.approx(0.05)]


_PASSES_AGREE = r"""
import numpy as np
from shearjam import random_packing
from shearjam.simulate import OverdampedShear, _kernels as K
from shearjam.system import get_box

atoms = random_packing(600, 0.9, seed=4)
dyn = OverdampedShear(atoms, 1e-3)
dyn.run(3)
st = dyn._state
Lx, Ly, _ = get_box(atoms)
m, nbands, nrows = (int(st.istate[x]) for x in (K.NPAIRS, K.NBANDS, K.NROWS))
assert nbands >= 4 and nrows > 0 and m % 4 != 0, (nbands, nrows, m)
pos = st.pos.reshape(-1)
pairs = tuple(a[:m] for a in st.pairs)
shift = st.pair_list(Lx, Ly).shifts()
vir1, vir2 = np.zeros((K.MAX_BANDS, 3)), np.zeros((K.MAX_BANDS, 3))
K.set_threads(2)
for threads in (2, 3):
    splits = np.zeros((2, threads + 1), np.int64)
    for alpha in (2.0, 2.5, 3.0):
        for virial in (False, True):
            one, two = np.zeros(2 * st.pos.shape[0]), np.zeros(2 * st.pos.shape[0])
            K.pair_forces_serial(pos, one, *pairs, st.band_pairs, nbands, shift, 1.3, alpha,
                                 vir1, virial)
            K.pair_forces_threads(pos, two, *pairs, st.band_pairs, nbands, shift, 1.3, alpha,
                                  vir2, virial, splits)
            assert np.abs(one).max() > 1e-3
            assert np.array_equal(one, two), (threads, alpha, virial)
            if virial:
                assert np.array_equal(vir1[:nbands], vir2[:nbands])
    # one sweep (pairs, then each finished row moved) == the pair pass, then the move
    for alpha in (2.0, 2.5):
        state = [a.reshape(-1).copy() for a in (st.pos, st.forces * 0.0, st.du)]
        c1 = np.zeros((1, 3), np.int64)
        K.pair_forces_serial(state[0], state[1], *pairs, st.band_pairs, nbands, shift, 1.3,
                             alpha, vir1, False)
        K.move_serial(*state, 0.1, 1e-4, 4.0, 1e-6, c1)
        for fused in ("serial", "prefetch", "threads"):
            other = [a.reshape(-1).copy() for a in (st.pos, st.forces * 0.0, st.du)]
            c2 = np.zeros((threads, 3), np.int64)
            if fused == "serial":
                c2 = np.zeros((1, 3), np.int64)
                K.fused_step(*other, *pairs, st.rows, nrows, nbands, shift, 1.3, alpha, 0.1,
                             1e-4, 4.0, 1e-6, c2)
            elif fused == "prefetch":
                # the sweep of large N (it also prefetches the disk state), here on a small state
                c2 = np.zeros((1, 3), np.int64)
                c2[0, 2] = -1
                K._fused_bands_prefetch(*other, *pairs, st.rows, nrows, nbands, 0, nbands,
                                        shift, 1.3, alpha, 0.1, 1e-4, 4.0, 1e-6, c2, 0)
            else:
                K.fused_step_threads(*other, *pairs, st.band_pairs, st.rows, nrows, nbands,
                                     shift, 1.3, alpha, 0.1, 1e-4, 4.0, 1e-6, c2, splits)
            assert all(np.array_equal(a, b) for a, b in zip(state, other)), (fused, alpha)
            assert c2[:, 0].sum() == c1[0, 0] > 0 and c2[:, 2].max() == c1[0, 2] == -1
print("agree")
"""


def test_one_thread_pair_pass_equals_the_threaded_passes_bit_for_bit():
    # the one-thread pass (4-wide numba intrinsic) against the threaded pass (even bands,
    # then odd bands, on 2 and 3 threads), harmonic, Hertzian and a pow law, with and
    # without the virial; and the one-sweep step (pairs, then every finished row moved, on
    # one thread and on threads) against the pass followed by the move; in a child process,
    # since the prange passes start numba's OpenMP layer (the fork test needs this process
    # free of it)
    import os
    import subprocess
    import sys
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env = dict(os.environ, PYTHONPATH=root + os.pathsep + os.environ.get("PYTHONPATH", ""))
    out = subprocess.run([sys.executable, "-c", _PASSES_AGREE], env=env, capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0 and out.stdout.strip() == "agree", out.stderr[-2000:]


def test_state_back_in_the_atoms_order_is_the_inverse_permutation():
    # the driver's return to atoms (to_original_order): compiled for (N, 2) float rows, numpy
    # for anything else; both must put row i of the state at atom perm[i]
    from shearjam import random_packing
    atoms = random_packing(300, 0.9, seed=5)
    atoms.calc = SoftDisks()
    dyn = OverdampedShear(atoms, 1e-3)
    dyn.run(40)
    st = dyn._state
    assert st.istate[K.NREBUILDS] >= 1 and not np.array_equal(st.perm, np.arange(300))
    rows = np.random.default_rng(2).normal(size=(300, 2))
    out = st.to_original_order(rows)
    assert np.array_equal(out[st.perm], rows)
    assert np.array_equal(st.to_original_order(rows[:, 0]), out[:, 0])   # 1-D: numpy's way
    ids = np.arange(300).reshape(-1, 1).repeat(2, axis=1)                   # ints: numpy's way
    assert np.array_equal(st.to_original_order(ids)[st.perm], ids)


@pytest.mark.parametrize("alpha", [2.0, 2.5])
def test_calls_that_leave_their_last_forces_to_the_next_call_change_no_bit(monkeypatch, alpha):
    # the driver's calls in the middle of a run end without their last force evaluation
    # (the next call's first sweep makes it); chunks of 7 steps, the one-sweep step forced on,
    # samples due at chunk ends and in between, must give one 120-step call's bits
    from shearjam import random_packing
    from shearjam.simulate import driver
    atoms = random_packing(400, 0.9, seed=8)
    atoms.calc = SoftDisks(alpha=alpha)
    monkeypatch.setattr(driver, "_SWEEP_MIN_DISKS", 1)
    out = {}
    for chunk_steps in (7, 10_000):
        monkeypatch.setattr(driver, "_CHUNK_WORK", 400 * chunk_steps)
        dyn, stress, disp = _recorded(atoms, 120, 3, 8)
        assert dyn.n_rebuilds >= 3
        out[chunk_steps] = (dyn.atoms.positions.copy(), dyn.nonaffine_displacement.copy(),
                            _series(stress, STRESS), _series(disp, DISP), dyn.n_rebuilds)
    (pos, nad, s1, d1, b1), (pos2, nad2, s2, d2, b2) = out.values()
    assert np.array_equal(pos, pos2) and np.array_equal(nad, nad2) and b1 == b2
    assert all(np.array_equal(s1[k], s2[k]) for k in STRESS)
    assert all(np.array_equal(d1[k], d2[k]) for k in DISP) and len(s1["steps"]) == 41


def test_the_prefetching_list_search_of_large_n_finds_exactly_the_pairs_in_reach():
    # from SWEEP_PREFETCH_MIN_DISKS disks the cell search prefetches the row above and the pair
    # slots ahead, a path no smaller test reaches: its half list must be every pair closer
    # than R_i + R_j + skin, once, against an independent periodic k-d tree search
    from scipy.spatial import cKDTree
    n = int(K.SWEEP_PREFETCH_MIN_DISKS)
    rng = np.random.default_rng(4)
    radii = np.where(rng.random(n) < 0.5, 0.5, 0.7)
    L = np.sqrt(np.pi * np.sum(radii ** 2) / 0.84)
    pos = rng.random((n, 2)) * L
    skin = 0.3
    ncx, ncy = K.cell_grid(L, L, 0.0, 2 * radii.max() + skin)
    order, cell_start = np.empty(n, np.int64), np.empty(ncx * ncy + 1, np.int64)
    K.cell_sort(pos, L, L, 0.0, ncx, ncy, np.arange(n), order, cell_start)
    pos, radii = pos[order].copy(), radii[order].copy()
    cap = 8 * n
    pi, pj = np.empty(cap, np.uint32), np.empty(cap, np.uint32)
    pcode, psr = np.empty(cap, np.uint16), np.empty(cap)
    m, _, _, _ = K.build_pairs_cells(pos, radii, cell_start, ncx, ncy, L, L, 0.0, skin, pi, pj,
                                     pcode, psr, np.empty(K.MAX_BANDS + 1, np.int64),
                                     np.empty((0, 4), np.int64))
    assert 0 < m <= cap
    lo = np.minimum(pi[:m], pj[:m]).astype(np.int64)
    hi = np.maximum(pi[:m], pj[:m]).astype(np.int64)
    assert np.array_equal(psr[:m], radii[lo] + radii[hi])
    found = np.sort(lo * n + hi)
    near = cKDTree(pos, boxsize=(L, L)).query_pairs(2 * radii.max() + skin, output_type="ndarray")
    a, b = near[:, 0], near[:, 1]
    d = pos[a] - pos[b]
    d -= L * np.round(d / L)
    keep = np.hypot(d[:, 0], d[:, 1]) < radii[a] + radii[b] + skin
    want = np.sort(np.minimum(a, b)[keep] * n + np.maximum(a, b)[keep])
    assert len(want) > 2 * n and np.array_equal(found, want)


# ---------------------------------------------------------------- double-buffered list builds
def test_a_list_build_writes_the_state_in_cell_order_into_the_other_buffers():
    # rebuild reads pos, base + du, radii, perm once and writes them, wrapped and in cell order
    # (ties by id), into the *_out arrays (the driver swaps them in); du is zeroed; in a box
    # too small for cells (brute force) the state stays where it is
    rng = np.random.default_rng(11)
    for n, L, swapped_expected in ((2000, 40.0, True), (12, 2.5, False)):
        pos = rng.uniform(-0.3 * L, 1.3 * L, (n, 2))       # some outside the cell
        base, du = rng.normal(size=(n, 2)), rng.normal(size=(n, 2))
        radii = rng.uniform(0.5, 0.7, n)
        perm = rng.permutation(n).astype(np.int64)
        ins = [a.copy() for a in (pos, base, du, radii, perm)]
        outs = [np.full_like(a, -7) for a in (pos, base, radii, perm)]
        cap = 40 * n
        pairs = (np.empty(cap, np.uint32), np.empty(cap, np.uint32), np.empty(cap, np.uint16),
                 np.empty(cap))
        Lx = Ly = L
        xy = 0.3
        *_, nrows, xy_out, swapped = K.rebuild(
            *ins, *outs, np.empty(n, np.int64), np.empty(4, np.int64), Lx, Ly, xy, 0.3,
            *pairs, np.zeros(K.MAX_BANDS + 1, np.int64), np.zeros((200, 4), np.int64))
        assert swapped == swapped_expected and xy_out == xy
        wrapped = pos.copy()
        K.wrap_positions(wrapped, Lx, Ly, xy)
        assert np.array_equal(ins[2], np.zeros((n, 2)))
        if not swapped:
            assert np.array_equal(ins[0], wrapped) and np.array_equal(ins[1], base + du)
            assert np.array_equal(ins[4], perm) and np.all(outs[0] == -7)
            continue
        pos_out, base_out, radii_out, perm_out = outs
        order = np.argsort(perm)[perm_out]           # row of the input that went to row i
        assert np.array_equal(np.sort(order), np.arange(n))
        assert np.array_equal(pos_out, wrapped[order])
        assert np.array_equal(base_out, (base + du)[order])
        assert np.array_equal(radii_out, radii[order]) and np.array_equal(perm_out, perm[order])
        ncx, ncy = K.cell_grid(Lx, Ly, xy, 2.0 * radii.max() + 0.3)
        cell = np.empty(n, np.int64)
        K._cells_flat(pos_out.reshape(-1), Lx, Ly, xy, ncx, ncy, cell)
        key = cell * n + perm_out                    # cell order, ties by original id
        assert np.all(np.diff(key) > 0) and nrows == ncy


def _odd_build_driver(atoms):
    dyn = OverdampedShear(fresh(atoms), 3e-2)
    while dyn._state is None or dyn._state.istate[K.NREBUILDS] % 2 == 0:
        dyn.run(25)
    return dyn


def test_a_state_saved_in_the_second_buffer_resumes_bit_identically_and_reads_as_before():
    # after an odd number of list builds the state lives in buffer 1; state_dict saves its
    # rows with parity 0, so the arrays mean what they meant before the double buffers, and
    # a dict as older code wrote it (10 istate entries) resumes on the same bits
    atoms = relaxed(300, 0.88, seed=6, steps=20)
    first = _odd_build_driver(atoms)
    st = first._state
    assert st.istate[K.PARITY] == 1
    builds = int(st.istate[K.NREBUILDS])
    state = pickle.loads(pickle.dumps(first.state_dict()))
    fast = state["fast_state"]
    assert fast["istate"][K.PARITY] == 0 and len(fast["istate"]) == K.ISTATE_SIZE
    assert np.array_equal(fast["pos"], st.pos) and np.array_equal(fast["perm"], st.perm)
    assert np.array_equal(fast["base"], st.base_buf[1])
    older = pickle.loads(pickle.dumps(state))
    older["fast_state"]["istate"] = older["fast_state"]["istate"][:10]
    runs = [OverdampedShear.from_state_dict(s) for s in (state, older)]
    first.run(200)
    for dyn in runs:
        dyn.run(200)
        assert dyn.n_rebuilds == first.n_rebuilds >= builds + 2
        assert np.array_equal(dyn.atoms.positions, first.atoms.positions)
        assert np.array_equal(dyn.nonaffine_displacement, first.nonaffine_displacement)


def test_the_atoms_are_written_once_per_run_and_not_after_a_call_that_changed_nothing(
        monkeypatch):
    # every run starts with a call of no steps (the forces of the current configuration);
    # when it builds no list either, the atoms hold its positions already and are not
    # written again (~30 ms at N = 1e6); a call that stepped or built a list writes them
    from shearjam.simulate import driver
    atoms = relaxed(300, 0.88, seed=7, steps=20)
    dyn, clean = OverdampedShear(fresh(atoms), 3e-2), OverdampedShear(fresh(atoms), 3e-2)
    writes = []
    sync = driver.OverdampedShear._sync_atoms
    monkeypatch.setattr(driver.OverdampedShear, "_sync_atoms",
                        lambda self: writes.append(self.nsteps) or sync(self))
    dyn.run(30)
    assert writes == [0, 0, 30]          # the new state, its first list build, the run's end
    dyn.run(0)
    dyn.run(30)
    assert writes == [0, 0, 30, 60]
    clean.run(60)
    assert np.array_equal(dyn.atoms.positions, clean.atoms.positions)
    assert np.array_equal(dyn.atoms.cell.array, clean.atoms.cell.array)
    assert dyn.atoms.info["shear_strain"] == clean.atoms.info["shear_strain"]


# ------------------------------------------------------------ arrays the list fills exactly
def test_pair_arrays_the_list_fills_exactly_count_as_too_small(monkeypatch):
    # the branch-free search writes every candidate at the next free slot, the last one once
    # the arrays are full: a list that fills them exactly may have lost its last pair
    from shearjam.simulate import pairs as P
    atoms = relaxed(400, 0.9, seed=11, steps=20)
    pos = atoms.positions[:, :2]
    radii = np.full(len(atoms), 0.5)
    radii[atoms.numbers != atoms.numbers[0]] = 0.7
    Lx, Ly = float(atoms.cell[0, 0]), float(atoms.cell[1, 1])
    ref = P.pair_list(pos, radii, Lx, Ly, 0.0, skin=0.2)
    m = len(ref.i)
    # a first guess below the count: the search runs again with room for one more
    monkeypatch.setattr(P, "pair_capacity", lambda n, skin: m - 1)
    again = P.pair_list(pos, radii, Lx, Ly, 0.0, skin=0.2)
    assert all(np.array_equal(a, b) for a, b in
               zip((ref.i, ref.j, ref.code, ref.sr), (again.i, again.j, again.code, again.sr)))
    # the searched arrays at exactly the count: the last pair was overwritten there
    order, cell_start = ref.order, None
    ncx, ncy = K.cell_grid(Lx, Ly, 0.0, 2 * 0.7 + 0.2)
    cell_start = np.empty(ncx * ncy + 1, np.int64)
    K.cell_sort(pos, Lx, Ly, 0.0, ncx, ncy, np.arange(len(pos)), np.empty(len(pos), np.int64),
                cell_start)
    full = [np.empty(m, a.dtype) for a in (ref.i, ref.j, ref.code, ref.sr)]
    count, *_ = K.build_pairs_cells(ref.pos, radii[order], cell_start, ncx, ncy, Lx, Ly, 0.0,
                                    0.2, *full, np.empty(K.MAX_BANDS + 1, np.int64),
                                    np.empty((0, 4), np.int64))
    assert count == m
    assert not all(np.array_equal(a, b) for a, b in zip((ref.i, ref.j, ref.code), full[:3]))


def test_the_loop_grows_pair_arrays_its_list_would_fill_exactly():
    atoms = relaxed(400, 0.9, seed=12, steps=20)
    dyn = OverdampedShear(fresh(atoms), 1e-3)
    dyn.run(1)
    st = dyn._state
    counts = []
    for capacity in (None, "exact"):
        # a list build of the current positions (run(0) takes no step), then another into
        # arrays of exactly its count
        if capacity == "exact":
            st.set_pair_capacity(counts[0])
        st.istate[K.NEED_REBUILD] = 1
        st.istate[K.FORCES_VALID] = 0
        dyn.run(0)
        counts.append(int(st.istate[K.NPAIRS]))
    assert counts[0] == counts[1] and len(st.pairs[0]) > counts[0]
