"""Calibration study of shearjam.collapse error bars.

For each configuration, the same ragged phi x rate grid gets many independent
noise draws; each draw is fitted (seeded), and the reported errors are
compared with the actual scatter of the estimates around the truth:

- ratio  = mean reported stderr / standard deviation of the estimates
           (1 = calibrated; the issue asks for agreement within 30 %),
- cover2 = fraction of draws whose +-2 stderr interval contains the truth
           (about 0.95 expected),
- bias   = (mean estimate - truth) / standard deviation of the estimates.

Both the curvature errors and (with --bootstrap N) the parametric-bootstrap
errors are checked.  Prints a markdown table, then a JSON object as the last
line of stdout.

    python benchmarks/calibrate_collapse.py            # 40 draws per configuration
    python benchmarks/calibrate_collapse.py --draws 30 --bootstrap 100
"""

import argparse
import json
import sys
import time

import numpy as np

from shearjam.collapse import fit_collapse, synthetic_table

#: name -> (observable, n_points, relative noise, fixed exponents?, correction to scaling)
CONFIGS = {
    "diffusion-400-3%": ("diffusion", 400, 0.03, False, None),
    "pressure-400-3%": ("pressure", 400, 0.03, False, None),
    "length-130-5%": ("length", 130, 0.05, False, None),
    "stress-130-1%": ("stress", 130, 0.01, False, None),
    "diffusion-130-3%-fixed-exponents": ("diffusion", 130, 0.03, True, None),
    # misspecified on purpose: y (1 + 2 |dphi|), a correction the form ignores
    "pressure-400-3%-correction-to-scaling": ("pressure", 400, 0.03, False, (2.0, 1.0)),
}


def run_config(name, draws, bootstrap, grid_seed=11):
    observable, n_points, noise, fixed, correction = CONFIGS[name]
    truth = synthetic_table(observable, n_points=n_points, noise=noise, seed=grid_seed).attrs["truth"]
    fix = {k: v for k, v in truth.items() if k != "phi_J"} if fixed else None
    est, err, berr, redchi, t0 = [], [], [], [], time.perf_counter()
    for draw in range(draws):
        df = synthetic_table(observable, n_points=n_points, noise=noise, seed=grid_seed,
                             noise_seed=1000 + draw, correction=correction)
        res = fit_collapse(df, observable, error_col="value_err", fix=fix, seed=draw,
                           bootstrap=bootstrap)
        names = [k for k in res.values if res.vary[k]]
        est.append([res.values[k] for k in names])
        err.append([res.stderr[k] for k in names])
        if bootstrap:
            berr.append([res.stderr_bootstrap[k] for k in names])
        redchi.append(res.quality["redchi"])
    seconds = time.perf_counter() - t0
    est, err = np.array(est), np.array(err)
    rows = {}
    for j, k in enumerate(names):
        scatter = est[:, j].std(ddof=1)
        row = {"truth": truth[k], "mean": est[:, j].mean(), "scatter": scatter,
               "mean_stderr": err[:, j].mean(), "ratio": err[:, j].mean() / scatter,
               "cover2": float(np.mean(np.abs(est[:, j] - truth[k]) <= 2 * err[:, j])),
               "cover1": float(np.mean(np.abs(est[:, j] - truth[k]) <= err[:, j])),
               "bias_over_scatter": (est[:, j].mean() - truth[k]) / scatter,
               "rms_error": float(np.sqrt(np.mean((est[:, j] - truth[k]) ** 2)))}
        if bootstrap:
            b = np.array(berr)[:, j]
            row.update(boot_ratio=b.mean() / scatter,
                       boot_cover2=float(np.mean(np.abs(est[:, j] - truth[k]) <= 2 * b)))
        rows[k] = row
    return {"observable": observable, "n_points": n_points, "noise": noise, "fixed_exponents": fixed,
            "correction": correction,
            "draws": draws, "bootstrap": bootstrap, "mean_redchi": float(np.mean(redchi)),
            "seconds": seconds, "params": rows}


