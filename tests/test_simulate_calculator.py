"""SoftDisks: forces and stress against analytic cases, brute force and finite differences."""

import numpy as np
import pytest
from ase.calculators.fd import calculate_numerical_forces

from shearjam import InputError, SoftDisks, random_packing
from shearjam.system import get_box, get_radii, set_radius_table


def brute_force_contacts(positions, radii, L, xy, k=1.0, alpha=2.0, images=3):
    """Reference energy, forces (N, 2), virial (txx, tyy, txy)/area, contact count.

    Sums over every pair i, j and every image na a + nb b with |na|, |nb| <=
    images, using the cell as given (no tilt reduction, no cell list), each
    unordered pair of images once.
    """
    pos = np.asarray(positions, dtype=float)[:, :2]
    n = len(pos)
    forces = np.zeros((n, 2))
    energy, tau, contacts = 0.0, np.zeros((2, 2)), 0
    for na in range(-images, images + 1):
        for nb in range(-images, images + 1):
            shift = np.array([na * L + nb * xy, nb * L])
            d = pos[:, None, :] - pos[None, :, :] + shift       # r_i - (r_j - shift)
            r = np.sqrt(np.sum(d * d, axis=2))
            delta = radii[:, None] + radii[None, :] - r
            if na == 0 and nb == 0:
                np.fill_diagonal(delta, -1.0)
            on = delta > 0
            fmag = np.where(on, k * np.clip(delta, 0, None) ** (alpha - 1), 0.0)
            with np.errstate(invalid="ignore", divide="ignore"):
                f = np.where(on[..., None], fmag[..., None] * d / r[..., None], 0.0)
            forces += f.sum(axis=1)
            # every ordered (i, j, image) counts half an unordered pair
            energy += 0.5 * np.sum(np.where(on, k / alpha * np.clip(delta, 0, None) ** alpha, 0.0))
            tau += 0.5 * np.einsum("ija,ijb->ab", f, d)
            contacts += int(on.sum())
    return energy, forces, tau / L ** 2, contacts // 2


def sheared(atoms, gamma):
    """Copy of atoms under an affine simple shear x += gamma y of cell and positions."""
    out = atoms.copy()
    cell = out.cell.array.copy()
    cell[1, 0] += gamma * cell[1, 1]
    out.set_cell(cell, scale_atoms=True)
    out.calc = SoftDisks(**atoms.calc.parameters)
    return out


def scaled(atoms, ex, ey):
    """Copy of atoms with x stretched by (1 + ex) and y by (1 + ey), affinely."""
    out = atoms.copy()
    cell = out.cell.array.copy()
    cell[:, 0] *= 1 + ex
    cell[:, 1] *= 1 + ey
    out.set_cell(cell, scale_atoms=True)
    out.calc = SoftDisks(**atoms.calc.parameters)
    return out


def tilted_packing(n, phi, seed, tilt=0.0):
    """random_packing in a cell of tilt xy = tilt * L (positions wrapped, strain = tilt)."""
    atoms = random_packing(n, phi, seed=seed)
    if tilt:
        cell = atoms.cell.array.copy()
        cell[1, 0] = tilt * cell[0, 0]
        atoms.set_cell(cell, scale_atoms=False)
        atoms.wrap()
        atoms.info["shear_strain"] = tilt
    return atoms


def dense(n=40, phi=0.92, seed=2, alpha=2.0, tilt=0.0):
    atoms = tilted_packing(n, phi, seed, tilt)
    atoms.calc = SoftDisks(alpha=alpha)
    return atoms


