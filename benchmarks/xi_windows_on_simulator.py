"""xi on our simulator: does each window of a long run scatter over seeds as its own error says?

``calibrate_on_simulator.py`` (warm-up 10, production 160 at rate 1e-2) finds
a seed-to-seed scatter of xi about half the mean reported error.  Here each
seed runs ``--production`` strain (default 640) and is cut into windows of
``--window`` strain (default 160); each window is analysed as a run of its
own (xi from the parabola over the bins of all runs pooled, its jackknife
error over ~50 time blocks of the window, as the library computes it) and,
per window position, the scatter of xi over seeds is compared with the mean
error (``ratio``; 1 = calibrated).  Also: the whole run, and the mean
correlation over seeds between the 40-strain segments of the first window
and of the later ones.

    python benchmarks/xi_windows_on_simulator.py                     # phi 0.80, 24 seeds: ~5 CPU-minutes
    python benchmarks/xi_windows_on_simulator.py --phi 0.88 --seeds 16
    python benchmarks/xi_windows_on_simulator.py --quick             # seconds (N = 64)

Prints a markdown table and a JSON object as the last line.
"""

import argparse
import json
import time

import numpy as np

from shearjam.analysis import correlation as co
from shearjam.analysis.uncertainty import series_error

from xi_segments_on_simulator import blocks_of_one_run


def window_xi(sums, frames, x, fit, target_blocks=50):
    """xi of one window over the given bins and its jackknife error over ~``target_blocks`` blocks."""
    k = max(1, sums.shape[0] // target_blocks)
    m = (sums.shape[0] // k) * k
    sb = sums[:m].reshape(-1, k, *sums.shape[1:]).sum(1)
    fb = frames[:m].reshape(-1, k).sum(1)
    n, total, nf = sb.shape[0], sb.sum(0), fb.sum()
    xi = co._curve(total, nf, x, fit)[1]
    jk = co._minima(co._normalised(total[None] - sb, nf - fb), x, fit)
    return xi, series_error(n * xi - (n - 1) * jk).err


def mean_offdiag(c):
    p = c.shape[0]
    return float((c.sum() - np.trace(c)) / (p * (p - 1))) if p > 1 else float("nan")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="N = 64, 4 seeds, short runs (seconds)")
    ap.add_argument("--phi", type=float, default=0.80)
    ap.add_argument("--rate", type=float, default=1e-2)
    ap.add_argument("--seeds", type=int, default=24)
    ap.add_argument("--warmup", type=float, default=10.0)
    ap.add_argument("--production", type=float, default=640.0)
    ap.add_argument("--window", type=float, default=160.0)
    args = ap.parse_args(argv)
    n = 64 if args.quick else 1024
    seeds, production, window, rate = ((4, 16.0, 4.0, 5e-2) if args.quick else
                                       (args.seeds, args.production, args.window, args.rate))
    t0 = time.perf_counter()
    runs = [blocks_of_one_run(n, args.phi, rate, s, args.warmup, production, max_blocks=1024)[:3]
            for s in range(seeds)]
    nb = min(r[0].shape[0] for r in runs)
    x = runs[0][2]
    fit = co._fit_bins(co._curve(sum(r[0].sum(0) for r in runs), sum(r[1].sum() for r in runs), x)[0])
    per_block = production / nb
    rows = []
    n_win = int(round(production / window))
    for label, parts in (("window", n_win), ("whole", 1)):
        m = nb // parts
        vals = np.array([[window_xi(r[0][i * m:(i + 1) * m], r[1][i * m:(i + 1) * m], x, fit) for i in range(parts)]
                         for r in runs])
        for i in range(parts):
            v, e = vals[:, i, 0], vals[:, i, 1]
            rows.append({"part": label, "from_strain": args.warmup + i * m * per_block,
                         "to_strain": args.warmup + (i + 1) * m * per_block, "seeds": seeds,
                         "mean": float(v.mean()), "scatter": float(v.std(ddof=1)), "mean_err": float(e.mean()),
                         "ratio": float(v.std(ddof=1) / e.mean())})
    # correlation over seeds between 40-strain segments, inside the first window and inside the later ones
    seg = max(1, int(round(40.0 / per_block))) if not args.quick else max(1, nb // 16)
    per_win = max(1, int(round(window / per_block)) // seg)
    segs = np.array([[co._curve(r[0][i * seg:(i + 1) * seg].sum(0), r[1][i * seg:(i + 1) * seg].sum(), x, fit)[1]
                      for i in range(nb // seg)] for r in runs])
    corr = np.corrcoef(segs.T)
    firsts = mean_offdiag(corr[:per_win, :per_win])
    laters = [mean_offdiag(corr[j:j + per_win, j:j + per_win]) for j in range(per_win, segs.shape[1] - per_win + 1, per_win)]
    keys = ["part", "from_strain", "to_strain", "seeds", "mean", "scatter", "mean_err", "ratio"]
    print(f"N {n}, phi {args.phi}, rate {rate}, warm-up {args.warmup}, {seeds} seeds x {production} strain, "
          f"parabola over x = {[round(float(x[b]), 3) for b in fit[2]]}\n")
    print("| " + " | ".join(keys) + " |\n|" + "---|" * len(keys))
    for r in rows:
        print("| " + " | ".join(f"{r[k]:.4g}" if isinstance(r[k], float) else str(r[k]) for k in keys) + " |")
    print(f"\nmean correlation over seeds of two 40-strain segments: first window {firsts:.3f}, "
          f"later windows {np.nanmean(laters):.3f}")
    print(json.dumps({"benchmark": "xi_windows_on_simulator", "n": n, "phi": args.phi, "rate": rate,
                      "warmup_strain": args.warmup, "production_strain": production, "window_strain": window,
                      "seeds": seeds, "fit_bins_x": [float(x[b]) for b in fit[2]], "rows": rows,
                      "segment_corr_first_window": firsts, "segment_corr_later_windows": float(np.nanmean(laters)),
                      "wall_s": round(time.perf_counter() - t0, 1)}))


if __name__ == "__main__":
    main()
