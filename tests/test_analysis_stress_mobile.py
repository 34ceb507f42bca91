"""Virial stresses, flow-curve errors, mobile clusters, snapshot figure and the analyze CLI."""

import json

import numpy as np
import pytest

from shearjam.analysis import (FlowCurve, MobileClusters, blocking_error, find_contacts,
                               flow_curve, mobile_clusters, nearest_image, virial_stress,
                               write_lammps_dump)
from shearjam.analysis.mobile import cluster_labels
from shearjam.analysis.synthetic import sheared_random_walks
from shearjam.errors import InputError
from shearjam.frame import Frame


def _packing(n=120, L=10.0, xy=2.3, seed=0):
    rng = np.random.default_rng(seed)
    pos = rng.uniform(0, L, size=(n, 2))
    radii = rng.choice([0.42, 0.58], n)
    return pos, radii, (L, L, xy)


def _energy(pos, radii, box):
    c = find_contacts(pos, radii, box)
    r = nearest_image(pos[c[:, 0]] - pos[c[:, 1]], box)
    d = radii[c[:, 0]] + radii[c[:, 1]] - np.hypot(r[:, 0], r[:, 1])
    return 0.5 * np.sum(d ** 2)


def test_contacts_match_brute_force_in_a_sheared_cell():
    pos, radii, box = _packing()
    found = {tuple(p) for p in find_contacts(pos, radii, box)}
    brute = set()
    for i in range(len(pos)):
        for j in range(i + 1, len(pos)):
            r = nearest_image(pos[i] - pos[j], box)
            if np.hypot(*r) < radii[i] + radii[j]:
                brute.add((i, j))
    assert found == brute and len(found) > 50


def test_virial_is_the_strain_derivative_of_the_energy():
    pos, radii, box = _packing()
    L, _, xy = box
    p, sigma = virial_stress(pos, radii, box)
    h = 1e-6

    def sheared(g):   # affine shear by g: x += g y, tilt += g L
        q = pos.copy()
        q[:, 0] += g * pos[:, 1]
        return _energy(q, radii, (L, L, xy + g * L))

    def dilated(e):
        return _energy(pos * (1 + e), radii, (L * (1 + e), L * (1 + e), xy * (1 + e)))

    area = L * L
    # sigma = (1/A) dE/dgamma ;  p = -(1/2A) dE/d(eps) for r -> (1 + eps) r
    assert sigma == pytest.approx((sheared(h) - sheared(-h)) / (2 * h) / area, rel=1e-5)
    assert p == pytest.approx(-(dilated(h) - dilated(-h)) / (2 * h) / (2 * area), rel=1e-5)
    assert p > 0


def test_virial_signs_are_the_papers_for_a_compressed_shear_contact():
    # one contact along the compression axis of u = (rate y, 0): normal (1, -1)/sqrt 2
    pos = np.array([[5.0, 5.0], [5.6, 4.4]])
    p, sigma = virial_stress(pos, np.array([0.5, 0.5]), (10.0, 10.0, 0.0))
    assert p > 0 and sigma > 0


def test_blocking_error_of_a_correlated_series():
    # AR(1) with known error of the mean: sqrt(var (1+a)/(1-a) / n)
    a, n, runs = 0.9, 2 ** 13, 30
    rng = np.random.default_rng(0)
    means, errs = [], []
    for _ in range(runs):
        e = rng.normal(size=n)
        x = np.empty(n)
        x[0] = e[0] / np.sqrt(1 - a * a)
        for k in range(1, n):
            x[k] = a * x[k - 1] + e[k]
        m, err, _ = blocking_error(x)
        means.append(m)
        errs.append(err)
    exact = np.sqrt((1 / (1 - a * a)) * (1 + a) / (1 - a) / n)
    assert np.mean(errs) == pytest.approx(exact, rel=0.2)
    assert np.std(means, ddof=1) == pytest.approx(exact, rel=0.35)
    naive = np.sqrt(1 / (1 - a * a) / n)
    assert np.mean(errs) > 3 * naive