def test_two_disks_analytic():
    atoms = random_packing(2, 0.3, seed=0)
    r_small, r_large = get_radii(atoms)
    L = atoms.cell[0, 0]
    gap = r_small + r_large - 0.1                       # overlap 0.1 along (3, 4)/5
    atoms.positions = [[1.0, 1.0, 0.0], [1.0 + 0.6 * gap, 1.0 + 0.8 * gap, 0.0]]
    atoms.calc = SoftDisks(k=2.0)
    assert atoms.get_potential_energy() == pytest.approx(0.5 * 2.0 * 0.1 ** 2, rel=1e-12)
    f = atoms.get_forces()
    np.testing.assert_allclose(f[1, :2], 2.0 * 0.1 * np.array([0.6, 0.8]), rtol=1e-12)
    np.testing.assert_allclose(f[0], -f[1], rtol=0, atol=1e-15)
    # virial of the one contact: tau_ab = f_a d_b / L^2, d = r_0 - r_1, f on 0 from 1
    d = -gap * np.array([0.6, 0.8])
    fij = -2.0 * 0.1 * np.array([0.6, 0.8])
    tau = np.outer(fij, d) / L ** 2
    s = atoms.get_stress()
    np.testing.assert_allclose([s[0], s[1], s[5]], [-tau[0, 0], -tau[1, 1], -tau[0, 1]], rtol=1e-12)
    assert atoms.calc.get_pressure(atoms) == pytest.approx(0.5 * (tau[0, 0] + tau[1, 1]), rel=1e-12)
    np.testing.assert_array_equal(atoms.calc.get_contact_numbers(atoms), [1, 1])
    np.testing.assert_array_equal(atoms.calc.get_contacts(atoms), [[0, 1]])


def test_hertzian_two_disks():
    atoms = random_packing(2, 0.3, seed=0)
    r = get_radii(atoms)
    atoms.positions = [[1.0, 1.0, 0.0], [1.0 + r.sum() - 0.04, 1.0, 0.0]]
    atoms.calc = SoftDisks(k=1.0, alpha=2.5)
    assert atoms.get_potential_energy() == pytest.approx(0.04 ** 2.5 / 2.5, rel=1e-12)
    assert atoms.get_forces()[1, 0] == pytest.approx(0.04 ** 1.5, rel=1e-12)


@pytest.mark.parametrize("alpha, tilt", [(2.0, 0.0), (2.0, 0.37), (2.5, -0.45)])
def test_matches_brute_force_over_images(alpha, tilt):
    atoms = dense(alpha=alpha, tilt=tilt)
    L, _, xy = get_box(atoms)
    e, f, tau, m = brute_force_contacts(atoms.positions, get_radii(atoms), L, xy, alpha=alpha)
    assert m > 20
    assert atoms.get_potential_energy() == pytest.approx(e, rel=1e-12)
    np.testing.assert_allclose(atoms.get_forces()[:, :2], f, rtol=0, atol=1e-13)
    s = atoms.get_stress()
    np.testing.assert_allclose([s[0], s[1], s[5]], [-tau[0, 0], -tau[1, 1], -tau[0, 1]],
                               rtol=0, atol=1e-14)
    assert len(atoms.calc.get_contacts(atoms)) == m
    assert atoms.calc.get_contact_numbers(atoms).sum() == 2 * m


@pytest.mark.parametrize("n", [2, 4, 16])
def test_tiny_boxes_count_every_image(n):
    # L below the cell-list size; a pair may touch through several images
    atoms = random_packing(n, 0.95, seed=n)
    radii = get_radii(atoms) * 1.3                       # polydisperse override, very dense
    atoms.set_array("radius", radii)
    cell = atoms.cell.array.copy()
    cell[1, 0] = 0.3 * cell[0, 0]
    atoms.set_cell(cell, scale_atoms=False)
    atoms.calc = SoftDisks()
    L, _, xy = get_box(atoms)
    e, f, tau, m = brute_force_contacts(atoms.positions, radii, L, xy, images=4)
    assert m >= n
    assert atoms.get_potential_energy() == pytest.approx(e, rel=1e-12)
    np.testing.assert_allclose(atoms.get_forces()[:, :2], f, rtol=0, atol=1e-13)
    s = atoms.get_stress()
    np.testing.assert_allclose([s[0], s[1], s[5]], [-tau[0, 0], -tau[1, 1], -tau[0, 1]],
                               rtol=0, atol=1e-13)


def test_total_force_is_zero():
    atoms = dense(n=400, phi=0.9, tilt=0.2)
    f = atoms.get_forces()
    assert np.abs(f).max() > 0.1
    assert np.abs(f.sum(axis=0)).max() < 1e-12


