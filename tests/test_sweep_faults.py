"""Faults in scene folders: foreign, altered or pickle checkpoints; damaged results;
stale temporaries; locks; unwritable folders and full disks -- each gives one clear line."""

import errno
import io
import json
import os
import pickle
import shutil
import subprocess
import sys
import time

import numpy as np
import pandas as pd
import pytest

from shearjam.cli import main as cli_main
from shearjam.errors import InputError, ShearjamError
from shearjam.sweep import runner as runner_module
from shearjam.sweep.runner import run_scene
from shearjam.sweep.scene import Scene
from shearjam.sweep.sweep import Sweep, collect_results, run_sweep

TINY = dict(n=32, rate=1e-1, warmup_strain=0.2, production_strain=3.0, observables=("msd", "stress"),
            relax_steps=300, checkpoint_strain=0.5)
A = Scene(phi=0.84, seed=1, **TINY)
B = Scene(phi=0.86, seed=1, **TINY)

TWO_SCENES = """
[scene]
n = 32
warmup_strain = 0.2
observables = ["msd", "stress"]
relax_steps = 300
checkpoint_strain = 0.5
[grid]
phi = [0.84, 0.86]
rate = [1e-1]
[production_strain]
default = 3.0
"""


class _Abort(Exception):
    pass


def _checkpoint_of(scene, folder, monkeypatch):
    """Run ``scene`` to its end but fail before its result: the folder keeps its last checkpoint."""
    def fail(*args, **kwargs):
        raise _Abort
    with monkeypatch.context() as m:
        m.setattr(runner_module, "_write_outputs", fail)
        with pytest.raises(_Abort):
            run_scene(scene, folder, progress=False)
    (path,) = [folder / f for f in os.listdir(folder) if f.startswith("checkpoint.")]
    return path


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished real scene folder, copied fresh for each test that damages it."""
    folder = tmp_path_factory.mktemp("finished") / A.name
    run_scene(A, folder, progress=False)
    return folder


@pytest.fixture
def damaged(finished, tmp_path):
    folder = tmp_path / "sweep" / A.name
    shutil.copytree(finished, folder)
    return folder


def test_checkpoint_of_another_scene_is_refused(tmp_path, monkeypatch):
    ckpt = _checkpoint_of(A, tmp_path / "a", monkeypatch)
    (tmp_path / "b").mkdir()
    shutil.copy(ckpt, tmp_path / "b" / ckpt.name)  # no scene.toml in b: only the checkpoint can tell
    with pytest.raises(InputError, match=r"belongs to another scene \(different phi\)"):
        run_scene(B, tmp_path / "b", progress=False)
    assert not (tmp_path / "b" / "result.json").exists()


def test_altered_checkpoint_bytes_are_refused(tmp_path, monkeypatch):
    ckpt = _checkpoint_of(A, tmp_path / "a", monkeypatch)
    good = ckpt.read_bytes()
    size = len(good)
    for fraction in (0.05, 0.2, 0.4, 0.6, 0.8, 0.95):
        at = int(fraction * size)
        bad = bytearray(good)
        bad[at] ^= 0x40
        ckpt.write_bytes(bytes(bad))
        with pytest.raises(InputError, match=f"{ckpt}.*delete it"):
            run_scene(A, tmp_path / "a", progress=False)
        assert not (tmp_path / "a" / "result.json").exists(), f"byte {at} flipped gave a result"


class _Marker:
    """Unpickling this creates a file: proof that loading ran code."""

    def __init__(self, path):
        self.path = path

    def __reduce__(self):
        return (open, (self.path, "w"))


@pytest.mark.parametrize("name", ["checkpoint.pkl", "checkpoint.npz"])
def test_pickle_checkpoint_is_refused_unloaded(tmp_path, name):
    folder = tmp_path / "a"
    folder.mkdir()
    (folder / "scene.toml").write_text(A.to_toml())
    marker = tmp_path / "code-ran"
    (folder / name).write_bytes(pickle.dumps({"format": 1, "x": _Marker(str(marker))}))
    with pytest.raises(InputError, match="pickle") as err:
        run_scene(A, folder, progress=False)
    assert "\n" not in str(err.value) and "delete" in str(err.value)
    assert not marker.exists(), "the pickle was loaded (and could run code)"


def _truncate(path):
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])


def _zero(path):
    path.write_bytes(bytes(path.stat().st_size))


def _drop_observables(path):
    data = json.loads(path.read_text())
    del data["observables"]
    path.write_text(json.dumps(data))


DAMAGE = {
    "truncated series": ("msd.csv", _truncate, "msd.csv does not match the sha256"),
    "zeroed series": ("stress.csv", _zero, "stress.csv does not match the sha256"),
    "deleted series": ("msd.csv", os.unlink, "msd.csv is missing"),
    "no observables": ("result.json", _drop_observables, "result.json has no observables"),
    "wrong JSON type": ("result.json", lambda p: p.write_text("[1, 2]"), "result.json is not a scene result"),
    "not JSON": ("result.json", lambda p: p.write_text('{"scene": '), "result.json is not valid JSON"),
}


@pytest.mark.parametrize("kind", sorted(DAMAGE))
def test_damaged_finished_scene_is_detected_with_the_file_named(kind, damaged):
    name, damage, message = DAMAGE[kind]
    damage(damaged / name)
    with pytest.raises(InputError, match=message) as err:
        run_scene(A, damaged, progress=False)
    assert str(damaged / name) in str(err.value) and "\n" not in str(err.value)
    with pytest.raises(InputError, match=message):
        collect_results(damaged.parent, write=False)


def test_sweep_reports_a_damaged_scene_and_keeps_the_others(damaged, tmp_path):
    sweep_file = tmp_path / "sweep.toml"
    sweep_file.write_text(TWO_SCENES)
    assert {s.name for s in Sweep.from_toml(sweep_file).scenes()} == {A.name, B.name}
    _truncate(damaged / "msd.csv")
    with pytest.raises(ShearjamError, match=r"1 of 2 scenes failed .*msd.csv does not match"):
        run_sweep(sweep_file, damaged.parent, progress=False)
    table = pd.read_csv(damaged.parent / "results.csv")
    assert table.phi.tolist() == [0.86]
    # reported, not rerun: the damaged file is left as it was for the user to look at
    assert not (damaged / "checkpoint.npz").exists()


def test_stale_temporaries_are_removed(damaged, tmp_path):
    (damaged / ".checkpoint.pkl.abc123.tmp").write_bytes(b"x" * 100)
    (damaged / ".result.json.zz.tmp").write_text("{")
    run_scene(A, damaged, progress=False)  # finished: read back, and the folder tidied
    assert not [f for f in os.listdir(damaged) if f.endswith(".tmp")]
    # an unfinished folder: the resumed run removes them too
    folder = tmp_path / "b"
    folder.mkdir()
    (folder / ".checkpoint.npz.q1.tmp").write_bytes(b"half")
    run_scene(B, folder, progress=False)
    assert not [f for f in os.listdir(folder) if f.endswith(".tmp")]


def test_write_lammps_dump_leaves_no_temporary_on_error(tmp_path):
    from shearjam.analysis import write_lammps_dump
    from shearjam.analysis.synthetic import sheared_random_walks
    path = tmp_path / "traj.dump"
    write_lammps_dump(path, sheared_random_walks(4, 2, seed=1))
    before = path.read_bytes()

    def frames_then_error():
        yield from sheared_random_walks(4, 2, seed=2)
        raise RuntimeError("stream broke")
    with pytest.raises(RuntimeError):
        write_lammps_dump(path, frames_then_error())
    assert os.listdir(tmp_path) == ["traj.dump"] and path.read_bytes() == before


_HOLD_LOCK = """
import sys, time
from shearjam.sweep.folder import SceneLock
with SceneLock(sys.argv[1]):
    print("locked", flush=True)
    time.sleep(60)