def smin_plus_one_check(seed=1):
    """Width of the literature's "S_min + 1" interval for phi_J against the curvature error.

    S (Houdayer-Hartmann) is profiled over phi_J with the exponents held at
    the optimum, so it is compared with the conditional curvature error (the
    fit with the exponents fixed there).
    """
    from shearjam.collapse import get_form, houdayer_hartmann
    from shearjam.collapse.data import prepare_data
    df = synthetic_table("diffusion", n_points=130, noise=0.03, seed=seed)
    res = fit_collapse(df, "diffusion", error_col="value_err", seed=0)
    best = dict(res.values)
    cond = fit_collapse(df, "diffusion", error_col="value_err", seed=0,
                        fix={"nu": best["nu"], "lambda": best["lambda"]})
    form = get_form("diffusion")
    data = prepare_data(df, form, error_col="value_err")
    grid = best["phi_J"] + np.linspace(-0.01, 0.01, 801)
    S = []
    for phi_J in grid:
        u, v, s, b = form.coordinates(dict(best, phi_J=phi_J), data)
        keep = np.abs(data.phi - phi_J) >= 1e-3
        S.append(houdayer_hartmann(u[keep], v[keep], s[keep], b[keep], data.phi[keep])[0])
    S = np.array(S)
    inside = grid[S <= np.nanmin(S) + 1]
    half_width = (inside.max() - inside.min()) / 2
    return {"S_min": float(np.nanmin(S)), "smin_plus_one_half_width": float(half_width),
            "conditional_curvature_stderr": cond.stderr["phi_J"],
            "width_over_stderr": float(half_width / cond.stderr["phi_J"])}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--draws", type=int, default=40, help="noise draws per configuration (>= 30 for the study)")
    ap.add_argument("--bootstrap", type=int, default=0, help="bootstrap refits per draw (0: curvature errors only)")
    ap.add_argument("--configs", nargs="*", default=list(CONFIGS), choices=list(CONFIGS))
    ap.add_argument("--quick", action="store_true", help="5 draws of the first configuration (a smoke run)")
    ap.add_argument("--smin1", action="store_true",
                    help="also compare the 'S_min + 1' interval of phi_J with the curvature error")
    args = ap.parse_args(argv)
    if args.quick:
        args.draws, args.configs = 5, args.configs[:1]
    out = {}
    head = "| configuration | param | truth | mean | scatter (SD) | mean stderr | ratio | 2-sigma coverage | 1-sigma coverage | bias/SD |"
    if args.bootstrap:
        head += " boot ratio | boot 2-sigma cov. |"
    print(head)
    print("|" + "---|" * (head.count("|") - 1))
    for name in args.configs:
        r = run_config(name, args.draws, args.bootstrap)
        out[name] = r
        for k, row in r["params"].items():
            line = (f"| {name} | {k} | {row['truth']:g} | {row['mean']:.5g} | {row['scatter']:.3g} | "
                    f"{row['mean_stderr']:.3g} | {row['ratio']:.2f} | {row['cover2']:.2f} | "
                    f"{row['cover1']:.2f} | {row['bias_over_scatter']:+.2f} |")
            if args.bootstrap:
                line += f" {row['boot_ratio']:.2f} | {row['boot_cover2']:.2f} |"
            print(line)
        print(f"<!-- {name}: {r['draws']} draws, mean reduced chi2 {r['mean_redchi']:.3f}, "
              f"{r['seconds']:.1f} s -->")
        sys.stdout.flush()
    summary = {"calibration": out}
    if args.smin1:
        summary["smin_plus_one"] = check = smin_plus_one_check()
        print(f"S_min + 1 half-width of phi_J: {check['smin_plus_one_half_width']:.2g}; conditional "
              f"curvature error {check['conditional_curvature_stderr']:.2g} "
              f"(ratio {check['width_over_stderr']:.1f})")
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
