"""A LAMMPS user's own run of the paper's model, read as it comes (issue 11).

The deck is what a LAMMPS user writes, not shearjam's export: ``atom_style atomic``, sizes
per type through ``pair_coeff`` cutoffs (R_I + R_J), ``fix brownian`` + ``fix deform ...
remap x``, a dump of ``id type x y ix iy vx vy`` and thermo with the (virial) pressure and
pxy.  ``shearjam analyze --radii --lammps-log`` must give the log's p and sigma, the D/rate
and xi of shearjam's own analysis of the same frames, and shearjam's virial of those frames
(radii per type) must be LAMMPS's; read with the wrong ``--velocities`` it must warn.
"""

import json
import math
import shutil

import numpy as np
import pytest

from shearjam.analysis import (FlowCurve, MobileClusters, TransverseMSD, VelocityCorrelation,
                               accumulate, read_trajectory, virial_stress)
from shearjam.cli import main
from shearjam.simulate import lammps_deck as ld

R_SMALL, R_LARGE = 0.5 / 1.2, 0.7 / 1.2
N, PHI, RATE, DT = 100, 0.88, 0.01, 0.1
RELAX, SHEAR, EVERY = 300, 3000, 10          # steps; a frame every strain 0.01, strain 3
DISCARD, WINDOW = 1.0, "0.05,1"

needs_lammps = pytest.mark.skipif(ld.find_lammps() is None and not ld.lammps_module_works(),
                                  reason="LAMMPS (lmp or Python module) missing")

USER_DECK = f"""# a user's deck: bidisperse soft disks, overdamped, sheared (not written by shearjam)
units           lj
dimension       2
boundary        p p p
atom_style      atomic
read_data       data.atomic
mass            * 1.0
pair_style      harmonic/cut
pair_coeff      1 1 0.5 {2 * R_SMALL!r}
pair_coeff      1 2 0.5 {R_SMALL + R_LARGE!r}
pair_coeff      2 2 0.5 {2 * R_LARGE!r}
neighbor        0.3 bin
neigh_modify    every 1 delay 0 check yes
timestep        {DT}
fix             drift all brownian 1.0 12345 rng none gamma_t 1.0
fix             plane all enforce2d
compute         vir all pressure NULL virial
thermo_style    custom step press pxy
thermo_modify   press vir
thermo          {EVERY}
run             {RELAX}
fix             shear all deform 1 xy erate {RATE} remap x flip yes
variable        p equal c_vir
variable        sigma equal -c_vir[4]
variable        p_atom atom v_p
variable        sigma_atom atom v_sigma
dump            d all custom {EVERY} dump.shear id type x y ix iy vx vy v_p_atom v_sigma_atom
dump_modify     d format float %.10g
run             {SHEAR}
write_data      data.final
"""


