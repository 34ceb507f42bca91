"""Predicting the strain (and core-hours) to a target error from pilot convergence records."""

import numpy as np
import pandas as pd
from scipy.signal import lfilter

from shearjam.analysis import FlowCurve
from shearjam.analysis.convergence import predict_strain
from shearjam.cli import main
from shearjam.frame import Frame
from shearjam.sweep.sweep import Sweep


def test_predict_strain_inverts_the_inverse_root_law():
    g = 2.0 ** np.arange(0, 6)
    conv = pd.DataFrame({"observable": "p", "strain": g, "wall_s": 3.0 * g, "estimate": 1.0,
                         "err": 0.1 / np.sqrt(g), "rel_err": 0.1 / np.sqrt(g), "n_eff": 10 * g})
    pred = predict_strain(conv, 0.01)
    assert pred["strain"] == np.float64(pred["per_observable"]["p"])
    np.testing.assert_allclose(pred["strain"], 100.0)
    np.testing.assert_allclose(pred["seconds_per_strain"], 3.0)


def _flow(n, dg, seed):
    x = lfilter([1.0], [1.0, -0.9], np.random.default_rng(seed).normal(size=n))
    acc = FlowCurve(discard_strain=0.0)
    for k in range(n):
        acc.update(Frame(positions=np.zeros((1, 2)), box=(1.0, 1.0, 0.0), strain=dg * k, time=float(k),
                         pressure=1.0 + 0.01 * x[k], shear_stress=0.2 + 0.01 * x[k]))
    return acc.result().convergence


def test_a_pilot_predicts_the_strain_at_which_the_true_error_reaches_the_target():
    # p = 1 + 0.01 x, x AR(1) with a = 0.9: the exact error of the mean after n frames is
    # 0.01 sqrt(var (1+a)/(1-a) / n) = 0.1 / sqrt(n); at 0.08 strain per frame, target 1e-3
    # is reached at n = 1e4 frames, strain 800.  Pilots: 64 strains (~40 correlation times).
    ratios = []
    for seed in range(8):
        conv = _flow(800, 0.08, seed)
        ratios.append(predict_strain(conv[conv.observable == "pressure"], 1e-3)["strain"] / 800.0)
    # a pilot's error rests on ~20 blocks (+-25 %), so the predicted strain scatters by ~+-50 %
    assert 0.6 < np.median(ratios) < 1.4, ratios
    assert all(0.2 < r < 2.5 for r in ratios), ratios


def test_sweep_estimate_with_target_error_reads_pilot_records(tmp_path, capsys):
    toml = tmp_path / "sweep.toml"
    toml.write_text('[scene]\nn = 32\nwarmup_strain = 0.5\nobservables = ["stress"]\nproduction_strain = 4.0\n'
                    '[grid]\nphi = [0.80, 0.86]\nrate = [1e-2]\nseed = [1]\n')
    scenes = Sweep.from_toml(toml).scenes()
    g = 2.0 ** np.arange(0, 4)
    conv = pd.DataFrame({"observable": "pressure", "strain": g, "wall_s": 10.0 * g, "estimate": 1.0,
                         "err": 0.1 / np.sqrt(g), "rel_err": 0.1 / np.sqrt(g), "n_eff": g})
    (tmp_path / "pilot" / scenes[0].name).mkdir(parents=True)
    conv.to_csv(tmp_path / "pilot" / scenes[0].name / "convergence.csv", index=False)
    rc = main(["sweep", str(toml), "--out", str(tmp_path / "o"), "--estimate", "--target-error", "0.01",
               "--pilot", str(tmp_path / "pilot")])
    out = capsys.readouterr().out
    assert rc == 0
    # strain 100 at 10 s per strain: 1000 s = 0.278 core-hours; the other scene has no pilot
    assert "0.278 core-hours" in out and "1 scene(s) without a pilot record" in out
    assert main(["sweep", str(toml), "--out", str(tmp_path / "o"), "--target-error", "0.01"]) == 2
    err = capsys.readouterr().err
    assert "--estimate" in err and "Traceback" not in err


