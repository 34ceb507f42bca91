"""Why do the seeds' xi scatter less than their jackknife errors?  Segments of runs on our simulator.

``calibrate_on_simulator.py`` finds, at N = 1024, phi 0.80, rate 1e-2, 160
strain, a seed-to-seed scatter of xi 0.43x the mean reported error.  This
script runs the same scenes (corr only), keeps each run's 50 time blocks of
the velocity correlation, and checks, with the parabola's bins fixed at those
of all the runs pooled (so bin choice plays no part; at phi 0.80, rate 1e-2
every run chose them too):

- ``within_run``: do segments of one run (2, 5, 10 per run) scatter about
  the run's mean as the jackknife pseudo-values predict (var(pv) / blocks per
  segment)?  ratio_sd = sqrt(observed / predicted); 1 = the per-run error
  is right about the run's own segments;
- ``pseudo_value_rho``: lag-1..12 autocorrelation of the pseudo-values,
  pooled over seeds (each seed centred);
- ``across_seeds``: the scatter over seeds of each segment, of the mean of
  the segments, and of the whole-run xi, against what independent segments
  would give (segment sd / sqrt(segments)), and the mean correlation, across
  seeds, between two segments of one run;
- ``bin_choice``: each whole run's xi from the parabola over the lowest bin
  and one bin either side, with the lowest bin taken as the first and as the
  second of the two deepest bins, and from a least-squares parabola over the
  four bins around them: the systematic of the bin choice.

    python benchmarks/xi_segments_on_simulator.py             # ~4 CPU-minutes (8 seeds x 160 strain)
    python benchmarks/xi_segments_on_simulator.py --quick     # seconds (N = 64)

Prints a summary and a JSON object as the last line.
"""

import argparse
import json
import time

import numpy as np

from shearjam.analysis import correlation as co
from shearjam.analysis.uncertainty import series_error
from shearjam.sweep import runner
from shearjam.sweep.scene import Scene


