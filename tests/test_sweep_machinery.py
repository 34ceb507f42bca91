"""Sweep machinery with a stand-in scene runner: grid expansion, strain tables,
skipping finished scenes, Dask LocalCluster == local processes, atomic files.

The stand-in (below, tests only) writes a deterministic fake result so that the
machinery is tested without the simulator's cost; the real runner is tested in
test_sweep_runner.py.
"""

import os

import numpy as np
import pandas as pd
import pytest

from shearjam.errors import InputError
from shearjam import _state
from shearjam._atomic import atomic_write_csv, atomic_write_json, atomic_write_text
from shearjam.sweep.scene import Scene
from shearjam.sweep.sweep import Sweep, collect_results, run_sweep

SWEEP_TOML = """
[scene]
n = 32
dt = 0.1
warmup_strain = 0.5
observables = ["stress"]

[grid]
phi = [0.80, 0.86]
rate = [1e-2, 1e-1]
seed = [1, 2]

[production_strain]
default = 4.0
"1e-2" = 2.0
"""


def standin_runner(scene, folder, progress=False):
    """A fake scene: deterministic numbers from its parameters; logs each call."""
    os.makedirs(folder, exist_ok=True)
    atomic_write_text(os.path.join(folder, "scene.toml"), scene.to_toml())
    with open(os.path.join(folder, "calls.log"), "a") as fh:
        fh.write("run\n")
    rng = np.random.default_rng([scene.seed, int(scene.phi * 1e4), int(-np.log10(scene.rate) * 100)])
    result = {"scene": scene.to_dict(),
              "provenance": {"steps": scene.total_steps, "seed": scene.seed},
              "observables": {"pressure": float(rng.random()), "pressure_err": 0.01}}
    # atomically, as the real runner does: the sweep reads finished results while others run
    atomic_write_json(os.path.join(folder, "result.json"), result)
    return result


@pytest.fixture
def sweep_file(tmp_path):
    path = tmp_path / "sweep.toml"
    path.write_text(SWEEP_TOML)
    return path


def test_grid_and_strain_table(sweep_file):
    sweep = Sweep.from_toml(sweep_file)
    scenes = sweep.scenes()
    assert len(scenes) == 2 * 2 * 2
    strains = {(s.rate): s.production_strain for s in scenes}
    assert strains == {1e-2: 2.0, 1e-1: 4.0}
    s = scenes[0]
    assert (s.phi, s.rate, s.seed) == (0.80, 1e-2, 1)
    # cost model: steps = strain / (rate dt)
    assert s.production_steps == round(2.0 / (1e-2 * 0.1)) == 2000
    assert s.warmup_steps == 500


def test_max_steps_caps_low_rates(tmp_path):
    text = SWEEP_TOML.replace('[production_strain]\ndefault = 4.0\n"1e-2" = 2.0\n',
                              "[production_strain]\ndefault = 4.0\n[limits]\nmax_steps = 1000\n")
    path = tmp_path / "s.toml"
    path.write_text(text)
    sweep = Sweep.from_toml(path)
    # rate 1e-2: 1000 steps = strain 1.0 < 4; rate 1e-1: 1000 steps = strain 10 > 4
    assert sweep.strain_for_rate(1e-2) == pytest.approx(1.0)
    assert sweep.strain_for_rate(1e-1) == 4.0


