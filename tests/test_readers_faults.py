"""Issue 9, reader side: ``shearjam analyze`` faults give one clear line (exit 2), and a
rate or time step the dump's own tilt history contradicts is refused.

Each test here failed before the fix (a traceback, a misleading message, or exit 0 with a
D/rate ten times off)."""

import gzip
import json

import numpy as np
import pytest

from shearjam.analysis import read_trajectory, write_lammps_dump
from shearjam.analysis.synthetic import sheared_random_walks
from shearjam.cli import main
from shearjam.errors import InputError, TrajectoryError

RATE = 0.01


def _walk_dump(path, n_frames=60, diffusivity=0.01):
    write_lammps_dump(path, sheared_random_walks(40, n_frames, box_length=8.0, rate=RATE,
                                                 frame_time=1.0, diffusivity=diffusivity, seed=3))
    return str(path)


def _analyze(capsys, *args):
    code = main(["analyze", *map(str, args)])
    out, err = capsys.readouterr()
    return code, out, err


def _one_line_error(err):
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


def test_rate_ten_times_off_is_refused_by_the_tilt_history(tmp_path, capsys):
    dump = _walk_dump(tmp_path / "w.dump", n_frames=200)
    options = ["--timestep", 1.0, "--velocities", "nonaffine", "--discard-strain", 0.1,
               "--window", "0.05,0.5", "--json"]
    code, out, err = _analyze(capsys, dump, "--rate", RATE, *options)
    assert code == 0, err
    # the walks' D/rate is 0.01 / 0.01 = 1; before the fix rate/10 gave 10.3 with exit 0
    assert json.loads(out)["D_over_rate"] == pytest.approx(1.0, abs=0.15)
    code, out, err = _analyze(capsys, dump, "--rate", RATE / 10, *options)
    assert code == 2 and out == "", (out, err)
    line = _one_line_error(err)
    assert "box tilt gives a strain rate of 0.01 " in line and dump in line and "(10 x rate)" in line


def test_timestep_ten_times_off_is_refused(tmp_path):
    dump = _walk_dump(tmp_path / "w.dump")
    with pytest.raises(InputError, match=r"strain rate of 0\.001 .*\(0\.1 x rate\)"):
        list(read_trajectory(dump, rate=RATE, timestep=10.0, velocities="nonaffine"))
    # the right pair reads through; a tilt history that never changes cannot contradict
    assert len(list(read_trajectory(dump, rate=RATE, timestep=1.0, velocities="nonaffine"))) == 60


