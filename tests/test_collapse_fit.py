"""shearjam.collapse fits on synthetic two-branch data with a known truth.

Ragged grids, 1-5 % multiplicative noise, several starting guesses.  The
30+-draw calibration study is benchmarks/calibrate_collapse.py; here a small
version of it keeps the error bars honest.
"""

import math

import numpy as np
import pandas as pd
import pytest

from shearjam.collapse import (CollapseInputError, fit_collapse, fit_joint_collapse, scan_windows,
                               synthetic_table)


def _within(res, truth, k=2.0):
    return {name: abs(res.values[name] - truth[name]) / res.stderr[name] for name in truth
            if res.vary.get(name)}


@pytest.mark.parametrize("observable,noise,start", [
    ("diffusion", 0.03, {"phi_J": 0.835, "nu": 0.6, "lambda": 2.5}),
    ("diffusion", 0.03, {"phi_J": 0.855, "nu": 1.8, "lambda": 6.0}),
    ("pressure", 0.01, {"phi_J": 0.84, "kappa": 0.7, "mu": 5.0}),
    ("stress", 0.05, {"phi_J": 0.85, "kappa": 1.6, "mu": 2.5}),
    ("length", 0.02, {"phi_J": 0.8433, "nu": 1.0, "lambda": 4.0}),
])
def test_recovers_truth_within_two_stderr_from_several_starts(observable, noise, start):
    df = synthetic_table(observable, n_points=130, noise=noise, seed=21)
    res = fit_collapse(df, observable, error_col="value_err", params=start, seed=3)
    z = _within(res, df.attrs["truth"])
    assert max(z.values()) < 2.0, (z, res.report())
    assert 0.5 < res.quality["redchi"] < 1.6
    assert res.n_points == 130


def test_local_search_from_nearby_start_finds_the_global_optimum():
    df = synthetic_table("diffusion", n_points=130, noise=0.03, seed=22)
    glob = fit_collapse(df, "diffusion", error_col="value_err", seed=0)
    for start in ({"phi_J": 0.842, "nu": 0.9, "lambda": 3.7}, {"phi_J": 0.845, "nu": 1.1, "lambda": 4.3}):
        loc = fit_collapse(df, "diffusion", error_col="value_err", params=start, search="local",
                           degree=glob.degrees["diffusion"])
        for name in glob.values:
            assert loc.values[name] == pytest.approx(glob.values[name], abs=0.05 * glob.stderr[name])


@pytest.mark.parametrize("observable", ["diffusion", "pressure"])
def test_exponents_fixed_at_truth_give_phi_J_to_1e3(observable):
    df = synthetic_table(observable, n_points=130, noise=0.03, seed=23)
    truth = df.attrs["truth"]
    res = fit_collapse(df, observable, error_col="value_err",
                       fix={k: v for k, v in truth.items() if k != "phi_J"}, seed=1)
    assert abs(res.values["phi_J"] - truth["phi_J"]) < 1e-3
    assert abs(res.values["phi_J"] - truth["phi_J"]) < 2.5 * res.stderr["phi_J"] + 1e-5
    assert [k for k, v in res.vary.items() if v] == ["phi_J"]
    assert all(res.stderr[k] == 0.0 for k in truth if k != "phi_J")


@pytest.mark.parametrize("observable", ["diffusion", "pressure"])
def test_accuracy_target_400_points_3_percent(observable):
    df = synthetic_table(observable, n_points=400, noise=0.03, seed=24)
    truth = df.attrs["truth"]
    res = fit_collapse(df, observable, error_col="value_err", seed=2)
    assert abs(res.values["phi_J"] - truth["phi_J"]) < 1e-3
    for name in truth:
        if name != "phi_J":
            assert abs(res.values[name] / truth[name] - 1) < 0.05, name