def blocks_of_one_run(n, phi, rate, seed, warmup, production, max_blocks=None):
    """The corr accumulator's time blocks (sums, frame counts) and bin positions of one scene.

    ``max_blocks`` (default the accumulator's, 64) time blocks are kept.
    """
    sc = Scene(n=n, phi=phi, rate=rate, seed=seed, dt=0.1, warmup_strain=warmup, production_strain=production,
               observables=("corr",), relax_steps=2000, checkpoint_strain=production)
    driver = runner._sim().OverdampedShear.from_state_dict(runner._initial_state(sc)["driver"])
    driver.run(sc.warmup_steps)
    accs = runner.make_accumulators(sc)
    if max_blocks is not None:
        accs["corr"]._max_blocks = max_blocks
    runner._sample(driver, sc, accs)
    driver.run(sc.production_steps)
    acc = accs["corr"]
    sums, counts, _ = acc._blocks.coarse(1)
    used = counts[:, 2, 0] > 0
    x = np.arange(acc._geom[0] // 2 + 1) * acc._geom[2]
    return sums[used], counts[used, 2, 0], x, acc.result()


def analyse(runs, parts_list=(2, 5, 10)):
    """The three checks of the module docstring, from ``runs`` [(sums, frames, x, result)]."""
    fit = co._fit_bins(co._curve(sum(r[0].sum(0) for r in runs), sum(r[1].sum() for r in runs), runs[0][2])[0])
    pvs, whole, errs, segs = [], [], [], {p: [] for p in parts_list}
    within = {p: [0.0, 0.0, 0] for p in parts_list}
    for sums, frames, x, res in runs:
        nb = sums.shape[0]
        total, nf = sums.sum(0), frames.sum()
        xi = co._curve(total, nf, x, fit)[1]
        jk = np.array([co._curve(total - sums[b], nf - frames[b], x, fit)[1] for b in range(nb)])
        pv = nb * xi - (nb - 1) * jk
        pvs.append(pv - pv.mean())
        whole.append(xi)
        errs.append(series_error(pv).err)
        for p in parts_list:
            m = nb // p
            seg = np.array([co._curve(sums[i * m:(i + 1) * m].sum(0), frames[i * m:(i + 1) * m].sum(), x, fit)[1]
                            for i in range(p)])
            segs[p].append(seg)
            within[p][0] += float(np.sum((seg - seg.mean()) ** 2))
            within[p][1] += float(pv.var(ddof=1) / m * (p - 1))
            within[p][2] += 1
    P = np.array([v[: min(map(len, pvs))] for v in pvs])
    var = float((P ** 2).mean())
    out = {"fit_bins": [int(b) for b in fit[2]], "seeds": len(runs),
           "whole_run_scatter": float(np.std(whole, ddof=1)), "mean_err": float(np.mean(errs)),
           "ratio": float(np.std(whole, ddof=1) / np.mean(errs)),
           "pseudo_value_rho": [round(float((P[:, :-k] * P[:, k:]).mean() / var), 3) for k in range(1, 13)],
           "within_run": [], "across_seeds": []}
    for p in parts_list:
        obs, pred, _ = within[p]
        S = np.array(segs[p])
        seg_sd = float(np.sqrt(S.var(0, ddof=1).mean()))
        corr = np.corrcoef(S.T) if p > 1 else np.ones((1, 1))
        out["within_run"].append({"segments": p, "ratio_sd": float(np.sqrt(obs / pred))})
        out["across_seeds"].append({"segments": p, "segment_sd": seg_sd,
                                    "independent_mean_sd": seg_sd / np.sqrt(p),
                                    "mean_of_segments_sd": float(S.mean(1).std(ddof=1)),
                                    "mean_pair_corr": float((corr.sum() - p) / (p * (p - 1)))})
    k = int(fit[0])
    # (reference bin, half-width, bins) as correlation._fit_bins gives them
    sets = {"three_bins_from_k": (k, 1, np.arange(k - 1, k + 2)),
            "three_bins_from_k_plus_1": (k + 1, 1, np.arange(k, k + 3)),
            "four_bins": (k, 2, np.arange(k - 1, k + 3))}
    out["bin_choice"] = {}
    for name, bins in sets.items():
        vals = [co._curve(sums.sum(0), frames.sum(), x, bins)[1] for sums, frames, x, _ in runs]
        sel = bins[2]
        out["bin_choice"][name] = {"bins_x": [float(runs[0][2][b]) for b in sel], "mean": float(np.mean(vals)),
                                   "scatter": float(np.std(vals, ddof=1))}
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="N = 64, 3 seeds, short runs (seconds)")
    ap.add_argument("--seeds", type=int, default=None)
    ap.add_argument("--phi", type=float, default=0.80)
    ap.add_argument("--rate", type=float, default=None)
    args = ap.parse_args(argv)
    n, seeds, rate, warmup, production = (64, 3, 5e-2, 1.0, 8.0) if args.quick else (1024, 8, 1e-2, 10.0, 160.0)
    seeds = args.seeds or seeds
    rate = args.rate or rate
    t0 = time.perf_counter()
    runs = [blocks_of_one_run(n, args.phi, rate, s, warmup, production) for s in range(seeds)]
    out = analyse(runs, (2, 5, 10) if not args.quick else (2,))
    out.update(benchmark="xi_segments_on_simulator", n=n, phi=args.phi, rate=rate, warmup_strain=warmup,
               production_strain=production, wall_s=round(time.perf_counter() - t0, 1))
    print(f"N {n}, phi {args.phi}, rate {rate}, {seeds} seeds x {production} strain: whole-run xi scatter "
          f"{out['whole_run_scatter']:.3g}, mean error {out['mean_err']:.3g} (ratio {out['ratio']:.2f})")
    for w, a in zip(out["within_run"], out["across_seeds"]):
        print(f"  {w['segments']} segments: within-run ratio_sd {w['ratio_sd']:.2f}; across seeds segment sd "
              f"{a['segment_sd']:.3g}, mean of segments sd {a['mean_of_segments_sd']:.3g} (independent: "
              f"{a['independent_mean_sd']:.3g}), mean pair correlation {a['mean_pair_corr']:.3f}")
    print(f"  pseudo-value autocorrelation, lags 1-12: {out['pseudo_value_rho']}")
    for name, b in out["bin_choice"].items():
        print(f"  parabola over x = {b['bins_x']}: mean xi {b['mean']:.4f}, scatter {b['scatter']:.3g} ({name})")
    print(json.dumps(out))


if __name__ == "__main__":
    main()
