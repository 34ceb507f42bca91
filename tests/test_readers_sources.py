"""One trajectory, three sources: a HOOMD-blue GSD file (written with gsd.hoomd), a LAMMPS
dump and an MDAnalysis Universe give the same observables; radii per type, per-frame stress
columns, LAMMPS logs and data files are read as documented."""

import warnings

import numpy as np
import pytest

from shearjam.analysis import (FlowCurve, MobileClusters, TransverseMSD, VelocityCorrelation,
                               accumulate, read_trajectory, write_lammps_dump)
from shearjam.analysis.gsd_reader import write_gsd
from shearjam.analysis.lammps_log import (parse_stress_columns, parse_type_radii,
                                          radii_from_data_file, read_thermo)
from shearjam.analysis.synthetic import sheared_random_walks
from shearjam.errors import InputError

gsd_hoomd = pytest.importorskip("gsd.hoomd")
RATE, N = 0.01, 60
RADII = {1: 0.3, 2: 0.4}


@pytest.fixture(scope="module")
def frames():
    """Random walks under shear (tilt flipped by Lx as LAMMPS does), float32-exact values."""
    out = list(sheared_random_walks(N, 150, box_length=8.0, rate=RATE, frame_time=1.0,
                                    diffusivity=1e-3, seed=4))
    for fr in out:
        fr.positions = fr.positions.astype(np.float32).astype(float)
        fr.velocities = fr.velocities.astype(np.float32).astype(float)
        fr.box = tuple(float(np.float32(v)) for v in fr.box)
        fr.info["types"] = np.where(np.arange(N) % 2 == 0, 1, 2)
    return out


def _observables(source, **read):
    accs = [TransverseMSD(rate=RATE, window=(0.05, 0.5), discard_strain=0.1),
            VelocityCorrelation(rate=RATE, discard_strain=0.1),
            FlowCurve(rate=RATE, discard_strain=0.1),
            MobileClusters(RATE, threshold=1.0, discard_strain=0.1)]
    accumulate(source, *accs, rate=RATE, timestep=1.0, velocities="nonaffine", **read)
    out = {}
    for acc in accs:
        out.update(acc.result().scalars())
    return out


def test_gsd_dump_and_universe_give_the_same_observables(frames, tmp_path):
    mda = pytest.importorskip("MDAnalysis")
    write_lammps_dump(tmp_path / "run.dump", frames)
    write_gsd(tmp_path / "run.gsd", frames)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")          # MDAnalysis guesses masses, warns on dt
        universe = mda.Universe(str(tmp_path / "run.dump"), format="LAMMPSDUMP")
        results = {"dump": _observables(str(tmp_path / "run.dump"), radii=RADII),
                   "gsd": _observables(str(tmp_path / "run.gsd"), radii=RADII),
                   "universe": _observables(universe, radii=RADII)}
    ref = results["dump"]
    assert ref["D_over_rate"] > 0 and ref["pressure"] > 0 and 0 < ref["mobile_fraction"] < 1
    for name in ("gsd", "universe"):
        got = results[name]
        assert set(got) == set(ref)
        for key, value in ref.items():
            if key in ("shear_stress", "shear_stress_err", "pressure_err"):
                # GSD (centred positions) and MDAnalysis (box as lengths and angles) store
                # float32: agreement to float32 precision, stresses to 1e-7 of p
                assert got[key] == pytest.approx(value, abs=1e-7 * ref["pressure"]), (name, key)
            elif isinstance(value, float) and np.isfinite(value):
                assert got[key] == pytest.approx(value, rel=1e-6), (name, key)
            else:
                assert got[key] == value or (np.isnan(got[key]) and np.isnan(value)), (name, key)


