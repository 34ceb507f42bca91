"""Regenerate docs/errors.md: calibrated errors, seed-to-seed scatter, systematic errors against run settings.

Sections (each a table in docs/errors.md, figures in docs/errors/):

1. per-run calibration on synthetic runs of known truth (``benchmarks/calibrate_errors.py``'s
   rows, and its stored run against main's estimators, ``--baseline JSON``);
2. on our simulator: seed-to-seed scatter of D/rate, xi, p, sigma over seeds
   against the mean reported error, at two phi and two rates;
3. systematic error against the time step (dt -> 0 extrapolation, linear in dt);
4. D/rate against the upper end of its window (one long run, re-evaluated);
5. an example convergence record (error against strain and wall seconds).

Small systems and strains so the whole report runs in minutes on a shared
2-core machine; the sizes used are printed in the report.

    python benchmarks/error_report.py                       # rewrites docs/errors.md
    python benchmarks/error_report.py --quick --out /tmp/e  # seconds; what the tests run
    python benchmarks/error_report.py --baseline before.json --calibration after.json

Prints a summary and a JSON object as the last line.
"""

import argparse
import json
import os
import sys
import tempfile
import time

import numpy as np
import pandas as pd

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

import calibrate_errors  # noqa: E402  (benchmarks/ is not a package)

from shearjam.sweep.runner import run_scene  # noqa: E402
from shearjam.sweep.scene import Scene  # noqa: E402

SCALARS = ["D_over_rate", "xi", "pressure", "shear_stress"]

FULL = dict(n=64, seeds=8, phis=(0.80, 0.88), rates=(1e-2, 5e-2), production_strain=16.0,
            dts=(0.4, 0.2, 0.1, 0.05, 0.025), dt_strain=8.0, window_strain=64.0, segment_strain=16.0, cal_runs=60,
            cal_rows=tuple(calibrate_errors.ROWS))
QUICK = dict(n=32, seeds=2, phis=(0.88,), rates=(5e-2,), production_strain=10.0,
             dts=(0.2, 0.1), dt_strain=4.0, window_strain=10.0, segment_strain=2.0, cal_runs=3,
             cal_rows=("D_over_rate-short", "xi-short", "stress-short"))


def _scene(n, phi, rate, seed, production_strain, dt=0.1, observables=("msd", "corr", "stress")):
    return Scene(n=n, phi=phi, rate=rate, seed=seed, dt=dt, warmup_strain=1.0,
                 production_strain=production_strain, observables=observables,
                 relax_steps=2000, checkpoint_strain=production_strain, corr_interval=0.2)


def _run(scene, work):
    res = run_scene(scene, os.path.join(work, f"{scene.name}_dt{scene.dt}_strain{scene.production_strain}"),
                    progress=False)
    return res["observables"], res["provenance"]["wall_s"]


def seed_scatter(cfg, work):
    rows = []
    for phi in cfg["phis"]:
        for rate in cfg["rates"]:
            obs = [_run(_scene(cfg["n"], phi, rate, s, cfg["production_strain"]), work)[0]
                   for s in range(cfg["seeds"])]
            for name in SCALARS:
                v = np.array([o.get(name, np.nan) for o in obs], float)
                e = np.array([o.get(f"{name}_err", np.nan) for o in obs], float)
                ok = np.isfinite(v) & np.isfinite(e)
                scatter = float(np.std(v[ok], ddof=1)) if ok.sum() > 1 else np.nan
                rows.append({"phi": phi, "rate": rate, "observable": name, "seeds": int(ok.sum()),
                             "mean": float(np.mean(v[ok])) if ok.any() else np.nan,
                             "scatter": scatter, "mean_err": float(np.mean(e[ok])) if ok.any() else np.nan,
                             "scatter_over_err": scatter / float(np.mean(e[ok])) if ok.sum() > 1 else np.nan})
    return pd.DataFrame(rows)