def test_deterministic_given_seed_and_bootstrap_agrees_with_curvature():
    df = synthetic_table("pressure", n_points=130, noise=0.03, seed=25)
    a = fit_collapse(df, "pressure", error_col="value_err", seed=7, bootstrap=60)
    b = fit_collapse(df, "pressure", error_col="value_err", seed=7, bootstrap=60)
    assert a.to_dict() == b.to_dict()
    pd.testing.assert_frame_equal(a.bootstrap, b.bootstrap)
    assert len(a.bootstrap) == 60
    for name in a.values:
        ratio = a.stderr_bootstrap[name] / a.stderr[name]
        assert 0.6 < ratio < 1.6, (name, ratio)


def test_curvature_errors_match_numerical_hessian_of_chi2():
    df = synthetic_table("diffusion", n_points=130, noise=0.03, seed=26)
    res = fit_collapse(df, "diffusion", error_col="value_err", seed=0)
    assert res.quality["error_scale"] == pytest.approx(max(1.0, res.quality["redchi"]))
    names = ["phi_J", "nu", "lambda"]
    x0 = np.array([res.values[n] for n in names])
    deg = res.degrees["diffusion"]

    def chi2(x):
        fixed = dict(zip(names, x))
        return fit_collapse(df, "diffusion", error_col="value_err", fix=fixed, degree=deg,
                            search="local").quality["chi2"]

    h = np.array([res.stderr[n] for n in names]) * 0.5
    H = np.zeros((3, 3))
    f0 = chi2(x0)
    for i in range(3):
        for j in range(i, 3):
            e_i, e_j = np.eye(3)[i] * h[i], np.eye(3)[j] * h[j]
            H[i, j] = H[j, i] = (chi2(x0 + e_i + e_j) - chi2(x0 + e_i - e_j)
                                 - chi2(x0 - e_i + e_j) + chi2(x0 - e_i - e_j)) / (4 * h[i] * h[j])
    cov = 2 * np.linalg.inv(H) * res.quality["error_scale"]
    np.testing.assert_allclose(np.sqrt(np.diag(cov)), [res.stderr[n] for n in names], rtol=0.1)
    assert f0 == pytest.approx(res.quality["chi2"], rel=1e-6)


def test_small_calibration_fixed_exponents():
    """Reported stderr of phi_J vs the scatter over 12 noise draws (the full study: benchmarks/)."""
    est, err = [], []
    for draw in range(12):
        df = synthetic_table("pressure", n_points=100, noise=0.03, seed=27, noise_seed=draw)
        res = fit_collapse(df, "pressure", error_col="value_err", fix={"kappa": 1.1, "mu": 3.5},
                           seed=draw, degree=7)
        est.append(res.values["phi_J"])
        err.append(res.stderr["phi_J"])
    est, err = np.array(est), np.array(err)
    # with 12 draws the scatter is known to ~20 %: demand agreement within a factor 1.6
    assert 1 / 1.6 < err.mean() / est.std(ddof=1) < 1.6
    assert np.mean(np.abs(est - 0.8433) <= 2 * err) >= 9 / 12


def test_joint_fit_shares_phi_J_and_is_tighter():
    p = synthetic_table("pressure", n_points=110, noise=0.03, seed=28)
    s = synthetic_table("stress", n_points=110, noise=0.03, seed=29)
    joint = fit_joint_collapse({"pressure": {"table": p}, "stress": {"table": s}},
                               error_col="value_err", seed=0)
    assert set(joint.values) == {"phi_J", "kappa_pressure", "mu_pressure", "kappa_stress", "mu_stress"}
    single = fit_collapse(p, "pressure", error_col="value_err", seed=0)
    assert joint.stderr["phi_J"] < single.stderr["phi_J"]
    truth = {"phi_J": 0.8433, "kappa_pressure": 1.1, "mu_pressure": 3.5, "kappa_stress": 1.2,
             "mu_stress": 3.3}
    assert max(_within(joint, truth).values()) < 2.5
    assert "kappa/mu [stress]" in joint.derived
    assert joint.n_points == 220