def _data_file(path, seed=0):
    rng = np.random.default_rng(seed)
    L = math.sqrt(N / 2 * math.pi * (R_SMALL ** 2 + R_LARGE ** 2) / PHI)
    pos = rng.random((N, 2)) * L
    types = [1] * (N // 2) + [2] * (N // 2)
    rows = "\n".join(f"{i + 1} {t} {x:.17g} {y:.17g} 0.0" for i, (t, (x, y)) in enumerate(zip(types, pos)))
    path.write_text(f"user data\n\n{N} atoms\n2 atom types\n\n0 {L!r} xlo xhi\n0 {L!r} ylo yhi\n"
                    f"-0.5 0.5 zlo zhi\n0 0 0 xy xz yz\n\nAtoms # atomic\n\n{rows}\n")


@pytest.fixture(scope="module")
def user_run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("user_run")
    _data_file(folder / "data.atomic")
    (folder / ld.INPUT_NAME).write_text(USER_DECK)
    ld.run_lammps(str(folder), timeout=120)
    return folder


def _analyze(capsys, folder, *extra, observables="msd,corr,stress,mobile"):
    code = main(["analyze", str(folder / "dump.shear"), "--rate", str(RATE), "--timestep", str(DT),
                 "--observables", observables, "--discard-strain", str(DISCARD),
                 "--window", WINDOW, "--json", *extra])
    out, err = capsys.readouterr()
    assert code == 0, err
    return json.loads(out), err


def _log_means(folder):
    """Steady-state means of Press and -Pxy at the dumped steps, read here from the log."""
    rows, header = {}, None
    for line in (folder / "log.lammps").read_text().splitlines():
        words = line.split()
        if words[:1] == ["Step"]:
            header = words
        elif line.startswith("Loop time"):
            header = None
        elif header and len(words) == len(header):
            try:
                rows[int(words[0])] = dict(zip(header, map(float, words)))
            except ValueError:
                pass
    first_steady = RELAX + round(DISCARD / (RATE * DT))
    steps = range(first_steady, RELAX + SHEAR + 1, EVERY)
    return (np.mean([rows[s]["Press"] for s in steps]),
            np.mean([-rows[s]["Pxy"] for s in steps]))


@needs_lammps
def test_analyze_reads_a_users_lammps_run_as_it_comes(user_run, capsys):
    radii = f"1={R_SMALL!r},2={R_LARGE!r}"
    got, err = _analyze(capsys, user_run, "--radii", radii, "--lammps-log",
                        str(user_run / "log.lammps"), "--velocities", "nonaffine")
    assert "warning" not in err
    p_log, sigma_log = _log_means(user_run)
    assert got["pressure"] == pytest.approx(p_log, rel=1e-12)
    assert got["shear_stress"] == pytest.approx(sigma_log, rel=1e-12)
    assert p_log > 0 and sigma_log > 0

    # shearjam's own analysis of the same frames: its virial from the radii, its D/rate, xi
    accs = {"msd": TransverseMSD(rate=RATE, window=(0.05, 1.0), discard_strain=DISCARD),
            "corr": VelocityCorrelation(rate=RATE, discard_strain=DISCARD),
            "virial": FlowCurve(rate=RATE, discard_strain=DISCARD, stress="virial"),
            "mobile": MobileClusters(RATE, discard_strain=DISCARD)}
    accumulate(str(user_run / "dump.shear"), *accs.values(), rate=RATE, timestep=DT,
               velocities="nonaffine", radii={1: R_SMALL, 2: R_LARGE})
    own = {name: acc.result() for name, acc in accs.items()}
    assert got["D_over_rate"] == own["msd"].D_over_rate and got["D_over_rate"] > 0
    assert got["xi"] == own["corr"].xi and got["xi"] > 0
    assert got["mobile_fraction"] == own["mobile"].mobile_fraction
    # LAMMPS computes the virial before fix deform's end-of-step remap, the dump holds the
    # remapped positions (one affine step, strain rate*dt = 1e-3, later): measured 0.08 % (p)
    # and 2.4 % (sigma) apart; with that step undone the virial is LAMMPS's own
    assert own["virial"].pressure == pytest.approx(p_log, rel=0.005)
    assert own["virial"].shear_stress == pytest.approx(sigma_log, rel=0.05)
    undone = []
    for k, fr in enumerate(read_trajectory(str(user_run / "dump.shear"), rate=RATE, timestep=DT,
                                           velocities="nonaffine", radii={1: R_SMALL, 2: R_LARGE})):
        if (fr.step - RELAX) * RATE * DT >= DISCARD - 1e-9:
            lx, ly, xy = fr.box
            step_strain = RATE * DT
            pos = fr.positions - np.outer(fr.positions[:, 1] * step_strain, [1.0, 0.0])
            undone.append(virial_stress(pos, fr.radii, (lx, ly, xy - step_strain * ly), None, 1.0))
    p_undone, sigma_undone = np.mean(undone, axis=0)
    assert p_undone == pytest.approx(p_log, rel=1e-7)           # measured 7e-10
    assert sigma_undone == pytest.approx(sigma_log, rel=1e-7)   # measured 5e-13

    # the same radii from the data file LAMMPS wrote (PairIJ Coeffs of harmonic/cut)
    from_data, _ = _analyze(capsys, user_run, "--data-file", str(user_run / "data.final"),
                            "--velocities", "nonaffine", observables="stress,mobile")
    # write_data prints the cutoffs with 6 digits (0.833333): radii to 4e-7, p to 1e-4
    assert from_data["pressure"] == pytest.approx(own["virial"].pressure, rel=1e-4)
    assert from_data["mobile_fraction"] == got["mobile_fraction"]


@needs_lammps
def test_mislabelled_brownian_velocities_warn(user_run, capsys):
    radii = f"1={R_SMALL!r},2={R_LARGE!r}"
    wrong, err = _analyze(capsys, user_run, "--radii", radii, observables="msd,mobile")  # total
    lines = [line for line in err.splitlines() if line]
    assert len(lines) == 1 and "warning" in lines[0] and "look non-affine" in lines[0]
    right, err = _analyze(capsys, user_run, "--radii", radii, "--velocities", "nonaffine",
                          observables="msd,mobile")
    assert err == ""
    # rate*y subtracted a second time corrupts the mobile fraction, not D/rate
    assert wrong["mobile_fraction"] != pytest.approx(right["mobile_fraction"], rel=0.05)
    assert wrong["D_over_rate"] == right["D_over_rate"]


@needs_lammps
def test_stresses_from_per_frame_dump_columns(user_run, capsys):
    """An atom-style variable equal to the global virial, dumped per atom, is a per-frame
    column; a column that differs between atoms (vx) is refused."""
    got, _ = _analyze(capsys, user_run, "--stress-columns",
                      "pressure=v_p_atom,shear_stress=v_sigma_atom", "--velocities", "nonaffine",
                      observables="stress")
    p_log, sigma_log = _log_means(user_run)
    # the dump's %.10g against the log's 8 digits
    assert got["pressure"] == pytest.approx(p_log, rel=1e-7)
    assert got["shear_stress"] == pytest.approx(sigma_log, rel=1e-6)
    code = main(["analyze", str(user_run / "dump.shear"), "--rate", str(RATE), "--timestep",
                 str(DT), "--observables", "stress", "--stress-columns",
                 "pressure=vx,shear_stress=v_sigma_atom", "--velocities", "nonaffine"])
    _, err = capsys.readouterr()
    assert code == 2 and "column 'vx' differs between atoms" not in err
    assert "no per-frame value 'vx'" in err          # vx is a Frame field, not a free column


@needs_lammps
def test_users_dump_and_log_survive_a_gzip_copy(user_run, tmp_path, capsys):
    import gzip
    with open(user_run / "dump.shear", "rb") as src, gzip.open(tmp_path / "dump.shear.gz", "wb") as dst:
        shutil.copyfileobj(src, dst)
    code = main(["analyze", str(tmp_path / "dump.shear.gz"), "--rate", str(RATE), "--timestep",
                 str(DT), "--observables", "stress", "--discard-strain", str(DISCARD), "--json",
                 "--lammps-log", str(user_run / "log.lammps"), "--velocities", "nonaffine"])
    out, err = capsys.readouterr()
    assert code == 0, err
    assert json.loads(out)["pressure"] == pytest.approx(_log_means(user_run)[0], rel=1e-12)