def test_flow_curve_from_frame_fields_and_from_the_virial():
    pos, radii, box = _packing()
    rng = np.random.default_rng(1)
    frames = []
    for k in range(64):
        q = np.mod(pos + rng.normal(0, 0.01, pos.shape), 10.0)
        frames.append(Frame(positions=q, box=box, strain=0.1 * k, radii=radii))
    res = flow_curve(frames, discard_strain=0.0)
    p0, s0 = virial_stress(frames[5].positions, radii, box)
    assert res.series["pressure"].iloc[5] == pytest.approx(p0)
    assert res.series["shear_stress"].iloc[5] == pytest.approx(s0)
    assert set(res.scalars()) == {f"{name}{suffix}" for name in ("pressure", "shear_stress")
                                  for suffix in ("", "_err", "_ci95", "_n_eff", "_n_blocks")}
    # frame fields win when present; stress="frame" refuses to compute
    for f in frames:
        f.pressure, f.shear_stress = 2.0, 1.0
    res = flow_curve(frames, discard_strain=0.0)
    assert res.pressure == 2.0 and res.pressure_err == 0.0
    bare = [Frame(positions=pos, box=box, strain=0.0)]
    with pytest.raises(InputError, match="radii"):
        flow_curve(bare, discard_strain=0.0)
    with pytest.raises(InputError, match="stress='frame'"):
        FlowCurve(stress="frame", discard_strain=0.0).update(
            Frame(positions=pos, box=box, strain=0.0, radii=radii))


def test_mobile_clusters_on_a_constructed_chain():
    # a chain of 5 touching disks, 3 of them fast, plus an isolated fast one
    pos = np.array([[1.0 + 0.9 * k, 5.0] for k in range(5)] + [[8.0, 8.0]])
    radii = np.full(6, 0.5)
    rate = 1e-3
    speed = np.array([0.0, 0.02, 0.02, 0.0, 0.02, 0.02])   # threshold 10 * rate = 0.01
    vel = np.column_stack([speed, np.zeros(6)])
    frame = Frame(positions=pos, box=(10.0, 10.0, 0.0), strain=0.0, velocities=vel, radii=radii)
    acc = MobileClusters(rate, discard_strain=0.0)
    acc.update(frame)
    res = acc.result()
    assert res.mobile_fraction == pytest.approx(4 / 6)
    labels = res.snapshot["labels"]
    assert labels[1] == labels[2] and labels[4] != labels[1] and labels[5] not in (labels[1], labels[4])
    assert list(res.sizes["size"]) == [1, 2] and list(res.sizes["count"]) == [2, 1]
    assert cluster_labels(np.zeros(3, bool), np.zeros((0, 2), int), 3).tolist() == [-1, -1, -1]
    import matplotlib
    matplotlib.use("Agg")
    ax = res.plot()
    filled = [c for c in ax.collections if c.get_facecolor().size and c.get_facecolor()[0][3] > 0]
    assert len(ax.collections) == 2 and len(filled) == 1


def test_mobile_needs_affine_flow_removed():
    frames = list(sheared_random_walks(10, 3, rate=0.01))
    for f in frames:
        f.velocities[:, 0] = np.nan
        f.radii = np.full(10, 0.5)
    with pytest.raises(InputError, match="rate="):
        mobile_clusters(frames, rate=0.01, discard_strain=0.0)


def _dump(tmp_path):
    frames = sheared_random_walks(40, 600, box_length=10.0, rate=0.05, frame_time=1.0,
                                  diffusivity=0.02, seed=4)
    path = tmp_path / "run.dump"
    write_lammps_dump(path, frames)
    return path


def test_analyze_cli_prints_json(tmp_path, capsys):
    from shearjam.cli import main
    path = _dump(tmp_path)
    code = main(["analyze", str(path), "--rate", "0.05", "--timestep", "1.0",
                 "--observables", "msd,corr", "--window", "1,5", "--json"])
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert code == 0
    assert {"D_over_rate", "D_over_rate_err", "xi", "xi_err", "n_frames", "n_particles"} <= set(out)
    assert out["n_frames"] == 600 and out["n_particles"] == 40
    assert out["D_over_rate"] == pytest.approx(0.02 / 0.05, rel=0.25)


def test_analyze_cli_errors_are_one_line(tmp_path, capsys):
    from shearjam.cli import main
    bad = tmp_path / "bad.dump"
    bad.write_text("ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n5\n")
    assert main(["analyze", str(bad), "--rate", "0.1", "--json"]) == 2
    err = capsys.readouterr().err.strip()
    assert "frame 0" in err and len(err.splitlines()) == 1
    assert main(["analyze", str(tmp_path / "none.dump"), "--rate", "0.1"]) == 2
    assert main(["analyze", str(bad), "--rate", "0.1", "--observables", "foo"]) == 2
    assert "unknown observable" in capsys.readouterr().err
