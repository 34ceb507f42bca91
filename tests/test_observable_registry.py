"""The observable registry, one frame per sampled step, recorded batches, and an observable added from outside."""

import json
import os
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from shearjam.analysis import FlowCurve, TransverseMSD, observables
from shearjam.analysis.base import Accumulator
from shearjam.analysis.sampling import attach
from shearjam.cli import main
from shearjam.errors import InputError
from shearjam.simulate import OverdampedShear, SoftDisks, random_packing
from shearjam.sweep.runner import make_accumulators, scene_settings
from shearjam.sweep.scene import Scene

SCENE = Scene(n=64, phi=0.86, rate=1e-2, warmup_strain=0.0, production_strain=2.0,
              observables=("msd", "corr", "stress", "mobile"), msd_interval=0.002, corr_interval=0.01,
              stress_interval=0.002, mobile_interval=0.05, seed=3)


def _driver(scene):
    atoms = random_packing(scene.n, scene.phi, seed=scene.seed)
    atoms.calc = SoftDisks(k=scene.k, alpha=scene.alpha)
    relax = OverdampedShear(atoms, 0.0, dt=scene.dt)
    relax.run(300)
    atoms.info["shear_strain"] = 0.0
    return OverdampedShear(atoms, scene.rate, dt=scene.dt, eta=scene.eta)


def _assert_results_equal(a, b):
    for name in a:
        ra, rb = a[name].result(), b[name].result()
        sa, sb = ra.scalars(), rb.scalars()
        assert sa.keys() == sb.keys()
        for key in sa:
            assert sa[key] == pytest.approx(sb[key], rel=1e-10, abs=1e-14, nan_ok=True), (name, key)
        table = observables.get(name).table
        pd.testing.assert_frame_equal(table(ra), table(rb), rtol=1e-10, atol=1e-14)


