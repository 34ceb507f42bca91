"""OverdampedShear: Euler recursion, Lees-Edwards boundaries, remaps, Verlet list, paths, contract."""

import pickle

import ase.io
import numpy as np
import pytest
from ase.calculators.calculator import Calculator, all_changes

from shearjam import Frame, OverdampedShear, SoftDisks, random_packing
from shearjam.simulate import pairs
from shearjam.simulate.pairs import auto_skin
from shearjam.system import get_box, get_radii
from test_simulate_calculator import brute_force_contacts, tilted_packing


class BruteDisks(Calculator):
    """Test calculator: harmonic disks summed over explicit images of the cell as given."""

    implemented_properties = ["energy", "forces", "stress"]

    def calculate(self, atoms=None, properties=("energy",), system_changes=all_changes):
        super().calculate(atoms, properties, system_changes)
        L, _, xy = get_box(self.atoms)
        e, f, tau, _ = brute_force_contacts(self.atoms.positions, get_radii(self.atoms), L, xy,
                                            images=3)
        forces = np.zeros((len(self.atoms), 3))
        forces[:, :2] = f
        self.results = {"energy": e, "forces": forces,
                        "stress": np.array([-tau[0, 0], -tau[1, 1], 0, 0, 0, -tau[0, 1]])}


def lattice_difference(a, b, L, xy):
    """a - b reduced modulo the lattice a = (L, 0), b = (xy, L)."""
    d = np.asarray(a, dtype=float)[:, :2] - np.asarray(b, dtype=float)[:, :2]
    ny = np.round(d[:, 1] / L)
    d[:, 0] -= ny * xy
    d[:, 1] -= ny * L
    d[:, 0] -= np.round(d[:, 0] / L) * L
    return d


def relaxed(n, phi, seed, steps=300, tilt=0.0):
    atoms = tilted_packing(n, phi, seed, tilt)
    atoms.calc = SoftDisks()
    OverdampedShear(atoms, 0.0).run(steps)
    return atoms


def fresh(atoms, calc=None):
    out = atoms.copy()
    out.calc = calc if calc is not None else SoftDisks(**atoms.calc.parameters)
    return out