def test_sweep_estimate_prints_the_68_interval_from_the_pilots_dof(tmp_path, capsys):
    """With the pilot's result.json, each scene's strain and the total get the interval its error's dof allows."""
    import json
    from shearjam.analysis.convergence import strain_interval
    from shearjam.analysis.uncertainty import t_factor
    toml = tmp_path / "sweep.toml"
    toml.write_text('[scene]\nn = 32\nwarmup_strain = 0.5\nobservables = ["stress"]\nproduction_strain = 4.0\n'
                    '[grid]\nphi = [0.80]\nrate = [1e-2]\nseed = [1]\n')
    scene = Sweep.from_toml(toml).scenes()[0]
    g = 2.0 ** np.arange(0, 4)
    conv = pd.DataFrame({"observable": "pressure", "strain": g, "wall_s": 10.0 * g, "estimate": 1.0,
                         "err": 0.1 / np.sqrt(g), "rel_err": 0.1 / np.sqrt(g), "n_eff": g})
    folder = tmp_path / "pilot" / scene.name
    folder.mkdir(parents=True)
    conv.to_csv(folder / "convergence.csv", index=False)
    err = 0.1 / np.sqrt(8.0)
    (folder / "result.json").write_text(json.dumps({"observables": {
        "pressure": 1.0, "pressure_err": err, "pressure_ci95": err * t_factor(12.0)}}))
    assert main(["sweep", str(toml), "--out", str(tmp_path / "o"), "--estimate", "--target-error", "0.01",
                 "--pilot", str(tmp_path / "pilot")]) == 0
    out = capsys.readouterr().out
    lo, hi = strain_interval(100.0, 12.0)
    assert lo < 100.0 < hi and hi / lo > 1.5  # 12 dof: the strain is known to ~+-40 %
    line = next(line for line in out.splitlines() if line.startswith("68 % interval"))
    assert f"{lo * 10 / 3600:.3g} - {hi * 10 / 3600:.3g} core-hours, against 0.278" in line


def test_error_dof_inverts_the_student_t_factor():
    from shearjam.analysis.convergence import error_dof
    from shearjam.analysis.uncertainty import t_factor
    for dof in (2.0, 7.0, 30.0, 400.0):
        np.testing.assert_allclose(error_dof(0.1, 0.1 * t_factor(dof)), dof, rtol=1e-4)
    assert error_dof(0.1, 0.1959) == np.inf and np.isnan(error_dof(0.0, 0.1)) and np.isnan(error_dof(0.1, np.nan))


def test_pooled_amplitude_is_the_dof_weighted_variance():
    from shearjam.analysis.convergence import pooled_amplitude
    # A^2 = (10 * 0.01 + 30 * 0.04) / 40 = 0.0325
    np.testing.assert_allclose(pooled_amplitude(0.1, 10, 0.2, 30), np.sqrt(0.0325))
    assert pooled_amplitude(0.1, 10, np.nan, np.nan) == 0.1
    assert np.isnan(pooled_amplitude(np.nan, 5, np.nan, 5))


def test_strain_interval_of_a_pilot_covers_the_strain_its_truth_needs():
    # 40 AR(1) pilots of 800 frames (~40 correlation times; the truth needs strain 800 for 1e-3):
    # the 68 % interval from each pilot's own dof (widened by ERROR_SCATTER) holds 800 in ~68 %
    from shearjam.analysis.convergence import pilot_amplitudes
    inside = []
    for seed in range(100, 140):
        x = lfilter([1.0], [1.0, -0.9], np.random.default_rng(seed).normal(size=800))
        acc = FlowCurve(discard_strain=0.0)
        for k in range(800):
            acc.update(Frame(positions=np.zeros((1, 2)), box=(1.0, 1.0, 0.0), strain=0.08 * k, time=float(k),
                             pressure=1.0 + 0.01 * x[k], shear_stress=0.2))
        res = acc.result()
        conv = res.convergence[res.convergence.observable == "pressure"]
        laws = pilot_amplitudes(conv, res.scalars())
        g_last = conv.strain.max()
        pred = predict_strain(conv, 1e-3, min_strain=g_last * (1 - 1e-9),
                              dof={"pressure": laws["pressure"]["dof"]})
        inside.append(pred["strain_lo68"] <= 800.0 <= pred["strain_hi68"])
    assert 0.5 <= np.mean(inside) <= 0.9, np.mean(inside)


def test_pool_laws_averages_a_squared_with_the_dof_and_adds_the_dof():
    from shearjam.analysis.convergence import pool_laws
    laws = [{"p": {"amplitude": 0.1, "dof": 10.0, "strain": 8.0},
             "s": {"amplitude": np.nan, "dof": 3.0, "strain": 8.0}},
            {"p": {"amplitude": 0.2, "dof": 30.0, "strain": 8.0}}]
    out = pool_laws(laws)
    np.testing.assert_allclose(out["p"]["amplitude"], np.sqrt(0.0325))
    assert out["p"]["dof"] == 40.0 and out["p"]["runs"] == 2 and out["p"]["strain"] == 16.0
    assert out["s"]["runs"] == 0 and np.isnan(out["s"]["amplitude"])
