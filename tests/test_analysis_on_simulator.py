"""The analysis on our own driver: on the fly and over stored frames/dumps give the same results."""

import numpy as np
import pytest

from shearjam.analysis import (FlowCurve, MobileClusters, TransverseMSD, VelocityCorrelation,
                               flow_curve, mobile_clusters, transverse_msd, velocity_correlation,
                               write_lammps_dump)
from shearjam.frame import Frame

simulate = pytest.importorskip("shearjam.simulate")

RATE, INTERVAL, DT = 1e-2, 10, 0.1
ALL = frozenset({"nonaffine_displacement", "velocities", "radii", "pressure", "shear_stress",
                 "contacts", "ids"})


class _Store:
    requires = ALL

    def __init__(self):
        self.frames = []

    def update(self, frame):
        self.frames.append(frame)


@pytest.fixture(scope="module")
def sheared_run():
    atoms = simulate.random_packing(64, 0.80, seed=1)
    simulate.OverdampedShear(atoms, rate=0.0).run(300)
    dyn = simulate.OverdampedShear(atoms, rate=RATE, dt=DT)
    live = {"msd": TransverseMSD(rate=RATE, window=(0.5, 3.0)),
            "corr": VelocityCorrelation(rate=RATE),
            "stress": FlowCurve(rate=RATE),
            "mobile": MobileClusters(RATE)}
    store = _Store()
    for acc in live.values():
        dyn.observe(acc, interval=INTERVAL)
    dyn.observe(store, interval=INTERVAL)
    dyn.run(6000)                           # strain 6, a frame every strain 0.01
    return live, store.frames


def test_on_the_fly_equals_stored_frames(sheared_run):
    live, frames = sheared_run
    assert len(frames) == 601
    msd = transverse_msd(frames, rate=RATE, window=(0.5, 3.0))
    np.testing.assert_array_equal(live["msd"].result().msd["msd"], msd.msd["msd"])
    assert live["msd"].result().D_over_rate == msd.D_over_rate
    corr = velocity_correlation(frames, rate=RATE)
    np.testing.assert_array_equal(live["corr"].result().table["C_norm"], corr.table["C_norm"])
    assert flow_curve(frames, rate=RATE).pressure == live["stress"].result().pressure
    assert mobile_clusters(frames, rate=RATE).mobile_fraction == \
        live["mobile"].result().mobile_fraction
    res = msd
    assert np.isfinite(res.D_over_rate) and res.D_over_rate > 0
    assert live["stress"].result().pressure > 0 and live["stress"].result().shear_stress > 0


def test_dump_of_the_run_reads_back_to_the_same_observables(sheared_run, tmp_path):
    """Through a LAMMPS dump (no image flags: unwrapped from consecutive frames; virial from radii)."""
    live, frames = sheared_run
    plain = [Frame(positions=f.positions, box=f.box, time=f.time, strain=f.strain, step=f.step,
                   ids=f.ids + 1, velocities=f.velocities, radii=f.radii) for f in frames]
    path = tmp_path / "run.dump"
    write_lammps_dump(path, plain)
    msd = transverse_msd(path, rate=RATE, timestep=DT, window=(0.5, 3.0))
    np.testing.assert_allclose(msd.msd["msd"], live["msd"].result().msd["msd"], rtol=1e-6)
    stress = flow_curve(path, rate=RATE, timestep=DT)
    np.testing.assert_allclose(stress.series["pressure"], live["stress"].result().series["pressure"],
                               rtol=1e-6)
    np.testing.assert_allclose(stress.series["shear_stress"],
                               live["stress"].result().series["shear_stress"], rtol=1e-5, atol=1e-9)
    corr = velocity_correlation(path, rate=RATE, timestep=DT, velocities="nonaffine")
    np.testing.assert_allclose(corr.table["C_norm"], live["corr"].result().table["C_norm"],
                               atol=1e-6)
