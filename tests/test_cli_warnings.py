"""shearjam's own warnings reach the command line as one line each."""

from shearjam.cli import main


def test_accuracy_warning_is_one_line_in_the_cli(tmp_path, capsys):
    scene = tmp_path / "fast.toml"
    # rate*dt = 0.1, allowed explicitly: the driver still warns about the accuracy
    scene.write_text("n = 16\nphi = 0.84\nrate = 1.0\nallow_large_strain_step = true\n"
                     "warmup_strain = 0.5\nproduction_strain = 1.0\nobservables = [\"stress\"]\n"
                     "relax_steps = 50\n")
    assert main(["run", str(scene), "--out", str(tmp_path / "out"), "--no-progress"]) == 0
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if "warning" in line.lower()]
    assert lines, err
    assert all(line.startswith("shearjam run: warning: ") for line in lines), err
    assert any("rate*dt" in line or "strain per step" in line for line in lines), err
    assert "warnings.warn" not in err and "Warning:" not in err