def test_registry_path_equals_one_observe_per_accumulator():
    """The runner's wiring (one frame per step, compiled records where offered) gives the old numbers."""
    old_accs, new_accs = make_accumulators(SCENE), make_accumulators(SCENE)
    old, new = _driver(SCENE), _driver(SCENE)
    for name, acc in old_accs.items():           # the code path before the registry
        old.observe(acc, SCENE.interval_steps(name))
    how = attach(new, new_accs, {name: SCENE.interval_steps(name) for name in new_accs})
    steps = SCENE.production_steps
    for d in (old, new):
        d.run(steps // 3)
        d.run(steps - steps // 3)
        if hasattr(d, "flush_records"):
            d.flush_records()
    assert set(how) == set(SCENE.observables)
    if hasattr(new, "record"):
        assert how["stress"] == how["msd"] == "record"
    _assert_results_equal(old_accs, new_accs)
    assert new_accs["msd"].result().n_frames == steps // SCENE.interval_steps("msd") + 1


def test_one_frame_per_sampled_step_with_the_union_of_fields():
    scene = SCENE.replace(corr_interval=0.02, mobile_interval=0.05, production_strain=0.2,
                          observables=("corr", "mobile"))
    dyn = _driver(scene)
    calls = []
    frame = dyn.frame

    def counting_frame(fields=()):
        calls.append((dyn.nsteps, frozenset(fields)))
        return frame(fields)

    dyn.frame = counting_frame
    accs = make_accumulators(scene)
    # the frame path (compiled=False; a driver that records neither kind takes it too)
    assert set(attach(dyn, accs, {name: scene.interval_steps(name) for name in accs},
                      compiled=False).values()) == {"frame"}
    dyn.run(scene.production_steps)
    steps = [s for s, _ in calls]
    assert len(steps) == len(set(steps))            # never two frames at one step
    corr, mobile = scene.interval_steps("corr"), scene.interval_steps("mobile")
    assert (corr, mobile) == (20, 50)
    assert steps == sorted({s for s in range(scene.production_steps + 1) if s % corr == 0 or s % mobile == 0})
    union = observables.get("mobile").fields | observables.get("corr").fields
    for step, fields in calls:     # only what the observables due at that step read
        assert fields == (union if step % mobile == 0 else observables.get("corr").fields)


def test_compiled_records_build_no_frames():
    """With the driver's records every observable is sampled in the loop: one frame (the box) at most."""
    dyn = _driver(SCENE)
    calls = []
    frame = dyn.frame
    dyn.frame = lambda fields=(): calls.append(frozenset(fields)) or frame(fields)
    accs = make_accumulators(SCENE)
    how = attach(dyn, accs, {name: SCENE.interval_steps(name) for name in accs})
    dyn.run(SCENE.production_steps // 4)
    assert how == {name: "record" for name in SCENE.observables}
    assert calls == [frozenset()]
    assert all(acc.result() is not None for acc in accs.values())


def _batches(frames, size, kind):
    for start in range(0, len(frames), size):
        chunk = frames[start:start + size]
        batch = SimpleNamespace(steps=np.array([f.step for f in chunk]),
                                strain=np.array([f.strain for f in chunk]),
                                time=np.array([f.time for f in chunk]))
        if kind == "stress":
            batch.pressure = np.array([f.pressure for f in chunk])
            batch.shear_stress = np.array([f.shear_stress for f in chunk])
        else:
            batch.values = np.stack([f.nonaffine_displacement for f in chunk])
        yield batch


@pytest.mark.parametrize("make", [
    lambda: TransverseMSD(rate=1e-2, discard_strain=0.05, window=(0.02, 1.0), lags_per_level=4),
    lambda: FlowCurve(rate=1e-2, discard_strain=0.05),
])
def test_recorded_batches_equal_frames(make):
    """update_batch on batches of the driver's samples equals update on their frames."""
    dyn = _driver(SCENE)
    frames = []
    dyn.attach(lambda: frames.append(dyn.frame(("nonaffine_displacement", "pressure", "shear_stress"))),
               interval=2)
    dyn.run(1000)
    by_frame, by_batch = make(), make()
    for f in frames:
        by_frame.update(f)
    for batch in _batches(frames, 7, by_batch.record_kind):   # 7: the cut falls inside a batch
        by_batch.update_batch(batch)
    a, b = by_frame.result(), by_batch.result()
    assert a.scalars() == pytest.approx(b.scalars(), rel=1e-12, nan_ok=True)
    pd.testing.assert_frame_equal(a.to_frame(), b.to_frame(), rtol=1e-12, atol=0)
    assert len(a.to_frame()) > 10


def test_empty_or_unknown_observable_list_is_refused(tmp_path, capsys):
    with pytest.raises(InputError, match="empty"):
        Scene(n=64, phi=0.86, rate=1e-2, observables=())
    with pytest.raises(InputError, match="unknown observable"):
        Scene(n=64, phi=0.86, rate=1e-2, observables=("msd", "nope"))
    out = tmp_path / "run"
    assert main(["run", "--n", "16", "--phi", "0.85", "--rate", "1e-2", "--observables", "",
                 "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert "empty" in err and len(err.splitlines()) == 1
    assert not out.exists() or not os.listdir(out)


# ----------------------------------------------------------------------------- from outside
class MeanTransverseSpeed(Accumulator):
    """<|v_y|> of the non-affine velocities: an observable defined only in this test file."""

    requires = frozenset({"velocities"})

    def __init__(self, rate=None, discard_strain=1.0):
        super().__init__(rate, discard_strain=discard_strain)
        self._rows = []

    def _consume(self, frame, strain):
        self._rows.append((strain, float(np.abs(frame.velocities[:, 1]).mean())))

    def result(self):
        table = pd.DataFrame(self._rows, columns=["strain", "speed"])
        return SimpleNamespace(table=table, scalars=lambda: {"mean_speed": float(table.speed.mean())})


@pytest.fixture
def extra_observable():
    entry = observables.register(observables.Observable(
        "speed", MeanTransverseSpeed, interval="corr_interval", series="speed.csv",
        make=lambda s: MeanTransverseSpeed(rate=s.rate, discard_strain=s.discard_strain),
        table=lambda res: res.table, scalars=("mean_speed",)))
    yield entry
    observables.unregister("speed")


def test_an_observable_registered_outside_runs_through_run_and_analyze(tmp_path, capsys, extra_observable):
    out = tmp_path / "run"
    assert main(["run", "--n", "32", "--phi", "0.85", "--rate", "1e-2", "--warmup-strain", "0.1",
                 "--production-strain", "0.5", "--observables", "speed,stress", "--corr-interval", "0.05",
                 "--relax-steps", "200", "--out", str(out), "--no-progress"]) == 0
    capsys.readouterr()
    result = json.loads((out / "result.json").read_text())
    series = pd.read_csv(out / "speed.csv")
    assert result["provenance"]["series"] == ["speed.csv", "stress.csv", "convergence.csv"]
    # strain 0.5 every 0.05 (the warm-up's last step is not a production sample)
    assert len(series) == 10 and series.strain.iloc[-1] == pytest.approx(0.6)
    assert result["observables"]["mean_speed"] == pytest.approx(series.speed.mean(), rel=1e-12)
    assert result["observables"]["mean_speed"] > 0

    from shearjam.analysis import read_trajectory, write_lammps_dump
    dyn = _driver(SCENE)
    frames = []
    dyn.attach(lambda: frames.append(dyn.frame(("velocities", "radii"))), interval=10)
    dyn.run(200)
    path = tmp_path / "run.dump"
    write_lammps_dump(path, frames)
    assert main(["analyze", str(path), "--rate", "1e-2", "--timestep", "0.1", "--format", "lammps-dump",
                 "--velocities", "nonaffine", "--observables", "speed", "--discard-strain", "0",
                 "--json"]) == 0
    printed = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    expect = np.mean([np.abs(f.velocities[:, 1]).mean()
                      for f in read_trajectory(str(path), format="lammps-dump", rate=1e-2, timestep=0.1,
                                               velocities="nonaffine")])
    assert printed["n_frames"] == 21 and printed["mean_speed"] == pytest.approx(expect, rel=1e-12)


def test_registry_settings_reach_the_accumulators():
    scene = SCENE.replace(mobile_threshold=4.0, k=2.0, max_msd_strain=50.0, seed=9)
    accs = make_accumulators(scene)
    assert accs["mobile"].threshold == 4.0 and accs["stress"].stiffness == 2.0
    assert accs["msd"].window == (1.0, 50.0)
    assert scene_settings(scene).seed == 9
    assert [observables.get(n).series for n in observables.names()[:4]] == \
        ["msd.csv", "corr.csv", "stress.csv", "mobile.csv"]
