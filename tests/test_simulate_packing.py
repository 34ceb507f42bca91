"""random_packing: composition, box, conventions, round trips, bad input."""

import math

import ase.io
import numpy as np
import pytest

import shearjam
from shearjam import InputError, random_packing
from shearjam.simulate import bidisperse_radii
from shearjam.system import get_box, get_radii, get_shear_strain


def test_composition_box_and_conventions():
    atoms = random_packing(100, 0.84, seed=7)
    assert len(atoms) == 100
    assert sorted(np.bincount(atoms.numbers).tolist()) == [0, 50, 50]
    r = get_radii(atoms)
    r_small, r_large = bidisperse_radii(1.4)
    assert r_large / r_small == pytest.approx(1.4, rel=1e-15)
    assert r_small + r_large == pytest.approx(1.0, rel=1e-15)          # mean diameter d0 = 1
    assert set(r.tolist()) == {r_small, r_large}
    L, Ly, xy = get_box(atoms)
    assert (Ly, xy) == (L, 0.0)
    np.testing.assert_array_equal(atoms.cell.array, [[L, 0, 0], [0, L, 0], [0, 0, 1]])
    assert atoms.pbc.tolist() == [True, True, False]
    assert np.sum(math.pi * r ** 2) / L ** 2 == pytest.approx(0.84, rel=1e-13)
    np.testing.assert_array_equal(atoms.positions[:, 2], 0.0)
    frac = atoms.get_scaled_positions(wrap=False)[:, :2]
    assert frac.min() >= 0 and frac.max() < 1
    assert get_shear_strain(atoms) == 0.0 and "shear_strain" in atoms.info


def test_seed_reproducible_and_size_ratio():
    a = random_packing(20, 0.7, seed=3)
    b = random_packing(20, 0.7, seed=3)
    c = random_packing(20, 0.7, seed=4)
    np.testing.assert_array_equal(a.positions, b.positions)
    assert not np.array_equal(a.positions, c.positions)
    r = get_radii(random_packing(4, 0.5, size_ratio=2.0, seed=0))
    assert r.max() / r.min() == pytest.approx(2.0)


def test_lazy_top_level_export():
    assert shearjam.random_packing is random_packing


@pytest.mark.parametrize("fmt", ["traj", "extxyz"])
def test_radii_survive_round_trip(tmp_path, fmt):
    atoms = random_packing(10, 0.8, seed=1)
    atoms.info["shear_strain"] = 1.25
    path = tmp_path / f"a.{fmt}"
    ase.io.write(path, atoms, format=fmt)
    back = ase.io.read(path, format=fmt)
    np.testing.assert_array_equal(get_radii(back), get_radii(atoms))
    assert get_shear_strain(back) == 1.25


def test_per_atom_radius_override_survives_extxyz(tmp_path):
    atoms = random_packing(6, 0.8, seed=1)
    poly = np.linspace(0.4, 0.6, 6)
    atoms.set_array("radius", poly)
    ase.io.write(tmp_path / "p.extxyz", atoms)
    np.testing.assert_allclose(get_radii(ase.io.read(tmp_path / "p.extxyz")), poly, rtol=1e-15)


@pytest.mark.parametrize("n, phi, match", [
    (7, 0.5, "even"), (0, 0.5, "at least 2"), (1, 0.5, "at least 2"), (2.5, 0.5, "integer"),
    (10, 0.0, r"\(0, 1\)"), (10, 1.0, r"\(0, 1\)"), (10, -0.2, r"\(0, 1\)"),
    (10, float("nan"), r"\(0, 1\)"),
])
def test_bad_input(n, phi, match):
    with pytest.raises(InputError, match=match):
        random_packing(n, phi)
    with pytest.raises(ValueError):      # InputError is a ValueError
        random_packing(n, phi)


def test_bad_size_ratio():
    with pytest.raises(InputError, match="size_ratio"):
        random_packing(10, 0.5, size_ratio=0.5)
