"""Whole-configuration records of the compiled loop ("velocity_grid" for C(x), "mobile"):
equal to the Python estimators on the driver's frames, checkpoint-safe, and frames of
velocities only computed from the loop's forces."""

import numpy as np
import pandas as pd
import pytest

from shearjam import _state
from shearjam.analysis import MobileClusters, VelocityCorrelation, observables
from shearjam.analysis.mobile import cluster_labels, mobile_mask
from shearjam.analysis.sampling import attach
from shearjam.errors import InputError
from shearjam.simulate import OverdampedShear, SoftDisks, random_packing
from shearjam.simulate import driver as driver_module
from shearjam.sweep.runner import _checkpoint_classes
from shearjam.sweep.scene import Scene
from shearjam.system import wrap_positions

RATE = 1e-2


def _driver(n=128, phi=0.83, seed=3):
    atoms = random_packing(n, phi, seed=seed)
    atoms.calc = SoftDisks()
    OverdampedShear(atoms, 0.0, dt=0.1).run(200)
    atoms.info["shear_strain"] = 0.0
    dyn = OverdampedShear(atoms, RATE, dt=0.1)
    dyn.run(77)                      # off the sampling grid, with some tilt
    return dyn


def _accumulators(discard):
    # threshold 1: about a fifth of the disks mobile at this rate, so clusters exist
    return {"corr": VelocityCorrelation(rate=RATE, discard_strain=discard, seed=5),
            "mobile": MobileClusters(RATE, discard_strain=discard, threshold=1.0)}


INTERVALS = {"corr": 10, "mobile": 7}


def _run(compiled, discard, steps=(1300, 1700)):
    dyn = _driver()
    accs = _accumulators(discard)
    how = attach(dyn, accs, INTERVALS, compiled=compiled)
    for s in steps:
        dyn.run(s)
    return accs, how


@pytest.mark.parametrize("discard", [0.0, 2.5])
def test_records_equal_the_frame_path(discard):
    """Same scene and seed: the compiled records give the numbers of frames fed to update()."""
    by_frame, how_f = _run(False, discard)
    by_record, how_r = _run(True, discard)
    assert set(how_f.values()) == {"frame"} and set(how_r.values()) == {"record"}
    for name in by_frame:
        a, b = by_frame[name].result(), by_record[name].result()
        sa, sb = a.scalars(), b.scalars()
        assert sa.keys() == sb.keys()
        for key in sa:
            assert sa[key] == pytest.approx(sb[key], rel=1e-12, abs=1e-15, nan_ok=True), (name, key)
        pd.testing.assert_frame_equal(a.to_frame(), b.to_frame(), rtol=1e-12, atol=1e-15)
    mob_f, mob_r = by_frame["mobile"].result(), by_record["mobile"].result()
    assert 0.05 < mob_f.mobile_fraction < 0.6 and len(mob_f.sizes) > 3     # clusters were there
    snap_f, snap_r = mob_f.snapshot, mob_r.snapshot
    for key in ("positions", "mobile", "labels", "radii", "box", "strain"):
        np.testing.assert_array_equal(np.asarray(snap_f[key]), np.asarray(snap_r[key]), err_msg=key)
    assert by_record["corr"].result().n_frames == by_frame["corr"].result().n_frames == (300 if discard == 0 else 50)


def test_grid_and_mobile_rows_are_the_frame_quantities():
    """Row by row: the binned field, sum v_y^2 and the clusters of the frame at that step."""
    dyn = _driver(n=96)
    grids, mobiles, frames = [], [], {}
    nx, ny = 13, 7
    rng = np.random.default_rng(1)
    queue = rng.uniform(size=(400, 2))
    used = [0]

    def offsets(k):
        return queue[used[0]:used[0] + k]

    def take(batch):
        used[0] += len(batch)
        grids.append(batch)

    dyn.record("velocity_grid", 9, take, grid=(nx, ny), offsets=offsets)
    dyn.record("mobile", 9, mobiles.append, speed=RATE)
    dyn.attach(lambda: frames.setdefault(dyn.nsteps, dyn.frame(("velocities", "contacts"))), interval=9)
    dyn.run(600)
    steps = np.concatenate([b.steps for b in grids])
    assert steps.tolist() == sorted(frames) and len(steps) > 60
    k = 0
    for gb, mb in zip(grids, mobiles):
        lx, ly = gb.meta["box"]
        for b, step in enumerate(gb.steps):
            fr = frames[int(step)]
            assert fr.box[:2] == (lx, ly)
            vy = fr.velocities[:, 1]
            shifted, _ = wrap_positions(fr.positions + queue[k] * (lx / nx, ly / ny), fr.box)
            col = np.floor(np.mod(shifted[:, 0], lx) / (lx / nx)).astype(int) % nx
            row = np.floor(shifted[:, 1] / (ly / ny)).astype(int) % ny
            np.testing.assert_array_equal(gb.offsets[b], queue[k])
            np.testing.assert_array_equal(
                gb.grid[b, 0], np.bincount(row * nx + col, weights=vy, minlength=nx * ny).reshape(ny, nx))
            np.testing.assert_array_equal(
                gb.grid[b, 1], np.bincount(row * nx + col, minlength=nx * ny).reshape(ny, nx))
            assert gb.sumsq[b] == pytest.approx(np.dot(vy, vy), rel=1e-13)
            k += 1
            # mobile: the same step (same recorder interval)
            assert mb.steps[b] == step
            mask = mobile_mask(fr.velocities, 1.0, threshold=RATE)
            labels = cluster_labels(mask, fr.contacts, len(mask))
            np.testing.assert_array_equal(mb.labels[b], labels)
            assert mb.count[b] == mask.sum()
            sizes = np.bincount(labels[labels >= 0], minlength=1)
            np.testing.assert_array_equal(mb.hist[b], np.bincount(sizes, minlength=len(mask) + 1)
                                          * (np.arange(len(mask) + 1) > 0))
            np.testing.assert_array_equal(mb.positions[b], fr.positions)
            assert mb.tilt[b] == fr.box[2]


