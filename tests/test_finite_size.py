"""Finite-size study: joining N<n> sweep folders, the exponent of L, the figure, bad input."""

import os

import numpy as np
import pandas as pd
import pytest

from shearjam.errors import InputError
from shearjam.sweep.finite_size import finite_size_table, main, size_exponents, write_finite_size

SIZES = (1024, 2048, 4096, 8192)


def _box(n, phi=0.84):
    # the box side of n bidisperse disks (mean diameter 1, 1:1.4) at packing fraction phi
    area = n / 2 * np.pi / 4 * (1.0 ** 2 + 1.4 ** 2) / (1.2 ** 2)
    return float(np.sqrt(area / phi))


def _write_study(root, rng, xi_exponent=0.5, rel_err=0.03, seeds=(1, 2)):
    """Two (phi, rate) points: xi ~ L^xi_exponent at phi 0.88, flat at phi 0.80; D/rate flat."""
    for n in SIZES:
        rows = []
        for phi, rate in ((0.80, 1e-4), (0.88, 1e-5)):
            L = _box(n, phi)
            xi_true = 0.3 * L ** xi_exponent if phi == 0.88 else 3.0
            for seed in seeds:
                rows.append({"phi": phi, "rate": rate, "seed": seed, "n": n, "L": L,
                             "xi": xi_true * (1 + rel_err * rng.standard_normal()), "xi_err": rel_err * xi_true,
                             "D_over_rate": 0.5 * (1 + rel_err * rng.standard_normal()),
                             "D_over_rate_err": rel_err * 0.5,
                             "pressure": 0.01, "pressure_err": 1e-4,
                             "shear_stress": 0.002, "shear_stress_err": 1e-5})
        os.makedirs(os.path.join(root, f"N{n}"))
        pd.DataFrame(rows).to_csv(os.path.join(root, f"N{n}", "results.csv"), index=False)


def test_exponents_recover_known_growth_and_flatness(tmp_path):
    rng = np.random.default_rng(3)
    _write_study(tmp_path, rng, xi_exponent=0.5)
    table = finite_size_table(str(tmp_path))
    assert sorted(table.n.unique()) == list(SIZES)
    assert (table.n_seeds == 2).all()
    slopes = size_exponents(table).set_index(["phi", "observable"])
    grow = slopes.loc[(0.88, "xi")]
    assert abs(grow.slope - 0.5) < 3 * grow.slope_err
    assert grow.verdict == "grows with L"
    flat = slopes.loc[(0.80, "xi")]
    assert abs(flat.slope) < 3 * flat.slope_err
    assert flat.verdict == "independent of L"
    assert slopes.loc[(0.88, "D_over_rate")].verdict == "independent of L"
    # ratio of the largest to the smallest box, with its error
    assert grow.ratio == pytest.approx((_box(8192, 0.88) / _box(1024, 0.88)) ** 0.5, rel=0.15)


def test_slope_errors_are_right_over_many_studies(tmp_path):
    # the exponent's error is checked against the scatter of 60 independent synthetic studies
    rng = np.random.default_rng(11)
    pulls = []
    for k in range(60):
        root = tmp_path / f"s{k}"
        _write_study(root, rng, xi_exponent=0.5, seeds=(1,))
        s = size_exponents(finite_size_table(str(root))).set_index(["phi", "observable"]).loc[(0.88, "xi")]
        pulls.append((s.slope - 0.5) / s.slope_err)
    pulls = np.asarray(pulls)
    # the chi2 inflation makes the error conservative, never too small
    assert 0.6 < np.std(pulls) < 1.3
    assert np.mean(np.abs(pulls) < 2) > 0.85


def test_writes_table_slopes_and_figure(tmp_path):
    _write_study(tmp_path / "study", np.random.default_rng(5))
    out = tmp_path / "out"
    assert main([str(tmp_path / "study"), "--out", str(out)]) == 0
    for name in ("finite_size.csv", "finite_size_slopes.csv", "finite_size.png"):
        assert (out / name).stat().st_size > 0
    assert not [p for p in os.listdir(out) if p.endswith(".tmp")]


def test_too_few_sizes_give_a_note_not_a_number(tmp_path):
    _write_study(tmp_path, np.random.default_rng(1))
    table = finite_size_table(str(tmp_path))
    slopes = size_exponents(table[table.n <= 2048])
    assert slopes.slope.isna().all()
    assert slopes.verdict.str.startswith("fewer than").all()


def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys):
    with pytest.raises(InputError, match="no N<n> folder"):
        finite_size_table(str(tmp_path))
    with pytest.raises(InputError, match="not a folder"):
        finite_size_table(str(tmp_path / "missing"))
    os.makedirs(tmp_path / "N1024")
    pd.DataFrame({"phi": [0.8], "rate": [1e-4], "xi": [2.0]}).to_csv(tmp_path / "N1024" / "results.csv",
                                                                    index=False)
    with pytest.raises(InputError, match="lack the column"):
        finite_size_table(str(tmp_path))
    assert main([str(tmp_path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "lack the column" in err[0]
    assert not (tmp_path / "o").exists()
