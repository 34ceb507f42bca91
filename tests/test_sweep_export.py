"""`shearjam export-lammps`: the deck holds the scene's relaxed packing and runs its steps."""

import json
import os

import pytest

from shearjam.cli import main
from shearjam.sweep.runner import relaxed_packing
from shearjam.sweep.scene import Scene

SCENE = 'n = 64\nphi = 0.86\nrate = 1e-2\nwarmup_strain = 0.5\nproduction_strain = 2.0\n' \
        'observables = ["stress"]\nrelax_steps = 500\n'


def test_export_writes_the_scene(tmp_path, capsys):
    path = tmp_path / "scene.toml"
    path.write_text(SCENE)
    assert main(["export-lammps", str(path), "--out", str(tmp_path / "deck")]) == 0
    assert "lmp -in in.shear" in capsys.readouterr().out
    meta = json.loads((tmp_path / "deck" / "shearjam_deck.json").read_text())
    scene = Scene.from_toml(path)
    assert meta["n"] == 64 and meta["steps"] == scene.total_steps == 2500
    assert meta["rate"] == scene.rate and meta["dt"] == scene.dt and meta["k"] == scene.k
    # a stress-only scene needs the stress series at its interval, and no dump
    assert meta["dumps"] == [] and meta["dump_every"] == 0
    assert meta["stress_every"] == meta["thermo_every"] == scene.interval_steps("stress")
    assert "dump " not in (tmp_path / "deck" / "in.shear").read_text()
    atoms, _ = relaxed_packing(scene)
    assert meta["initial_box"][0] == pytest.approx(atoms.cell[0, 0], rel=1e-15)


def test_exported_deck_starts_from_the_relaxed_packing(tmp_path):
    from shearjam.simulate.lammps_deck import (find_lammps, lammps_module_works, read_stress_series,
                                               run_lammps)
    if find_lammps() is None and not lammps_module_works():
        pytest.skip("LAMMPS not available (neither lmp nor the lammps Python module)")
    path = tmp_path / "scene.toml"
    path.write_text(SCENE)
    assert main(["export-lammps", str(path), "--out", str(tmp_path / "deck")]) == 0
    run = run_lammps(str(tmp_path / "deck"), timeout=120)
    scene = Scene.from_toml(path)
    assert run.steps == scene.total_steps and run.natoms == scene.n
    series = read_stress_series(str(tmp_path / "deck" / "stress.dat"))
    atoms, _ = relaxed_packing(scene)
    # step 0 of the LAMMPS run is our relaxed packing: same pressure and shear stress
    assert series.pressure.iloc[0] == pytest.approx(atoms.calc.get_pressure(atoms), rel=1e-10, abs=1e-14)
    assert series.shear_stress.iloc[0] == pytest.approx(atoms.calc.get_shear_stress(atoms), rel=1e-8,
                                                        abs=1e-12)


def test_export_writes_one_dump_per_interval_with_the_columns_read(tmp_path):
    from shearjam.sweep.cli_export import export_scene
    scene = Scene.from_dict({"n": 64, "phi": 0.86, "rate": 1e-2, "warmup_strain": 0.5,
                             "production_strain": 2.0, "relax_steps": 10,
                             "observables": ["msd", "corr", "mobile"], "msd_interval": 0.01,
                             "corr_interval": 0.05, "mobile_interval": 0.05})
    deck = export_scene(scene, tmp_path / "deck")
    meta = json.loads((tmp_path / "deck" / "shearjam_deck.json").read_text())
    dumps = {d["every"]: d for d in meta["dumps"]}
    assert sorted(dumps) == [scene.interval_steps("msd"), scene.interval_steps("corr")] == [10, 50]
    assert dumps[10]["columns"] == ["id", "x", "y", "ix", "iy"]
    assert dumps[50]["columns"] == ["id", "type", "radius", "x", "y", "vx", "vy"]
    assert meta["stress_every"] is None and deck.stress is None
    text = (tmp_path / "deck" / "in.shear").read_text()
    assert "ave/time" not in text and text.count("dump_modify") == 2
    assert [os.path.basename(p) for p in deck.dumps] == [dumps[10]["file"], dumps[50]["file"]]