"""


def test_a_running_scene_is_locked_and_its_holder_named(tmp_path):
    folder = tmp_path / "a"
    folder.mkdir()
    holder = subprocess.Popen([sys.executable, "-c", _HOLD_LOCK, str(folder)], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked", holder.stderr.read()
        with pytest.raises(ShearjamError, match=f"being run by another process \\(pid {holder.pid} on host"):
            run_scene(A, folder, progress=False)
    finally:
        holder.kill()
        holder.wait()
    # the lock dies with its holder: the scene now runs
    result = run_scene(A, folder, progress=False)
    assert result["observables"]["pressure"] > 0
    assert ".lock" not in os.listdir(folder)


def _cli(args, capsys):
    status = cli_main(args)
    err = capsys.readouterr().err
    return status, err


def _one_line(err):
    # shearjam's own warnings (e.g. a relaxation cap) are one line each and may precede the error
    err = "".join(line for line in err.splitlines(keepends=True)
                  if not line.startswith("shearjam ") or ": warning: " not in line)
    return err.count("\n") == 1 and "Traceback" not in err


def test_cli_run_corrupt_checkpoint_is_one_line(tmp_path, monkeypatch, capsys):
    ckpt = _checkpoint_of(A, tmp_path / "a", monkeypatch)
    ckpt.write_bytes(ckpt.read_bytes()[:200])
    args = ["run", str(tmp_path / "a" / "scene.toml"), "--out", str(tmp_path / "a"), "--no-progress"]
    status, err = _cli(args, capsys)
    assert status == 2 and _one_line(err) and str(ckpt) in err, err


def test_cli_run_result_json_of_the_wrong_type_is_one_line(damaged, capsys):
    (damaged / "result.json").write_text('"done"')
    status, err = _cli(["run", str(damaged / "scene.toml"), "--out", str(damaged), "--no-progress"], capsys)
    assert status == 2 and _one_line(err) and "result.json is not a scene result (a JSON str" in err, err


def _failing(func, code, match):
    def wrapped(*args, **kwargs):
        target = str(args[0]) if args else ""
        if match in target:
            raise OSError(code, os.strerror(code))
        return func(*args, **kwargs)
    return wrapped


@pytest.mark.parametrize("code, where", [(errno.ENOSPC, "fsync"), (errno.EROFS, "open"),
                                         (errno.EACCES, "open"), (errno.EACCES, "makedirs")])
def test_cli_run_unwritable_output_is_one_line(tmp_path, monkeypatch, capsys, code, where):
    out = tmp_path / "out"
    if where == "fsync":
        # a full disk shows on the first flush to it
        monkeypatch.setattr(os, "fsync", lambda fd: (_ for _ in ()).throw(OSError(code, os.strerror(code))))
    else:
        monkeypatch.setattr(os, where, _failing(getattr(os, where), code, str(out)))
    args = ["run", "--n", "32", "--phi", "0.84", "--rate", "0.1", "--production-strain", "1",
            "--warmup-strain", "0.1", "--observables", "stress", "--out", str(out / "s"), "--no-progress"]
    status, err = _cli(args, capsys)
    assert status == 2 and _one_line(err) and os.strerror(code) in err and str(out) in err, err


def test_sweep_results_csv_on_a_full_disk_is_one_line(tmp_path, monkeypatch, capsys):
    from shearjam import _atomic
    sweep_file = tmp_path / "sweep.toml"
    sweep_file.write_text('[scene]\nn = 32\nobservables = ["stress"]\nrelax_steps = 100\n'
                          'warmup_strain = 0.1\n[grid]\nphi = [0.84]\nrate = [0.1]\n'
                          '[production_strain]\ndefault = 1.0\n')
    replace = _atomic.os.replace

    def no_space_for_results(src, dst):
        if str(dst).endswith("results.csv"):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return replace(src, dst)
    monkeypatch.setattr(_atomic.os, "replace", no_space_for_results)
    status, err = _cli(["sweep", str(sweep_file), "--out", str(tmp_path / "out"), "--no-progress"], capsys)
    assert status == 2 and _one_line(err) and "results.csv: No space left on device" in err, err
    assert not [f for f in os.listdir(tmp_path / "out") if f.endswith(".tmp")]


def test_second_sweep_leaves_a_running_scene_to_its_holder(tmp_path):
    sweep_file = tmp_path / "sweep.toml"
    sweep_file.write_text(TWO_SCENES)
    folder = tmp_path / "out" / A.name
    folder.mkdir(parents=True)
    holder = subprocess.Popen([sys.executable, "-c", _HOLD_LOCK, str(folder)], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked", holder.stderr.read()
        with pytest.raises(ShearjamError, match=rf"1 scene\(s\) are being run by another process \(first: "
                                                rf"{A.name}, pid {holder.pid} on host"):
            run_sweep(sweep_file, tmp_path / "out", progress=False)
    finally:
        holder.kill()
        holder.wait()
    assert pd.read_csv(tmp_path / "out" / "results.csv").phi.tolist() == [0.86]
    assert not (folder / "result.json").exists() and not (folder / "checkpoint.npz").exists()


def interrupted_runner(scene, folder, progress=False):
    """Finishes phi 0.84; Ctrl-C arrives while phi 0.86 runs."""
    if scene.phi == 0.86:
        raise KeyboardInterrupt
    return run_scene(scene, folder, progress=progress)


def test_ctrl_c_in_a_one_process_sweep_writes_results_and_says_so(tmp_path):
    from shearjam.sweep import SweepInterrupted
    sweep_file = tmp_path / "sweep.toml"
    sweep_file.write_text(TWO_SCENES)
    with pytest.raises(SweepInterrupted) as err:
        run_sweep(sweep_file, tmp_path / "out", progress=False, runner=interrupted_runner)
    assert (err.value.finished, err.value.total) == (1, 2) and err.value.note == ""
    assert pd.read_csv(err.value.results_path).phi.tolist() == [0.84]


def test_a_finished_scene_is_read_from_a_read_only_folder(damaged, monkeypatch):
    expected = json.loads((damaged / "result.json").read_text())

    def read_only(*args, **kwargs):
        raise OSError(errno.EROFS, os.strerror(errno.EROFS))
    for name in ("open", "unlink", "makedirs"):  # no lock file, no tidying, no folder can be made
        monkeypatch.setattr(os, name, read_only)
    assert run_scene(A, damaged, progress=False) == expected
