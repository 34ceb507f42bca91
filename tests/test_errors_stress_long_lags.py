"""benchmarks/calibrate_stress_long_lags.py: the tools behind docs/errors.md section 2f, on known truth."""

import json
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "benchmarks"))

import calibrate_stress_long_lags as long_lags  # noqa: E402


def test_pooled_acf_summed_over_every_lag_is_the_scatter_of_the_seeds():
    # an identity: the triangle-weighted sum of the autocovariance about the seed mean at each
    # sample is the variance of the runs' means over seeds; it fails with a wrong normalisation
    rng = np.random.default_rng(1)
    x = np.cumsum(rng.standard_normal((9, 700)), axis=1) * 0.1 + rng.standard_normal((9, 700))
    c = long_lags.pooled_acf(x)
    assert np.isclose(long_lags.acf_error(c, 700, 699), x.mean(axis=1).std(ddof=1), rtol=1e-10)
    # cut at lag 0 it is the white-noise error of the pooled variance
    assert np.isclose(long_lags.acf_error(c, 700, 0), np.sqrt(c[0] / 700))


def test_gaussian_replay_has_the_asked_correlation_and_series_error_is_unbiased_on_it():
    n, a = 2000, 0.9
    c = a ** np.arange(n)                       # AR(1), where series_error is calibrated (section 1)
    rng = np.random.default_rng(2)
    lam, c_eff, clipped = long_lags.circulant(c, n)
    assert clipped < 1e-9 and np.allclose(c_eff[:50], c[:50], atol=1e-9)
    x = long_lags.gaussian_series(lam, n, 300, rng)
    z = x - x.mean(axis=1, keepdims=True)
    assert abs(np.mean(z * z) - 1) < 0.05 and abs(np.mean(z[:, :-1] * z[:, 1:]) - a) < 0.05
    rep = long_lags.replay(c, n, 0.0, seeds=20, sets=20, observed=1.0, rng=rng)
    assert 0.9 < rep["true_over_mean_err"] < 1.1 and rep["in_0_5_2"] > 0.9


def test_quick_run_finds_an_injected_common_drift_and_removes_it(tmp_path, capsys):
    out = tmp_path / "long_lags.json"
    assert long_lags.main(["--quick", "--out", str(out)]) == 0
    res = json.loads(out.read_text())
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["rows"] == res["rows"]
    row = {(r["phi"], r["observable"]): r for r in res["rows"]}
    drifting, flat = row[(0.8, "pressure")], row[(0.88, "pressure")]
    # the quick store's phi 0.80 pressure carries a trend common to its 8 seeds of 6 errors of the mean
    assert drifting["drift_slope_sigma"] > 10 and drifting["ratio"] < 0.3
    assert 0.6 < drifting["ratio_common_removed"] < 1.6
    assert abs(flat["drift_slope_sigma"]) < 4 and abs(flat["ratio_common_removed"] / flat["ratio"] - 1) < 0.2
    # the report's section 2f reads the same JSON
    import error_report
    text = "\n".join(error_report._stress_long_lags_lines(str(out)))
    assert "### 2f." in text and "tail_factor" in text and "p_low" in text


def test_no_store_is_a_one_line_error(capsys):
    assert long_lags.main([]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("calibrate_stress_long_lags:") and "\n" not in err
