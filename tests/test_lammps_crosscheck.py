"""shearjam's simulator and analysis against LAMMPS running the exported deck.

The same relaxed packing is stepped 100 steps by LAMMPS and by
``OverdampedShear``; they agree to 1e-9 in positions (modulo the lattice of
the sheared cell) and to 1e-10 in forces, pressure and shear stress.  A LAMMPS
run begins with one step without the affine part (see
``shearjam.simulate.lammps_deck``), so shearjam takes one step at rate 0 and
then 99 at the rate.  Skipped without a working LAMMPS (``lmp`` or its Python
module).
"""

import numpy as np
import pytest

from shearjam.analysis import read_trajectory
from shearjam.simulate import OverdampedShear, SoftDisks
from shearjam.simulate import lammps_deck as ld
from test_lammps_deck import dump_frames, lammps_state, min_image, needs_lammps
from test_simulate_calculator import tilted_packing


def relaxed_packing(n, phi, seed, tilt_fraction, alpha=2.0, polydisperse=False):
    atoms = tilted_packing(n, phi, seed, tilt_fraction)
    if polydisperse:
        atoms.set_array("radius", np.random.default_rng(seed).uniform(0.4, 0.6, n))
    atoms.calc = SoftDisks(k=1.0, alpha=alpha)
    OverdampedShear(atoms, 0.0).run(60)  # relaxed a little: overlaps still large
    return atoms


@needs_lammps
@pytest.mark.parametrize("n, rate, tilt_fraction, fast, alpha, polydisperse", [
    (256, 1e-2, 0.0, True, 2.0, False),
    (64, 0.1, 0.45, True, 2.0, False),     # two tilt flips in 100 steps
    (64, -0.05, -0.2, False, 2.0, False),  # generic path through atoms.get_forces()
    (64, 0.05, 0.1, True, 2.5, False),     # Hertzian: LAMMPS pair_style lepton
    (64, 0.05, 0.1, True, 2.0, True),      # per-atom radii: LAMMPS lepton/sphere
])
def test_100_steps_agree_with_lammps(tmp_path, n, rate, tilt_fraction, fast, alpha, polydisperse):
    steps, dt = 100, 0.1
    atoms = relaxed_packing(n, 0.85, seed=n, tilt_fraction=tilt_fraction, alpha=alpha,
                            polydisperse=polydisperse)
    strain0 = atoms.info["shear_strain"]
    deck = ld.export_scene_deck(atoms, tmp_path, rate=rate, dt=dt, k=1.0, eta=1.0, steps=steps,
                                dump_every=steps, alpha=alpha)
    ld.run_lammps(deck, timeout=60)

    OverdampedShear(atoms, 0.0, dt=dt, fast=fast).run(1)
    OverdampedShear(atoms, rate, dt=dt, fast=fast).run(steps - 1)
    x, f, row = lammps_state(deck, rate, dt)

    L, xy = atoms.cell[0, 0], atoms.cell[1, 0]
    assert np.abs(min_image(x - atoms.positions[:, :2], L, xy)).max() < 1e-9
    forces = atoms.get_forces()[:, :2]
    assert np.abs(forces).max() > 1e-3
    assert np.abs(f - forces).max() < 1e-10
    assert row["pressure"] == pytest.approx(atoms.calc.get_pressure(atoms), abs=1e-10)
    assert row["shear_stress"] == pytest.approx(atoms.calc.get_shear_stress(atoms), abs=1e-10)
    # LAMMPS's box (and strain) are one affine step ahead of the compared state
    assert atoms.info["shear_strain"] == pytest.approx(strain0 + rate * dt * (steps - 1), abs=1e-12)
    assert row["strain"] == pytest.approx(atoms.info["shear_strain"] + rate * dt, abs=1e-12)


@needs_lammps
def test_analysis_reads_the_dump_of_an_exported_deck(tmp_path):
    steps, dt, rate, every = 60, 0.1, 0.1, 10
    atoms = relaxed_packing(64, 0.85, seed=3, tilt_fraction=0.4)  # flips at steps ~10 and ~110
    deck = ld.export_scene_deck(atoms, tmp_path, rate=rate, dt=dt, k=1.0, eta=1.0, steps=steps,
                                dump_every=every)
    ld.run_lammps(deck, timeout=60)
    frames = list(read_trajectory(deck.dump, format="lammps-dump", timestep=dt,
                                  velocities="nonaffine"))
    assert [fr.step for fr in frames] == list(range(0, steps + 1, every))

    raw = dump_frames(deck.dump)
    L = atoms.cell[0, 0]
    for fr, (step, xy, cols) in zip(frames, raw):
        assert fr.box == pytest.approx((L, L, xy), abs=1e-12)
        assert fr.strain == pytest.approx(0.4 + rate * dt * step, abs=1e-12)
        np.testing.assert_array_equal(fr.ids, cols["id"].astype(int))
        np.testing.assert_allclose(fr.radii, cols["radius"], rtol=0, atol=0)
        np.testing.assert_allclose(fr.velocities, np.column_stack([cols["vx"], cols["vy"]]),
                                   rtol=0, atol=1e-15)
        # unwrapped positions x + ix Lx + iy xy, y + iy Ly are what the image flags mean
        unwrapped = np.column_stack([cols["x"] + cols["ix"] * L + cols["iy"] * xy,
                                     cols["y"] + cols["iy"] * L])
        assert fr.image is not None
        mine = np.column_stack([fr.positions[:, 0] + fr.image[:, 0] * L + fr.image[:, 1] * xy,
                                fr.positions[:, 1] + fr.image[:, 1] * L])
        np.testing.assert_allclose(mine, unwrapped, rtol=0, atol=1e-9)
    # the transverse non-affine displacement is the unwrapped y displacement
    dy = frames[-1].nonaffine_displacement[:, 1] - frames[0].nonaffine_displacement[:, 1]
    y_unwrapped = [cols["y"] + cols["iy"] * L for _, _, cols in (raw[0], raw[-1])]
    np.testing.assert_allclose(dy, y_unwrapped[1] - y_unwrapped[0], rtol=0, atol=1e-9)