@pytest.mark.parametrize("text, message", [
    ("[grid]\nphi=[0.8]\n", "rate must be a non-empty list"),
    ("[grid]\nphi=[0.8]\nrate=[1e-2]\n[scene]\nn=33\n", "n must be even"),
    ("[grid]\nphi=[1.2]\nrate=[1e-2]\n[scene]\nn=32\n", "phi must be in (0, 1)"),
    ("[grid]\nphi=[0.8]\nrate=[1e-2]\n[scene]\nn=32\nbogus=1\n", "unknown key(s) 'bogus'"),
    ("[grid]\nphi=[0.8]\nrate=[1e-2]\n[scene]\nn=32\n[production_strain]\n\"1e-3\"=2\n",
     "no entry for rate 0.01"),
    ("[grid]\nphi=[0.8]\nrate=[1e-2]\n[scene]\nn=32\nwarmup_strain=-1\n", "warmup_strain must be >= 0"),
    ("[gird]\nphi=[0.8]\n", "unknown key(s)/table(s) 'gird'"),
])
def test_bad_sweep_files(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(InputError) as err:
        Sweep.from_toml(path)
    assert message in str(err.value)
    assert "\n" not in str(err.value)


def test_rerun_skips_finished_scenes(tmp_path, sweep_file):
    out = tmp_path / "out"
    first = run_sweep(sweep_file, out, workers=1, progress=False, runner=standin_runner)
    assert len(first) == 8
    # remove one result: only that scene runs again
    victim = Sweep.from_toml(sweep_file).scenes()[3]
    os.unlink(out / victim.name / "result.json")
    second = run_sweep(sweep_file, out, workers=1, progress=False, runner=standin_runner)
    calls = {s.name: (out / s.name / "calls.log").read_text().count("run")
             for s in Sweep.from_toml(sweep_file).scenes()}
    assert calls.pop(victim.name) == 2
    assert set(calls.values()) == {1}
    pd.testing.assert_frame_equal(first, second)
    on_disk = pd.read_csv(out / "results.csv")
    assert len(on_disk) == 8 and np.allclose(on_disk.pressure, first.pressure, rtol=1e-15)


def test_changed_scene_refuses_old_folder(tmp_path, sweep_file):
    out = tmp_path / "out"
    run_sweep(sweep_file, out, workers=1, progress=False, runner=standin_runner)
    sweep_file.write_text(SWEEP_TOML.replace("default = 4.0", "default = 8.0"))
    with pytest.raises(InputError, match="different production_strain"):
        run_sweep(sweep_file, out, workers=1, progress=False, runner=standin_runner)


def test_dask_local_cluster_equals_process_pool(tmp_path, sweep_file):
    pytest.importorskip("dask.distributed")
    pool = run_sweep(sweep_file, tmp_path / "pool", workers=2, progress=False, runner=standin_runner)
    dask = run_sweep(sweep_file, tmp_path / "dask", workers=1, scheduler="local", progress=False,
                     runner=standin_runner, dask_kwargs={"processes": False})
    assert len(pool) == 8
    pd.testing.assert_frame_equal(pool, dask)


def test_atomic_writes_leave_no_temporary(tmp_path):
    atomic_write_text(tmp_path / "a.txt", "hello")
    atomic_write_csv(tmp_path / "t.csv", pd.DataFrame({"x": [0.1, 1 / 3]}))
    _state.save(tmp_path / "c.npz", {"a": np.arange(3)}, classes=())
    assert sorted(os.listdir(tmp_path)) == ["a.txt", "c.npz", "t.csv"]
    assert pd.read_csv(tmp_path / "t.csv").x.tolist() == [0.1, 1 / 3]
    assert _state.load(tmp_path / "c.npz", classes=())[0]["a"].tolist() == [0, 1, 2]
    with pytest.raises(FileNotFoundError):
        _state.load(tmp_path / "missing.npz", classes=())

    class Boom:
        pass
    with pytest.raises(TypeError, match="cannot be stored"):
        _state.save(tmp_path / "c.npz", {"x": Boom()}, classes=())
    # the old file survives a failed write, and no temporary is left behind
    assert _state.load(tmp_path / "c.npz", classes=())[0]["a"].tolist() == [0, 1, 2]
    assert sorted(os.listdir(tmp_path)) == ["a.txt", "c.npz", "t.csv"]


def test_scene_toml_round_trip(tmp_path):
    scene = Scene(n=64, phi=0.84, rate=1e-3, observables=("msd", "stress"), seed=3)
    path = tmp_path / "s.toml"
    path.write_text(scene.to_toml())
    assert Scene.from_toml(path) == scene


def test_collect_results_reads_every_finished_folder(tmp_path, sweep_file):
    out = tmp_path / "out"
    run_sweep(sweep_file, out, workers=1, progress=False, runner=standin_runner)
    table = collect_results(out, write=False)
    assert len(table) == 8 and {"phi", "rate", "seed", "pressure", "steps"} <= set(table.columns)


def test_atomic_files_get_the_ordinary_mode(tmp_path):
    mask = os.umask(0o022)
    os.umask(mask)
    atomic_write_text(tmp_path / "a.txt", "x")
    with open(tmp_path / "b.txt", "w") as fh:
        fh.write("x")
    assert (os.stat(tmp_path / "a.txt").st_mode & 0o777) == (os.stat(tmp_path / "b.txt").st_mode & 0o777)


def failing_runner(scene, folder, progress=False):
    """Stand-in that fails for phi = 0.86 and works otherwise."""
    if scene.phi == 0.86:
        raise RuntimeError("simulated instability")
    return standin_runner(scene, folder, progress)


@pytest.mark.parametrize("workers", [1, 2])
def test_failed_scene_does_not_stop_the_others(tmp_path, sweep_file, workers):
    from shearjam.errors import ShearjamError
    out = tmp_path / "out"
    with pytest.raises(ShearjamError, match=r"4 of 8 scenes failed .* RuntimeError: simulated instability"):
        run_sweep(sweep_file, out, workers=workers, progress=False, runner=failing_runner)
    table = pd.read_csv(out / "results.csv")
    assert sorted(table.phi.unique()) == [0.80] and len(table) == 4
    # a rerun runs only the failed scenes
    final = run_sweep(sweep_file, out, workers=1, progress=False, runner=standin_runner)
    assert len(final) == 8
    ran_twice = [d for d in os.listdir(out) if (out / d / "calls.log").exists()
                 and (out / d / "calls.log").read_text().count("run") > 1]
    assert ran_twice == []


@pytest.mark.parametrize("order", ["longest", "shortest"])
def test_scenes_start_longest_or_shortest_first(tmp_path, sweep_file, order):
    from shearjam.sweep.runner import run_scene
    started = []

    def recording_runner(scene, folder, progress=False):
        started.append(scene.cost)
        return run_scene(scene, folder, progress=progress)

    run_sweep(Sweep.from_toml(sweep_file), tmp_path / order, workers=1, progress=False,
              runner=recording_runner, order=order)
    assert len(started) == 8 and len(set(started)) > 1
    assert started == sorted(started, reverse=(order == "longest"))


def test_unknown_order_is_refused(tmp_path, sweep_file):
    with pytest.raises(InputError, match="order"):
        run_sweep(Sweep.from_toml(sweep_file), tmp_path / "x", order="random")