@pytest.mark.parametrize("fast", [True, False])
@pytest.mark.parametrize("rate", [0.0, 0.05])
def test_two_disks_follow_euler_recursion_of_overlap(fast, rate):
    # disks at equal y: the shear flow leaves their separation alone
    atoms = random_packing(2, 0.1, seed=0)
    sr = get_radii(atoms).sum()
    delta0 = 0.3
    atoms.positions = [[3.0, 2.0, 0.0], [3.0 + sr - delta0, 2.0, 0.0]]
    k, dt, eta = 1.5, 0.1, 2.0
    atoms.calc = SoftDisks(k=k)
    dyn = OverdampedShear(atoms, rate, dt=dt, eta=eta, fast=fast)
    overlaps = []
    dyn.attach(lambda: overlaps.append(
        sr - np.hypot(*lattice_difference(atoms.positions[1:], atoms.positions[:1],
                                          *get_box(atoms)[::2])[0])), interval=1)
    dyn.run(40)
    expected = [delta0]
    for _ in range(40):
        expected.append(expected[-1] * (1 - 2 * dt * k / eta))
    np.testing.assert_allclose(overlaps, expected, rtol=1e-12, atol=1e-15)
    # and each disk moved by half the overlap relaxed, as pure non-affine motion
    np.testing.assert_allclose(dyn.nonaffine_displacement[1], [0.5 * (delta0 - expected[-1]), 0],
                               rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("fast", [True, False])
def test_crossing_top_boundary_reenters_shifted_by_tilt(fast):
    atoms = random_packing(2, 0.05, seed=0)
    L = atoms.cell[0, 0]
    cell = atoms.cell.array.copy()
    cell[1, 0] = 0.3 * L
    atoms.set_cell(cell, scale_atoms=False)
    sr = get_radii(atoms).sum()
    top = np.array([2.0, L - 0.01])
    atoms.positions = [[top[0], top[1], 0.0], [top[0], top[1] - (sr - 0.2), 0.0]]
    atoms.calc = SoftDisks()
    rate, dt = 0.01, 0.1
    dyn = OverdampedShear(atoms, rate, dt=dt, fast=fast)
    dyn.run(1)
    # Euler: the top disk is pushed up by dt k delta = 0.02 across y = L
    unwrapped = top + np.array([rate * dt * top[1], dt * 0.2])
    tilt = 0.3 * L + rate * dt * L
    assert atoms.cell[1, 0] == pytest.approx(tilt, rel=1e-14)
    expected = unwrapped - np.array([tilt, L])
    expected[0] %= L
    np.testing.assert_allclose(atoms.positions[0, :2], expected, rtol=0, atol=1e-13)
    assert 0 < atoms.positions[0, 1] < 0.02


def test_run_across_tilt_remaps_equals_run_that_never_remaps():
    atoms = relaxed(16, 0.9, seed=5, tilt=0.45)
    a, b = fresh(atoms), fresh(atoms, BruteDisks())
    fast = OverdampedShear(a, 0.1)                                   # remaps at gamma = 0.5
    plain = OverdampedShear(b, 0.1, tilt_remap=False, fast=False)     # tilt just grows
    for _ in range(4):
        fast.run(25)
        plain.run(25)
        L = a.cell[0, 0]
        assert abs(a.cell[1, 0]) <= L / 2
        assert b.cell[1, 0] == pytest.approx(a.cell[1, 0] + L, abs=1e-9) or \
            b.cell[1, 0] == pytest.approx(a.cell[1, 0], abs=1e-9)
        np.testing.assert_allclose(lattice_difference(a.positions, b.positions, L, a.cell[1, 0]),
                                   0.0, atol=1e-10)
        np.testing.assert_allclose(fast.nonaffine_displacement, plain.nonaffine_displacement,
                                   rtol=0, atol=1e-10)
        np.testing.assert_allclose(a.get_forces(), b.get_forces(), rtol=0, atol=1e-10)
    assert b.cell[1, 0] > 1.2 * L and fast.strain == pytest.approx(1.45)
    assert np.abs(a.get_forces()).max() > 1e-3


@pytest.mark.parametrize("skin", ["auto", auto_skin(1_000_000)])
def test_verlet_list_never_misses_a_contact(skin):
    # "auto" is 0.2 at this size; the second case is the skin "auto" picks for 1e6 disks
    atoms = relaxed(64, 0.9, seed=11, steps=100)
    dyn = OverdampedShear(atoms, 0.1, skin=skin)
    record = []
    dyn.attach(lambda: record.append((atoms.positions.copy(), get_box(atoms),
                                      dyn.nonaffine_displacement)), interval=1)
    dyn.run(200)
    assert dyn.n_rebuilds >= 5
    radii = get_radii(atoms)
    worst = 0.0
    for (pos, (L, _, xy), nad), (_, _, nad_next) in zip(record[:-1], record[1:]):
        used = (nad_next - nad) / dyn.dt * dyn.eta      # the forces the compiled step used
        _, f, _, _ = brute_force_contacts(pos, radii, L, xy, images=1)
        worst = max(worst, np.abs(used - f).max())
    assert worst < 1e-10


@pytest.mark.filterwarnings("ignore::shearjam.errors.AccuracyWarning")
@pytest.mark.parametrize("alpha", [2.0, 2.5])
def test_verlet_list_never_misses_a_contact_at_large_strain_steps(alpha):
    # strain 0.02 per step: the affine flow moves the top row by ~0.17 d0 per step (about
    # the skin) and changes pair separations by up to 0.05 d0, so the criterion (on the
    # non-affine displacement plus the strain bound) is tested where the affine part
    # dominates; 256 disks use the cell list, and the run crosses a tilt remap
    atoms = relaxed(256, 0.9, seed=5, steps=60)
    atoms.calc = SoftDisks(alpha=alpha)
    dyn = OverdampedShear(atoms, 0.2, check_stability=False)
    record = []
    dyn.attach(lambda: record.append((atoms.positions.copy(), get_box(atoms),
                                      dyn.nonaffine_displacement)), interval=1)
    dyn.run(30)
    L = get_box(atoms)[0]
    # L > 3 cut-offs at the largest tilt: the cell list is used throughout
    assert dyn.n_rebuilds >= 6 and dyn.strain > 0.55 and L > 3 * 2.53 * 1.5
    radii = get_radii(atoms)
    worst = scale = 0.0
    for (pos, (L, _, xy), nad), (_, _, nad_next) in zip(record[:-1], record[1:]):
        used = (nad_next - nad) / dyn.dt * dyn.eta      # the forces the compiled step used
        _, f, _, _ = brute_force_contacts(pos, radii, L, xy, alpha=alpha, images=1)
        worst = max(worst, np.abs(used - f).max())
        scale = max(scale, np.abs(f).max())
    assert worst < 1e-10 and scale > 0.05


def test_fast_path_equals_generic_path_over_1000_steps():
    atoms = relaxed(64, 0.86, seed=3)
    a, b = fresh(atoms), fresh(atoms)
    fast = OverdampedShear(a, 1e-2)
    generic = OverdampedShear(b, 1e-2, fast=False)
    assert fast.fast and not generic.fast
    fast.run(1000)
    generic.run(1000)
    L, _, xy = get_box(a)
    np.testing.assert_allclose(a.cell.array, b.cell.array, rtol=0, atol=1e-12)
    np.testing.assert_allclose(lattice_difference(a.positions, b.positions, L, xy), 0, atol=1e-10)
    np.testing.assert_allclose(fast.nonaffine_displacement, generic.nonaffine_displacement,
                               rtol=0, atol=1e-10)
    assert fast.strain == pytest.approx(generic.strain, abs=1e-13) and fast.nsteps == 1000
    assert np.abs(fast.nonaffine_displacement).max() > 0.05       # the disks did move


@pytest.mark.parametrize("n", [16, 256])
def test_state_dict_resume_is_bit_identical(n):
    atoms = relaxed(n, 0.88, seed=n, steps=50)
    a, b = fresh(atoms), fresh(atoms)
    straight = OverdampedShear(a, 3e-2)
    straight.run(2000)
    first = OverdampedShear(b, 3e-2)
    first.run(1000)
    state = pickle.loads(pickle.dumps(first.state_dict()))
    del first, b
    resumed = OverdampedShear.from_state_dict(state)
    resumed.run(1000)
    c = resumed.atoms
    assert resumed.nsteps == 2000 and resumed.time == straight.time
    assert np.array_equal(c.positions, a.positions)
    assert np.array_equal(c.cell.array, a.cell.array)
    assert np.array_equal(resumed.nonaffine_displacement, straight.nonaffine_displacement)
    assert resumed.strain == straight.strain == c.info["shear_strain"]
    assert np.array_equal(resumed.frame(["forces"]).forces, straight.frame(["forces"]).forces)


def test_auto_skin_is_chosen_by_size_and_kept_on_resume(monkeypatch):
    assert [auto_skin(n) for n in (64, 8192, 32768, 65536, 262144, 1_000_000)] == \
        [0.2, 0.2, 0.2, 0.3, 0.3, 0.4]
    atoms = relaxed(64, 0.88, seed=4, steps=50)
    a, b = fresh(atoms), fresh(atoms)
    assert OverdampedShear(fresh(atoms), 3e-2).skin == 0.2
    # a rule that gives 64 disks the large-N skin: the resumed run must keep that skin
    # (from the state), not re-run today's rule, to stay bit-identical
    monkeypatch.setattr(pairs, "AUTO_SKINS", ((16, 0.2),))
    straight = OverdampedShear(a, 3e-2)
    first = OverdampedShear(b, 3e-2)
    assert straight.skin == first.skin == 0.4
    straight.run(600)
    first.run(300)
    state = pickle.loads(pickle.dumps(first.state_dict()))
    monkeypatch.undo()
    resumed = OverdampedShear.from_state_dict(state)
    assert resumed.skin == 0.4 and state["skin"] == 0.4
    resumed.run(300)
    assert resumed.n_rebuilds == straight.n_rebuilds >= 3
    assert np.array_equal(resumed.atoms.positions, a.positions)
    assert np.array_equal(resumed.nonaffine_displacement, straight.nonaffine_displacement)


def test_generic_path_state_dict_resume():
    atoms = relaxed(16, 0.88, seed=1, steps=50)
    a, b = fresh(atoms, BruteDisks()), fresh(atoms, BruteDisks())
    straight = OverdampedShear(a, 3e-2)
    straight.run(40)
    first = OverdampedShear(b, 3e-2)
    first.run(20)
    resumed = OverdampedShear.from_state_dict(pickle.loads(pickle.dumps(first.state_dict())),
                                              calc=BruteDisks())
    resumed.run(20)
    assert np.array_equal(resumed.atoms.positions, a.positions)
    assert np.array_equal(resumed.nonaffine_displacement, straight.nonaffine_displacement)


class Recorder:
    requires = frozenset({"velocities", "pressure", "nonaffine_displacement", "ids"})

    def __init__(self):
        self.frames = []

    def update(self, frame):
        self.frames.append(frame)


def test_observe_feeds_requested_fields_only():
    atoms = relaxed(64, 0.88, seed=2, steps=50)
    dyn = OverdampedShear(atoms, 1e-2)
    rec = dyn.observe(Recorder(), interval=10)
    assert dyn.accumulators == [rec]
    dyn.run(25)
    assert [f.step for f in rec.frames] == [0, 10, 20]
    f = rec.frames[-1]
    assert isinstance(f, Frame)
    assert f.time == pytest.approx(2.0) and f.strain == pytest.approx(0.02)
    assert f.forces is None and f.contacts is None and f.radii is None and f.shear_stress is None
    np.testing.assert_array_equal(f.ids, np.arange(64))
    assert f.positions.shape == (64, 2) and f.velocities.shape == (64, 2)
    assert f.pressure > 0
    # the frame of the current state against the calculator
    now = dyn.frame(["velocities", "forces", "pressure", "shear_stress", "contacts", "radii"])
    np.testing.assert_allclose(now.forces, atoms.get_forces()[:, :2], rtol=0, atol=1e-14)
    np.testing.assert_allclose(now.velocities, now.forces / dyn.eta, rtol=0, atol=0)
    assert now.pressure == pytest.approx(atoms.calc.get_pressure(atoms), rel=1e-13)
    assert now.shear_stress == pytest.approx(atoms.calc.get_shear_stress(atoms), rel=1e-12)
    np.testing.assert_array_equal(now.contacts, atoms.calc.get_contacts(atoms))
    assert now.box == get_box(atoms) and now.step == 25
    with pytest.raises(ValueError, match="image"):
        dyn.frame(["image"])


def test_atoms_hold_current_state_and_trajectory(tmp_path):
    atoms = relaxed(64, 0.88, seed=4, steps=50)
    path = tmp_path / "run.traj"
    dyn = OverdampedShear(atoms, -0.2, trajectory=str(path), loginterval=50)
    dyn.run_strain(-6.0)                                  # 300 steps, 12 tilt remaps
    assert dyn.nsteps == 300 and dyn.strain == pytest.approx(-6.0)
    assert atoms.info["shear_strain"] == dyn.strain
    L, _, xy = get_box(atoms)
    assert -L / 2 <= xy < L / 2
    frac = atoms.get_scaled_positions(wrap=False)[:, :2]
    assert frac.min() >= 0 and frac.max() < 1
    frames = ase.io.read(path, ":")
    assert len(frames) == 7
    assert frames[-1].info["shear_strain"] == pytest.approx(-6.0)
    np.testing.assert_array_equal(frames[-1].positions, atoms.positions)
    np.testing.assert_array_equal(get_radii(frames[-1]), get_radii(atoms))


def test_changed_atoms_between_runs_are_picked_up():
    atoms = relaxed(64, 0.86, seed=6, steps=50)
    dyn = OverdampedShear(atoms, 0.0)
    dyn.run(10)
    p0 = dyn.frame(["pressure"]).pressure
    atoms.set_array("radius", get_radii(atoms) * 1.1)
    dyn.run(1)
    assert dyn.frame(["pressure"]).pressure > 2 * p0
    atoms.positions[3, 0] += 0.5
    before = atoms.positions.copy()
    dyn.run(1)
    assert np.abs(lattice_difference(atoms.positions, before, *get_box(atoms)[::2])).max() < 0.2


def test_threads_agree_with_one_thread():
    atoms = relaxed(256, 0.88, seed=8, steps=20)
    a, b = fresh(atoms), fresh(atoms)
    OverdampedShear(a, 1e-2).run(200)
    OverdampedShear(b, 1e-2, threads=2).run(200)
    np.testing.assert_allclose(lattice_difference(a.positions, b.positions, *get_box(a)[::2]), 0,
                               atol=1e-11)
