"""The LAMMPS deck writer, and LAMMPS running it against known dynamics.

The LAMMPS runs are checked against the exact Euler recursion of a two-disk
overlap and against a brute-force O(N^2) forward-Euler integrator of the model
written here from its equations (Lees-Edwards minimum image in the sheared
cell), so they need neither the simulator nor the analysis.  They are skipped
when the ``lmp`` executable is missing or does not start.
"""

import math
import os
import subprocess

import ase
import numpy as np
import pytest

from shearjam.errors import InputError
from shearjam.simulate import lammps_deck as ld
from shearjam.system import get_radii, set_radius_table

R_SMALL, R_LARGE = 0.5 / 1.2, 0.7 / 1.2


def _lmp_works():
    lmp = ld.find_lammps()
    if lmp is None:
        return False
    try:
        proc = subprocess.run([lmp, "-h"], env=ld._lammps_env(), capture_output=True, timeout=30)
    except (OSError, subprocess.SubprocessError):
        return False
    return proc.returncode == 0


HAVE_LMP = _lmp_works()
HAVE_MODULE = ld.lammps_module_works()
HAVE_LAMMPS = HAVE_LMP or HAVE_MODULE
needs_lammps = pytest.mark.skipif(not HAVE_LAMMPS,
                                  reason="LAMMPS (lmp or Python module) missing or not starting")


def disks(positions, radii_by_species, numbers, box):
    """Atoms in shearjam's convention from 2D positions and a (Lx, Ly, xy) box."""
    lx, ly, xy = box
    pos = np.zeros((len(numbers), 3))
    pos[:, :2] = positions
    atoms = ase.Atoms(numbers=numbers, positions=pos, cell=[[lx, 0, 0], [xy, ly, 0], [0, 0, 1]],
                      pbc=(True, True, False))
    set_radius_table(atoms, radii_by_species)
    return atoms