def test_derived_exponents_and_propagated_errors():
    df = synthetic_table("diffusion", n_points=130, noise=0.03, seed=30)
    res = fit_collapse(df, "diffusion", error_col="value_err", seed=0)
    v, e = res.derived["nu/lambda"]
    assert v == pytest.approx(res.values["nu"] / res.values["lambda"])
    c = res.covariance
    nu, lam = res.values["nu"], res.values["lambda"]
    g = np.array([1 / lam, -nu / lam ** 2])
    sub = c.loc[["nu", "lambda"], ["nu", "lambda"]].to_numpy()
    assert e == pytest.approx(math.sqrt(g @ sub @ g), rel=1e-4)
    assert res.derived["1-nu/lambda"][0] == pytest.approx(1 - v)
    assert res.derived["1-nu/lambda"][1] == pytest.approx(e)
    assert abs(v - 0.25) < 3 * e


def test_branch_free_form_agrees_with_two_branch():
    df = synthetic_table("diffusion", n_points=130, noise=0.02, seed=31)
    two = fit_collapse(df, "diffusion", error_col="value_err", seed=0)
    free = fit_collapse(df, "diffusion", error_col="value_err", form="branch-free", seed=0)
    for name in two.values:
        diff = abs(two.values[name] - free.values[name])
        assert diff < 2.5 * math.hypot(two.stderr[name], free.stderr[name]), name


def test_meet_constraint_and_no_error_column():
    df = synthetic_table("pressure", n_points=130, noise=0.02, seed=32)
    met = fit_collapse(df, "pressure", error_col="value_err", meet=True, seed=0)
    assert max(_within(met, df.attrs["truth"]).values()) < 2.0
    m = met.master_curves
    hi = min(m[m.branch == b].u.max() for b in ("below", "above"))
    ends = [np.interp(hi, m[m.branch == b].u, m[m.branch == b].v) for b in ("below", "above")]
    assert ends[0] == pytest.approx(ends[1], abs=1e-3)
    # without errors: floor of 5 %, errors scaled by the reduced chi2 (about (0.02/0.05)^2 here)
    noerr = fit_collapse(df, "pressure", seed=0)
    assert noerr.quality["error_scale"] == pytest.approx(noerr.quality["redchi"])
    assert 0.1 < noerr.quality["redchi"] < 0.3
    assert max(_within(noerr, df.attrs["truth"]).values()) < 2.5


def test_finite_size_scaling_form_like_fssa():
    rng = np.random.default_rng(33)
    rho_c, nu, zeta = 0.593, 4 / 3, 0.4
    rows = []
    for L in (16, 32, 64, 128):
        rho = np.sort(rng.uniform(0.55, 0.63, 25))
        x = (rho - rho_c) * L ** (1 / nu)
        y = L ** (zeta / nu) / (1 + np.exp(-x))
        dy = 0.01 * y
        rows.append(pd.DataFrame({"rho": rho, "L": L, "y": y + dy * rng.standard_normal(25), "dy": dy}))
    df = pd.concat(rows, ignore_index=True)
    res = fit_collapse(df, "finite-size", phi_col="rho", rate_col="L", value_col="y", error_col="dy",
                       params={"rho_c": {"value": 0.59, "min": 0.57, "max": 0.61},
                               "nu": {"value": 1.0, "min": 0.5, "max": 3.0},
                               "zeta": {"value": 0.0, "min": -2.0, "max": 2.0}}, seed=0)
    assert max(_within(res, {"rho_c": rho_c, "nu": nu, "zeta": zeta}).values()) < 2.5
    assert abs(res.values["rho_c"] - rho_c) < 2e-3


def test_window_scan_reports_stability():
    df = synthetic_table("pressure", n_points=130, noise=0.03, seed=34)
    scan = scan_windows(df, "pressure", rate_max=(None, 1e-3), error_col="value_err", seed=0)
    assert len(scan) == 2
    assert scan.n_points.iloc[1] < scan.n_points.iloc[0]
    assert scan.phi_J_shift.iloc[0] == 0.0
    assert abs(scan.phi_J_shift.iloc[1]) < 4  # same truth: the estimate moves by a few errors at most
    # 6 points on 5 curves: too few for a collapse at any phi_J (rate_max = 1e-6 keeps 21 points on
    # 11 curves, which is fittable: it used to fail only because the refinement crossed a branch edge)
    bad = scan_windows(df, "pressure", rate_max=(1.3e-7,), error_col="value_err", seed=0)
    assert "error" in bad.columns and isinstance(bad.error.iloc[0], str)


