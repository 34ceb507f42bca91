"""The real scene runner: outputs and provenance, kill -9 and resume == uninterrupted,
a real sweep on a Dask LocalCluster == the same sweep on local processes."""

import json
import math
import os
import signal
import subprocess
import sys
import time

import pandas as pd
import pytest

from shearjam.errors import InputError
from shearjam.sweep.folder import load_checkpoint
from shearjam._provenance import code_revision
from shearjam.sweep.runner import _checkpoint_classes, run_scene
from shearjam.sweep.scene import Scene
from shearjam.sweep.sweep import Sweep, run_sweep

# Long enough (about 1e5 steps of 512 disks) that a kill lands mid-run, short enough for the suite.
KILL_SCENE = """\
n = 512
phi = 0.85
rate = 1e-3
seed = 3
warmup_strain = 0.5
production_strain = 10.0
observables = ["msd", "corr", "stress", "mobile"]
checkpoint_strain = 0.5
relax_steps = 2000
"""

SERIES = ["msd.csv", "corr.csv", "stress.csv", "mobile.csv"]


def _same(a, b):
    return a == b or (isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b))


def _assert_same_observables(a, b):
    assert a.keys() == b.keys()
    for key in a:
        assert _same(a[key], b[key]), f"{key}: {a[key]!r} != {b[key]!r}"


def _run_cli(args, **kwargs):
    return subprocess.Popen([sys.executable, "-m", "shearjam", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kwargs)


def test_small_scene_outputs(tmp_path):
    scene = Scene(n=32, phi=0.86, rate=5e-2, warmup_strain=0.5, production_strain=8.0,
                  observables=("msd", "stress"), relax_steps=500, seed=2)
    result = run_scene(scene, tmp_path / "s", progress=False)
    files = sorted(os.listdir(tmp_path / "s"))
    # only the requested observables are written; the checkpoint is gone
    assert files == ["convergence.csv", "msd.csv", "result.json", "scene.toml", "stress.csv"]
    obs = result["observables"]
    assert {"D_over_rate", "D_over_rate_err", "pressure", "pressure_err", "shear_stress",
            "shear_stress_err"} <= set(obs)
    assert "xi" not in obs and "mobile_fraction" not in obs
    prov = result["provenance"]
    assert prov["steps"] == scene.total_steps == round(8.5 / (5e-2 * 0.1))
    assert prov["strain"] == pytest.approx(8.5, abs=1e-9)
    assert prov["seed"] == 2 and prov["wall_s"] > 0 and prov["resumed"] is False
    assert prov["shearjam_version"]
    assert prov["git_commit"] == code_revision()
    # repulsive contacts under positive shear: p > 0 and sigma > 0 (paper signs)
    assert obs["pressure"] > 0 and obs["shear_stress"] > 0
    stress = pd.read_csv(tmp_path / "s" / "stress.csv")
    assert stress.pressure.mean() == pytest.approx(obs["pressure"], rel=1e-12)
    # a finished folder is not run again: same result, no new work
    again = run_scene(scene, tmp_path / "s", progress=False)
    assert again == json.loads((tmp_path / "s" / "result.json").read_text())


def test_kill_9_then_resume_equals_uninterrupted(tmp_path):
    scene_file = tmp_path / "scene.toml"
    scene_file.write_text(KILL_SCENE)
    ref = run_scene(Scene.from_toml(scene_file), tmp_path / "ref", progress=False)

    out = tmp_path / "killed"
    proc = _run_cli(["run", str(scene_file), "--out", str(out), "--no-progress"])
    ckpt = out / "checkpoint.npz"
    scene = Scene.from_toml(scene_file)
    classes = _checkpoint_classes(scene)
    state = None
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None:
        try:
            state = load_checkpoint(out, scene, classes)
        except InputError:  # the folder may not exist yet
            state = None
        if state is not None and state["phase"] == "production" and state["phase_steps_done"] > 0:
            break
        time.sleep(0.005)
    assert proc.poll() is None, "the run finished before it could be killed: make KILL_SCENE longer"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL
    assert not (out / "result.json").exists()
    assert ckpt.exists()
    killed_at = state["phase_steps_done"]
    assert 0 < killed_at < Scene.from_toml(scene_file).production_steps

    proc = _run_cli(["run", str(scene_file), "--out", str(out), "--no-progress"])
    stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 0, stderr
    resumed = json.loads((out / "result.json").read_text())
    assert resumed["provenance"]["resumed"] is True
    _assert_same_observables(ref["observables"], resumed["observables"])
    for name in SERIES:
        assert (tmp_path / "ref" / name).read_bytes() == (out / name).read_bytes(), name
    assert not ckpt.exists()


SWEEP = """
[scene]
n = 32
warmup_strain = 0.5
observables = ["msd", "corr", "stress"]
relax_steps = 500
[grid]
phi = [0.80, 0.88]
rate = [5e-2, 1e-1]
[production_strain]
default = 7.0
"""

_RUN_DEPENDENT = ["wall_s", "host", "resumed"]


def test_sweep_dask_local_cluster_equals_local_processes(tmp_path):
    pytest.importorskip("dask.distributed")
    path = tmp_path / "sweep.toml"
    path.write_text(SWEEP)
    pool = run_sweep(path, tmp_path / "pool", workers=2, progress=False)
    dask = run_sweep(path, tmp_path / "dask", workers=1, scheduler="local", progress=False,
                     dask_kwargs={"processes": False})
    assert len(pool) == len(Sweep.from_toml(path).scenes()) == 4
    pd.testing.assert_frame_equal(pool.drop(columns=_RUN_DEPENDENT), dask.drop(columns=_RUN_DEPENDENT))
    assert pool.pressure.notna().all() and pool.xi.notna().any()
    on_disk = pd.read_csv(tmp_path / "dask" / "results.csv")
    assert len(on_disk) == 4
    for name in ("msd.csv", "corr.csv", "stress.csv"):
        for scene in Sweep.from_toml(path).scenes():
            a = (tmp_path / "pool" / scene.name / name).read_bytes()
            b = (tmp_path / "dask" / scene.name / name).read_bytes()
            assert a == b, (scene.name, name)


def test_code_revision_names_the_checkout_commit():
    import shearjam
    root = os.path.dirname(os.path.dirname(os.path.abspath(shearjam.__file__)))
    try:
        head = subprocess.run(["git", "-C", root, "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, check=True).stdout.strip()
        top = subprocess.run(["git", "-C", root, "rev-parse", "--show-toplevel"], capture_output=True,
                             text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("shearjam does not run from a git checkout here")
    if os.path.realpath(top) != os.path.realpath(root):
        assert code_revision() == "unknown"   # an installed copy inside another repository
    else:
        assert code_revision().split("+")[0] == head