def segment_check(cfg, work):
    """For each phi: one run 8x as long, its stress series cut into 8 runs; their scatter against their errors.

    Separates the estimator from seed-to-seed differences: if the segments
    also scatter more than their errors, the series is correlated over times
    a segment cannot see.  Also the blocking curve of each whole series
    (error of the mean against block length; it should plateau).
    """
    from shearjam.analysis.uncertainty import series_error
    rate = cfg["rates"][-1]
    rows, curve = [], []
    for phi in cfg["phis"]:
        scene = _scene(cfg["n"], phi, rate, 0, 8 * cfg["segment_strain"], observables=("stress",))
        folder = os.path.join(work, f"segments_{phi}")
        run_scene(scene, folder, progress=False)
        series = pd.read_csv(os.path.join(folder, "stress.csv"))
        k = len(series) // 8
        dg = float(series.strain.iloc[1] - series.strain.iloc[0])
        for name in ("pressure", "shear_stress"):
            est = [series_error(series[name].to_numpy()[i * k:(i + 1) * k]) for i in range(8)]
            m, e = np.array([x.mean for x in est]), np.array([x.err for x in est])
            rows.append({"phi": phi, "observable": name, "segment_strain": cfg["segment_strain"],
                         "scatter": float(m.std(ddof=1)), "mean_err": float(e.mean()),
                         "scatter_over_err": float(m.std(ddof=1) / e.mean())})
            x = series[name].to_numpy(float)
            length = 1
            while x.size >= 8:
                curve.append({"series": f"{name} phi {phi}", "block_strain": length * dg,
                              "err_of_mean": float(np.std(x, ddof=1) / np.sqrt(x.size))})
                x = x[x.size % 2:]
                x = 0.5 * (x[0::2] + x[1::2])
                length *= 2
    return pd.DataFrame(rows), pd.DataFrame(curve), (cfg["phis"], rate, 8 * cfg["segment_strain"])


def dt_scan(cfg, work):
    from shearjam.errors import NumericalInstabilityError
    from shearjam.sweep.runner import check_stability
    rows = []
    phi, rate = cfg["phis"][-1], cfg["rates"][-1]
    for dt in cfg["dts"]:
        scene = _scene(cfg["n"], phi, rate, 0, cfg["dt_strain"], dt=dt)
        try:
            check_stability(scene)
        except NumericalInstabilityError as exc:
            rows.append({"dt": dt, "stable": False, "note": str(exc).split(";")[0]})
            continue
        obs, wall = _run(scene, work)
        row = {"dt": dt, "stable": True, "wall_s": wall}
        for name in SCALARS:
            row[name], row[f"{name}_err"] = obs.get(name, np.nan), obs.get(f"{name}_err", np.nan)
        rows.append(row)
    table = pd.DataFrame(rows)
    extrap = {}
    stable = table[table.stable] if "stable" in table else table
    for name in SCALARS:
        sub = stable[np.isfinite(stable.get(name, pd.Series(dtype=float)))] if name in stable else stable[:0]
        if len(sub) >= 2:
            w = 1.0 / np.maximum(sub[f"{name}_err"].to_numpy(float), 1e-300) ** 2
            coef, cov = np.polyfit(sub.dt, sub[name], 1, w=np.sqrt(w), cov="unscaled") if len(sub) > 2 else \
                (np.polyfit(sub.dt, sub[name], 1), np.full((2, 2), np.nan))
            at01 = float(np.polyval(coef, 0.1))
            extrap[name] = {"dt0": float(coef[1]), "dt0_err": float(np.sqrt(cov[1, 1])),
                            "bias_at_dt_0.1": at01 - float(coef[1])}
    return table, extrap, (phi, rate)


def window_scan(cfg, work):
    """D/rate of one run against the upper end of its window (re-evaluated on the same accumulator)."""
    from shearjam.analysis import TransverseMSD
    from shearjam.sweep import runner
    phi, rate = cfg["phis"][0], cfg["rates"][-1]
    scene = _scene(cfg["n"], phi, rate, 0, cfg["window_strain"], observables=("msd",))
    state = runner._initial_state(scene)
    driver = runner._sim().OverdampedShear.from_state_dict(state["driver"])
    driver.run(scene.warmup_steps)
    accs = runner.make_accumulators(scene)
    runner._sample(driver, scene, accs)
    driver.run(scene.production_steps)
    acc = accs["msd"]
    assert isinstance(acc, TransverseMSD)
    rows = []
    for hi in (2.0, 4.0, 8.0, 16.0, 32.0, 100.0):
        acc.window = (1.0, hi)
        res = acc.result()
        rows.append({"window_hi_asked": hi, "window_used_hi": res.window_used[1], "capped": res.window_capped,
                     "D_over_rate": res.D_over_rate, "D_over_rate_err": res.D_over_rate_err,
                     "n_blocks": res.n_blocks})
    return pd.DataFrame(rows), (phi, rate, cfg["window_strain"]), res