def test_checkpoint_between_runs_continues_the_grid_offsets(tmp_path):
    """Accumulators saved (plain-data state file) and resumed on a rebuilt driver: same numbers."""
    scene = Scene(n=64, phi=0.85, rate=RATE, observables=("corr", "mobile"))
    classes = _checkpoint_classes(scene)
    whole = _accumulators(0.0)
    dyn = _driver(n=64)
    start = dyn.state_dict()
    attach(dyn, whole, INTERVALS)
    dyn.run(1500)

    part = _accumulators(0.0)
    dyn = OverdampedShear.from_state_dict(start)
    attach(dyn, part, INTERVALS)
    dyn.run(733)
    path = tmp_path / "ckpt.npz"
    _state.save(path, {"driver": dyn.state_dict(), "accs": part}, classes)
    back, _ = _state.load(path, classes)
    dyn = OverdampedShear.from_state_dict(back["driver"])
    part = back["accs"]
    attach(dyn, part, INTERVALS)
    dyn.run(1500 - 733)
    for name in whole:
        a, b = whole[name].result(), part[name].result()
        pd.testing.assert_frame_equal(a.to_frame(), b.to_frame(), check_exact=True)
        assert a.scalars() == pytest.approx(b.scalars(), rel=0, abs=0, nan_ok=True)


def test_frame_kinds_need_the_compiled_path_and_their_options():
    dyn = _driver(n=32)
    with pytest.raises(InputError, match="options"):
        dyn.record("velocity_grid", 5, lambda b: None)
    with pytest.raises(InputError, match="grid"):
        dyn.record("velocity_grid", 5, lambda b: None, grid=(0, 3), offsets=lambda k: np.zeros((k, 2)))
    with pytest.raises(InputError, match="speed"):
        dyn.record("mobile", 5, lambda b: None, speed=-1.0)
    with pytest.raises(InputError, match="options"):
        dyn.record("stress", 5, lambda b: None, speed=1.0)
    generic = OverdampedShear(dyn.atoms, RATE, dt=0.1, fast=False)
    assert generic.record_kinds == {"stress", "nonaffine_displacement"}
    with pytest.raises(InputError, match="compiled path"):
        generic.record("mobile", 5, lambda b: None, speed=1.0)
    # the registry then feeds frames: same observables, no error
    accs = observables.make_accumulators(["corr", "mobile"], observables.Settings(rate=RATE))
    assert set(attach(generic, accs, {"corr": 5, "mobile": 5}).values()) == {"frame"}


def test_velocity_frame_uses_the_loop_forces_and_no_virial(monkeypatch):
    dyn = _driver(n=64)
    dyn.run(13)
    full = dyn.frame(("forces", "pressure"))

    def refuse(*args, **kwargs):
        raise AssertionError("a velocity-only frame evaluated the contacts")

    monkeypatch.setattr(driver_module, "evaluate_contacts", refuse)
    fr = dyn.frame(("velocities", "forces"))
    np.testing.assert_allclose(fr.forces, full.forces, rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(fr.velocities, fr.forces / dyn.eta)
    assert fr.pressure is None and fr.shear_stress is None
    # atoms moved by hand: the loop's forces are stale, so the contacts are evaluated again
    dyn.atoms.positions = dyn.atoms.positions + 1e-3
    with pytest.raises(AssertionError, match="evaluated the contacts"):
        dyn.frame(("velocities",))
