"""Scene files: validation up front, one-line errors, exit status 2."""

import subprocess
import sys

import pytest

from shearjam.cli import main
from shearjam.sweep.scene import Scene

GOOD = 'n = 32\nphi = 0.84\nrate = 1e-2\nproduction_strain = 2.0\nobservables = ["stress"]\n'

BAD = [
    (GOOD + "temperature = 1.0\n", "unknown key(s) 'temperature'"),
    (GOOD.replace("n = 32", "n = 33"), "n must be even"),
    (GOOD.replace("n = 32", "n = 1"), "n must be an integer >= 2"),
    (GOOD.replace("phi = 0.84", "phi = 1.3"), "phi must be in (0, 1)"),
    (GOOD.replace("phi = 0.84", "phi = 0"), "phi must be in (0, 1)"),
    (GOOD.replace("rate = 1e-2", "rate = -1e-3"), "rate must be > 0"),
    (GOOD.replace("production_strain = 2.0", "production_strain = -2.0"), "production_strain must be > 0"),
    (GOOD + "warmup_strain = -1\n", "warmup_strain must be >= 0"),
    (GOOD.replace('["stress"]', '["stress", "viscosity"]'), "unknown observable(s) 'viscosity'"),
    (GOOD + "dt = 0\n", "dt must be > 0"),
    (GOOD.replace("phi = 0.84\n", ""), "missing required key(s) phi"),
    (GOOD.replace('["stress"]', '["msd"]').replace("2.0", "0.5"), "msd needs production_strain > 1"),
    ("n = 32\nphi = \n", "not valid TOML"),
]


@pytest.mark.parametrize("text, message", BAD)
def test_bad_scene_rejected_in_process(tmp_path, capsys, text, message):
    path = tmp_path / "scene.toml"
    path.write_text(text)
    status = main(["run", str(path), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert status == 2
    assert message in err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert not (tmp_path / "out").exists()  # nothing written before validation


def test_bad_scene_subprocess_exit_2_no_traceback(tmp_path):
    path = tmp_path / "scene.toml"
    path.write_text(GOOD.replace("n = 32", "n = 33"))
    proc = subprocess.run([sys.executable, "-m", "shearjam", "run", str(path), "--out", str(tmp_path / "o")],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.strip() == f"shearjam run: error: {path}: n must be even (half small, half large disks), got 33"


def test_bad_sweep_subprocess_exit_2(tmp_path):
    path = tmp_path / "sweep.toml"
    path.write_text("[scene]\nn = 32\n[grid]\nphi = [0.8, 1.5]\nrate = [1e-2]\n")
    proc = subprocess.run([sys.executable, "-m", "shearjam", "sweep", str(path), "--out", str(tmp_path / "o")],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert "phi must be in (0, 1), got 1.5" in proc.stderr and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


def test_flags_override_file(tmp_path):
    from argparse import ArgumentParser
    from shearjam.sweep import cli_run
    path = tmp_path / "scene.toml"
    path.write_text(GOOD)
    parser = ArgumentParser()
    cli_run.add_arguments(parser)
    args = parser.parse_args([str(path), "--out", "x", "--phi", "0.86", "--observables", "msd,stress"])
    scene = cli_run.scene_from_args(args)
    assert scene.phi == 0.86 and scene.n == 32 and scene.observables == ("msd", "stress")


def test_cost_model():
    s = Scene(n=512, phi=0.84, rate=1e-4, dt=0.1, warmup_strain=1.0, production_strain=2.0)
    assert s.total_steps == 300000  # (1 + 2) / (1e-4 * 0.1)
    assert s.cost == 512 * 300000
    assert s.interval_steps("msd") == 1600  # default 0.016 strain = 0.016 / (1e-4 * 0.1) steps


def test_unstable_time_step_rejected_before_any_work(tmp_path, capsys):
    path = tmp_path / "scene.toml"
    path.write_text(GOOD.replace("phi = 0.84", "phi = 0.88") + "dt = 1.5\nallow_large_strain_step = true\n")
    status = main(["run", str(path), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert status == 2 and err.count("\n") == 1
    assert "dt = 1.5 exceeds the explicit-Euler limit" in err and "try dt <=" in err
    assert not (tmp_path / "out").exists()
    # a stiffer contact law makes the default dt unstable too
    path.write_text(GOOD.replace("phi = 0.84", "phi = 0.88") + "k = 30.0\n")
    assert main(["run", str(path), "--out", str(tmp_path / "out")]) == 2
    assert "exceeds the explicit-Euler limit" in capsys.readouterr().err