def _md(table, floatfmt=".4g"):
    cols = list(table.columns)
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for _, r in table.iterrows():
        cells = []
        for c in cols:
            v = r[c]
            cells.append(format(v, floatfmt) if isinstance(v, (float, np.floating)) else str(v))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _cal_table(rows):
    t = pd.DataFrame([dict(row=k, **{c: v[c] for c in ("length", "truth", "mean", "scatter", "ratio",
                                                          "in_0.5_2", "cover_ci95", "cover_2err", "finite")})
                      for k, v in rows.items()])
    return t


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="tiny sizes (seconds), for the tests")
    ap.add_argument("--out", default=os.path.join(HERE, "..", "docs"),
                    help="folder of errors.md and errors/ figures (default docs/)")
    ap.add_argument("--calibration", help="JSON last line of calibrate_errors.py (else it is run here)")
    ap.add_argument("--baseline", help="JSON last line of calibrate_errors.py run against main's estimators")
    args = ap.parse_args(argv)
    cfg = QUICK if args.quick else FULL
    t0 = time.perf_counter()
    os.makedirs(os.path.join(args.out, "errors"), exist_ok=True)
    if args.calibration:
        cal = json.loads(open(args.calibration).read().strip().splitlines()[-1])["rows"]
    else:
        cal = calibrate_errors.calibrate(list(cfg["cal_rows"]), cfg["cal_runs"])
    base = json.loads(open(args.baseline).read().strip().splitlines()[-1])["rows"] if args.baseline else None
    with tempfile.TemporaryDirectory() as work:
        scatter = seed_scatter(cfg, work)
        segments, blocking_curve, seg_scene = segment_check(cfg, work)
        dts, extrap, dt_scene = dt_scan(cfg, work)
        window, win_scene, win_res = window_scan(cfg, work)
    figures = {}
    from shearjam._plotting import pyplot
    plt = pyplot()
    ax1, ax2 = win_res.plot_convergence()
    fig = ax1.figure
    fig.tight_layout()
    figures["convergence"] = os.path.join("errors", "convergence.png")
    fig.savefig(os.path.join(args.out, figures["convergence"]), dpi=110)
    plt.close(fig)

    lines = ["# Errors against run time", "",
             "Generated by `python benchmarks/error_report.py" + "".join(f" {a}" for a in (argv or sys.argv[1:]))
             + "`"
             f" ({time.strftime('%Y-%m-%d')}, {time.perf_counter() - t0:.0f} s on a shared 2-core machine). "
             "How each error is computed: [analysis.md](analysis.md).", "",
             "## 1. Per-run calibration on synthetic runs of known truth", "",
             "Made by `python benchmarks/calibrate_errors.py --runs 150` and `... --runs 150 --only "
             "D_over_rate200` (the JSON last lines are stored in docs/errors/calibration_after.json; the same "
             "commands with `PYTHONPATH=/work/main`, i.e. main at 176b7cb, gave calibration_before.json). "
             "Rows: see the script's docstring; `D_over_rate-200walkers` is the case of issue 10. `in_0.5_2`: fraction "
             "of runs whose reported error is within [0.5, 2] x the true run-to-run scatter (asked >= 0.90); "
             "`cover_ci95`: fraction whose 95 % Student-t interval contains the truth (asked 0.93-0.97); "
             "`cover_2err`: the same with +-2 errors.", "", "After (this branch):", "",
             _md(_cal_table(cal), ".3g"), ""]
    if base:
        lines += ["Before (main's estimators, same script with `PYTHONPATH=/work/main`; main has no "
                  "Student-t intervals, so `cover_ci95` is nan):", "", _md(_cal_table(base), ".3g"), ""]
    lines += ["## 2. Seed-to-seed scatter on our simulator", "",
              f"N = {cfg['n']}, warm-up strain 1, production strain {cfg['production_strain']}, "
              f"{cfg['seeds']} seeds per (phi, rate), dt = 0.1. `scatter_over_err` = standard deviation over "
              "seeds / mean reported error (1 = calibrated; with 8 seeds the scatter itself is known to "
              "about +-25 %).", "", _md(scatter, ".3g"), "",
              "Passing the factor-1.3 criterion: "
              f"{int((np.abs(np.log(scatter.scatter_over_err)) <= np.log(1.3)).sum())} of "
              f"{int(np.isfinite(scatter.scatter_over_err).sum())} rows.", "",
              "### 2b. The same check inside one run", "",
              f"phi = {', '.join(map(str, seg_scene[0]))}, rate = {seg_scene[1]}, N = {cfg['n']}, seed 0: one run "
              f"of production strain {seg_scene[2]} each, its stress series cut into 8 segments, each analysed "
              "as a run of its own.", "",
              _md(segments, ".3g"), "",
              "Blocking curve of the whole series (standard error of the mean of block averages against "
              "block length; for a series whose correlation time is shorter than the blocks it is flat):", "",
              _md(blocking_curve.pivot(index="block_strain", columns="series", values="err_of_mean")
                  .reset_index(), ".3g"), "",
              "## 3. Systematic error against the time step", "",
              f"phi = {dt_scene[0]}, rate = {dt_scene[1]}, N = {cfg['n']}, production strain {cfg['dt_strain']}, "
              "seed 0; dt outside the explicit-Euler limit are marked unstable.", "", _md(dts, ".4g"), "",
              "Linear extrapolation to dt -> 0 (weighted by the reported errors) and the bias of dt = 0.1:", ""]
    if extrap:
        lines += [_md(pd.DataFrame([dict(observable=k, **v) for k, v in extrap.items()]), ".3g"), ""]
    lines += ["## 4. D/rate against the upper end of its window", "",
              f"One run: phi = {win_scene[0]}, rate = {win_scene[1]}, N = {cfg['n']}, production strain "
              f"{win_scene[2]}; the same accumulator re-evaluated with window (1, hi).", "", _md(window, ".4g"), "",
              "## 5. Convergence record of that run", "", f"![convergence]({figures['convergence']})", "",
              "## Known limits", "",
              "- Per-run errors rest on the correlations a run can see. A series correlated over times "
              "comparable to the run (section 2b: a blocking curve still rising at the longest blocks) gets "
              "errors that are too small, by the factor in section 2b, and no single-run estimator can "
              "detect it; use several seeds (their scatter) or longer runs.",
              "- Where the segments of one run are calibrated but the seeds scatter more (section 2 against "
              "2b), the runs differ by something that lasts longer than a run (the packing, the transient "
              "after the warm-up): quote the seed-to-seed scatter.",
              "- The D/rate error assumes a diffusive MSD in the window (the independent-walker covariance "
              "scaled by one measured factor). Where Delta^2/(2 gamma) still falls across the window "
              "(section 4), D/rate depends on the window and its error is too small.",
              "- Stopping at a target error (`shearjam run --target-error`) stops at the first checkpoint "
              "where the estimated errors are below the target; since the estimates scatter, the true "
              "error at the stop is somewhat larger than the target on average.", "",
              "## Not measured here", "",
              "Against N (1024 to 8192) and warm-up strain, and the collapse parameters against the core-hours "
              "of a sweep, are not in this report yet (too long for the shared machine this was written on).", ""]
    with open(os.path.join(args.out, "errors.md"), "w") as fh:
        fh.write("\n".join(lines))
    summary = {"benchmark": "error_report", "quick": bool(args.quick), "wall_s": round(time.perf_counter() - t0, 1),
               "seed_scatter_over_err": {f"{r.observable}@phi{r.phi}_rate{r.rate:g}": r.scatter_over_err
                                         for r in scatter.itertuples()},
               "dt_extrapolation": extrap, "out": os.path.abspath(os.path.join(args.out, "errors.md"))}
    print(_md(scatter, ".3g"))
    print(json.dumps(summary, default=float))


if __name__ == "__main__":
    main()
