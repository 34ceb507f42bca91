"""Regenerate docs/errors.md: calibrated errors, seed-to-seed scatter, systematic errors against run settings.

Sections (each a table in docs/errors.md, figures in docs/errors/):

1. per-run calibration on synthetic runs of known truth (``benchmarks/calibrate_errors.py``'s
   rows; stored earlier runs with ``--previous``, ``--xi-before``, ``--baseline``);
2. on our simulator at N = 1024: seed-to-seed scatter of D/rate, xi, p, sigma over 8 seeds
   against the mean reported error, at two phi and two rates
   (``benchmarks/calibrate_on_simulator.py``, ``--simulator JSON``), and inside one run (N = 64);
   2f: p and sigma at phi 0.80, rate 1e-2 on the stored 32-seed runs of 2e (drift, pooled
   autocorrelation, segments, Gaussian replay; ``benchmarks/calibrate_stress_long_lags.py``,
   ``--stress-long-lags JSON``);
3. systematic error against the time step (dt -> 0 extrapolation, linear in dt; N = 64);
4. D/rate against the upper end of its window (one long run, re-evaluated; N = 64);
5. an example convergence record (error against strain and wall seconds);
6. runs that stop at a target error against their pilot's prediction
   (``benchmarks/check_target_error.py``, ``--target JSON``);
7-9. against N (1024-8192), dt at N = 1024, warm-up strain, and the collapse parameters against the
   core-hours of a sweep (``benchmarks/systematics.py``, ``--systematics JSON``); 10. the
   high-rate warm-up transient (``benchmarks/check_warmup_transient.py``, ``--warmup JSON``).

Sections 2 and 6 run their scripts' ``--quick`` modes when no JSON is given; 7-9 are
left out without one.  What made docs/errors.md::

    python benchmarks/error_report.py --calibration docs/errors/calibration_now.json \
        --xi-before docs/errors/calibration_xi_before_fix.json \
        --previous docs/errors/calibration_session1.json --baseline docs/errors/calibration_before.json \
        --simulator docs/errors/simulator.json --simulator-short docs/errors/simulator_production40.json \
        --simulator-steady docs/errors/simulator_steady.json \\
        --target docs/errors/target_error.json docs/errors/target_error_pilot128.json \\
                 docs/errors/target_error_pilot128x4.json \\
                 docs/errors/target_error_own_rule.json docs/errors/target_error_pilot128_own_rule.json \\
                 docs/errors/target_error_pilot128_own_rule_seeds4-7.json \\
        --xi-segments docs/errors/xi_segments.json \\
        --xi-windows docs/errors/xi_windows_phi080.json docs/errors/xi_windows_phi088.json \\
        --error-of-error docs/errors/error_of_error.json \\
        --systematics docs/errors/systematics.json --warmup docs/errors/warmup_transient.json
    # the full command of the current docs/errors.md is its first paragraph
    python benchmarks/error_report.py --quick --out /tmp/e  # seconds; what the tests run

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
import calibrate_on_simulator  # noqa: E402
import check_target_error  # noqa: E402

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
    from shearjam.errors import InputError, NumericalInstabilityError
    from shearjam.sweep.runner import check_stability
    rows = []
    phi, rate = cfg["phis"][-1], cfg["rates"][-1]
    for dt in cfg["dts"]:
        try:
            scene = _scene(cfg["n"], phi, rate, 0, cfg["dt_strain"], dt=dt)
            check_stability(scene)
            obs, wall = _run(scene, work)
        except (NumericalInstabilityError, InputError) as exc:
            # unstable, or refused by the strain-per-step accuracy limit
            rows.append({"dt": dt, "stable": False, "note": str(exc).split(";")[0].split(":")[0]})
            continue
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


def _last_json(path):
    with open(path) as fh:
        return json.loads(fh.read().strip().splitlines()[-1])


def _capture(main, argv):
    """Run a benchmark's main() and return its JSON last line."""
    import contextlib
    import io
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        main(argv)
    return json.loads(buf.getvalue().strip().splitlines()[-1])


def _sim_tables(sim):
    keys = ["phi", "rate", "observable", "seeds", "mean", "scatter", "mean_err", "ratio", "ratio_lo68",
            "ratio_hi68", "within_1_3"]
    rows = pd.DataFrame([{k: r.get(k, np.nan) for k in keys} for r in sim["rows"]])
    # scatter / median reported error: robust to one run whose error is huge (a flat xi minimum)
    rows["ratio_median_err"] = [r["scatter"] / float(np.median(r["errors"])) if r.get("errors") else np.nan
                                for r in sim["rows"]]
    pooled = pd.DataFrame(sim["pooled"])
    return pooled, rows


def _warmup_transient_lines(warmup):
    """Section 10: the bias of a warm-up of strain 1 at high rates (shear-induced layering)."""
    table = pd.DataFrame([{
        "N": r["n"], "phi": r["phi"], "rate": r["rate"], "seeds": len(r["seeds"]),
        "window": f"{r['reference_window'][0]:g}-{r['reference_window'][1]:g}",
        "p bias %": 100 * r["bias"]["pressure"]["relative_bias"],
        "p bias err %": 100 * r["bias"]["pressure"]["relative_bias_err"],
        "sigma bias %": 100 * r["bias"]["shear_stress"]["relative_bias"],
        "sigma bias err %": 100 * r["bias"]["shear_stress"]["relative_bias_err"],
        "layering at strain 1": r["layering_at_window_end"][0],
        f"layering at strain {r['strain']:g}": r["layering_at_window_end"][-1],
        "p plateau": r["bias"]["pressure"]["plateau"]} for r in warmup["rows"]])
    commands = warmup.get("commands", ["python benchmarks/check_warmup_transient.py"])
    return ["## 10. A warm-up of strain 1 at high rates: shear-induced layering", "",
            "Each scene discards `warmup_strain` (1, as in the paper: 'shear strain larger than unity') "
            "from a relaxed random packing. At high rates that is not enough: p and sigma keep falling for a "
            "strain of order 100 while the disks order into layers parallel to the flow (spacing about "
            "1 d0) that slide over each other. `layering` is max_n S(k_y = 2 pi n / Ly) / N (about 1/N in a "
            "liquid). The bias is that of the reference scenes' own window (strain 1 to 1 + production "
            "strain) against the mean over the last window (strain 104-200), mean over seeds with the "
            "seed-to-seed standard error (2 seeds at N = 8192: rough errors).", "",
            "It is the model's physics, not this code's: LAMMPS running the exported deck from the same "
            "starts (N = 1024, phi 0.84, rate 0.1, 4 seeds) gives mean p 0.0397 over strain 0-50 and "
            "0.0338 over 350-400, against 0.0398 and 0.0337 here (seed-to-seed errors 0.0002-0.0007). "
            "Composition bands are absent (variance of the large-disk fraction over 16 slabs along y "
            "0.5-1.3 times random mixing): it is not demixing.", "",
            _md(table, ".3g"), "",
            "- At rate 0.1 every phi is affected, at both sizes; at 3e-2 the fluid side (phi 0.80) strongly "
            "and phi 0.84 by 1-5 %; at 1e-2 and below the window agrees with the long-strain plateau "
            "within about 1 %.",
            "- The committed reference data (N = 1024, warm-up 1) therefore measure the isotropic "
            "transient, not the steady state, at rate 1e-1 (every phi) and 3e-2 (phi <= 0.84).",
            "- The paper's scaling describes the disordered flowing state; the paper-size campaign keeps "
            "warm-up 1 and flags rates >= 3e-2 as transient (data/README.md). The layered steady state "
            "needs a warm-up strain of 100 or more.", "",
            "Commands: " + "; ".join(f"`{c}`" for c in commands) + ".", ""]


def _merged(paths):
    """The rows and group rows of several calibrate_on_simulator.py JSONs (one per state-point set)."""
    runs = [_last_json(p) for p in paths]
    return runs, [r for run in runs for r in run["rows"]], [r for run in runs for r in run.get("group_rows", [])]