def test_universe_of_a_gsd_file_gives_the_dumps_msd_and_stress(frames, tmp_path):
    """MDAnalysis reads GSD itself (positions centred as HOOMD stores them, no velocities,
    HOOMD's tilt factor stored as an angle alpha = arccos(xy)): the Universe's positions are
    wrapped into shearjam's cell, periodic images of the same disks, and the tilt recovered,
    so D/rate and the virial are the dump's (with the tilt read as gamma, p was 1.5 % off)."""
    mda = pytest.importorskip("MDAnalysis")
    write_lammps_dump(tmp_path / "run.dump", frames)
    write_gsd(tmp_path / "run.gsd", frames)

    def msd_and_stress(source):
        accs = [TransverseMSD(rate=RATE, window=(0.05, 0.5), discard_strain=0.1),
                FlowCurve(rate=RATE, discard_strain=0.1)]
        accumulate(source, *accs, rate=RATE, timestep=1.0, radii=RADII, velocities="nonaffine")
        return accs[0].result().D_over_rate, accs[1].result().pressure
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        universe = mda.Universe(str(tmp_path / "run.gsd"))
        got = msd_and_stress(universe)
    want = msd_and_stress(str(tmp_path / "run.dump"))
    assert got == pytest.approx(want, rel=1e-6)


def test_gsd_box_is_a_tilt_factor_and_positions_are_centred(frames, tmp_path):
    path = tmp_path / "hand.gsd"
    lx, ly, tilt_factor = 10.0, 8.0, 0.25          # HOOMD: a2 = (xy Ly, Ly)
    snap = gsd_hoomd.Frame()
    snap.configuration.box = [lx, ly, 0.0, tilt_factor, 0.0, 0.0]
    snap.configuration.dimensions = 2
    snap.configuration.step = 500
    snap.particles.N = 2
    snap.particles.types = ["A", "B"]
    snap.particles.typeid = [0, 1]
    # the lower corner of HOOMD's centred cell, and its centre
    snap.particles.position = [[-(lx + tilt_factor * ly) / 2, -ly / 2, 0], [0, 0, 0]]
    snap.particles.image = [[1, -1, 0], [0, 2, 0]]
    snap.particles.diameter = [0.8, 1.2]
    with gsd_hoomd.open(str(path), "w") as f:
        f.append(snap)
    fr, = list(read_trajectory(str(path), timestep=0.01))
    assert fr.box == (lx, ly, tilt_factor * ly)
    np.testing.assert_allclose(fr.positions, [[0, 0], [(lx + 2.0) / 2, ly / 2]], atol=1e-6)
    np.testing.assert_array_equal(fr.image, [[1, -1], [0, 2]])
    np.testing.assert_allclose(fr.radii, [0.4, 0.6])
    assert fr.time == pytest.approx(5.0) and fr.strain == pytest.approx(0.25)
    assert fr.velocities is None                    # not stored: not made up
    # radii by type name override the diameters
    fr, = list(read_trajectory(str(path), radii={"A": 0.5, "B": 0.7}))
    np.testing.assert_allclose(fr.radii, [0.5, 0.7])


def test_gsd_follows_images_and_tilt_flips(frames, tmp_path):
    write_gsd(tmp_path / "run.gsd", frames)
    back = list(read_trajectory(str(tmp_path / "run.gsd"), timestep=1.0, rate=RATE,
                                velocities="nonaffine"))
    flips = sum(abs(a.box[2] - b.box[2]) > 4.0 for a, b in zip(frames, frames[1:]))
    assert flips >= 1                                # the walk crosses a tilt flip
    for orig, got in zip(frames, back):
        np.testing.assert_array_equal(got.image, orig.image)
        np.testing.assert_allclose(got.positions, orig.positions, atol=2e-6)
        assert got.box[2] == pytest.approx(orig.box[2], abs=1e-6)
        assert got.strain == pytest.approx(orig.strain, abs=1e-6)


def test_per_frame_stress_columns_from_gsd_log_and_dump(frames, tmp_path):
    path = tmp_path / "logged.gsd"
    with gsd_hoomd.open(str(path), "w") as f:
        for k, fr in enumerate(frames[:5]):
            snap = gsd_hoomd.Frame()
            snap.configuration.box = [fr.box[0], fr.box[1], 0, fr.box[2] / fr.box[1], 0, 0]
            snap.configuration.dimensions = 2
            snap.configuration.step = k
            snap.particles.N = N
            snap.particles.position = np.column_stack([fr.positions - 4.0, np.zeros(N)])
            # HOOMD's pressure tensor [xx, xy, xz, yy, yz, zz]
            snap.log["md/compute/ThermodynamicQuantities/pressure_tensor"] = np.array(
                [1.0 + k, -0.1 * k, 0, 3.0 + k, 0, 0])
            snap.log["pressure"] = np.array([2.0 + k])
            f.append(snap)
    spec = ("pressure=pressure,shear_stress=-md/compute/ThermodynamicQuantities/"
            "pressure_tensor[1]")
    got = list(read_trajectory(str(path), stress_columns=spec))
    assert [g.pressure for g in got] == [2.0, 3.0, 4.0, 5.0, 6.0]
    assert [g.shear_stress for g in got] == pytest.approx([0.0, 0.1, 0.2, 0.3, 0.4])
    with pytest.raises(InputError, match="no per-frame value 'Press'"):
        list(read_trajectory(str(path), stress_columns="pressure=Press,shear_stress=-Pxy"))


