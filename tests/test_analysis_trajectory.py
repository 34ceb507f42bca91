"""Readers and unwrapping of shearjam.analysis: LAMMPS dumps, ASE files, arrays."""

import gzip

import numpy as np
import pytest

from shearjam.analysis import (iter_lammps_dump, read_trajectory, write_lammps_dump)
from shearjam.analysis.synthetic import sheared_random_walks
from shearjam.errors import InputError, TrajectoryError
from shearjam.frame import Frame


def _walk(images=True, n_frames=60, **kw):
    opts = dict(box_length=8.0, rate=0.05, frame_time=1.0, diffusivity=0.02, seed=3,
                true_displacements=True)
    opts.update(kw)
    return list(sheared_random_walks(20, n_frames, images=images, **opts))


def test_synthetic_walk_flips_its_tilt():
    frames = _walk()
    xy = np.array([f.box[2] for f in frames])
    assert np.all(np.abs(xy) <= 4.0 + 1e-12)
    assert np.sum(np.abs(np.diff(xy)) > 4.0) >= 1, "the test trajectory must flip its tilt"


@pytest.mark.parametrize("images", [True, False])
def test_unwrapping_recovers_the_true_nonaffine_displacement_across_flips(images, tmp_path):
    frames = _walk(images=images)
    path = tmp_path / "walk.dump"
    write_lammps_dump(path, frames)
    read = list(read_trajectory(path, timestep=1.0, rate=0.05))
    assert len(read) == len(frames)
    for mine, true in zip(read, frames):
        assert mine.strain == pytest.approx(true.strain, abs=1e-9)
        np.testing.assert_allclose(mine.nonaffine_displacement, true.info["true_nonaffine"],
                                   atol=1e-7)
    if images:
        assert read[0].image is not None
    else:
        assert read[0].image is None


def test_image_flags_not_updated_at_flips_are_repaired():
    # a code that keeps ix at a tilt flip: its x + ix Lx + iy xy jumps by -iy Lx there
    frames = _walk(images=True)
    offset = np.zeros(20, dtype=np.int64)
    for prev, f in zip(frames[:-1], frames[1:]):
        if abs(f.box[2] - prev.box[2]) > 4.0:
            offset += f.image[:, 1] * int(np.round((prev.box[2] - f.box[2]) / 8.0))
        f.image = f.image - np.column_stack([offset, np.zeros(20, dtype=np.int64)])
    assert np.any(offset), "the walk must have flipped with particles at iy != 0"
    read = list(read_trajectory(frames))
    assert sum(f.info.get("image_flip_corrections", 0) for f in read) > 0
    for mine in read:
        np.testing.assert_allclose(mine.nonaffine_displacement, mine.info["true_nonaffine"],
                                   atol=1e-9)


def test_frames_in_memory_unwrap_like_the_file(tmp_path):
    frames = _walk(images=False)
    direct = list(read_trajectory(frames))
    for mine, true in zip(direct, frames):
        np.testing.assert_allclose(mine.nonaffine_displacement, true.info["true_nonaffine"],
                                   atol=1e-9)