def _seeds32_lines(new_paths, old_paths, soft_paths, moves, soft_cal):
    """Section 2e: the lag-dependent D/rate error on 32 seeds per row, before and after; xi's soft bin choice tried."""
    runs, rows, groups = _merged(new_paths)
    _, old_rows, old_groups = _merged(old_paths) if old_paths else (None, [], [])
    _, soft_rows, _ = _merged(soft_paths) if soft_paths else (None, [], [])
    key = lambda r: (r["phi"], r["rate"], r["observable"])  # noqa: E731
    before = {key(r): r for r in old_rows}
    soft = {key(r): r for r in soft_rows}
    rows = [r for r in rows if "ratio" in r]          # rows with two or more finite values
    groups = [g for g in groups if "ratio" in g]
    table = []
    for r in rows:
        b = before.get(key(r), {})
        table.append({"phi": r["phi"], "rate": r["rate"], "observable": r["observable"], "seeds": r["seeds"],
                      "scatter": r["scatter"], "mean_err_before": b.get("mean_err", np.nan),
                      "ratio_before": b.get("ratio", np.nan), "mean_err": r["mean_err"], "ratio": r["ratio"],
                      "ratio_lo68": r["ratio_lo68"], "ratio_hi68": r["ratio_hi68"], "within_1_3": r["within_1_3"],
                      "ratio_median_err": r["ratio_median_err"]})
    table = pd.DataFrame(table)
    gbefore = {key(g) + (g["group"],): g for g in old_groups}
    gtab = []
    for (phi, rate, obs), grp in pd.DataFrame(groups).groupby(["phi", "rate", "observable"], sort=False):
        g = grp.sort_values("group")
        old = [gbefore.get((phi, rate, obs, k), {}) for k in g.group]
        gtab.append({"phi": phi, "rate": rate, "observable": obs,
                     "group_ratios_before": ", ".join(f"{o.get('ratio', np.nan):.2f}" for o in old),
                     "group_ratios": ", ".join(f"{v:.2f}" for v in g.ratio),
                     "within_1_3_before": int(sum(bool(o.get("within_1_3", False)) for o in old)),
                     "within_1_3": int(g.within_1_3.sum()), "groups": len(g)})
    gtab = pd.DataFrame(gtab)
    cfgs = "; ".join(f"rate {', '.join(f'{r:g}' for r in run['config']['rates'])}: warm-up "
                     f"{', '.join(f'{v:g}' for v in run['config']['warmup_strain'].values())}, production "
                     f"{', '.join(f'{v:g}' for v in run['config']['production_strain'].values())}" for run in runs)
    seeds = runs[0]["config"]["seeds"]
    first = runs[0]["config"].get("first_seed", 0)
    inside = table[table.within_1_3]
    outside = table[~table.within_1_3]
    d = table[table.observable == "D_over_rate"]
    g_in, g_in_before = int(gtab.within_1_3.sum()), int(gtab.within_1_3_before.sum())
    lines = [f"### 2e. {seeds} seeds per row, and the D/rate error's factor measured at every lag", "",
             "The D/rate error scales the independent-walker covariance of the MSD by a factor for collective, "
             "non-Gaussian motion. It was one factor, measured at the window's first lag; on our simulator it "
             "depends on the lag (one run at phi 0.88, rate 1e-2, 160 strain: 1.56 at gamma 1, 0.82 at 3.8, 0.97 at "
             "8, 0.53-0.60 at 12-16, 0.05-0.2 from the few blocks at 20-33; 7.9 at gamma 1 and 2.5-3.9 beyond 12 at "
             "phi 0.80). It is now measured at every lag with at least 3 time blocks and fitted as a power law of "
             "the lag (`msd.amplitude_law`; module notes of shearjam/analysis/msd.py). The choice among variants "
             "(one factor; a power law with and without Akaike's rule for its slope; a separate level per origin "
             "grid; the raw per-lag factors) was made on separate development runs (seeds 100-107 at phi 0.88, "
             "rate 1e-2, warm-up 330: ratio 0.67 with the old factor, 0.78 with the power law), before the runs "
             "below were analysed; the synthetic calibration of section 1 is for the same estimator.", "",
             f"N = {runs[0]['config']['n']}, seeds {first}-{first + seeds - 1} per (phi, rate), dt 0.1 ({cfgs}: "
             "rate 1e-2 past the first 320 strain after the packing, section 2a). Each run once, its "
             "accumulators kept (`--store`), then analysed by this revision's estimators and, the same runs, "
             "by the previous revision's (`before`; ec3ebfb). Groups of 8 are the seeds in order, fixed before "
             "the runs. Commands (the campaign took ~40 minutes of two processes on the shared machine):", "",
             "    python benchmarks/calibrate_on_simulator.py --phis 0.88 --rates 0.01 --warmup-strain 330 "
             "--production-strain 160 --seeds 32 --store /tmp/simcal_steady     # and --phis 0.80",
             "    python benchmarks/calibrate_on_simulator.py --phis 0.88 --rates 0.001 --warmup-strain 10 "
             "--production-strain 20 --seeds 32 --store /tmp/simcal_1e3         # and --phis 0.80",
             "    python benchmarks/calibrate_on_simulator.py --phis 0.80 0.88 --rates 0.01 --warmup-strain 330 "
             "--production-strain 160 --seeds 32 --groups 4 --store /tmp/simcal_steady --analyse-only "
             "--out docs/errors/simulator32_steady.json    # likewise rate 1e-3: simulator32_rate1e-3.json",
             "    PYTHONPATH=<export of ec3ebfb> python benchmarks/calibrate_on_simulator.py ... --analyse-only "
             "--out docs/errors/simulator32_steady_before.json", "",
             f"Pooled over the {seeds} seeds (the scatter of {seeds} values known to ~13 %: `ratio_lo68`-`ratio_hi68` "
             f"from chi^2_{seeds - 1}); p's, sigma's and xi's estimators did not change:", "",
             _md(table, ".3g"), "",
             f"{len(inside)} of {len(table)} rows within [1/1.3, 1.3] (before: "
             f"{int(((table.ratio_before >= 1 / 1.3) & (table.ratio_before <= 1.3)).sum())}). D/rate: "
             + ", ".join(f"phi {r.phi:g} rate {r.rate:g} {r.ratio_before:.2f} -> {r.ratio:.2f}" for r in d.itertuples())
             + ". Outside: " + ("; ".join(f"{r.observable} at phi {r.phi:g}, rate {r.rate:g} ({r.ratio:.2f}, 68 % "
                                          f"interval {r.ratio_lo68:.2f}-{r.ratio_hi68:.2f})"
                                          for r in outside.itertuples()) or "none") + ".", "",
             "The same seeds in four groups of 8, each group's ratio (a calibrated error lands inside [1/1.3, 1.3] "
             f"in ~66 % of 8-seed groups): {g_in} of {int(gtab.groups.sum())} group-rows inside (before: "
             f"{g_in_before}).", "", _md(gtab, ".3g"), "",
             "The 8-seed rows of sections 2 and 2a (D/rate at phi 0.88, rate 1e-2: 0.31; xi at phi 0.88, rate 1e-3: "
             "0.41) are not reproduced at 32 seeds: there the previous estimators read 0.76 and 0.88. The seed-0-7 "
             "group of this campaign does not repeat those runs' values either (the code has changed since: "
             "different trajectories from the same seeds), and 8-seed groups of one row scatter widely (xi at "
             "phi 0.80, rate 1e-2: 0.35-1.94), so the old rows' extremes were in part the scatter of 8 seeds.", ""]
    if soft_rows:
        srows = []
        for r in rows:
            if r["observable"] != "xi":
                continue
            s_ = soft.get(key(r), {})
            srows.append({"phi": r["phi"], "rate": r["rate"], "scatter": r["scatter"], "mean_err": r["mean_err"],
                          "ratio": r["ratio"], "soft_scatter": s_.get("scatter", np.nan),
                          "soft_mean_err": s_.get("mean_err", np.nan), "soft_ratio": s_.get("ratio", np.nan),
                          "soft_ratio_median_err": s_.get("ratio_median_err", np.nan)})
        lines += ["#### xi where the well's bottom sits between two bins: a soft bin choice, tried and reverted", "",
                  "xi is the vertex of a parabola around the lowest bin of C(x). Where the bottom sits half-way "
                  "between two bins, noise picks the lowest. For the three-bin parabolas (lowest bin at x <= 3.5 d0 with 0.5-wide "
                  "bins) the value does not jump there (at an exact tie both three-point vertices are k + 1/2), but "
                  "the error does: the parabola on the shallow side is weakly curved and its vertex noisy. Tried "
                  "(commit 78c483b): the lowest bin and each neighbour weighted by the chance, from C's jackknife "
                  "errors, that it is the lowest, xi the weighted mean of their parabolas' vertices (continuous in "
                  "the data; replicates keep the weights). Synthetic standing wave: passes (xi-short 1000 runs "
                  + (f"ratio {soft_cal['xi-short']['ratio']:.2f}, in_0.5_2 {soft_cal['xi-short']['in_0.5_2']:.3f}, "
                     f"cover_ci95 {soft_cal['xi-short']['cover_ci95']:.3f}; xi-long 400 runs ratio "
                     f"{soft_cal['xi-long']['ratio']:.2f}, in_0.5_2 {soft_cal['xi-long']['in_0.5_2']:.3f}, cover_ci95 "
                     f"{soft_cal['xi-long']['cover_ci95']:.3f}; docs/errors/calibration_xi_soft.json)" if soft_cal else "")
                  + ". On the 32 seeds above (docs/errors/simulator32_*_xi_soft.json) its errors were 1.5-2x the "
                  "scatter wherever it acted (the neighbour's weakly curved parabola enters every run whose two "
                  "lowest bins are within their errors; a linearised jackknife gives the same errors, so it is not "
                  "the jackknife's nonlinearity), while the plain rule is calibrated on all four rows:", "",
                  _md(pd.DataFrame(srows), ".3g"), "",
                  "So it was reverted; xi and its error are the plain rule's, and no committed xi moves. "]
        if moves:
            summ = pd.DataFrame(moves["summary"])
            lines[-1] += ("Had it been kept, the committed xi would have moved as follows (soft - plain, from every "
                          "committed corr.csv, read only, at 78c483b; docs/errors/xi_soft_choice_moves.json; the "
                          f"plain rule reproduces the stored xi: {moves['hard_equals_stored']}):")
            lines += ["", _md(summ, ".3g"), ""]
        else:
            lines += [""]
    return lines


