"""Numerical safety and bad input of the driver; tiny boxes, high density, fast rates, long strains."""

import numpy as np
import pytest

from shearjam import InputError, NumericalInstabilityError, OverdampedShear, SoftDisks, \
    random_packing
from shearjam.system import get_box, get_radii
from test_simulate_calculator import brute_force_contacts


def packing(n=64, phi=0.9, seed=0, k=1.0, alpha=2.0):
    atoms = random_packing(n, phi, seed=seed)
    atoms.calc = SoftDisks(k=1.0, alpha=alpha)
    OverdampedShear(atoms, 0.0).run(200)
    atoms.calc = SoftDisks(k=k, alpha=alpha)
    return atoms


@pytest.mark.parametrize("fast", [True, False])
def test_unstable_dt_is_refused_before_the_first_step(fast):
    atoms = packing(k=40.0)
    before = atoms.positions.copy()
    with pytest.raises(NumericalInstabilityError, match="step 0") as info:
        OverdampedShear(atoms, 1e-3, dt=0.1, fast=fast).run(10)
    err = info.value
    assert err.step == 0 and "explicit-Euler limit" in err.cause
    np.testing.assert_array_equal(atoms.positions, before)
    # the suggested dt is stable: a long run keeps the energy bounded and decreasing at rate 0
    e0 = atoms.get_potential_energy()
    OverdampedShear(atoms, 0.0, dt=err.stable_dt, fast=fast).run(300)
    assert atoms.get_potential_energy() < e0


def test_divergence_during_the_run_names_step_and_cause():
    atoms = packing(k=40.0)
    dyn = OverdampedShear(atoms, 1e-3, dt=0.1, check_stability=False)
    with pytest.raises(NumericalInstabilityError) as info:
        dyn.run(500)
    err = info.value
    assert 0 < err.step < 500 and dyn.nsteps == err.step
    assert "runaway" in err.cause or "non-finite" in err.cause
    assert f"step {err.step}" in str(err) and err.stable_dt < 0.1


def test_hertzian_stiffness_grows_with_overlap():
    # alpha = 2.5: the contact stiffness 1.5 k sqrt(delta) is large for deep overlaps
    atoms = packing(phi=0.95, alpha=2.5, k=60.0)
    with pytest.raises(NumericalInstabilityError, match="alpha = 2.5"):
        OverdampedShear(atoms, 1e-3, dt=0.1).run(1)


def test_coincident_disks_give_a_clear_error():
    atoms = random_packing(16, 0.5, seed=1)
    atoms.positions[1] = atoms.positions[0]
    atoms.calc = SoftDisks()
    with pytest.raises(NumericalInstabilityError, match="disks 0 and 1 have coincident") as info:
        OverdampedShear(atoms, 0.0).run(5)
    assert info.value.step == 0
    # without the up-front check the NaN of the first step is caught
    with pytest.raises(NumericalInstabilityError, match="non-finite") as info:
        OverdampedShear(atoms, 0.0, check_stability=False).run(5)
    assert info.value.step == 1


@pytest.mark.parametrize("n", [2, 4, 16])
def test_tiny_dense_boxes_at_rate_one_for_thousand_strain(n):
    # L below the cell-list size; 1000 tilt remaps
    atoms = random_packing(n, 0.95, seed=n)
    atoms.calc = SoftDisks()
    dyn = OverdampedShear(atoms, 1.0)
    dyn.run_strain(1000.0)
    assert dyn.nsteps == 10_000 and dyn.strain == pytest.approx(1000.0, rel=1e-12)
    L, _, xy = get_box(atoms)
    assert -L / 2 <= xy < L / 2 and np.all(np.isfinite(atoms.positions))
    frame = dyn.frame(["forces", "pressure"])
    e, f, tau, m = brute_force_contacts(atoms.positions, get_radii(atoms), L, xy, images=4)
    np.testing.assert_allclose(frame.forces, f, rtol=0, atol=1e-12)
    assert frame.pressure == pytest.approx(0.5 * (tau[0, 0] + tau[1, 1]), rel=1e-12)
    assert m > 0 and frame.pressure > 0


def test_dense_large_rate_runs():
    atoms = random_packing(256, 0.95, seed=2)
    atoms.calc = SoftDisks()
    dyn = OverdampedShear(atoms, 1.0)
    dyn.run(300)
    assert dyn.frame(["shear_stress"]).shear_stress > 0


@pytest.mark.parametrize("kwargs, match", [
    ({"rate": float("nan")}, "rate"), ({"dt": 0.0}, "dt"), ({"dt": -1}, "dt"),
    ({"eta": 0.0}, "eta"), ({"threads": 0}, "threads"), ({"skin": 0.0}, "skin"),
    ({"skin": "fast"}, "skin"), ({"skin": None}, "skin"),
])
def test_bad_parameters(kwargs, match):
    atoms = random_packing(8, 0.5, seed=0)
    args = {"rate": 0.1} | kwargs
    rate = args.pop("rate")
    with pytest.raises(InputError, match=match):
        OverdampedShear(atoms, rate, **args)