def test_expression_constraint_and_lambda_name():
    df = synthetic_table("diffusion", n_points=130, noise=0.03, seed=35)
    res = fit_collapse(df, "diffusion", error_col="value_err", seed=0,
                       params={"lambda": {"expr": "4 * nu"}})
    assert res.values["lambda"] == pytest.approx(4 * res.values["nu"])
    assert res.stderr["lambda"] == pytest.approx(4 * res.stderr["nu"], rel=1e-3)
    assert not res.vary["lambda"] and "lambda" in res.to_dict()["params"]


def test_bad_settings_and_tables():
    df = synthetic_table("diffusion", n_points=130, noise=0.03, seed=36)
    with pytest.raises(CollapseInputError, match="unknown parameter 'kappa'"):
        fit_collapse(df, "diffusion", params={"kappa": 1.0})
    with pytest.raises(CollapseInputError, match="above the critical point"):
        fit_collapse(df, "diffusion", fix={"phi_J": 0.95})
    few = df[df.phi.isin([0.80, 0.81, 0.82, 0.85, 0.86]) & (df.rate < 1e-6)]
    with pytest.raises(CollapseInputError, match="point"):
        fit_collapse(few, "diffusion", fix={"phi_J": 0.8433}, degree=6)
    with pytest.raises(CollapseInputError, match="at least 4 distinct phi"):
        fit_collapse(df[df.phi.isin([0.80, 0.90])], "diffusion")


def test_result_outputs(tmp_path):
    import json
    import matplotlib
    matplotlib.use("Agg")
    df = synthetic_table("length", n_points=100, noise=0.03, seed=37)
    res = fit_collapse(df, "length", error_col="value_err", seed=0, bootstrap=10)
    d = json.loads(json.dumps(res.to_dict()))
    assert set(d["params"]) == {"phi_J", "nu", "lambda"}
    assert d["params"]["lambda"]["stderr_bootstrap"] > 0
    text = res.report()
    assert "[[Variables]]" in text and "lambda:" in text and "C(nu, lambda)" in text
    ax = res.plot()
    assert ax.get_xscale() == "log" and ax.get_yscale() == "log"
    ax.figure.savefig(tmp_path / "c.png")
    assert set(res.master_curves.branch) == {"below", "above"}
    c = res.collapsed
    assert len(c) == 100 and c.included.all()
    # collapse coordinates as documented: Y = |dphi|^nu xi, X = rate / |dphi|^lambda
    dphi = np.abs(c.phi - res.values["phi_J"])
    np.testing.assert_allclose(c.Y, dphi ** res.values["nu"] * c.value, rtol=1e-12)
    np.testing.assert_allclose(c.X, c.rate / dphi ** res.values["lambda"], rtol=1e-12)


def test_all_fixed_and_rate_window_bookkeeping():
    df = synthetic_table("length", n_points=100, noise=0.03, seed=37)
    res = fit_collapse(df, "length", error_col="value_err", rate_max=1e-3, fix=df.attrs["truth"])
    assert res.n_rows == 100
    assert res.n_points == int((df.rate <= 1e-3).sum()) < 100
    assert res.derived["nu/lambda"] == (0.25, 0.0)
    assert res.values == df.attrs["truth"]


def test_points_at_phi_J_are_dropped_by_the_dphi_window():
    phis = (0.80, 0.81, 0.82, 0.83, 0.8437, 0.85, 0.86, 0.87, 0.88, 0.90)
    df = synthetic_table("pressure", phis=phis, n_points=120, noise=0.03, seed=38)
    res = fit_collapse(df, "pressure", error_col="value_err", seed=0)
    near = res.collapsed.phi == 0.8437
    assert not res.collapsed.included[near].any()  # |dphi| = 4e-4 < 1e-3
    assert res.collapsed.included[~near].all() and res.n_points == int((~near).sum())
    assert max(_within(res, df.attrs["truth"]).values()) < 2.0