def _stress_long_lags_lines(path):
    """Section 2f: why p and sigma at phi 0.80, rate 1e-2 read ~0.77 over 32 seeds (calibrate_stress_long_lags.py)."""
    res = _last_json(path)
    rows, reps = pd.DataFrame(res["rows"]), pd.DataFrame(res["replay"])
    segs, blk, acf = pd.DataFrame(res["segments"]), pd.DataFrame(res["blocking"]), res["acf"]
    at = lambda t, phi, rate, obs: t[(t.phi == phi) & (t.rate == rate) & (t.observable == obs)]  # noqa: E731
    p, s = at(rows, 0.8, 0.01, "pressure").iloc[0], at(rows, 0.8, 0.01, "shear_stress").iloc[0]
    cut = min(c for c in res["cut"] if c > 0)
    rep = lambda obs, c: at(reps, 0.8, 0.01, obs)[lambda t: t.cut == c].iloc[0]  # noqa: E731
    rp, rs, wp, ws = rep("pressure", cut), rep("shear_stress", cut), rep("pressure", 0.0), rep("shear_stress", 0.0)
    mid = [rep(o, 0.25) for o in ("pressure", "shear_stress")] if 0.25 in res["cut"] else None
    ap_ = next(a for a in acf if a["phi"] == 0.8 and a["rate"] == 0.01 and a["observable"] == "pressure")
    as_ = next(a for a in acf if a["phi"] == 0.8 and a["rate"] == 0.01 and a["observable"] == "shear_stress")
    seg = lambda obs: at(segs, 0.8, 0.01, obs).set_index("segment_strain").ratio  # noqa: E731
    sp, ss = seg("pressure"), seg("shear_stress")
    others = rows[~((rows.phi == 0.8) & (rows.rate == 0.01))]
    rtab = rows[["phi", "rate", "observable", "seeds", "scatter", "mean_err", "ratio", "chi2_lo68", "chi2_hi68",
                 "boot_lo68", "boot_hi68", "err_cv", "blocks_used", "z_sd", "z_within_1", "group_ratios",
                 "ratio_without_lowest_group", "seed_pair_corr"]]
    dtab = rows[["phi", "rate", "observable", "ratio", "ratio_common_removed", "drift_chi2", "drift_chi2_dof",
                 "drift_chi2_p", "drift_slope_sigma", "drift_span_over_mean_err", "drift_worst_bin_strain",
                 "drift_worst_bin_sigma", "drift_worst_bin_seeds_same_side"]]
    stab = segs.assign(col=lambda t: "phi " + t.phi.map("{:g}".format) + " rate " + t.rate.map("{:g}".format)
                       + " " + t.observable)
    stab = {rate: stab[stab.rate == rate].pivot(index="segment_strain", columns="col", values="ratio").reset_index()
            for rate in sorted(segs.rate.unique(), reverse=True)}
    btab = at(blk, 0.8, 0.01, "pressure")[["block_strain", "blocks", "rms_err", "scatter_over_rms_err"]].merge(
        at(blk, 0.8, 0.01, "shear_stress")[["blocks", "rms_err", "scatter_over_rms_err"]], on="blocks",
        suffixes=("_p", "_sigma"))
    acf_rows = []
    for a in acf:
        if a["rate"] != 0.01:
            continue
        acf_rows.append({k: v for k, v in a.items()})
    atab = pd.DataFrame(acf_rows)
    reps_t = reps[["phi", "rate", "observable", "cut", "runs", "true_over_mean_err", "in_0_5_2", "err_cv",
                   "set_ratio_median", "set_ratio_lo68", "set_ratio_hi68", "observed_ratio", "p_low"]]
    fig = os.path.join("errors", os.path.basename(res["figure"])) if res.get("figure") else None
    w10 = lambda a: a.get("W_9.99", a.get("W_10", np.nan))  # noqa: E731
    # how many jackknife errors the tail factor of p and of sigma lies below 1
    z = sorted((1 - a["tail_factor"]) / a["tail_factor_err"] for a in (ap_, as_))
    zs = f"{z[0]:.1f}-{z[1]:.1f}"
    lines = [
        "### 2f. p and sigma at phi 0.80, rate 1e-2: why 32 seeds agree better than their errors say", "",
        f"The one row of section 2e outside [1/1.3, 1.3] is p at phi 0.80, rate 1e-2 (ratio {p.ratio:.3f}; sigma "
        f"{s.ratio:.3f}, just inside). The stored runs of section 2e, re-analysed (no new simulation; "
        f"docs/errors/simulator32_stress_long_lags.json, {res['wall_s']:.0f} s on the shared 2-core machine):", "",
        "    python benchmarks/calibrate_stress_long_lags.py --store /tmp/simcal_steady /tmp/simcal_1e3 "
        "--out docs/errors/simulator32_stress_long_lags.json --figure docs/errors/stress_seed_mean.png", "",
        "Per row: the ratio with its 68 % interval from chi^2 (the scatter's own uncertainty only, as in section "
        "2e) and from resampling seeds (`boot_*`, which also carries the scatter of the reported errors); "
        "`err_cv` the scatter of the 32 reported errors over their mean; `blocks_used` blocks x runs at the "
        "level the blocking read; `z_sd` the standard deviation over runs of (run mean - seed mean) / the run's "
        "own error, and `z_within_1` the fraction of runs within one error of the seed mean (1 and 0.68 for "
        "calibrated Gaussian errors: the per-run view); `group_ratios` the ratios of the four 8-seed groups "
        "of section 2e, `ratio_without_lowest_group` that of the 24 other seeds, and `seed_pair_corr` the mean "
        "correlation of two seeds' series (blocks of 1/160 of the run, own means removed; 0 for independent "
        "runs).", "",
        _md(rtab, ".3g"), ""]
    if fig:
        lines += [f"![seed mean of p and sigma against strain]({fig})", "",
                  "Seed mean of p and sigma in 16 bins of the run, +-1 seed-to-seed error (32 seeds).", ""]
    lines += [
        "**(a) A drift common to all seeds: present, small.** `ratio_common_removed`: the ratio of the runs "
        "with the seed mean at each strain subtracted (scaled by sqrt(32/31) for the share of each run's own "
        "noise that goes with it); `drift_chi2` that of the seed mean in 16 bins of the run about its overall "
        "mean, from each bin's seed-to-seed error; `drift_slope_sigma` the slope common to all seeds in its "
        "standard errors, `drift_span_over_mean_err` its rise over the run in mean reported errors; "
        "`drift_worst_bin_*` the bin furthest from the mean and how many seeds lie on that side of their own "
        "mean there.", "", _md(dtab, ".3g"), "",
        f"At phi 0.80, rate 1e-2 the seed mean is not flat: "
        f"chi^2 {p.drift_chi2:.1f} for {int(p.drift_chi2_dof)} dof (p = {p.drift_chi2_p:.3f}) for p and "
        f"{s.drift_chi2:.1f} (p = {s.drift_chi2_p:.3f}) for sigma, its largest excursion "
        f"{p.drift_worst_bin_sigma:+.1f} standard errors in the bin at strain {p.drift_worst_bin_strain:.0f} "
        f"after the packing ({int(p.drift_worst_bin_seeds_same_side)} of {int(p.seeds)} seeds on that side of "
        "their own mean there) and a slope common to all seeds of "
        f"{p.drift_slope_sigma:.1f} and {s.drift_slope_sigma:.1f} standard errors (its span over the run "
        f"{p.drift_span_over_mean_err:.1f} and {s.drift_span_over_mean_err:.1f} mean errors). The other rows "
        f"show at most {others.drift_slope_sigma.abs().max():.1f} standard errors of slope; phi 0.88, rate 1e-3 (20 "
        "strain after a warm-up of 10) has chi^2 p = "
        + ", ".join(f"{v:.2f}" for v in others[(others.phi == 0.88) & (others.rate == 0.001)].drift_chi2_p)
        + " (p, sigma) without a change of its ratios on removing it. So the ensemble "
        "at this state point still changes 330-490 strain after the packing (where the disks slowly order "
        "into layers, section 10; that the two are linked is not shown here). A common drift enlarges every "
        "run's blocking error and not the scatter between seeds, but removing it moves the ratio only to "
        f"{p.ratio_common_removed:.3f} (p) and {s.ratio_common_removed:.3f} (sigma).", "",
        "**(b) The estimator: a few per cent conservative for this correlation, not the cause.** The blocking curve "
        "(rms over the 32 runs of the standard error from blocks of each length; `scatter_over_rms_err` 1 "
        "where it meets the seeds' scatter) is still rising at the longest blocks:", "",
        _md(btab, ".3g"), "",
        f"so the correlations of p and sigma here reach tens of strain; the blocking reads 7-62 blocks and the "
        f"32 errors scatter by {p.err_cv:.0%} and {s.err_cv:.0%} (8-15 % at phi 0.88, rate 1e-2). The pooled "
        "autocorrelation of the 32 seeds (about the seed mean at each strain) gives the error of a run's mean "
        "when summed to lag W (`W_*`, strain), the integrated autocorrelation time to W = T/8 (`tau_int_strain`) "
        "and `tail_factor` = sqrt(sum over all lags / sum to T/8) with its jackknife error over seeds (the sum "
        "over all lags is the seeds' scatter, an identity):", "",
        _md(atab, ".3g"), "",
        f"Summed to 10-20 strain it gives {w10(ap_):.3g} and {ap_['W_20']:.3g} for p against the mean reported "
        f"{ap_['mean_err']:.3g} ({w10(as_):.3g}, {as_['W_20']:.3g} against {as_['mean_err']:.3g} for sigma): "
        "the blocking reports what the correlations a run can resolve say. Gaussian series with this "
        f"autocorrelation cut at {cut:g} x the run (20 strain, tapered to zero at 40; the cut was taken where "
        f"the summed autocorrelation above stops rising, before any replay was run), {int(rp.runs)} runs "
        f"analysed by `series_error`: exact / mean reported error {rp.true_over_mean_err:.3f} (p), "
        f"{rs.true_over_mean_err:.3f} (sigma), `in_0.5_2` {rp.in_0_5_2:.3f}, {rs.in_0_5_2:.3f}; their errors "
        f"scatter by {rp.err_cv:.0%} and {rs.err_cv:.0%}, near the measured runs' {p.err_cv:.0%} and "
        f"{s.err_cv:.0%}, so the replay is a fair model of what the estimator sees. The "
        "estimator is a few per cent conservative for this shape, inside section 1's calibration, and was not "
        "changed (no variant was tried: there is no bias of the size of the miss to remove).", "",
        "**(c) The rest: the scatter of 32 seeds, mostly one group of 8, beyond the ~20 strain a run "
        "resolves.** By the identity above the seeds' scatter is the pooled autocorrelation summed over all "
        "lags; it is smaller than the sum to 20 strain by the tail factor "
        f"{ap_['tail_factor']:.3f} +- {ap_['tail_factor_err']:.3f} (p) and "
        f"{as_['tail_factor']:.3f} +- {as_['tail_factor_err']:.3f} (sigma), {zs} jackknife errors below 1: "
        "either parts of a run more than 20 strain apart are, net, anticorrelated, or these 32 seeds happen to "
        f"agree. Where it sits: the 8-seed groups read {p.group_ratios} (p) and {s.group_ratios} (sigma); "
        f"without the lowest (seeds 24-31) the 24 others read {p.ratio_without_lowest_group:.2f} and "
        f"{s.ratio_without_lowest_group:.2f}. The runs are independent (`seed_pair_corr` "
        f"{p.seed_pair_corr:+.3f}) and alike in length and sampling. Per run: `z_sd` {p.z_sd:.2f} and "
        f"{s.z_sd:.2f} (each known to ~13 %), {p.z_within_1:.0%} and {s.z_within_1:.0%} of runs within one "
        "error of the seed mean (0.68 calibrated). Segments of each run, each analysed as a run of its own (ratio "
        "pooled over a run's segments), show the same from both sides: errors too small for segments of 5-20 "
        f"strain ({sp.iloc[:3].min():.2f}-{sp.iloc[:3].max():.2f} for p, {ss.iloc[:3].min():.2f}-"
        f"{ss.iloc[:3].max():.2f} for sigma, each known to 2-5 % from its dof; "
        "correlations of 5-40 strain that a short segment cannot see), about right at 40 strain "
        f"({sp.iloc[3]:.2f}, {ss.iloc[3]:.2f}), too large at 80 and 160 ({sp.iloc[4]:.2f}, {sp.iloc[5]:.2f}; "
        f"{ss.iloc[4]:.2f}, {ss.iloc[5]:.2f}):", ""]
    for rate, t in stab.items():
        lines += [_md(t, ".3g"), ""]
    lines += [
        "Replayed as Gaussian series (`cut` 0: the whole measured autocorrelation; "
        f"{cut:g}: cut at 20 strain" + ("; 0.25: at 40" if mid else "") + "), in sets of 32 runs: the median and 68 % range of a set's ratio, and "
        "`p_low`, the fraction of sets at or below the measured ratio:", "",
        _md(reps_t, ".3g"), "",
        f"With the whole measured autocorrelation the replay reproduces the measured row ({wp.set_ratio_median:.2f}, "
        f"{ws.set_ratio_median:.2f}); without the tail beyond 20 strain a set of 32 seeds reads "
        f"{p.ratio:.3f} or lower in {rp.p_low:.0%} of sets (p; sigma {rs.p_low:.0%}; each +-"
        f"{np.sqrt(rp.p_low * (1 - rp.p_low) / res['sets']):.1%} from {res['sets']} sets), and its 68 % range is "
        f"{rp.set_ratio_lo68:.2f}-{rp.set_ratio_hi68:.2f}; its lowest 8-seed group reads as low as the measured "
        f"one in {rp.get('group_p_low_min', np.nan):.1%} of sets (p; sigma {rs.get('group_p_low_min', np.nan):.1%}, "
        f"with the whole autocorrelation {wp.get('group_p_low_min', np.nan):.1%} and "
        f"{ws.get('group_p_low_min', np.nan):.1%})"
        + (f"; cut at 40 strain instead (which keeps part of the negative region, 20-80 strain) "
           f"{mid[0].true_over_mean_err:.3f} and {mid[1].true_over_mean_err:.3f} exact / mean reported, "
           f"p_low {mid[0].p_low:.0%} and {mid[1].p_low:.0%}" if mid else "")
        + ". Had each of the ~12 independent rows of section 2e "
        f"(p and sigma of a state point count once) this row's {rp.p_low:.0%} chance on either side, at least one "
        f"row this far out would turn up with probability {1 - (1 - 2 * rp.p_low) ** 12:.2f}. So 32 seeds "
        "cannot tell whether the negative tail is physics of the slowly changing state or chance; more "
        "seeds or much longer runs would.", "",
        "**Cause, and what to do.** Not an estimator bug: the reported p and sigma errors at phi 0.80, rate "
        "1e-2 are what the run's own correlations up to ~20 strain say, a few per cent conservative; the seeds "
        f"agree better because of a small drift common to all of them (removed, the ratios read "
        f"{p.ratio_common_removed:.2f} and {s.ratio_common_removed:.2f}) and because one group of 8 seeds "
        f"(24-31) lies unusually close together (the other 24 read {p.ratio_without_lowest_group:.2f} and "
        f"{s.ratio_without_lowest_group:.2f}); as a correlation, a net anticorrelation beyond 20 strain "
        f"at {zs} standard errors, chance or physics, not established. What matters for a user: "
        "at a state point whose blocking curve still rises at the longest blocks (`convergence.csv`: "
        "rel_err x sqrt(strain) still growing), correlations reach tens of strain, so a run shorter than "
        "~40 strain gets errors too small (1.4-1.7x at 5-20 strain here) and no single-run estimator can see "
        "it; run at least ~40 strain, quote the scatter of several seeds for the final error, and check for a "
        "common drift (the seed mean against strain, as in the figure, or the halves of a run): here the "
        "ensemble still changes 330-490 strain after the packing, so a warm-up beyond 500 strain would be "
        "needed to see whether it settles (not run here).", ""]
    return lines