def test_rows_are_sorted_by_id_and_bounding_box_is_converted(tmp_path):
    # negative tilt, nonzero origin, shuffled rows, scaled coordinates
    lx, ly, xy, xlo, ylo = 10.0, 8.0, -3.0, -5.0, 2.0
    rng = np.random.default_rng(0)
    s = rng.uniform(0, 1, size=(6, 2))
    x = xlo + s[:, 0] * lx + s[:, 1] * xy
    y = ylo + s[:, 1] * ly
    order = np.array([3, 0, 5, 1, 4, 2])
    lines = ["ITEM: TIMESTEP", "7", "ITEM: NUMBER OF ATOMS", "6",
             "ITEM: BOX BOUNDS xy xz yz pp pp pp",
             f"{xlo + min(0, xy)} {xlo + lx + max(0, xy)} {xy}", f"{ylo} {ylo + ly} 0", "-0.5 0.5 0",
             "ITEM: ATOMS id type xs ys zs vx vy diameter"]
    for k in order:
        lines.append(f"{k + 1} 1 {float(s[k, 0])!r} {float(s[k, 1])!r} 0 {k + 0.5} {-k} {1.0 + 0.1 * k}")
    path = tmp_path / "box.lammpstrj"
    path.write_text("\n".join(lines) + "\n")
    (frame,) = list(iter_lammps_dump(path, timestep=0.5, rate=0.1))
    assert frame.box == pytest.approx((lx, ly, xy))
    assert frame.step == 7 and frame.time == pytest.approx(3.5)
    np.testing.assert_array_equal(frame.ids, np.arange(1, 7))
    np.testing.assert_allclose(frame.positions, np.column_stack([x - xlo, y - ylo]), atol=1e-12)
    np.testing.assert_allclose(frame.radii, 0.5 * (1.0 + 0.1 * np.arange(6)))
    # total velocities become non-affine: only v_x changes, by rate * y
    np.testing.assert_allclose(frame.velocities[:, 1], -np.arange(6.0))
    np.testing.assert_allclose(frame.velocities[:, 0], np.arange(6) + 0.5 - 0.1 * (y - ylo))


def test_unwrapped_coordinates_in_a_dump_give_image_flags(tmp_path):
    frames = _walk(n_frames=30)
    path = tmp_path / "u.dump"
    with open(path, "w") as out:
        for f in frames:
            lx, ly, xy = f.box
            xu = f.positions[:, 0] + f.image[:, 0] * lx + f.image[:, 1] * xy
            yu = f.positions[:, 1] + f.image[:, 1] * ly
            out.write(f"ITEM: TIMESTEP\n{f.step}\nITEM: NUMBER OF ATOMS\n{f.n_particles}\n"
                      f"ITEM: BOX BOUNDS xy xz yz pp pp pp\n{min(0, xy)} {lx + max(0, xy)} {xy}\n"
                      f"0 {ly} 0\n-0.5 0.5 0\nITEM: ATOMS id xu yu\n")
            for i, (a, b) in enumerate(zip(xu, yu)):
                out.write(f"{i + 1} {float(a)!r} {float(b)!r}\n")
    for mine, true in zip(read_trajectory(path, timestep=1.0), frames):
        np.testing.assert_allclose(mine.positions, true.positions, atol=1e-9)
        np.testing.assert_allclose(mine.nonaffine_displacement, true.info["true_nonaffine"],
                                   atol=1e-7)


def _dump_text(tmp_path, n_frames=5):
    path = tmp_path / "ok.dump"
    write_lammps_dump(path, _walk(n_frames=n_frames))
    return path, path.read_text()


def test_truncated_dump_names_the_frame_and_keeps_earlier_frames(tmp_path):
    path, text = _dump_text(tmp_path)
    cut = text[: text.index("ITEM: TIMESTEP\n3\n") + 200]
    bad = tmp_path / "cut.dump"
    bad.write_text(cut)
    got = []
    with pytest.raises(TrajectoryError, match="frame 3") as info:
        for frame in read_trajectory(bad, timestep=1.0):
            got.append(frame)
    assert info.value.frame == 3
    assert [f.step for f in got] == [0, 1, 2]


def test_corrupt_dump_names_the_frame(tmp_path):
    path, text = _dump_text(tmp_path)
    start = text.index("ITEM: TIMESTEP\n2\n")
    line_start = text.index("ITEM: ATOMS", start)
    line_start = text.index("\n", line_start) + 1
    bad_text = text[:line_start] + "1 1 nonsense 0.5\n" + text[text.index("\n", line_start) + 1:]
    bad = tmp_path / "bad.dump"
    bad.write_text(bad_text)
    with pytest.raises(TrajectoryError, match="frame 2 .*corrupt"):
        list(read_trajectory(bad))
    # one number too many on a line
    extra = text[:line_start] + text[line_start:text.index("\n", line_start)] + " 7" + \
        text[text.index("\n", line_start):]
    bad.write_text(extra)
    with pytest.raises(TrajectoryError, match="frame 2 .*corrupt"):
        list(read_trajectory(bad))
    # garbage where a frame should start
    bad.write_text(text + "hello\n")
    with pytest.raises(TrajectoryError, match="frame 5"):
        list(read_trajectory(bad))