def test_radii_per_type_parse_and_refuse():
    assert parse_type_radii("1=0.4167,2=0.5833") == {1: 0.4167, 2: 0.5833}
    assert parse_type_radii({"A": 0.5}) == {"A": 0.5}
    for bad in ("1:0.4", "1=-0.4", "1=abc", ""):
        with pytest.raises(InputError):
            parse_type_radii(bad)
    assert parse_stress_columns("pressure=Press,shear_stress=-Pxy") == {
        "pressure": ("Press", 1.0), "shear_stress": ("Pxy", -1.0)}
    with pytest.raises(InputError, match="no column for shear_stress"):
        parse_stress_columns("pressure=Press")


def test_missing_type_radius_is_named(frames, tmp_path):
    write_lammps_dump(tmp_path / "run.dump", frames[:3])
    with pytest.raises(InputError, match="no radius for type 2"):
        list(read_trajectory(str(tmp_path / "run.dump"), radii={1: 0.3}))


def test_thermo_log_blocks_and_data_file_radii(tmp_path):
    log = tmp_path / "log.lammps"
    log.write_text(
        "LAMMPS (22 Jul 2025)\nPer MPI rank memory allocation (min/avg/max) = 3 | 3 | 3 Mbytes\n"
        "   Step          Press          Pxy\n         0   1.5   -0.25\n        10   1.6   -0.3\n"
        "Loop time of 0.1 on 1 procs for 10 steps with 4 atoms\n\n"
        "Per MPI rank memory allocation (min/avg/max) = 3 | 3 | 3 Mbytes\n"
        "   Step          Press          Pxy   c_x\n        10   1.7   -0.35  1\n"
        "WARNING: something (src/x.cpp:1)\n        20   1.8   -0.4  2\n"
        "Loop time of 0.1 on 1 procs for 10 steps with 4 atoms\n")
    table = read_thermo(log)
    assert list(table.index) == [0, 10, 20]
    assert list(table["Press"]) == [1.5, 1.7, 1.8]          # the later run's step 10
    data = tmp_path / "data.pair"
    data.write_text("title\n\n4 atoms\n2 atom types\n\nPair Coeffs # harmonic/cut\n\n"
                    "1 0.5 0.8334\n2 0.5 1.1666\n\nAtoms # atomic\n\n1 1 0 0 0\n")
    assert radii_from_data_file(data) == {"by_type": {1: 0.4167, 2: 0.5833}}
    data.write_text("title\n\n2 atoms\n\nAtoms # sphere\n\n1 1 0.8 1.0 0 0 0\n2 2 1.2 1.0 1 1 0\n")
    assert radii_from_data_file(data) == {"by_id": {1: 0.4, 2: 0.6}}
    data.write_text("title\n\n2 atoms\n\nAtoms # atomic\n\n1 1 0 0 0\n")
    with pytest.raises(InputError, match="no radii"):
        radii_from_data_file(data)


def test_stress_columns_from_ase_info(frames):
    import ase
    images = []
    for k, fr in enumerate(frames[:4]):
        lx, ly, xy = fr.box
        atoms = ase.Atoms("H" * N, positions=np.column_stack([fr.positions, np.zeros(N)]),
                          cell=[[lx, 0, 0], [xy, ly, 0], [0, 0, 1]], pbc=(True, True, False))
        atoms.info.update({"p_virial": 0.5 + k, "pxy": -0.1 * k, "label": "not a number"})
        images.append(atoms)
    got = list(read_trajectory(images, timestep=1.0, stress_columns="pressure=p_virial,"
                               "shear_stress=-pxy"))
    assert [g.pressure for g in got] == [0.5, 1.5, 2.5, 3.5]
    assert [g.shear_stress for g in got] == pytest.approx([0.0, 0.1, 0.2, 0.3])
