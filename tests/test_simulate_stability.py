"""Numerical safety of the simulator (issue 9) and its physics rules written once (issue 8).

Every test here failed on main before the change it pins, except the
bit-identity tests of the refactored rules (stress, geometry), which pin
that nothing changed.  The stability matrix of docs/simulate.md is
``test_matrix_*``: each cell either runs with its stated accuracy or stops
with one line naming the cause and the remedy.
"""

import math
import warnings

import numpy as np
import pytest
from ase.calculators.calculator import Calculator, all_changes

from shearjam import InputError, NumericalInstabilityError, OverdampedShear, SoftDisks, random_packing
from shearjam.errors import AccuracyWarning, ConvergenceWarning
from shearjam.system import get_box


def relaxed(n=64, phi=0.9, seed=0, k=1.0, alpha=2.0, steps=300):
    atoms = random_packing(n, phi, seed=seed)
    atoms.calc = SoftDisks(alpha=alpha)
    OverdampedShear(atoms, 0.0).run(steps)
    atoms.calc = SoftDisks(k=k, alpha=alpha)
    return atoms


def quiet_run(dyn, steps):
    """Run without the accuracy warnings (tests that look at something else)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AccuracyWarning)
        dyn.run(steps)


# ---------------------------------------------------------------- NaN / inf positions
@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_position_is_refused_at_construction_naming_the_disk(bad):
    atoms = random_packing(16, 0.84, seed=1)
    atoms.positions[5, 1] = bad
    with pytest.raises(InputError, match="OverdampedShear: disk 5 has a non-finite position"):
        OverdampedShear(atoms, 1e-3)
    atoms.calc = SoftDisks()
    with pytest.raises(InputError, match="SoftDisks: disk 5 has a non-finite position"):
        atoms.get_potential_energy()


def test_the_finite_position_check_refuses_exactly_nan_and_inf_in_x_and_y():
    # its fast path (one sum of all coordinates) must neither pass a NaN/inf nor refuse
    # finite x, y whose sum overflows or a non-finite z, which is not checked
    from shearjam.system import check_finite_positions
    atoms = random_packing(16, 0.84, seed=1)
    check_finite_positions(atoms)
    atoms.positions[:, 0] = 1e308                  # the sum overflows to inf
    atoms.positions[4, 2] = np.nan                  # z is not a coordinate of the disks
    check_finite_positions(atoms)
    for bad in (np.nan, np.inf, -np.inf):
        atoms.positions[9, 1] = bad
        with pytest.raises(InputError, match="disk 9 has a non-finite position"):
            check_finite_positions(atoms)
    atoms.positions[2, 0] = np.inf                  # inf + -inf: a NaN sum, first disk named
    with pytest.raises(InputError, match="disk 2 has a non-finite position"):
        check_finite_positions(atoms)


def test_non_finite_position_set_between_runs_is_refused():
    atoms = random_packing(16, 0.84, seed=1)
    dyn = OverdampedShear(atoms, 1e-3)
    dyn.run(10)
    pos = atoms.positions.copy()
    pos[3, 0] = np.nan
    atoms.positions = pos
    with pytest.raises(InputError, match="disk 3 has a non-finite position"):
        dyn.run(10)


class NaNAfter(Calculator):
    """SoftDisks forces, except that disk ``bad`` gets NaN from the call ``after`` on."""

    implemented_properties = ["energy", "forces"]

    def __init__(self, bad, after):
        super().__init__()
        self.inner, self.bad, self.after, self.calls = SoftDisks(), bad, after, 0

    def calculate(self, atoms=None, properties=("energy",), system_changes=all_changes):
        super().calculate(atoms, properties, system_changes)
        self.calls += 1
        f = self.inner.get_forces(self.atoms).copy()
        if self.calls > self.after:
            f[self.bad] = np.nan
        self.results = {"energy": 0.0, "forces": f}


def test_generic_path_names_non_finite_force_without_blaming_dt():
    atoms = relaxed(16, 0.84)
    atoms.calc = NaNAfter(bad=7, after=2)
    dyn = OverdampedShear(atoms, 1e-3)
    with pytest.raises(NumericalInstabilityError) as info:
        dyn.run(10)
    msg = str(info.value)
    assert "non-finite position/force" in msg and "disk 7" in msg and "NaNAfter" in msg
    assert "try dt" not in msg and info.value.stable_dt is None and info.value.step == 3
    assert np.all(np.isfinite(atoms.positions))          # atoms keep the last good step


# ---------------------------------------------------------------- float32 positions
def test_float32_positions_are_integrated_in_float64():
    ref = relaxed(32, 0.86)
    f32 = ref.copy()
    f32.arrays["positions"] = ref.arrays["positions"].astype(np.float32).astype(np.float64)
    ref.positions = f32.positions                    # the same float32-representable start
    f32.arrays["positions"] = f32.arrays["positions"].astype(np.float32)
    for atoms in (ref, f32):
        atoms.calc = SoftDisks()
        quiet_run(OverdampedShear(atoms, 1e-2, fast=False), 200)
    assert f32.positions.dtype == np.float64
    np.testing.assert_allclose(f32.positions, ref.positions, rtol=0, atol=1e-12)


# ---------------------------------------------------------------- strain and displacement per step
def test_large_strain_per_step_warns_once_with_the_remedy():
    atoms = relaxed(32, 0.86)
    dyn = OverdampedShear(atoms, 1.0, dt=0.1)
    with pytest.warns(AccuracyWarning, match=r"strain per step rate\*dt = 0.1 exceeds its accuracy limit 0.01.*dt <= 0.01"):
        dyn.run(5)
    with warnings.catch_warnings():
        warnings.simplefilter("error", AccuracyWarning)
        dyn.run(5)                                   # said once per driver
        OverdampedShear(atoms, 0.1, dt=0.1).run(5)    # rate dt = 0.01: within the limit


def test_large_displacement_per_step_warns():
    # an unrelaxed dense start sheared at a modest rate: disks move ~0.1 d0 per step
    atoms = random_packing(64, 0.9, seed=3)
    atoms.calc = SoftDisks()
    with pytest.warns(AccuracyWarning, match=r"largest non-affine step max\|F\| dt/eta is .* d0 at step 3"):
        OverdampedShear(atoms, 1e-3, dt=0.1).run(3)
    with warnings.catch_warnings():
        warnings.simplefilter("error", AccuracyWarning)
        OverdampedShear(atoms, 0.0, dt=0.1).run(3)       # a relaxation: only its end matters


def test_scene_refuses_large_strain_step_unless_allowed(tmp_path):
    from shearjam.sweep import Scene
    with pytest.raises(InputError, match=r"rate\*dt = 0.1 exceeds its accuracy limit 0.01.*allow_large_strain_step"):
        Scene(n=32, phi=0.84, rate=1.0)
    assert Scene(n=32, phi=0.84, rate=1.0, allow_large_strain_step=True).rate == 1.0
    assert Scene(n=32, phi=0.84, rate=1.0, dt=0.01).rate == 1.0
    path = tmp_path / "s.toml"
    path.write_text("n = 32\nphi = 0.84\nrate = 1.0\nallow_large_strain_step = true\n")
    assert Scene.from_toml(path).allow_large_strain_step is True


# ---------------------------------------------------------------- cost guard
def test_absurd_step_counts_are_refused_naming_the_count():
    from shearjam.sweep import Scene
    with pytest.raises(InputError, match=r"needs 1.1e\+14 steps.*max_steps"):
        Scene(n=32, phi=0.84, rate=1e-12)
    assert Scene(n=32, phi=0.84, rate=1e-12, max_steps=10 ** 15).total_steps == 110_000_000_000_000
    dyn = OverdampedShear(random_packing(8, 0.5, seed=0), 1e-12)
    with pytest.raises(InputError, match=r"needs 1e\+13 steps, more than max_steps = 1e\+09"):
        dyn.run_strain(1.0)
    assert dyn.nsteps == 0
    OverdampedShear(random_packing(8, 0.5, seed=0), 1e-3).run_strain(0.01, max_steps=100)
    with pytest.raises(InputError, match="max_steps = 10"):
        OverdampedShear(random_packing(8, 0.5, seed=0), 1e-3).run_strain(0.01, max_steps=10)


# ---------------------------------------------------------------- t0 units in the message
def test_instability_message_states_dt_in_t0_units_when_k_is_not_one():
    atoms = relaxed(k=40.0)
    with pytest.raises(NumericalInstabilityError) as info:
        OverdampedShear(atoms, 1e-3, dt=0.1).run(1)
    msg = str(info.value)
    # dt = 0.1 is 4 t0 at k = 40; lambda_max is stated per k (about 5.6 for a relaxed packing)
    assert "dt = 0.1 (4 t0) exceeds" in msg and "(now 0.1 (4 t0); t0 = eta/k = 0.025)" in msg
    lam = float(msg.split("(lambda_max = ")[1].split(" k/d0^2")[0])
    assert 3.0 < lam < 12.0
    limit = float(msg.split("2 eta/lambda_max = ")[1].split(" ")[0])
    assert limit == pytest.approx(2.0 / (40.0 * lam), rel=5e-3)
    stable = info.value.stable_dt
    assert f"try dt <= {stable:.3g} ({stable / 0.025:.3g} t0)" in msg


# ---------------------------------------------------------------- dt = "auto"
@pytest.mark.parametrize("k, alpha", [(1.0, 2.0), (100.0, 2.0), (10.0, 2.5)])
def test_auto_time_step_is_stable_and_relaxes(k, alpha):
    from shearjam.simulate import auto_time_step, check_time_step
    atoms = random_packing(64, 0.9, seed=2)
    atoms.calc = SoftDisks(k=k, alpha=alpha)
    e0 = atoms.get_potential_energy()
    dyn = OverdampedShear(atoms, 0.0, dt="auto")
    limit = check_time_step(atoms, dyn.dt)
    assert dyn.dt == pytest.approx(0.25 * limit, rel=1e-9) and dyn.dt == auto_time_step(atoms)
    dyn.run(200)
    assert atoms.get_potential_energy() < e0
    sheared = OverdampedShear(atoms, 5.0, dt="auto")       # the accuracy limit rate dt <= 0.01
    assert sheared.dt == pytest.approx(min(0.25 * check_time_step(atoms, 1e-9), 0.002), rel=1e-6)
    with pytest.raises(InputError, match="auto"):
        OverdampedShear(atoms, 0.0, dt="fast")


# ---------------------------------------------------------------- relaxation
def test_relax_warns_when_its_cap_is_hit():
    from shearjam.simulate import relax
    atoms = random_packing(64, 0.9, seed=0)
    with pytest.warns(ConvergenceWarning, match="cap of 100 steps"):
        res = relax(atoms, force_tol=1e-9, max_steps=100)
    assert not res.converged and res.steps == 100 and res.max_force > 1e-9
    with warnings.catch_warnings():
        warnings.simplefilter("error", ConvergenceWarning)
        res = relax(atoms, force_tol=1.0, max_steps=1000)
    assert res.converged and res.steps <= 500


@pytest.mark.parametrize("method", ["overdamped", "fire"])
def test_relax_methods_reach_the_tolerance(method):
    from shearjam.simulate import relax
    from shearjam.simulate.relax import max_force
    atoms = random_packing(64, 0.9, seed=0)
    res = relax(atoms, force_tol=1e-4, max_steps=20000, method=method, check_every=50)
    assert res.converged and max_force(atoms) == res.max_force < 1e-4
    L, _, xy = get_box(atoms)
    assert np.all((atoms.positions[:, 1] >= 0) & (atoms.positions[:, 1] < L))


def test_runner_relaxation_warns_at_its_cap():
    from shearjam.sweep import Scene
    from shearjam.sweep.runner import relaxed_packing
    scene = Scene(n=32, phi=0.86, rate=1e-2, relax_steps=50, relax_force_tol=1e-9)
    with pytest.warns(ConvergenceWarning, match="cap of 50 steps"):
        atoms, info = relaxed_packing(scene)
    assert info["steps"] == 50 and info["max_force"] > 1e-9


# ---------------------------------------------------------------- one rule: virial -> stresses
def test_virial_to_stress_is_one_rule_and_bit_identical():
    from shearjam.simulate.pairs import evaluate_contacts, pair_list
    from shearjam.system import get_radii, stress_from_virial
    atoms = relaxed(64, 0.9)
    atoms.set_cell(atoms.cell.array + [[0, 0, 0], [0.7, 0, 0], [0, 0, 0]], scale_atoms=False)
    L, Ly, xy = get_box(atoms)
    w = evaluate_contacts(pair_list(atoms.positions, get_radii(atoms), L, Ly, xy), 1.0, 2.0)["virial"]
    txx, tyy, txy = (t / (L * Ly) for t in w)        # the rule as written before, by hand
    p, sigma, s = stress_from_virial(w, L * Ly)
    assert (p, sigma) == (0.5 * (txx + tyy), -txy)
    assert s.tolist() == [-txx, -tyy, 0.0, 0.0, 0.0, -txy]
    assert atoms.get_stress(voigt=True).tolist() == s.tolist()
    assert (atoms.calc.get_pressure(atoms), atoms.calc.get_shear_stress(atoms)) == (p, sigma)
    fr = OverdampedShear(atoms, 1e-3).frame(["pressure", "shear_stress"])
    assert (fr.pressure, fr.shear_stress) == (p, sigma)


# ---------------------------------------------------------------- stability matrix
@pytest.mark.parametrize("alpha", [2.0, 2.5])
@pytest.mark.parametrize("k", [1.0, 10.0, 100.0])
def test_matrix_stiffness_at_dt_0_1(k, alpha):
    atoms = relaxed(64, 0.9, alpha=alpha, k=k)
    if k == 1.0:
        dyn = OverdampedShear(atoms, 1e-3, dt=0.1)
        dyn.run(300)
        assert np.isfinite(dyn.frame(["pressure"]).pressure)
        return
    with pytest.raises(NumericalInstabilityError, match="explicit-Euler limit") as info:
        OverdampedShear(atoms, 1e-3, dt=0.1).run(1)
    msg = str(info.value)
    assert "\n" not in msg and f"t0 = eta/k = {1 / k:.3g}" in msg and "try dt <=" in msg
    dyn = OverdampedShear(atoms, 1e-3, dt=info.value.stable_dt)      # the remedy works
    dyn.run(300)
    assert np.isfinite(dyn.frame(["pressure"]).pressure)


@pytest.mark.parametrize("phi", [0.5, 0.84, 0.95])
def test_matrix_packing_fraction(phi):
    atoms = random_packing(64, phi, seed=5)
    atoms.calc = SoftDisks()
    OverdampedShear(atoms, 0.0).run(300)
    dyn = OverdampedShear(atoms, 1e-2, dt=0.1)
    dyn.run_strain(0.5)
    fr = dyn.frame(["pressure", "shear_stress"])
    assert np.isfinite(fr.pressure) and np.isfinite(fr.shear_stress) and fr.pressure >= 0
    z = atoms.calc.get_contact_numbers(atoms).mean()
    if phi == 0.5:
        assert z < 2.0               # dilute: collisions only
    if phi == 0.95:
        assert z > 3.5               # far above jamming: more than isostatic (4) but for rattlers


@pytest.mark.parametrize("rate", [0.0, 1e-7, 1.0, 10.0])
def test_matrix_rate(rate):
    atoms = relaxed(64, 0.9)
    dyn = OverdampedShear(atoms, rate, dt=0.1)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", AccuracyWarning)
        dyn.run(200)
    warned = [w for w in caught if issubclass(w.category, AccuracyWarning)]
    assert bool(warned) == (rate * 0.1 > 0.01)             # fast rates are said to be inaccurate
    assert np.isfinite(dyn.frame(["pressure"]).pressure) and dyn.strain == pytest.approx(200 * 0.1 * rate)
    # at the accurate dt the same rate is quiet
    with warnings.catch_warnings():
        warnings.simplefilter("error", AccuracyWarning)
        dt = 0.1 if rate * 0.1 <= 0.01 else 0.01 / rate
        OverdampedShear(relaxed(64, 0.9), rate, dt=dt).run(50)


@pytest.mark.parametrize("n", [2, 4, 16, 8192])
def test_matrix_system_size(n):
    atoms = random_packing(n, 0.9, seed=n)
    atoms.calc = SoftDisks()
    # the up-front Lanczos on a random start of 8192 disks takes ~5 s (harmonic random
    # starts are stable at dt 0.1: lambda_max ~ 9.6 k); the sheared run below checks
    OverdampedShear(atoms, 0.0, check_stability=n < 8192).run(100 if n < 8192 else 20)
    dyn = OverdampedShear(atoms, 1e-2, dt=0.1)
    dyn.run(100 if n < 8192 else 20)
    fr = dyn.frame(["pressure", "forces"])
    assert np.isfinite(fr.pressure) and np.all(np.isfinite(fr.forces))


def test_matrix_coincident_and_nearly_coincident_disks():
    atoms = random_packing(16, 0.5, seed=1)
    atoms.positions[1] = atoms.positions[0]
    with pytest.raises(NumericalInstabilityError, match="disks 0 and 1 have coincident centres.*displace"):
        OverdampedShear(atoms, 0.0).run(1)
    near = random_packing(16, 0.5, seed=1)
    near.positions[1] = near.positions[0] + [1e-9, 0.0, 0.0]
    dyn = OverdampedShear(near, 0.0)
    dyn.run(300)                   # the force direction is defined: they separate
    d = near.get_distance(0, 1, mic=True)
    assert d > 0.5 and np.all(np.isfinite(near.positions))


def test_matrix_thousand_strain_without_drift_of_p_and_sigma():
    # N = 16 at rate 1, dt 0.01 (within the accuracy limit): 1000 tilt remaps
    atoms = relaxed(16, 0.95, seed=16)
    dyn = OverdampedShear(atoms, 1.0, dt=0.01)
    samples = []
    dyn.attach(lambda: samples.append((dyn.strain, *(lambda f: (f.pressure, f.shear_stress))(
        dyn.frame(["pressure", "shear_stress"])))), interval=10)
    dyn.run_strain(1000.0)
    a = np.array(samples)
    a = a[a[:, 0] > 200.0]         # N = 16 at phi 0.95 forgets its start only after a strain of ~200
    assert dyn.strain == pytest.approx(1000.0, rel=1e-12)
    L, _, xy = get_box(atoms)
    assert -L / 2 <= xy < L / 2
    halves = np.array_split(a, 2)
    for col in (1, 2):
        blocks = [np.array([b[:, col].mean() for b in np.array_split(h, 25)]) for h in halves]
        m = [b.mean() for b in blocks]
        err = math.hypot(*(b.std(ddof=1) / math.sqrt(len(b)) for b in blocks))
        assert abs(m[0] - m[1]) < 4 * err and m[0] > 0


# ---------------------------------------------------------------- one cell geometry
def test_the_wrap_that_stores_only_the_rows_it_changes_is_the_wrap_bit_for_bit():
    # the large-N list build's wrap skips the stores of rows already in the cell; with signed
    # zeros (which the wrap may flip and == does not see), NaN, inf and rows outside the cell
    from shearjam.simulate import _kernels as K
    rng = np.random.default_rng(3)
    lx, ly = 7.3, 5.1
    for xy in (0.0, 1.7, -3.6):
        pos = rng.uniform(0.0, 1.0, size=(400, 2)) * [lx, ly]
        K.wrap_positions(pos, lx, ly, xy)
        pos[::7] += rng.uniform(-15, 15, size=pos[::7].shape)
        pos[:8] = [[-0.0, 1.0], [1.0, -0.0], [-0.0, -0.0], [0.0, 0.0], [np.nan, 1.0],
                   [1.0, np.inf], [lx, ly], [-1e-17, 0.5]]
        want, got = pos.copy(), pos.copy()
        K._wrap_flat(want.reshape(-1), lx, ly, xy)
        K._wrap_flat_moved(got.reshape(-1), lx, ly, xy)
        assert np.array_equal(got.view(np.int64), want.view(np.int64))
        assert not np.array_equal(want.view(np.int64), pos.view(np.int64))


def test_cell_geometry_is_one_rule_with_a_bit_identical_compiled_twin():
    from shearjam.simulate import _kernels as K
    from shearjam.system import nearest_image, reduce_tilt, wrap_positions
    rng = np.random.default_rng(0)
    lx, ly = 7.3, 5.1
    for xy in (0.0, 1.7, -3.6, 3.65, 40.2):
        pos = rng.uniform(-15, 15, size=(300, 2))
        pos[:3] = [[0.0, -1e-17], [lx, ly], [-xy, -ly]]           # on and just off the edges
        ours, image = wrap_positions(pos, (lx, ly, xy))
        compiled = pos.copy()
        K.wrap_positions(compiled, lx, ly, xy)     # C-contiguous: through the flat loop
        assert np.array_equal(ours, compiled)
        strided = np.asfortranarray(pos)           # any other layout: the row loop
        K.wrap_positions(strided, lx, ly, xy)
        assert np.array_equal(ours, strided)
        flat = pos.copy()                          # the list build's vectorised loop
        K._wrap_flat(flat.reshape(-1), lx, ly, xy)
        assert np.array_equal(ours, flat)
        ncx, ncy = K.cell_grid(lx, ly, xy, 1.2)
        cells = np.empty(len(pos), np.int64)
        K._cells_flat(ours.reshape(-1), lx, ly, xy, ncx, ncy, cells)
        sy = ours[:, 1] / ly
        cx = np.clip(np.floor((ours[:, 0] - sy * xy) / lx * ncx), 0, ncx - 1)
        assert np.array_equal(cells, np.clip(np.floor(sy * ncy), 0, ncy - 1) * ncx + cx)
        np.testing.assert_allclose(ours[:, 0] + image[:, 0] * lx + image[:, 1] * xy, pos[:, 0], atol=1e-12)
        np.testing.assert_allclose(ours[:, 1] + image[:, 1] * ly, pos[:, 1], atol=1e-12)
        assert np.all((ours[:, 1] >= 0) & (ours[:, 1] < ly))
        assert reduce_tilt(xy, lx) == K.reduce_tilt(xy, lx) and -lx / 2 <= reduce_tilt(xy, lx) < lx / 2
        red = reduce_tilt(xy, lx)                  # the same lattice, so the same images
        d = nearest_image(pos[:, None, :] - pos[None, :40, :], (lx, ly, red))
        brute = pos[:, None, :] - pos[None, :40, :]
        best = np.full(d.shape[:2], np.inf)
        for i in range(-6, 7):
            for j in range(-7, 8):
                e = brute + [i * lx + j * red, j * ly]
                best = np.minimum(best, np.hypot(e[..., 0], e[..., 1]))
        # the row-then-column image is the nearest one whenever it is within half the short side
        near = best < 0.5 * min(lx, ly) - abs(red) / 2
        assert near.sum() > 500
        np.testing.assert_allclose(np.hypot(d[..., 0], d[..., 1])[near], best[near], atol=1e-12)


def test_runner_relaxation_with_the_old_keys_is_bit_identical_to_the_old_loop():
    # what relaxed_packing did before: 500-step driver calls until max |F_a| < tol or the cap
    import warnings as w
    from shearjam.sweep import Scene
    from shearjam.sweep.runner import relaxed_packing
    scene = Scene(n=64, phi=0.86, rate=1e-2, seed=3, relax_steps=1500, relax_force_tol=1e-6)
    old = random_packing(64, 0.86, seed=3)
    old.calc = SoftDisks()
    dyn = OverdampedShear(old, 0.0, dt=0.1)
    for _ in range(3):
        dyn.run(500)
        assert np.abs(old.get_forces()[:, :2]).max() >= 1e-6     # so the old loop ran to the cap
    with w.catch_warnings():
        w.simplefilter("ignore", ConvergenceWarning)
        new, info = relaxed_packing(scene)
    assert info["steps"] == 1500 and np.array_equal(new.positions, old.positions)


# ---------------------------------------------------------------- Gershgorin bound
@pytest.mark.parametrize("alpha", [2.0, 2.5, 3.0])
def test_gershgorin_bound_is_its_formula_bit_for_bit_and_bounds_the_hessian(alpha):
    # the compiled bound takes harmonic and Hertzian pairs four at a time (vector IR): it must
    # be the scalar formula, summed pair by pair into rows i then j, for any pair count
    from shearjam.simulate import _kernels as K
    from shearjam.simulate.pairs import gershgorin_bound, largest_hessian_eigenvalue, pair_list
    from shearjam.system import get_radii
    k = 1.3                 # not 1: a product by k rounds, so the order of the operations shows
    atoms = relaxed(n=40, phi=0.95, alpha=alpha, steps=50)
    Lx, Ly, xy = get_box(atoms)
    plist = pair_list(atoms.positions[:, :2], get_radii(atoms), Lx, Ly, xy, skin=0.3)
    pos = plist.pos.copy()
    deep = [0, plist.n_pairs // 2, plist.n_pairs - 1]
    pos[plist.j[deep]] = pos[plist.i[deep]] + 0.02  # deep overlaps: the other term of the max
    squeezed = type(plist)(pos, plist.order, Lx, Ly, plist.xy, plist.i, plist.j, plist.code,
                           plist.sr, plist.ka, plist.kb)
    for pl in (plist, squeezed):
        for m in (pl.n_pairs, pl.n_pairs - 1, pl.n_pairs - 2, pl.n_pairs - 3):
            args = pl.arrays()
            d = pl.separations()[:m]
            r = np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1])
            assert r.min() > 0.0
            delta = np.maximum(pl.sr[:m] - r, 0.0)
            if alpha == 2.0:
                kc = np.maximum(k, k * delta / r)
            elif alpha == 2.5:
                sd = np.sqrt(delta)
                kc = np.maximum(1.5 * k * sd, k * (delta * sd) / r)
            else:
                with np.errstate(divide="ignore"):      # 0 ** negative: out of contact anyway
                    kc = np.maximum((alpha - 1.0) * k * delta ** (alpha - 2.0),
                                    k * delta ** (alpha - 1.0) / r)
            kc = np.where((delta > 0.0) & (pl.i[:m] != pl.j[:m]), kc, 0.0)
            want = np.zeros(len(pos))
            for i, j, c in zip(pl.i[:m], pl.j[:m], kc):
                want[i] += c
                want[j] += c
            rows = np.empty(len(pos))
            got = K.gershgorin(args[0], *args[1:5], m, args[6], k, alpha, rows)
            strided = np.empty((len(pos), 2))
            again = K.gershgorin(args[0], *args[1:5], m, args[6], k, alpha, strided[:, 0])
            assert np.array_equal(rows, want) and np.array_equal(strided[:, 0], want)
            assert got == again == 2.0 * want.max()
            if alpha in (2.0, 2.5):
                # the four-pair loop with the prefetches of N >= 262144 disks and without
                end = m // 4 * 4
                part = np.zeros(len(pos))
                for i, j, c in zip(pl.i[:end], pl.j[:end], kc[:end]):
                    part[i] += c
                    part[j] += c
                for prefetch in (True, False):
                    groups = np.zeros(len(pos))
                    K._bound_groups(groups, args[0].reshape(-1), *args[1:5], end, args[6], k,
                                    alpha, prefetch)
                    assert np.array_equal(groups, part)
        assert (np.sqrt(np.sum(pl.separations() ** 2, axis=1)) < pl.sr).sum() > 60
    assert gershgorin_bound(squeezed, 1.0, alpha) > gershgorin_bound(plist, 1.0, alpha)
    assert gershgorin_bound(plist, 1.0, alpha) >= largest_hessian_eigenvalue(plist, 1.0, alpha) > 0


def test_the_lanczos_check_runs_blas_on_one_thread(monkeypatch):
    # OpenBLAS's idle threads spin after a threaded call: a one-thread run used ~28 % more
    # CPU than wall time, taken from the process on the other core (a sweep's other worker)
    import scipy.sparse.linalg as spla
    from threadpoolctl import threadpool_info, threadpool_limits

    from shearjam.simulate.pairs import largest_hessian_eigenvalue, pair_list
    from shearjam.system import get_radii
    atoms = relaxed(n=40, phi=0.95, steps=50)
    Lx, Ly, xy = get_box(atoms)
    plist = pair_list(atoms.positions[:, :2], get_radii(atoms), Lx, Ly, xy, skin=0.3)
    seen = []
    real = spla.eigsh

    def eigsh(*args, **kwargs):
        seen.append({p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"})
        return real(*args, **kwargs)

    monkeypatch.setattr(spla, "eigsh", eigsh)
    with threadpool_limits(limits=2, user_api="blas"):
        outside = {p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"}
        lam = largest_hessian_eigenvalue(plist, 1.0, 2.0)
    assert lam > 0
    assert seen == [{1}], (seen, outside)