def test_generic_two_branch_form_equals_named_form():
    """'two-branch' with a = -nu, b = lambda is the diffusion form with other names."""
    df = synthetic_table("diffusion", n_points=130, noise=0.03, seed=39)
    named = fit_collapse(df, "diffusion", error_col="value_err", seed=0)
    generic = fit_collapse(df, "two-branch", error_col="value_err", seed=0,
                           params={"a": {"value": -1.0, "min": -3.0, "max": -0.2},
                                   "b": {"value": 4.0, "min": 1.0, "max": 8.0}})
    assert generic.values["a"] == pytest.approx(-named.values["nu"], abs=0.05 * named.stderr["nu"])
    assert generic.values["b"] == pytest.approx(named.values["lambda"], abs=0.05 * named.stderr["lambda"])
    assert generic.stderr["b"] == pytest.approx(named.stderr["lambda"], rel=0.02)
    assert generic.derived["a/b"][0] == pytest.approx(-named.derived["nu/lambda"][0], rel=1e-3)


def test_correction_to_scaling_removes_the_bias_it_causes():
    """y (1 + 2|dphi|): without a correction kappa is many errors off; with omega = 1 it is not."""
    df = synthetic_table("pressure", n_points=400, noise=0.03, seed=11, noise_seed=1000,
                         correction=(2.0, 1.0))
    plain = fit_collapse(df, "pressure", error_col="value_err", seed=0)
    assert abs(plain.values["kappa"] - 1.1) > 5 * plain.stderr["kappa"]
    fixed = fit_collapse(df, "pressure", error_col="value_err", seed=0, correction=0,
                         fix={"omega": 1.0})
    assert max(_within(fixed, df.attrs["truth"]).values()) < 2.0
    assert fixed.stderr["kappa"] > plain.stderr["kappa"]  # the correction costs precision
    c = fixed.collapsed
    assert not np.allclose(c.Y, c.Y_scaling) and (plain.collapsed.Y == plain.collapsed.Y_scaling).all()


def test_trial_phi_j_leaving_one_curve_is_infeasible_not_an_error():
    # default bounds [0.82, 0.846]: above phi_J = 0.845 only the 0.86 curve is on the upper branch
    phis = (0.80, 0.82, 0.83, 0.84, 0.846, 0.86)
    df = synthetic_table("diffusion", phis=phis, n_points=90, noise=0.05, seed=1)
    with pytest.raises(CollapseInputError, match="1 curve"):
        fit_collapse(df, "diffusion", error_col="value_err", fix={"phi_J": 0.8455})
    res = fit_collapse(df, "diffusion", error_col="value_err", seed=0)
    assert res.bounds["phi_J"] == (0.82, 0.846)
    lo, hi = res.settings["admissible_range"]["phi_J"]
    assert lo == pytest.approx(0.821) and hi == pytest.approx(0.845)   # phi_i -+ dphi_min
    assert lo <= res.values["phi_J"] <= hi and "phi_J" not in res.at_bound
    assert max(_within(res, df.attrs["truth"]).values()) < 2.0


def test_no_admissible_phi_j_is_still_an_error():
    df = synthetic_table("diffusion", n_points=130, noise=0.03, seed=38)
    # above 0.885 only the 0.90 curve is on the upper branch, for every phi_J in the bounds
    with pytest.raises(CollapseInputError, match="every phi_J in its bounds"):
        fit_collapse(df, "diffusion", error_col="value_err", seed=0,
                     params={"phi_J": {"value": 0.89, "min": 0.885, "max": 0.95}})
    # a start that cannot be fitted is moved only by a global search
    with pytest.raises(CollapseInputError, match="1 curve"):
        fit_collapse(df, "diffusion", error_col="value_err", search="local",
                     params={"phi_J": {"value": 0.885, "min": 0.81, "max": 0.89}})
    res = fit_collapse(df, "diffusion", error_col="value_err", seed=0,
                       params={"phi_J": {"value": 0.885, "min": 0.81, "max": 0.89}})
    assert max(_within(res, df.attrs["truth"]).values()) < 2.0