def test_gzipped_dump_reads_the_same(tmp_path):
    path, text = _dump_text(tmp_path)
    gz = tmp_path / "ok.dump.gz"
    with gzip.open(gz, "wt") as out:
        out.write(text)
    a = [f.positions for f in read_trajectory(path)]
    b = [f.positions for f in read_trajectory(gz)]
    for u, v in zip(a, b):
        np.testing.assert_array_equal(u, v)


def test_ase_files_keep_radii_and_strain(tmp_path):
    ase = pytest.importorskip("ase")
    import ase.io
    from shearjam.system import set_radius_table
    frames = _walk(n_frames=6)
    images = []
    for f in frames:
        lx, ly, xy = f.box
        atoms = ase.Atoms(numbers=[1, 2] * 10, positions=np.column_stack([f.positions, np.zeros(20)]),
                          cell=[[lx, 0, 0], [xy, ly, 0], [0, 0, 1]], pbc=(True, True, False))
        set_radius_table(atoms, {1: 0.4, 2: 0.6})
        atoms.info["shear_strain"] = f.strain
        images.append(atoms)
    for name in ("t.extxyz", "t.traj"):
        path = tmp_path / name
        ase.io.write(path, images)
        read = list(read_trajectory(path, timestep=1.0))
        assert len(read) == 6
        np.testing.assert_allclose(read[0].radii, [0.4, 0.6] * 10)
        for mine, true in zip(read, frames):
            assert mine.strain == pytest.approx(true.strain)
            np.testing.assert_allclose(mine.nonaffine_displacement, true.info["true_nonaffine"],
                                       atol=1e-7)
    # an iterable of Atoms goes through the same door
    read = list(read_trajectory(images, timestep=1.0))
    np.testing.assert_allclose(read[-1].nonaffine_displacement, frames[-1].info["true_nonaffine"],
                               atol=1e-9)
    # a truncated extxyz names the frame
    text = (tmp_path / "t.extxyz").read_text().splitlines()
    (tmp_path / "cut.extxyz").write_text("\n".join(text[: 2 * 22 + 5]) + "\n")
    with pytest.raises(TrajectoryError, match="frame 2"):
        list(read_trajectory(tmp_path / "cut.extxyz"))


def test_plain_arrays_and_bad_input():
    pos = np.random.default_rng(0).uniform(0, 5, size=(4, 3, 2))
    frames = list(read_trajectory(pos, box=(5.0, 5.0, 0.0), timestep=2.0))
    assert [f.time for f in frames] == [0.0, 2.0, 4.0, 6.0]
    cells = np.tile(np.diag([5.0, 5.0, 1.0]), (4, 1, 1))
    frames2 = list(read_trajectory(pos, box=cells, time=np.arange(4.0)))
    np.testing.assert_allclose(frames2[-1].nonaffine_displacement, frames[-1].nonaffine_displacement)
    with pytest.raises(InputError, match="box"):
        list(read_trajectory(pos))
    with pytest.raises(InputError, match="format"):
        read_trajectory(__file__)
    with pytest.raises(FileNotFoundError):
        read_trajectory("no/such/file.dump")
    with pytest.raises(InputError, match="not a Frame|expected a Frame"):
        list(read_trajectory([1, 2, 3]))
    gen = (f for f in frames)
    traj = read_trajectory(gen)
    list(traj)
    with pytest.raises(InputError, match="one-shot"):
        list(traj)


def test_changing_atom_set_is_an_error(tmp_path):
    frames = _walk(n_frames=3)
    frames[2] = Frame(positions=frames[2].positions[:-1], box=frames[2].box, step=2,
                      ids=frames[2].ids[:-1])
    path = tmp_path / "x.dump"
    write_lammps_dump(path, frames)
    with pytest.raises(TrajectoryError, match="frame 2"):
        list(read_trajectory(path))