def random_disks(n, phi, seed, tilt_fraction=0.0, aspect=1.0):
    """Bidisperse disks at random positions (not relaxed) in an Lx x (aspect Lx) box,
    tilt xy = tilt_fraction Lx."""
    rng = np.random.default_rng(seed)
    L = math.sqrt(n / 2 * math.pi * (R_SMALL**2 + R_LARGE**2) / (phi * aspect))
    atoms = disks(rng.random((n, 2)) * [L, aspect * L], {1: R_SMALL, 2: R_LARGE},
                  [1] * (n // 2) + [2] * (n // 2), (L, aspect * L, tilt_fraction * L))
    atoms.wrap()
    atoms.info["shear_strain"] = tilt_fraction / aspect  # xy / Ly
    return atoms


def min_image(d, L, xy, Ly=None):
    """Lees-Edwards minimum image of 2D separations d in the cell a=(L,0), b=(xy,Ly)."""
    Ly = L if Ly is None else Ly
    d = np.array(d, dtype=float)
    iy = np.round(d[..., 1] / Ly)
    d[..., 0] -= iy * xy
    d[..., 1] -= iy * Ly
    d[..., 0] -= np.round(d[..., 0] / L) * L
    return d


def reference_forces(x, radii, L, xy, k=1.0, alpha=2.0, Ly=None):
    """Brute-force contact forces and virial tau_ab = (1/(Lx Ly)) sum_{i<j} f_ij,a r_ij,b."""
    Ly = L if Ly is None else Ly
    r_vec = min_image(x[:, None, :] - x[None, :, :], L, xy, Ly)
    r = np.sqrt((r_vec**2).sum(-1))
    np.fill_diagonal(r, np.inf)
    overlap = radii[:, None] + radii[None, :] - r
    touching = overlap > 0
    # f_ij = k delta^(alpha-1) r_ij / |r_ij|
    safe_overlap = np.where(touching, overlap, 0.0)
    safe_r = np.where(touching, r, 1.0)
    f_over_r = np.where(touching, k * safe_overlap ** (alpha - 1) / safe_r, 0.0)
    forces = (f_over_r[..., None] * r_vec).sum(axis=1)
    tau = 0.5 * np.einsum("ij,ija,ijb->ab", f_over_r, r_vec, r_vec) / (L * Ly)
    return forces, tau


def reference_run(atoms, rate, steps, *, dt=0.1, k=1.0, eta=1.0, alpha=2.0, affine_first_step=True):
    """Forward Euler x += dt (rate y e_x + F/eta) in a shearing cell, O(N^2).

    Returns positions, tilt, forces and virial of the final state (and sets
    ``reference_run.previous_forces``, the forces of the last step taken).  With
    ``affine_first_step=False`` the first step has rate 0 (what a LAMMPS run does).
    """
    radii = get_radii(atoms)
    L, Ly, xy = atoms.cell[0, 0], atoms.cell[1, 1], atoms.cell[1, 0]
    x = atoms.get_positions()[:, :2].copy()
    for step in range(steps):
        f, _ = reference_forces(x, radii, L, xy, k, alpha, Ly)
        reference_run.previous_forces = f
        r = rate if (step > 0 or affine_first_step) else 0.0
        x[:, 0] += dt * r * x[:, 1]
        x += dt * f / eta
        xy += r * dt * Ly
        iy = np.floor(x[:, 1] / Ly)
        x[:, 0] -= iy * xy
        x[:, 1] -= iy * Ly
    f, tau = reference_forces(x, radii, L, xy, k, alpha, Ly)
    return x, xy, f, tau


def dump_frames(path):
    """All frames of a custom dump as (step, tilt xy, {column: array}), rows by id."""
    frames = []
    for block in open(path).read().split("ITEM: TIMESTEP")[1:]:
        head, body = block.split("ITEM: ATOMS")
        step = int(head.split()[0])
        xy = float(head.split("ITEM: BOX BOUNDS")[1].splitlines()[1].split()[2])
        lines = body.strip().splitlines()
        table = np.array([ln.split() for ln in lines[1:]], dtype=float)
        table = table[np.argsort(table[:, 0])]
        frames.append((step, xy, {c: table[:, i] for i, c in enumerate(lines[0].split())}))
    return frames


def read_last_dump_frame(path):
    """Last frame of a custom dump as (timestep, {column: array}), rows by id."""
    step, _, cols = dump_frames(path)[-1]
    return step, cols


def lammps_state(deck, rate, dt, velocities=False):
    """The LAMMPS state at its last force evaluation: dumped x with the end-of-step
    affine remap undone, forces and the stress row of that step (and the dumped
    velocities if asked)."""
    step, cols = read_last_dump_frame(deck.dump)
    order = np.argsort(cols["id"])
    x = np.column_stack([cols["x"], cols["y"]])[order]
    f = np.column_stack([cols["fx"], cols["fy"]])[order]
    v = np.column_stack([cols["vx"], cols["vy"]])[order]
    # fix deform remap x at the end of the step: x += rate dt (y - ylo), ylo = 0
    x[:, 0] -= rate * dt * x[:, 1]
    stress = ld.read_stress_series(deck.stress)
    row = stress[stress["step"] == step].iloc[0]
    return (x, f, row, v) if velocities else (x, f, row)


# --------------------------------------------------------------- writer alone


def test_data_file_round_trips_positions_box_and_types(tmp_path):
    atoms = random_disks(16, 0.8, seed=3, tilt_fraction=-0.3)
    deck = ld.write_lammps_deck(atoms, tmp_path, rate=1e-3, steps=10, dump_every=5)
    text = open(deck.data).read().splitlines()
    L = float(atoms.cell[0, 0])
    assert f"0.0 {L!r} xlo xhi" in text and f"0.0 {L!r} ylo yhi" in text
    assert f"{float(atoms.cell[1, 0])!r} 0.0 0.0 xy xz yz" in text
    rows = np.array([ln.split() for ln in text[text.index("Atoms # sphere") + 2:]], dtype=float)
    assert rows.shape == (16, 10)
    np.testing.assert_array_equal(rows[:, 0], np.arange(1, 17))
    np.testing.assert_array_equal(rows[:, 1], atoms.numbers)          # 1 small, 2 large
    np.testing.assert_array_equal(rows[:, 2], 2 * get_radii(atoms))   # diameters
    np.testing.assert_array_equal(rows[:, 4:6], atoms.positions[:, :2])  # bit-exact
    assert not [p for p in os.listdir(tmp_path) if p.endswith(".tmp")]


def test_input_sets_every_pair_cutoff_explicitly(tmp_path):
    atoms = random_disks(8, 0.8, seed=1)
    deck = ld.write_lammps_deck(atoms, tmp_path, rate=2e-4, dt=0.05, k=3.0, eta=2.5, steps=7,
                                dump_every=7)
    lines = open(deck.input).read().splitlines()
    coeffs = {tuple(ln.split()[1:3]): ln.split()[3:] for ln in lines if ln.startswith("pair_coeff")}
    assert coeffs == {
        ("1", "1"): ["1.5", repr(2 * R_SMALL)],
        ("1", "2"): ["1.5", repr(R_SMALL + R_LARGE)],
        ("2", "2"): ["1.5", repr(2 * R_LARGE)],
    }
    text = "\n".join(lines)
    assert "pair_style      harmonic/cut" in text
    assert "rng none gamma_t 2.5" in text
    assert "xy erate 0.0002 remap x flip yes" in text
    assert "timestep        0.05" in text
    assert "dimension       2" in text


def test_other_exponents_use_lepton_and_rate_zero_has_no_deform(tmp_path):
    atoms = random_disks(8, 0.8, seed=1)
    deck = ld.export_scene_deck(atoms, tmp_path, rate=0.0, dt=0.1, k=1.0, eta=1.0, steps=5,
                                dump_every=0, alpha=2.5)
    text = open(deck.input).read()
    assert "pair_style      lepton" in text
    assert f'"0.4*({2 * R_LARGE!r}-r)^2.5"' in text
    assert "deform" not in text
    assert "dump " not in text and deck.dump is None


@pytest.mark.parametrize("kwargs, match", [
    (dict(rate=1e-3, steps=10, dt=0.0), "dt"),
    (dict(rate=1e-3, steps=10, k=-1.0), "k"),
    (dict(rate=float("nan"), steps=10), "rate"),
    (dict(rate=1e-3, steps=10, alpha=1.5), "alpha"),
    (dict(rate=1e-3, steps=2.5), "steps"),
    (dict(rate=1e-3, steps=10, dump_every=-1), "dump_every"),
    (dict(rate=1e-3, steps=10, dump_name="../x"), "dump_name"),
])
def test_bad_parameters_are_rejected(tmp_path, kwargs, match):
    with pytest.raises(InputError, match=match):
        ld.write_lammps_deck(random_disks(4, 0.5, seed=0), tmp_path / "d", **kwargs)
    assert not (tmp_path / "d" / ld.INPUT_NAME).exists()


def test_bad_cells_are_rejected(tmp_path):
    atoms = random_disks(4, 0.5, seed=0)
    atoms.set_cell([[5, 1, 0], [0, 5, 0], [0, 0, 1]])
    with pytest.raises(InputError, match="cell"):
        ld.write_lammps_deck(atoms, tmp_path, rate=0.0, steps=1)


def test_polydisperse_systems_use_per_atom_radii(tmp_path):
    atoms = random_disks(40, 0.5, seed=0)
    atoms.set_array("radius", np.linspace(0.4, 0.6, 40))
    deck = ld.write_lammps_deck(atoms, tmp_path, rate=0.0, steps=1)
    text = open(deck.input).read()
    assert "pair_style      lepton/sphere 1.2" in text
    assert 'pair_coeff      * * "0.5*max(0,radi+radj-r)^2.0"' in text
    data = open(deck.data).read().splitlines()
    assert "1 atom types" in data
    rows = np.array([ln.split() for ln in data[data.index("Atoms # sphere") + 2:]], dtype=float)
    np.testing.assert_array_equal(rows[:, 2], 2 * np.linspace(0.4, 0.6, 40))


# -------------------------------------------------------------- LAMMPS runs


@needs_lammps
def test_two_disk_relaxation_follows_exact_euler_recursion(tmp_path):
    # Two unlike disks on a horizontal line: the affine flow moves both by the
    # same amount, and each moves dt k delta/eta apart, so the overlap obeys
    # delta_{n+1} = delta_n (1 - 2 k dt / eta) while delta > 0.
    k, eta, dt, delta0, steps = 2.0, 3.0, 0.2, 0.3, 12
    L = 6.0
    sep = R_SMALL + R_LARGE - delta0
    atoms = disks([[1.0, 2.5], [1.0 + sep, 2.5]], {1: R_SMALL, 2: R_LARGE}, [1, 2], (L, L, 0.0))
    deck = ld.write_lammps_deck(atoms, tmp_path, rate=0.05, dt=dt, k=k, eta=eta, steps=steps,
                                dump_every=steps)
    ld.run_lammps(deck, timeout=60)
    _, cols = read_last_dump_frame(deck.dump)
    overlap = R_SMALL + R_LARGE - abs(cols["x"][1] - cols["x"][0])
    expected = delta0 * (1 - 2 * k * dt / eta) ** steps
    assert overlap == pytest.approx(expected, rel=1e-12, abs=1e-15)
    assert np.abs(cols["y"] - 2.5).max() < 1e-15
    # the force on the small disk at the last step is -k delta (pointing to -x)
    assert cols["fx"][0] == pytest.approx(-k * expected, rel=1e-12)


@needs_lammps
@pytest.mark.parametrize("rate, tilt_fraction, aspect", [
    (0.1, 0.45, 1.0), (-0.05, -0.4, 1.0), (0.0, 0.2, 1.0), (0.08, 0.3, 1.6)])
def test_lammps_matches_brute_force_euler_across_box_flips(tmp_path, rate, tilt_fraction, aspect):
    # rate 0.1 over 100 steps from tilt 0.45 L flips the box twice over
    steps, dt = 100, 0.1
    atoms = random_disks(64, 0.85, seed=7, tilt_fraction=tilt_fraction, aspect=aspect)
    eta = 1.5
    deck = ld.write_lammps_deck(atoms, tmp_path, rate=rate, dt=dt, eta=eta, steps=steps,
                                dump_every=steps)
    ld.run_lammps(deck, timeout=60)
    x_ref, xy_ref, f_ref, tau = reference_run(atoms, rate, steps, dt=dt, eta=eta,
                                              affine_first_step=False)
    x, f, row, v = lammps_state(deck, rate, dt, velocities=True)
    L, Ly = atoms.cell[0, 0], atoms.cell[1, 1]
    assert np.abs(min_image(x - x_ref, L, xy_ref, Ly)).max() < 1e-9
    assert np.abs(f - f_ref).max() < 1e-10
    # dumped velocities: non-affine, F/eta of the step before the dump
    assert np.abs(v - reference_run.previous_forces / eta).max() < 1e-10
    assert np.abs(v - f_ref / eta).max() > 1e-8
    assert np.abs(f_ref).max() > 1e-3  # a real, jammed-ish configuration
    p, sigma = (tau[0, 0] + tau[1, 1]) / 2, -tau[0, 1]
    assert row["pressure"] == pytest.approx(p, abs=1e-10)
    assert row["shear_stress"] == pytest.approx(sigma, abs=1e-10)
    assert row["tau_xy"] == pytest.approx(tau[0, 1], abs=1e-10)
    assert row["strain"] == pytest.approx(tilt_fraction / aspect + rate * dt * steps, abs=1e-12)
    if rate > 0:
        assert sigma > 0 and p > 0  # paper signs: positive for repulsion and positive rate


@needs_lammps
def test_first_step_of_a_run_has_no_affine_part(tmp_path):
    # Pin the offset: with the affine part in the first step the reference
    # differs from LAMMPS by far more than the tolerance.
    steps, dt, rate = 20, 0.1, 0.1
    atoms = random_disks(32, 0.85, seed=2)
    deck = ld.write_lammps_deck(atoms, tmp_path, rate=rate, dt=dt, steps=steps, dump_every=steps)
    ld.run_lammps(deck, timeout=60)
    x, _, _ = lammps_state(deck, rate, dt)
    L = atoms.cell[0, 0]
    x_off, xy_off, _, _ = reference_run(atoms, rate, steps, dt=dt, affine_first_step=False)
    x_on, xy_on, _, _ = reference_run(atoms, rate, steps, dt=dt, affine_first_step=True)
    assert np.abs(min_image(x - x_off, L, xy_off)).max() < 1e-11
    assert np.abs(min_image(x - x_on, L, xy_on)).max() > 1e-4


@needs_lammps
def test_hertzian_deck_with_lepton_matches_brute_force(tmp_path):
    steps, dt, rate = 50, 0.1, 0.02
    atoms = random_disks(48, 0.85, seed=5, tilt_fraction=0.1)
    deck = ld.write_lammps_deck(atoms, tmp_path, rate=rate, dt=dt, alpha=2.5, steps=steps,
                                dump_every=steps)
    ld.run_lammps(deck, timeout=60)
    x_ref, xy_ref, f_ref, tau = reference_run(atoms, rate, steps, dt=dt, alpha=2.5,
                                              affine_first_step=False)
    x, f, row = lammps_state(deck, rate, dt)
    assert np.abs(min_image(x - x_ref, atoms.cell[0, 0], xy_ref)).max() < 1e-9
    assert np.abs(f - f_ref).max() < 1e-10
    assert row["shear_stress"] == pytest.approx(-tau[0, 1], abs=1e-10)


@pytest.mark.skipif(not HAVE_LMP or ld.find_mpirun() is None, reason="lmp or mpirun missing")
def test_two_mpi_ranks_give_the_same_trajectory(tmp_path):
    steps, dt, rate = 60, 0.1, 0.1
    atoms = random_disks(128, 0.85, seed=11, tilt_fraction=0.3)
    decks = [ld.write_lammps_deck(atoms, tmp_path / str(n), rate=rate, dt=dt, steps=steps,
                                  dump_every=steps) for n in (1, 2)]
    runs = [ld.run_lammps(deck, nprocs=n, timeout=120) for n, deck in zip((1, 2), decks)]
    assert [r.nprocs for r in runs] == [1, 2]
    (x1, f1, r1), (x2, f2, r2) = (lammps_state(d, rate, dt) for d in decks)
    L = atoms.cell[0, 0]
    xy = (0.3 + rate * dt * (steps - 1)) * L
    assert np.abs(min_image(x1 - x2, L, xy)).max() < 1e-9
    assert np.abs(f1 - f2).max() < 1e-10
    assert r1["shear_stress"] == pytest.approx(r2["shear_stress"], abs=1e-12)


@needs_lammps
def test_run_lammps_reports_failures_clearly(tmp_path):
    atoms = random_disks(8, 0.8, seed=1)
    deck = ld.write_lammps_deck(atoms, tmp_path, rate=0.0, steps=1)
    with open(deck.input, "a") as fh:
        fh.write("no_such_command 1\n")
    with pytest.raises(ld.ShearjamError, match="LAMMPS failed"):
        ld.run_lammps(deck, timeout=60)


@pytest.mark.skipif(not (HAVE_LMP and HAVE_MODULE), reason="needs both lmp and the Python module")
def test_python_module_backend_runs_the_same_deck(tmp_path):
    steps, dt, rate = 30, 0.1, 0.05
    atoms = random_disks(48, 0.85, seed=4, tilt_fraction=0.2)
    decks = [ld.write_lammps_deck(atoms, tmp_path / b, rate=rate, dt=dt, steps=steps,
                                  dump_every=steps) for b in ("lmp", "python")]
    runs = [ld.run_lammps(d, backend=b, timeout=60) for d, b in zip(decks, ("lmp", "python"))]
    assert [r.backend for r in runs] == ["lmp", "python"]
    (x1, f1, r1), (x2, f2, r2) = (lammps_state(d, rate, dt) for d in decks)
    assert np.abs(x1 - x2).max() < 1e-12 and np.abs(f1 - f2).max() < 1e-12
    assert r1["pressure"] == pytest.approx(r2["pressure"], abs=1e-14)


@needs_lammps
def test_relaxation_run_before_the_sheared_run(tmp_path):
    # relax_steps at rate 0, then a run whose first step is again non-affine:
    # relax + 1 steps at rate 0, then steps - 1 sheared steps; output from step 0
    relax, steps, dt, rate = 30, 40, 0.1, 0.05
    atoms = random_disks(48, 0.85, seed=9, tilt_fraction=0.1)
    deck = ld.write_lammps_deck(atoms, tmp_path, rate=rate, dt=dt, steps=steps, dump_every=steps,
                                thermo_every=10, relax_steps=relax)
    ld.run_lammps(deck, timeout=60)
    relaxed = atoms.copy()
    x_relaxed, _, _, _ = reference_run(atoms, 0.0, relax, dt=dt)
    relaxed.positions[:, :2] = x_relaxed
    x_ref, xy_ref, f_ref, tau = reference_run(relaxed, rate, steps, dt=dt, affine_first_step=False)
    x, f, row = lammps_state(deck, rate, dt)
    assert np.abs(min_image(x - x_ref, atoms.cell[0, 0], xy_ref)).max() < 1e-9
    assert np.abs(f - f_ref).max() < 1e-10
    stress = ld.read_stress_series(deck.stress)
    assert stress["step"].tolist() == [0, 10, 20, 30, 40]
    assert stress["strain"].tolist() == pytest.approx([0.1 + rate * dt * s for s in (0, 10, 20, 30, 40)],
                                                      abs=1e-12)
    assert row["shear_stress"] == pytest.approx(-tau[0, 1], abs=1e-10)


@needs_lammps
@pytest.mark.parametrize("alpha", [2.0, 2.5])
def test_polydisperse_deck_matches_brute_force(tmp_path, alpha):
    steps, dt, rate = 50, 0.1, 0.05
    atoms = random_disks(64, 0.85, seed=3, tilt_fraction=0.2)
    atoms.set_array("radius", np.random.default_rng(0).uniform(0.4, 0.6, 64))
    deck = ld.write_lammps_deck(atoms, tmp_path, rate=rate, dt=dt, alpha=alpha, steps=steps,
                                dump_every=steps)
    assert "lepton/sphere" in open(deck.input).read()
    ld.run_lammps(deck, timeout=60)
    x_ref, xy_ref, f_ref, tau = reference_run(atoms, rate, steps, dt=dt, alpha=alpha,
                                              affine_first_step=False)
    x, f, row = lammps_state(deck, rate, dt)
    assert np.abs(min_image(x - x_ref, atoms.cell[0, 0], xy_ref)).max() < 1e-9
    assert np.abs(f - f_ref).max() < 1e-10
    assert row["shear_stress"] == pytest.approx(-tau[0, 1], abs=1e-10)