def _cal_table(rows):
    t = pd.DataFrame([dict(row=k, runs=v.get("runs"),
                           **{c: v.get(c, np.nan) for c in ("length", "truth", "mean", "scatter", "ratio",
                                                            "in_0.5_2", "cover_ci95", "cover_ci95_sd",
                                                            "cover_2err", "finite")})
                      for k, v in rows.items()])
    return t


def _target_text(by_pilot):
    """What section 6's tables show, from their per-rule summary."""
    def row(rule, pilot, pilots=1):
        r = by_pilot[(by_pilot.rule == rule) & (by_pilot.pilot_strain == pilot) & (by_pilot.pilots == pilots)]
        return r.iloc[0] if len(r) == 1 else None
    out = []
    long_p, long_o, long_4 = row("pooled", 128.0), row("own", 128.0), row("pooled", 128.0, 4)
    if long_p is not None:
        out.append(
            f"With 128-strain pilots and the pooled stop, {int(long_p.within_20pct)} of {int(long_p.rows)} stops are "
            f"within 20 % of the prediction (median stop/predicted {long_p.median_stop_over_predicted:.2f}), "
            f"{int(long_p.pooled_at_target)} with the pooled error at the target and {int(long_p.errors_at_target)} "
            f"with the run's own errors there too; {int(long_p.stop_in_interval68)} of {int(long_p.rows)} stops lie "
            f"inside the prediction's 68 % interval. The stops agree with each other (strain "
            f"{long_p.stop_strain_min:.3g}-{long_p.stop_strain_max:.3g}) far better than the predictions do "
            f"({long_p.predicted_min:.3g}-{long_p.predicted_max:.3g}): what misses is the prediction, whose error is "
            "that of one pilot's error estimate, doubled in the strain (relative sd ~sqrt(2 / dof)), and the "
            "interval says so (checkpoints every 1 strain put < 1 % into the stop; without a pilot the "
            "smoothing by a fit over the run's records, kept for that case, biased the stop late only by "
            "requiring the current error too). Within 20 % at one sigma needs ~50 effective degrees of "
            "freedom in the pilot, "
            "i.e. ~110 blocks of independent data (a pilot several times longer than 128 strain here, or the "
            "records of several pilots or earlier runs of the state point pooled).")
    if long_4 is not None:
        out.append(
            f"Four 128-strain pilots of other seeds pooled (`--pilots 4`: one prediction for all {int(long_4.rows)} "
            f"runs, strain {long_4.predicted_min:.3g}): {int(long_4.within_20pct)} of {int(long_4.rows)} stops within "
            f"20 % (median stop/predicted {long_4.median_stop_over_predicted:.2f}, stops "
            f"{long_4.stop_strain_min:.3g}-{long_4.stop_strain_max:.3g}), {int(long_4.errors_at_target)} with the "
            f"run's own errors at the target, {int(long_4.stop_in_interval68)} inside the 68 % interval. The stops "
            "sit near the prediction partly by construction: the pilots' dof outweigh a run's own at its stop, "
            "so the pooled stop is the prediction corrected by the run's records in proportion to their dof; "
            f"the runs' own errors at the stop, {long_4.own_err_min:.3g}-{long_4.own_err_max:.3g}, say the same "
            "law independently. The prediction itself is as good as the pooled pilots' error estimate "
            "(its 68 % interval above).")
    both = row("pooled_and_own", 128.0, 4)
    if both is not None and long_4 is not None:
        out.append(
            f"This revision's stop (rule `pooled_and_own`, docs/errors/target_error_pilot128x4_pooled_and_own.json; "
            "`run_scene` with a pilot now requires the run's own error at the target as well as the pooled law, "
            "because with the pooled law alone one of the eight runs above stopped with its own error at 1.013x "
            "the target: not capped by production_strain, stopped by the target, its pooled error 0.00300 and "
            f"its own 0.00304): the same command, {int(both.within_20pct)} of {int(both.rows)} stops within 20 % "
            f"(median stop/predicted {both.median_stop_over_predicted:.2f}, stops "
            f"{both.stop_strain_min:.3g}-{both.stop_strain_max:.3g} against the prediction {both.predicted_min:.3g}), "
            f"{int(both.errors_at_target)} of {int(both.rows)} with the run's own errors at the target (largest "
            f"{both.own_err_max:.3g}) and {int(both.stop_in_interval68)} inside the 68 % interval. (The pooled "
            f"pilots' prediction, {both.predicted_min:.3g}, differs from the run above, "
            f"{long_4.predicted_min:.3g}, though the command and seeds are the same: the code changed between "
            "the two runs of the script, and what moved the pilots' records was not looked into.)")
    if long_o is not None:
        out.append(f"Last session's own-error rule with the same pilots: {int(long_o.within_20pct)} of "
                   f"{int(long_o.rows)} within 20 %, stops {long_o.stop_strain_min:.3g}-{long_o.stop_strain_max:.3g}.")
    short_p = by_pilot[(by_pilot.rule == "pooled") & (by_pilot.pilot_strain == 8.0) & (by_pilot.pilots == 1)]
    if len(short_p):
        out.append("8-strain pilots (pooled rule): " + "; ".join(
            f"target {r.target:g}: {int(r.within_20pct)} of {int(r.rows)} within 20 %, median stop/predicted "
            f"{r.median_stop_over_predicted:.2f}, {int(r.stop_in_interval68)} inside the 68 % interval"
            for r in short_p.itertuples()) + ". An 8-strain pilot is shorter than the stress's slowest "
            "correlations at phi 0.84, rate 1e-2 (A = rel_err sqrt(strain) of the shear stress rose from 0.022-0.033 "
            "at strain 1-32 to 0.041-0.046 at 128-256 in one 256-strain run), which its blocking cannot see, so its "
            "prediction is biased low whatever its dof. The pooled stop trusts it in proportion to its dof and so "
            f"comes early: the runs' own errors were at the target in only {int(short_p.errors_at_target.sum())} of "
            f"{int(short_p.rows.sum())} (the pooled one in {int(short_p.pooled_at_target.sum())}). Pooling assumes "
            "the pilot's law is the run's; with a pilot shorter than the slowest correlation, run without it "
            "(the own rule's final errors were at the target in 11 of 12).")
    return " ".join(out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="tiny sizes (seconds), for the tests")
    ap.add_argument("--out", default=os.path.join(HERE, "..", "docs"),
                    help="folder of errors.md and errors/ figures (default docs/)")
    ap.add_argument("--calibration", help="JSON last line of calibrate_errors.py (else it is run here)")
    ap.add_argument("--baseline", help="JSON last line of calibrate_errors.py run against main's estimators")
    ap.add_argument("--calibration-before", help="JSON of calibrate_errors.py of the previous revision's estimators")
    ap.add_argument("--previous", help="JSON of calibrate_errors.py from the previous estimators (last session)")
    ap.add_argument("--xi-before", help="JSON of calibrate_errors.py --rows xi-short before the xi fix, same seeds")
    ap.add_argument("--simulator", help="JSON of calibrate_on_simulator.py (else its --quick mode is run here)")
    ap.add_argument("--simulator-short", help="JSON of calibrate_on_simulator.py at shorter production strains")
    ap.add_argument("--target", nargs="+", help="JSON(s) of check_target_error.py (else its --quick mode is run here)")
    ap.add_argument("--xi-segments", help="JSON of xi_segments_on_simulator.py (section 2c; else left out)")
    ap.add_argument("--simulator-steady", help="JSON of calibrate_on_simulator.py with a long warm-up at rate 1e-2 "
                                               "(the steady state; section 2a)")
    ap.add_argument("--xi-windows", nargs="+", help="JSON(s) of xi_windows_on_simulator.py (section 2b)")
    ap.add_argument("--error-of-error", help="JSON of error_of_error.py (section 6a)")
    ap.add_argument("--seeds32", nargs="+", help="JSON(s) of calibrate_on_simulator.py --groups 4 over 32 seeds "
                                                 "(section 2e)")
    ap.add_argument("--seeds32-before", nargs="+", help="the same stored runs analysed by the previous estimators")
    ap.add_argument("--seeds32-xi-soft", nargs="+", help="the same stored runs analysed with the soft xi bin choice "
                                                         "(78c483b)")
    ap.add_argument("--xi-moves", help="JSON of xi_soft_choice_moves.py at 78c483b (section 2e)")
    ap.add_argument("--xi-soft-calibration", help="JSON of calibrate_errors.py xi rows at 78c483b (section 2e)")
    ap.add_argument("--stress-long-lags", help="JSON of calibrate_stress_long_lags.py on the stored 32-seed runs "
                                               "(section 2f)")
    ap.add_argument("--systematics", help="JSON of systematics.py (N, warm-up, collapse against core-hours)")
    ap.add_argument("--warmup", help="JSON of check_warmup_transient.py (the high-rate transient; "
                                     "docs/errors/warmup_transient.json holds its rows with the commands)")
    args = ap.parse_args(argv)
    cfg = QUICK if args.quick else FULL
    t0 = time.perf_counter()
    os.makedirs(os.path.join(args.out, "errors"), exist_ok=True)
    if args.calibration:
        cal = json.loads(open(args.calibration).read().strip().splitlines()[-1])["rows"]
    else:
        cal = calibrate_errors.calibrate(list(cfg["cal_rows"]), cfg["cal_runs"])
    base = _last_json(args.baseline)["rows"] if args.baseline else None
    cal_before = _last_json(args.calibration_before)["rows"] if args.calibration_before else None
    previous = _last_json(args.previous)["rows"] if args.previous else None
    xi_before = _last_json(args.xi_before)["rows"] if args.xi_before else None
    sim = _last_json(args.simulator) if args.simulator else _capture(calibrate_on_simulator.main, ["--quick"])
    sim_short = _last_json(args.simulator_short) if args.simulator_short else None
    if args.target:
        runs = [_last_json(path) for path in args.target]
        target = dict(runs[0], rows=[r for run in runs for r in run["rows"]])
    else:
        target = _capture(check_target_error.main, ["--quick"])
    syst = _last_json(args.systematics) if args.systematics else None
    xiseg = _last_json(args.xi_segments) if args.xi_segments else None
    sim_steady = _last_json(args.simulator_steady) if args.simulator_steady else None
    xiwin = [_last_json(p) for p in args.xi_windows] if args.xi_windows else []
    eoe = _last_json(args.error_of_error) if args.error_of_error else None
    warmup = _last_json(args.warmup) if args.warmup else None
    with tempfile.TemporaryDirectory() as work:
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

    cmd = "python benchmarks/error_report.py" + "".join(f" {a}" for a in (argv or sys.argv[1:]))
    lines = ["# Errors against run time", "",
             f"Generated by `{cmd}` ({time.strftime('%Y-%m-%d')}, {time.perf_counter() - t0:.0f} s on a shared "
             "2-core machine; the stored JSON files in docs/errors/ are the last lines of the benchmark "
             "scripts named in each section). How each error is computed: [analysis.md](analysis.md).", "",
             "## 1. Per-run calibration on synthetic runs of known truth", "",
             "`python benchmarks/calibrate_errors.py` (rows: see its docstring; `D_over_rate-200walkers` is "
             "the case of issue 10). `in_0.5_2`: fraction of runs whose reported error is within [0.5, 2] x "
             "the true run-to-run scatter (asked >= 0.90); `cover_ci95`: fraction whose 95 % Student-t "
             "interval contains the truth (asked 0.93-0.97), with `cover_ci95_sd`, its binomial standard "
             "error sqrt(0.95 x 0.05 / runs): 0.018 at 150 runs, so a perfectly calibrated interval lands "
             "inside 0.93-0.97 in only ~74 % of 150-run rows; 0.011 at 400 runs. `cover_2err`: +-2 errors.",
             "", "Now (docs/errors/calibration_lagfactor.json): the D/rate rows with this revision's "
             "lag-dependent error factor (section 2e) on fresh seeds 30000 on, 400 runs each "
             "(`python benchmarks/calibrate_errors.py --only D_over_rate D_over_rate200 --runs 400 "
             "--first-seed 30000`); the xi and stress rows, whose estimators did not change, are those of the "
             "previous revision (docs/errors/calibration_now.json, below).", "", _md(_cal_table(cal), ".3g"), ""]
    if cal_before:
        lines += ["Previous revision (docs/errors/calibration_now.json, the D/rate error with one factor measured at "
                  "the window's first lag): the xi and stress rows on fresh seeds 20000 on, 1000 "
                  "runs for the short rows (the two that read 0.925 and 0.973 at 400 and 150 runs) and for xi-long "
                  "(seeds 40000 on; it read 0.973 +- 0.011 at 400 runs, seeds 20000 on), 400 for the "
                  "stress-long rows, with the Student-t intervals of blocking errors at their effective degrees of "
                  "freedom (section 6a); the D/rate rows seeds 5000 on, 400 and 150 runs. The short rows at 1000 "
                  "runs with the plain dof (blocks - 1) read `cover_ci95` 0.923 +- 0.007 for xi (a real miss: the "
                  "xi jackknife's error scatters 1.9x more than chi^2 with its dof) and 0.947, 0.945 for p and "
                  "sigma (the 0.973 of 150 runs was noise).", "", _md(_cal_table(cal_before), ".3g"), ""]
    if xi_before:
        lines += ["xi at 30 frames before and after the jackknife fix (every replicate now fits its parabola "
                  "over the bins the full sample chose), same 400 seeds "
                  "(docs/errors/calibration_xi_before_fix.json):", "",
                  _md(_cal_table(xi_before), ".3g"), ""]
    if previous:
        lines += ["Previous session's table (seeds 0-149, 150 runs; D/rate estimator unchanged since: the D rows "
                  "that read 0.90-0.91 there read 0.938 +- 0.011 and 0.945 +- 0.011 on 400 fresh seeds, so "
                  "that miss was the 150-run coverage's own scatter, 2-3 binomial sd; "
                  "docs/errors/calibration_session1.json):", "", _md(_cal_table(previous), ".3g"), ""]
    if base:
        lines += ["Before issue 10 (main at 176b7cb, no Student-t intervals so `cover_ci95` is nan; "
                  "docs/errors/calibration_before.json):", "", _md(_cal_table(base), ".3g"), ""]
    pooled, simrows = _sim_tables(sim)
    cfg_sim = sim["config"]
    lines += ["## 2. Seed-to-seed scatter on our simulator", "",
              f"`python benchmarks/calibrate_on_simulator.py` (docs/errors/simulator.json): N = {cfg_sim['n']}, "
              f"{cfg_sim['seeds']} seeds per (phi, rate), dt 0.1, warm-up / production strain per rate "
              f"{cfg_sim['warmup_strain']} / {cfg_sim['production_strain']}. `ratio` = standard deviation of "
              "the seeds' values / mean reported error (1 = calibrated). With 8 seeds the scatter is itself "
              "uncertain by ~27 % (`ratio_lo68`-`ratio_hi68`: its 68 % interval from chi^2_7), so even a "
              "perfect error lands inside [1/1.3, 1.3] in only ~66 % of rows; the pooled ratio over the four "
              "rows of an observable (chi^2 with 28 dof) is known to ~13 %.", "",
              _md(pooled, ".3g"), "", _md(simrows, ".3g"), ""]
    if sim_short:
        p2, r2 = _sim_tables(sim_short)
        lines += [f"The same with production strain {sim_short['config']['production_strain']} "
                  "(docs/errors/simulator_production40.json): at phi 0.80, rate 1e-2 the stress and D/rate "
                  "have a slow component (autocorrelation of p ~0.2 from strain 0.5 to 5, blocking curve of a "
                  "200-strain run still rising at blocks of 20 strain) that a 40-strain run cannot see, and one "
                  "seed (2) sat low in p, sigma and D/rate for its whole run: ratios 2-3. At 160 strain (above) "
                  "they are calibrated.", "", _md(p2, ".3g"), "", _md(r2, ".3g"), ""]
    if sim_steady:
        p3, r3 = _sim_tables(sim_steady)
        warm = next(iter(sim_steady["config"]["warmup_strain"].values()))
        lines += [f"### 2a. The steady state at rate 1e-2: warm-up {warm:g} strain", "",
                  "`python benchmarks/calibrate_on_simulator.py --rates 0.01 --warmup-strain 330 "
                  "--production-strain 160` (docs/errors/simulator_steady.json): the same 8 seeds per phi, "
                  "their production window moved past the first 320 strain after the packing, where seeds "
                  "agree better than their errors say (section 2b). The rate-1e-3 rows (20-strain runs) are "
                  "those of the table above.", "", _md(p3, ".3g"), "", _md(r3, ".3g"), "",
                  "Rows outside [1/1.3, 1.3]: " + "; ".join(
                      f"{r.observable} at phi {r.phi:g} ({r.ratio:.2f}, 68 % interval "
                      f"{r.ratio_lo68:.2f}-{r.ratio_hi68:.2f})"
                      for r in r3.itertuples() if not r.within_1_3) + ". With 8 seeds a calibrated error "
                  "lands outside in ~1 row of 3; D/rate at phi 0.88 (0.31) was read as the limit of its one "
                  "first-lag error factor; section 2e measures these rows again on 32 seeds, with the factor "
                  "measured at every lag, and xi's whole-run ratios over 24 and 16 seeds are in section 2b.", ""]
    if xiwin:
        wrows = pd.DataFrame([dict(phi=w["phi"], rate=w["rate"], **r) for w in xiwin for r in w["rows"]])
        corr = pd.DataFrame([{"phi": w["phi"], "rate": w["rate"], "seeds": w["seeds"],
                              "parabola_bins_x": ", ".join(f"{b:.3g}" for b in w["fit_bins_x"]),
                              "segment_corr_first_window": w["segment_corr_first_window"],
                              "segment_corr_later_windows": w["segment_corr_later_windows"]} for w in xiwin])
        first = wrows[(wrows.part == "window") & (wrows.from_strain == wrows.from_strain.min())]
        later = wrows[(wrows.part == "window") & (wrows.from_strain > wrows.from_strain.min() + 1e-9)]
        whole = wrows[wrows.part == "whole"]
        lines += ["### 2b. xi on the simulator: the first window after the packing", "",
                  "`python benchmarks/xi_windows_on_simulator.py` and `... --phi 0.88 --seeds 16` "
                  "(docs/errors/xi_windows_phi080.json, xi_windows_phi088.json): N = 1024, rate 1e-2, warm-up "
                  f"{xiwin[0]['warmup_strain']:g}, each seed run for {xiwin[0]['production_strain']:g} strain and cut "
                  f"into windows of {xiwin[0]['window_strain']:g} strain, each window analysed as a run of its own "
                  "(its jackknife error over ~50 time blocks, the parabola over the bins of all runs pooled); "
                  "per window, the scatter of xi over seeds against the mean error.", "",
                  _md(wrows, ".4g"), "", _md(corr, ".3g"), "",
                  f"The first window after the packing (strain {first.from_strain.min():g}-{first.to_strain.min():g}) "
                  f"reads ratio {', '.join(f'{v:.2f}' for v in first.ratio)}; the later windows "
                  f"{later.ratio.min():.2f}-{later.ratio.max():.2f} and the whole runs "
                  f"{', '.join(f'{v:.2f}' for v in whole.ratio)}. So the per-run error is right for the steady "
                  "state, and what section 2 measured at 160 strain after a warm-up of 10 (ratios 0.43-0.50) is "
                  "the first window after preparation, over which independent packings agree about twice "
                  "better than their errors say; at phi 0.88 the second window still reads low, so the "
                  "effect lasts 160-320 strain. Within that window a run's 40-strain segments are "
                  "anticorrelated over seeds (mean pair correlation in the table), not later (0.01 and 0.13): "
                  "no single run can see it, as its blocks are uncorrelated at every lag it can resolve "
                  "(section 2c), and it errs on the safe side (errors too large). Cause not established "
                  "(the layering order that builds up at phi 0.80, rate 1e-2 over ~200 strain, section 10, is "
                  "one candidate). With the production window past it (section 2a, warm-up 330) the xi rows "
                  "read as in that table.", ""]
    if xiseg:
        seg = pd.DataFrame([dict(w, **{k: v for k, v in a.items() if k != "segments"})
                            for w, a in zip(xiseg["within_run"], xiseg["across_seeds"])])
        seg.insert(1, "segment_strain", xiseg["production_strain"] / seg.segments)
        bc = xiseg["bin_choice"]
        bins = pd.DataFrame([{"fit": k, "bins_x": ", ".join(f"{b:.3g}" for b in v["bins_x"]), "mean_xi": v["mean"],
                              "scatter": v["scatter"]} for k, v in xiseg["bin_choice"].items()])
        lines += ["### 2c. xi segments of 160-strain runs after a warm-up of 10 (last session's check)", "",
                  f"`python benchmarks/xi_segments_on_simulator.py` (docs/errors/xi_segments.json): N = "
                  f"{xiseg['n']}, phi {xiseg['phi']}, rate {xiseg['rate']}, {xiseg['seeds']} seeds x "
                  f"{xiseg['production_strain']} strain (the row of section 2 with ratio 0.43), each run's 50 "
                  "time blocks of C(x) kept and the parabola's bins fixed (x = "
                  f"{', '.join(f'{b:.3g}' for b in xiseg['bin_choice']['three_bins_from_k']['bins_x'])}, the bins "
                  f"every run chose). Whole runs: xi scatter {xiseg['whole_run_scatter']:.3g} over seeds against a "
                  f"mean jackknife error {xiseg['mean_err']:.3g} (ratio {xiseg['ratio']:.2f}). Each run cut into "
                  "2, 5, 10 segments: `ratio_sd` = the segments' scatter about their run's mean over what the "
                  "run's pseudo-values predict (1 = the jackknife right about its own run); `segment_sd` the "
                  "scatter of one segment over seeds; `mean_of_segments_sd` that of the mean of a run's segments, "
                  "against `independent_mean_sd` = segment_sd / sqrt(segments); `mean_pair_corr` the correlation, "
                  "over seeds, of two segments of one run.", "", _md(seg, ".3g"), "",
                  f"Pseudo-value autocorrelation (lags 1-12, pooled over seeds): {xiseg['pseudo_value_rho']}.", "",
                  "What this rules out and what it finds: the jackknife over frames does not treat correlated "
                  "blocks as independent (the pseudo-values are uncorrelated at lags 1-12, and a run's segments "
                  f"scatter about its mean as its pseudo-values say, ratio_sd {seg.ratio_sd.min():.2f}-{seg.ratio_sd.max():.2f}), and the "
                  "parabola is not badly conditioned here (every run picks the same three bins, whose curvature "
                  "is far from zero; fixing the bins changes no value). What differs is between runs: a segment "
                  "of 16-32 strain scatters over seeds as its error says, but the halves of a 160-strain run "
                  f"are anticorrelated (mean correlation {seg.mean_pair_corr.iloc[0]:.2f} over {xiseg['seeds']} seeds), so whole runs agree {1 / xiseg['ratio']:.1f}x better than "
                  "independent halves would: xi's fluctuations fall faster than 1/sqrt(strain) beyond ~30 "
                  f"strain (segment scatter {', '.join(f'{v:.2g}' for v in seg.segment_sd[::-1])}, {xiseg['whole_run_scatter']:.2g} at "
                  f"{', '.join(f'{v:.3g}' for v in seg.segment_strain[::-1])}, {xiseg['production_strain']:.3g} strain). A single "
                  "run cannot see a correlation at half its length (its blocking has 2 blocks there), so the "
                  f"error stays conservative, {1 / xiseg['ratio']:.1f}x at {xiseg['production_strain']:.3g} strain. The cause of the anticorrelation is not "
                  "found here (8 seeds); section 2b finds it: the first 160-320 strain after the packing.", "",
                  "The bin choice, on the same runs (whole-run xi with the parabola over the other bins):", "",
                  _md(bins, ".4g"), "",
                  f"so the value depends on the fit by more than its error: by "
                  f"{abs(bc['three_bins_from_k']['mean'] - bc['three_bins_from_k_plus_1']['mean']):.3g} between the "
                  f"two three-bin choices (which of the two deepest bins is taken as the lowest: the bin-choice "
                  f"systematic of section 2 at production 40, where three of eight seeds took the other one), and "
                  f"by {abs(bc['four_bins']['mean'] - bc['three_bins_from_k']['mean']):.3g} for a least-squares "
                  "parabola over the four bins around the minimum, which the asymmetric well (C rises steeply "
                  "towards x = 0.5, slowly beyond 1.5) pulls outwards. With 0.5-wide bins the minimum of C is "
                  "located only to this accuracy at this state point; finer bins (`bin_width`) or a fit to a "
                  "model of the well's shape would be the fix. Not changed here (the estimator's calibration, "
                  "section 1, is for these bins, and the corr settings belong to the observable registry).", ""]
    lines += ["### 2d. Inside one run (N = 64)", "",
              f"phi = {', '.join(map(str, seg_scene[0]))}, rate = {seg_scene[1]}, N = {cfg['n']}, seed 0: one run "
              f"of production strain {seg_scene[2]} each, its stress series cut into 8 segments, each analysed "
              "as a run of its own.", "",
              _md(segments, ".3g"), "",
              "Blocking curve of the whole series (standard error of the mean of block averages against "
              "block length; for a series whose correlation time is shorter than the blocks it is flat):", "",
              _md(blocking_curve.pivot(index="block_strain", columns="series", values="err_of_mean")
                  .reset_index(), ".3g"), ""]
    if args.seeds32:
        lines += _seeds32_lines(args.seeds32, args.seeds32_before, args.seeds32_xi_soft,
                                _last_json(args.xi_moves) if args.xi_moves else None,
                                _last_json(args.xi_soft_calibration)["rows"] if args.xi_soft_calibration else None)
    if args.stress_long_lags:
        lines += _stress_long_lags_lines(args.stress_long_lags)
    lines += ["## 3. Systematic error against the time step", "",
              f"phi = {dt_scene[0]}, rate = {dt_scene[1]}, N = {cfg['n']}, production strain {cfg['dt_strain']}, "
              "seed 0; dt outside the explicit-Euler limit are marked unstable.", "", _md(dts, ".4g"), "",
              "Linear extrapolation to dt -> 0 (weighted by the reported errors) and the bias of dt = 0.1:", ""]
    if extrap:
        lines += [_md(pd.DataFrame([dict(observable=k, **v) for k, v in extrap.items()]), ".3g"), ""]
    lines += ["## 4. D/rate against the upper end of its window", "",
              f"One run: phi = {win_scene[0]}, rate = {win_scene[1]}, N = {cfg['n']}, production strain "
              f"{win_scene[2]}; the same accumulator re-evaluated with window (1, hi).", "", _md(window, ".4g"), "",
              "## 5. Convergence record of that run", "", f"![convergence]({figures['convergence']})", ""]
    tkeys = ("case", "rule", "target", "seed", "pilots", "pilot_strain", "pilot_dof", "predicted_strain",
             "predicted_lo68",
             "predicted_hi68", "stopped_strain", "stop_over_predicted", "within_20pct", "stopped_by",
             "worst_rel_err", "errors_at_target", "pooled_rel_err", "pooled_at_target")
    defaults = {"rule": "own", "pilots": 1, "pilot_dof": np.nan, "predicted_lo68": np.nan, "predicted_hi68": np.nan,
                "pooled_rel_err": np.nan, "pooled_at_target": False}
    trows = pd.DataFrame([{k: r.get(k, defaults.get(k, "target" if r.get("target_reached") else "production_strain"))
                           for k in tkeys} for r in target["rows"]])
    trows["in_interval68"] = ((trows.predicted_lo68 <= trows.stopped_strain)
                              & (trows.stopped_strain <= trows.predicted_hi68))
    by_pilot = trows.groupby(["rule", "pilots", "pilot_strain", "target"], sort=True).agg(
        rows=("seed", "size"), within_20pct=("within_20pct", "sum"), errors_at_target=("errors_at_target", "sum"),
        pooled_at_target=("pooled_at_target", "sum"), stop_in_interval68=("in_interval68", "sum"),
        median_stop_over_predicted=("stop_over_predicted", "median"),
        stop_strain_min=("stopped_strain", "min"), stop_strain_max=("stopped_strain", "max"),
        predicted_min=("predicted_strain", "min"), predicted_max=("predicted_strain", "max"),
        own_err_min=("worst_rel_err", "min"), own_err_max=("worst_rel_err", "max")).reset_index()
    lines += ["## 6. Runs that stop at a target error", "",
              "`python benchmarks/check_target_error.py` (pilot 8 strain, 4 seeds per case) and `... --pilot 128 "
              "--cases stress --targets 0.003 --seeds 8`, the same with `--pilots 4` "
              "(docs/errors/target_error.json, target_error_pilot128.json, target_error_pilot128x4.json): "
              f"N = {target['n']}, phi = {target['phi']}, rate = {target['rate']}. "
              "A pilot's convergence.csv and result.json predict the strain (`predict_strain`: A = rel_err "
              "sqrt(strain) of its last record, as `shearjam sweep --estimate --target-error`) with a 68 % "
              "interval from the degrees of freedom of the pilot's error (`strain_interval`; `pilot_dof` is the "
              "effective dof, section 6a); a fresh seed then runs with `target_error` and `pilot` (the `pooled` "
              "rule: it stops at the first checkpoint where the error law pooled over pilot and run, A^2 "
              "averaged with their dof, reaches the target, `pooled_rel_err` at the stop) and a production "
              "strain 4x the prediction; D/rate's window is (1, 2) in both runs. Rows with rule `own` are "
              "last session's (no pilot in the run: it stopped where its own current and fitted errors were "
              "both at the target; the prediction a fit over all the pilot's records; "
              "docs/errors/target_error_own_rule.json and target_error_pilot128_own_rule*.json). Asked: stop "
              "within 20 % of the prediction (`within_20pct`) with the final error at most the target "
              "(`errors_at_target`: the run's own errors; `pooled_at_target`: the pooled one the stop uses).",
              "", _md(trows, ".3g"), "", "Per rule, pilot length and target:", "", _md(by_pilot, ".3g"), "",
              _target_text(by_pilot), ""]
    if eoe:
        lines += ["### 6a. How much an error estimate scatters", "",
                  "`python benchmarks/error_of_error.py` (docs/errors/error_of_error.json): AR(1) series "
                  "(coefficient `a`) of `n` samples, 300 each, analysed by `series_error`: the mean error "
                  "over the exact one, the standard deviation of log(err), and its ratio to sqrt(1 / (2 dof)), "
                  "the value for a chi^2 variance with the error's dof (blocks - 1).", "",
                  _md(pd.DataFrame(eoe["rows"]), ".3g"), "",
                  f"The error scatters {min(r['ratio'] for r in eoe['rows']):.2g}-"
                  f"{max(r['ratio'] for r in eoe['rows']):.2g}x (mean {eoe['mean_ratio']:.2g}) more than its dof "
                  "says: the blocking level it is read from moves from run to run, and its 1 + 2 rho_1 factor is "
                  "itself estimated. For the xi jackknife of 30 frames the factor is 1.9. Student-t intervals "
                  f"of blocking errors therefore use the effective dof, (blocks - 1) / {eoe['error_scatter']:g}^2 "
                  "(`uncertainty.interval_factor`; a measured constant, not one fitted to the coverage): the "
                  "30-frame xi intervals covered 92.3 +- 0.7 % of 1000 runs with the plain dof "
                  "(docs/errors/calibration_plain_dof_1000.json) and cover as in section 1 with it. The D/rate "
                  "intervals (a GLS slope with one measured factor, not a blocking error) keep blocks - 1. The "
                  "same effective dof sets the width of a predicted strain (section 6) and the weights of "
                  "the pooled stop.", ""]
    if syst:
        sz, wu, co = syst["size"], syst["warmup"], syst["collapse"]
        skeys = ["n"] + [c for k in SCALARS for c in (k, f"{k}_err", f"{k}_dev_sigma")]
        lines += ["## 7. Systematic error against N", "",
                  f"`python benchmarks/systematics.py` (docs/errors/systematics.json): phi {sz['phi']}, rate "
                  f"{sz['rate']}, warm-up {sz['warmup']}, production strain {sz['production']}, seed 0. "
                  "`*_dev_sigma` = (value - value at the largest N) / combined error.", "",
                  _md(pd.DataFrame(sz["rows"])[skeys], ".4g"), "",
                  "Largest |dev_sigma| per observable: " + ", ".join(
                      f"{k} {np.nanmax(np.abs(pd.DataFrame(sz['rows'])[f'{k}_dev_sigma'])):.2g}" for k in SCALARS)
                  + " (one seed per N: a size effect would have to exceed the statistical error to show).", "",
                  ]
        if "dt" in syst:
            dtd = syst["dt"]
            lines += ["### 7b. Against the time step at N = 1024", "",
                      f"`python benchmarks/systematics.py --studies dt`: N {dtd['n']}, phi {dtd['phi']}, rate "
                      f"{dtd['rate']}, warm-up 1, production strain {dtd['production']}, seed 0 (section 3's scan "
                      "at a realistic size).", "",
                      _md(pd.DataFrame(dtd["rows"]).drop(columns=["wall_s"], errors="ignore"), ".4g"), "",
                      "Linear extrapolation to dt -> 0 and the bias of dt = 0.1:", "",
                      _md(pd.DataFrame([dict(observable=k, **v) for k, v in dtd["extrapolation"].items()]), ".3g"),
                      ""]
        lines += ["## 8. Systematic error against the warm-up strain", "",
                  f"N {wu['n']}, phi {wu['phi']}, rate {wu['rate']}, production strain {wu['production']}, "
                  f"mean over {wu['seeds']} seeds and the error of that mean.", "",
                  _md(pd.DataFrame(wu["rows"])[["warmup_strain"] + [c for k in SCALARS for c in (k, f"{k}_err")]],
                      ".4g"), "",
                  "## 9. Collapse parameters against the core-hours of a sweep", "",
                  "Synthetic D/rate collapse data (`shearjam.collapse.synthetic_table`: 130 points on 11 curves, "
                  f"rates 1e-7 to 1e-2, truth {co['truth']}), with the per-point relative error of the measured "
                  "law rel_err = 0.03 sqrt(10 / (strain x seeds)) (3 % at strain 10, one seed), fitted with "
                  "`fit_collapse`. Core-hours = sum over points of strain x seeds / (rate dt) steps x N = 1024 x "
                  f"{co['cost_per_particle_step_s']:.3g} s per particle-step (measured in section 7, wall time of "
                  "whole scenes on the shared machine). `*_rms_error`: rms deviation from the truth over the "
                  "draws; `*_mean_stderr`: the mean error the fit reports.", "",
                  _md(pd.DataFrame(co["rows"]), ".3g"), "",
                  "Slope of log(rms error) against log(core-hours): " + ", ".join(
                      f"{k} {np.polyfit(np.log([r['core_hours'] for r in co['rows']]), np.log([r[f'{k}_rms_error'] for r in co['rows']]), 1)[0]:.2f}"
                      for k in ("phi_J", "nu", "lambda")) + " (-0.5 = error as 1/sqrt(cost)).", ""]
    if warmup:
        lines += _warmup_transient_lines(warmup)
    if not syst:
        lines += ["## 7-9. Against N, warm-up strain, and the collapse against core-hours", "",
                  "Not run here: pass `--systematics JSON` from `python benchmarks/systematics.py`.", ""]
    lines += ["## Known limits", "",
              "- Per-run errors rest on the correlations a run can see. A series correlated over times "
              "comparable to the run (section 2d; phi 0.80, rate 1e-2 at 40 strain in section 2) gets errors "
              "that are too small and no single-run estimator can detect it; run longer or use several seeds.",
              "- The D/rate error rests on the covariance of independent Brownian walkers, scaled lag by lag by "
              "a factor fitted as a power law of the lag (section 2e; 32 seeds: ratios 0.92-1.26 at phi 0.80 "
              "and 0.88, rates 1e-2 and 1e-3). The factor also depends on the origin grid of a lag, not only "
              "on the lag: where the MSD's ring levels meet it jumps (one run at rate 1e-2: 0.82 -> 1.37 at "
              "gamma 3.8 -> 4.1 for phi 0.88, 6.8 -> 3.9 for phi 0.80), i.e. the time structure of the real "
              "covariance differs from the Brownian one; the power law averages over that. At long lags the "
              "factor rests on 3-8 blocks, so a run's error there is set mostly by the fit through its shorter lags.",
              "- The xi error (jackknife over time blocks) is right on the synthetic standing wave (section 1) "
              "and, on the simulator, for windows past the first 160-320 strain after the packing and for whole "
              "640-strain runs (section 2b); over the first window independent packings agree about twice "
              "better than their errors say (ratios 0.43-0.61), which no single run can see.",
              "- xi's parabola is fitted over the bins around the lowest one; where the well's minimum sits "
              "half-way between two bins, runs of one state point take either bin. For three-bin parabolas "
              "(xi < 3.75 d0) the value is continuous there but the error is not: the shallow side's parabola "
              "is weakly curved, and runs that take it report larger errors (phi 0.88, rate 1e-3, 32 seeds: "
              "errors 0.03-0.41 against a scatter of 0.11; the mean error is nevertheless calibrated, ratio "
              "0.88, section 2e; the 0.41-0.46 of 8-16 seeds was one run's error of 1.95). A soft bin choice "
              "(continuous in the data) made the errors 1.5-2x too large and was reverted (section 2e). "
              "Finer bins (`bin_width`, which changes every committed xi) or a model of the well's shape "
              "would remove the bin choice itself; not done.",
              "- xi depends on which bins its parabola is fitted over: at phi 0.80, rate 1e-2 (production 40) "
              "the seeds' xi were 1.2395-1.2497 (five), 1.264, 1.291 and 1.296 "
              "(docs/errors/simulator_phi080_rate1e-2_production40.json, per-seed values), presumably as the "
              "lowest bin is 1.0 or 1.5 d0 (a well centred near 1.25, between two 0.5-wide bins, fitted by a "
              "three-point parabola over either side): a systematic of up to ~0.045 d0 (4 %), larger than the "
              "statistical error of a 160-strain run (not verified bin by bin; finer bins or a fit over more "
              "bins would show it).",
              "- p and sigma at phi 0.80, rate 1e-2 (steady state, 160 strain): errors ~1.3x larger than the "
              "scatter of 32 seeds (ratios 0.77, 0.77), where 8 seeds had read 1.26 and 1.20 (section 2a). Not "
              "an estimator bias (section 2f): the blocking error is what the pooled autocorrelation of the 32 "
              "seeds up to 20 strain says, and 3-5 % conservative on Gaussian series with that correlation; the "
              "seeds share a small drift (the ensemble still changes 330-490 strain after the packing), and their "
              "scatter is low mostly in one group of 8 seeds (24-31: p ratio 0.35; the other 24 seeds 0.88): as a "
              "correlation, net negative beyond 20 strain at 1.6-1.8 standard errors, physics or chance (a row "
              "this far out has a 7 % chance without that tail). Per run the errors are about right (sd of "
              "(value - seed mean) / error 0.93, 72 % within one error). At that state point correlations reach "
              "20-40 strain, so runs of 5-20 strain report p and sigma errors 1.4-1.7x too small.",
              "- A target-error run can stop only as well as its errors can be trusted: a run shorter than "
              "the slowest correlation of its series reports errors that are too small and then fall slower "
              "than 1/sqrt(strain); its pilot must be longer than that correlation for the prediction to "
              "hold (section 6). And a prediction from one pilot is only as good as that pilot's error "
              "estimate: 20 % on the strain needs ~50 effective degrees of freedom (section 6a).", ""]
    with open(os.path.join(args.out, "errors.md"), "w") as fh:
        fh.write("\n".join(lines))
    summary = {"benchmark": "error_report", "quick": bool(args.quick), "wall_s": round(time.perf_counter() - t0, 1),
               "simulator_pooled_ratio": {r["observable"]: r["pooled_ratio"] for r in sim["pooled"]},
               "target_within_20pct": [r["within_20pct"] for r in target["rows"]],
               "dt_extrapolation": extrap, "out": os.path.abspath(os.path.join(args.out, "errors.md"))}
    print(json.dumps(summary, default=float))


if __name__ == "__main__":
    main()