def test_forces_are_minus_energy_gradient():
    atoms = dense(n=24, phi=0.9, alpha=2.5, tilt=0.1)
    numerical = calculate_numerical_forces(atoms, eps=1e-6)
    np.testing.assert_allclose(atoms.get_forces()[:, :2], numerical[:, :2], rtol=0, atol=1e-8)


@pytest.mark.parametrize("alpha", [2.0, 2.5])
def test_stress_is_energy_derivative_under_affine_strain(alpha):
    atoms = dense(n=60, phi=0.9, alpha=alpha, tilt=0.2)
    area = atoms.cell[0, 0] * atoms.cell[1, 1]
    s = atoms.get_stress()
    h = 1e-6

    def de(make):
        return (make(h).get_potential_energy() - make(-h).get_potential_energy()) / (2 * h * area)

    # simple shear x += gamma y: dE/dgamma / A = s_xy = sigma
    assert de(lambda g: sheared(atoms, g)) == pytest.approx(s[5], rel=1e-6, abs=1e-12)
    assert atoms.calc.get_shear_stress(atoms) == s[5]
    assert de(lambda e: scaled(atoms, e, 0.0)) == pytest.approx(s[0], rel=1e-6)
    assert de(lambda e: scaled(atoms, 0.0, e)) == pytest.approx(s[1], rel=1e-6)
    # isotropic compression: dE/d(eps) / A = s_xx + s_yy = -2 p
    assert de(lambda e: scaled(atoms, e, e)) == pytest.approx(-2 * atoms.calc.get_pressure(atoms),
                                                              rel=1e-6)
    assert atoms.calc.get_pressure(atoms) > 0


def test_sign_of_shear_stress_pinned():
    # one contact along the compression axis of positive shear, (1, -1)/sqrt 2:
    # shearing further (gamma > 0) compresses it, so sigma = dE/dgamma / A > 0
    atoms = random_packing(2, 0.2, seed=0)
    gap = get_radii(atoms).sum() - 0.05
    atoms.positions = [[5.0, 5.0, 0.0], [5.0 + gap / np.sqrt(2), 5.0 - gap / np.sqrt(2), 0.0]]
    atoms.calc = SoftDisks()
    assert atoms.calc.get_shear_stress(atoms) > 0
    assert atoms.calc.get_pressure(atoms) > 0
    assert sheared(atoms, 1e-3).get_potential_energy() > atoms.get_potential_energy()


def test_lattice_equivalent_cells_give_same_results():
    atoms = dense(n=60, tilt=0.3)
    other = atoms.copy()
    cell = other.cell.array.copy()
    cell[1, 0] -= cell[0, 0]                           # b -> b - a, same lattice
    other.set_cell(cell, scale_atoms=False)
    other.positions[:7] += cell[1] * 2 - cell[0]       # some disks by lattice vectors
    other.calc = SoftDisks()
    assert other.get_potential_energy() == pytest.approx(atoms.get_potential_energy(), rel=1e-12)
    np.testing.assert_allclose(other.get_forces(), atoms.get_forces(), rtol=0, atol=1e-12)
    np.testing.assert_allclose(other.get_stress(), atoms.get_stress(), rtol=0, atol=1e-13)


def test_radius_change_invalidates_cache():
    atoms = dense(n=40)
    e0 = atoms.get_potential_energy()
    atoms.set_array("radius", get_radii(atoms) * 1.05)
    e1 = atoms.get_potential_energy()
    assert e1 > e0
    atoms.set_array("radius", None)
    assert atoms.get_potential_energy() == pytest.approx(e0, rel=1e-15)
    r = get_radii(atoms)
    set_radius_table(atoms, {1: float(r.min()) * 0.9, 2: float(r.max())})
    assert atoms.get_potential_energy() < e0


def test_bad_parameters():
    with pytest.raises(InputError, match="alpha"):
        SoftDisks(alpha=1.5)
    with pytest.raises(InputError, match="stiffness"):
        SoftDisks(k=-1)
    atoms = random_packing(4, 0.5, seed=0)
    del atoms.info["radius_table"]
    atoms.calc = SoftDisks()
    with pytest.raises(InputError, match="radii"):
        atoms.get_forces()