def test_bad_calls_and_atoms():
    atoms = random_packing(8, 0.5, seed=0)
    dyn = OverdampedShear(atoms, 0.1)
    with pytest.raises(InputError, match="steps"):
        dyn.run(-1)
    with pytest.raises(InputError, match="opposite sign"):
        dyn.run_strain(-1.0)
    with pytest.raises(InputError, match="non-zero"):
        OverdampedShear(atoms, 0.0).run_strain(1.0)
    with pytest.raises(InputError, match="interval"):
        dyn.observe(object(), 0)
    bad = atoms.copy()
    bad.set_cell([[3.0, 0.5, 0], [0, 3.0, 0], [0, 0, 1]])
    with pytest.raises(InputError, match="cell"):
        OverdampedShear(bad, 0.1)
    bare = atoms.copy()
    del bare.info["radius_table"]
    with pytest.raises(InputError, match="radii"):
        OverdampedShear(bare, 0.1)
    with pytest.raises(InputError, match="SoftDisks"):
        from ase.calculators.emt import EMT
        other = atoms.copy()
        other.calc = EMT()
        OverdampedShear(other, 0.1, fast=True)


def test_contacts_formed_during_the_run_are_checked_at_list_builds():
    # dilute and relaxed: no contacts, so the up-front check passes; shear
    # then makes collisions, each with lambda = 2k = 60 > 2 eta / dt
    atoms = random_packing(64, 0.5, seed=4)
    atoms.calc = SoftDisks()
    OverdampedShear(atoms, 0.0).run(300)
    atoms.set_array("radius", 0.98 * get_radii(atoms))     # no overlap left
    assert atoms.calc.get_contact_numbers(atoms).sum() == 0
    atoms.calc = SoftDisks(k=30.0)
    dyn = OverdampedShear(atoms, 0.5)
    with pytest.raises(NumericalInstabilityError) as info:
        dyn.run(2000)
    err = info.value
    assert err.step > 0 and "explicit-Euler limit" in err.cause
    # a single contact already has lambda = 2k; more contacts only stiffen
    assert 0 < err.stable_dt <= 1.6 / 60.0 * (1 + 1e-9)


def test_check_time_step_reports_the_limit_the_driver_enforces():
    from shearjam.simulate import check_time_step
    atoms = packing(k=40.0)                      # k from the attached SoftDisks

    def stiff_copy():
        other = atoms.copy()
        other.calc = SoftDisks(k=40.0)
        return other

    limit = check_time_step(atoms, 1e-3)
    assert limit == check_time_step(atoms, 1e-3, k=40.0, alpha=2.0, eta=1.0)
    assert 1e-3 < limit < 0.1 / 4               # k = 40 is 40 times stiffer than k = 1
    assert check_time_step(atoms, 1e-3, eta=3.0) == pytest.approx(3 * limit, rel=1e-3)
    # just below: the driver accepts it and a run at rate 0 relaxes
    relaxed = stiff_copy()
    e0 = relaxed.get_potential_energy()
    OverdampedShear(relaxed, 0.0, dt=0.999 * limit).run(200)
    assert relaxed.get_potential_energy() < e0
    # just above and well above: refused by both, with the same cause and suggestion
    for dt in (1.001 * limit, 3 * limit):
        with pytest.raises(NumericalInstabilityError, match="explicit-Euler limit") as ours:
            check_time_step(atoms, dt)
        with pytest.raises(NumericalInstabilityError) as driver:
            OverdampedShear(stiff_copy(), 1e-3, dt=dt).run(0)
        assert ours.value.step == driver.value.step == 0 and ours.value.cause == driver.value.cause
        assert ours.value.stable_dt == driver.value.stable_dt < limit
        assert check_time_step(atoms, ours.value.stable_dt) == limit


def test_check_time_step_edge_cases():
    from shearjam.simulate import check_time_step
    dilute = random_packing(16, 0.3, seed=0)
    dilute.set_array("radius", 0.05 * get_radii(dilute))
    assert check_time_step(dilute, 10.0) == float("inf")   # no contacts, no limit
    same = random_packing(16, 0.5, seed=1)
    same.positions[1] = same.positions[0]
    with pytest.raises(NumericalInstabilityError, match="disks 0 and 1 have coincident"):
        check_time_step(same, 0.1)
    with pytest.raises(InputError, match="dt"):
        check_time_step(dilute, 0.0)
    with pytest.raises(InputError, match="alpha"):
        check_time_step(dilute, 0.1, alpha=1.5)