def test_truncated_gz_dump_is_one_line(tmp_path, capsys):
    dump = _walk_dump(tmp_path / "w.dump")
    data = gzip.compress(open(dump, "rb").read())
    bad = tmp_path / "w.dump.gz"
    bad.write_bytes(data[: len(data) // 2])
    code, _, err = _analyze(capsys, bad, "--rate", RATE, "--timestep", 1.0)
    assert code == 2
    line = _one_line_error(err)
    assert str(bad) in line and "truncated" in line and "frame " in line


def test_non_gzip_gz_dump_is_one_line(tmp_path, capsys):
    dump = _walk_dump(tmp_path / "w.dump")
    bad = tmp_path / "plain.dump.gz"
    bad.write_bytes(open(dump, "rb").read())
    code, _, err = _analyze(capsys, bad, "--rate", RATE, "--timestep", 1.0)
    assert code == 2
    line = _one_line_error(err)
    assert str(bad) in line and "not a gzip file" in line


def test_decreasing_timesteps_are_named_not_no_steady_state(tmp_path, capsys):
    frames = list(sheared_random_walks(20, 30, box_length=8.0, rate=RATE, seed=1))
    # a restarted run appended to an old dump: steps 0..29 then 10..29 again
    again = list(sheared_random_walks(20, 30, box_length=8.0, rate=RATE, seed=1))[10:]
    path = tmp_path / "appended.dump"
    write_lammps_dump(path, frames + again)
    code, _, err = _analyze(capsys, path, "--rate", RATE, "--timestep", 1.0,
                            "--discard-strain", 0.05, "--velocities", "nonaffine")
    assert code == 2
    line = _one_line_error(err)
    assert "no steady-state" not in line
    assert "frame 30" in line and "timestep 10 does not follow timestep 29" in line
    with pytest.raises(TrajectoryError) as info:
        list(read_trajectory(path, velocities="nonaffine"))
    assert info.value.frame == 30


def test_dump_error_frame_is_the_file_frame_and_names_the_file(tmp_path, capsys):
    frames = list(sheared_random_walks(20, 40, box_length=8.0, rate=RATE, seed=2))
    # a frame missing at file frame 25 (steps 0..24, 26..40): unequal spacing there
    kept = frames[:25] + frames[26:]
    path = tmp_path / "gap.dump"
    write_lammps_dump(path, kept)
    code, _, err = _analyze(capsys, path, "--rate", RATE, "--timestep", 1.0,
                            "--discard-strain", 0.1, "--velocities", "nonaffine")
    assert code == 2
    line = _one_line_error(err)
    # discard 0.1 = 10 frames: the accumulator's own count would say frame 15
    assert f"{path}: frame 25 (step 26):" in line and "not equally spaced" in line
    assert "frame 15" not in line


def test_times_that_go_back_are_refused_for_any_source():
    frames = list(sheared_random_walks(10, 6, rate=RATE, seed=0))
    frames[4].time = frames[2].time
    with pytest.raises(InputError, match="frame 4 .* not after frame 3"):
        list(read_trajectory(frames))


def test_mislabelled_velocities_warn_and_right_labels_do_not(tmp_path):
    from shearjam.analysis.reader_options import VelocityConventionWarning
    # the walks' velocities are non-affine; a small D makes the slope measurable
    dump = _walk_dump(tmp_path / "w.dump", n_frames=30, diffusivity=1e-4)
    with pytest.warns(VelocityConventionWarning, match="look non-affine"):
        list(read_trajectory(dump, rate=RATE, timestep=1.0))
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error", VelocityConventionWarning)
        list(read_trajectory(dump, rate=RATE, timestep=1.0, velocities="nonaffine"))
    # the same velocities made total (affine flow added) and read as non-affine
    frames = list(sheared_random_walks(40, 30, box_length=8.0, rate=RATE, diffusivity=1e-4,
                                       seed=3))
    nonaffine = [fr.velocities.copy() for fr in frames]
    for fr in frames:
        fr.velocities = fr.velocities.copy()
        fr.velocities[:, 0] += RATE * fr.positions[:, 1]
    write_lammps_dump(tmp_path / "total.dump", frames)
    with pytest.warns(VelocityConventionWarning, match="look total"):
        list(read_trajectory(tmp_path / "total.dump", rate=RATE, timestep=1.0,
                             velocities="nonaffine"))
    with warnings.catch_warnings():
        warnings.simplefilter("error", VelocityConventionWarning)
        traj = list(read_trajectory(tmp_path / "total.dump", rate=RATE, timestep=1.0))
    np.testing.assert_allclose(traj[5].velocities, nonaffine[5], atol=1e-8)


def test_corrupt_gsd_is_one_line(tmp_path, capsys):
    pytest.importorskip("gsd.hoomd")
    from shearjam.analysis.gsd_reader import write_gsd
    good = tmp_path / "run.gsd"
    write_gsd(good, sheared_random_walks(20, 5, box_length=8.0, rate=RATE, seed=1))
    data = good.read_bytes()
    for name, content in (("garbage.gsd", b"not a gsd file at all" * 10),
                          ("cut.gsd", data[: len(data) // 2])):
        bad = tmp_path / name
        bad.write_bytes(content)
        code, _, err = _analyze(capsys, bad, "--rate", RATE, "--timestep", 1.0)
        assert code == 2, err
        line = _one_line_error(err)
        assert str(bad) in line
