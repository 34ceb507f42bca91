"""Why p and sigma at phi 0.80, rate 1e-2 read scatter/error ~0.77 over 32 seeds: the stored runs re-analysed.

Reads the accumulators that ``calibrate_on_simulator.py --store DIR`` kept
(one pickle per seed) and, for each (phi, rate) and for p and sigma, asks
three questions of the same runs (docs/errors.md, section 2f):

drift common to all seeds
    the mean over seeds of the series in ``--bins`` bins of the run, its chi^2
    about the overall mean (from the seed-to-seed error of each bin), the
    slope common to all seeds, and the scatter/error ratio of the series with
    the seed mean at each strain subtracted (``ratio_common_removed``, scaled
    by sqrt(seeds / (seeds - 1)) for the part of each run's own noise that the
    subtraction removes);
what the estimator sees against what the seeds say
    the pooled autocorrelation function of all seeds (about the seed mean at
    each strain), the error of a run's mean it implies when truncated at lag W
    (``acf_err_W``), and the scatter/error ratio of segments of every length
    (each segment analysed as a run of its own, its scatter over seeds pooled
    over the run's segments);
is the miss the estimator or the data
    Gaussian series with the pooled correlation function, cut at lag
    ``--cut`` x run length (tapered linearly to zero at twice that), analysed
    by ``series_error``: the estimator's bias for this correlation shape
    (``true_over_mean_err`` of a ``replay`` row: exact error over mean reported
    error; 1 = unbiased) and, in sets of as many runs as there are seeds, how
    often a set's scatter/error ratio falls as low as the one measured
    (``p_low``) and a set's lowest 8-run group as low as the lowest measured
    one (``group_p_low_min``); ``--cut 0`` keeps the whole measured function.

Also per row: each run's deviation from the seed mean in its own error
(``z_sd``, ``z_within_1``), the 8-seed group ratios, the mean correlation
between two seeds' series (``seed_pair_corr``, 0 for independent runs), the
blocking curve (rms over runs) and the integrated autocorrelation time.

The 68 % interval of the measured ratio is given two ways: from chi^2 with
seeds - 1 dof (the scatter's own uncertainty only, as calibrate_on_simulator.py
prints it) and by resampling seeds (``boot_lo68``-``boot_hi68``), which also
carries the scatter of the reported errors.

    python benchmarks/calibrate_stress_long_lags.py --store /tmp/simcal_steady /tmp/simcal_1e3 \\
        --out docs/errors/simulator32_stress_long_lags.json --figure docs/errors/stress_seed_mean.png
    python benchmarks/calibrate_stress_long_lags.py --quick      # synthetic stored runs (seconds)

Prints a markdown table per question, then a JSON object as the last line.
"""

import argparse
import glob
import json
import os
import pickle
import re
import sys
import time

import numpy as np
from scipy import stats

from shearjam.analysis.uncertainty import series_error

from calibrate_on_simulator import ratio_interval

OBSERVABLES = (("pressure", 2), ("shear_stress", 3))
NAME = re.compile(r"phi(?P<phi>[0-9.]+)_rate(?P<rate>[0-9.e+-]+)_seed(?P<seed>\d+)\.pkl$")


def load_store(folders):
    """{(phi, rate): (strain (n,), {"pressure": (seeds, n), "shear_stress": (seeds, n)}, seeds)} from pickles."""
    found = {}
    for folder in folders:
        for path in glob.glob(os.path.join(folder, "*.pkl")):
            m = NAME.search(os.path.basename(path))
            if not m:
                continue
            with open(path, "rb") as fh:
                kept = pickle.load(fh)
            tables = [acc._table() for acc in kept["accumulators"].values()
                      if getattr(acc, "record_kind", None) == "stress"]
            if tables:
                key = (float(m["phi"]), float(m["rate"]))
                found.setdefault(key, []).append((int(m["seed"]), tables[0]))
    out = {}
    for key, runs in sorted(found.items()):
        runs.sort(key=lambda r: r[0])
        n = min(t.shape[0] for _, t in runs)
        out[key] = (runs[0][1][:n, 0], {name: np.array([t[:n, col] for _, t in runs]) for name, col in OBSERVABLES},
                    [s for s, _ in runs])
    return out


def errors_of(x):
    """Means and reported errors of each row of ``x`` (runs, n)."""
    est = [series_error(row) for row in x]
    return np.array([e.mean for e in est]), np.array([e.err for e in est]), np.array([e.n_blocks for e in est])


def boot_interval(means, errs, rng, resamples=4000, level=0.68):
    """Interval of scatter / mean error from resampling whole seeds."""
    k = means.size
    idx = rng.integers(0, k, size=(resamples, k))
    r = means[idx].std(axis=1, ddof=1) / errs[idx].mean(axis=1)
    return tuple(float(q) for q in np.percentile(r, [50 - 50 * level, 50 + 50 * level]))


def drift(strain, x, bins):
    """Seed mean in ``bins`` equal bins of the run: its chi^2 about the overall mean, the slope common to all seeds."""
    seeds, n = x.shape
    per = max(1, n // int(bins))
    nb = n // per
    b = x[:, :nb * per].reshape(seeds, nb, per).mean(axis=2)
    centre = strain[:nb * per].reshape(nb, per).mean(axis=1)
    mean, se = b.mean(axis=0), b.std(axis=0, ddof=1) / np.sqrt(seeds)
    chi2 = float(np.sum(((mean - mean.mean()) / se) ** 2))
    worst = int(np.argmax(np.abs(mean - mean.mean()) / se))
    # a common excursion moves most seeds the same way; a few seeds' large ones do not
    side = np.sign(mean[worst] - mean.mean())
    same_side = int(np.sum(np.sign(b[:, worst] - b.mean(axis=1)) == side))
    slopes = np.array([np.polyfit(centre, row, 1)[0] for row in b])
    slope, slope_se = float(slopes.mean()), float(slopes.std(ddof=1) / np.sqrt(seeds))
    return dict(bin_strain=float(per * (strain[1] - strain[0])), bins=int(nb), chi2=chi2, chi2_dof=int(nb - 1),
                chi2_p=float(stats.chi2.sf(chi2, nb - 1)), slope=slope, slope_se=slope_se,
                slope_sigma=slope / slope_se if slope_se > 0 else float("nan"),
                worst_bin_strain=float(centre[worst]), worst_bin_sigma=float((mean[worst] - mean.mean()) / se[worst]),
                worst_bin_seeds_same_side=same_side,
                span_over_mean_err=float("nan")), (centre, mean, se)


def pooled_acf(x):
    """Autocovariance at every lag, pooled over seeds, about the seed mean at each sample (unbiased for that)."""
    seeds, n = x.shape
    z = x - x.mean(axis=0)
    f = np.fft.rfft(z, 2 * n, axis=1)
    c = np.fft.irfft(f * np.conj(f), axis=1)[:, :n].sum(axis=0)
    return c / (seeds * (n - np.arange(n))) * seeds / (seeds - 1)


def acf_error(c, n, lag):
    """Error of an n-sample mean from autocovariance ``c`` truncated at ``lag`` samples (triangle weights)."""
    k = np.arange(min(lag, n - 1) + 1)
    w = (n - k).astype(float)
    w[1:] *= 2.0
    return float(np.sqrt(max(np.sum(w * c[k]), 0.0)) / n)


def blocking_curve(x):
    """Standard error of the mean from blocks of 1, 2, 4, ... samples (pairwise averaging, >= 4 blocks), per run."""
    x = np.asarray(x, float)
    sizes, errs = [], []
    while x.shape[1] >= 4:
        nb = x.shape[1]
        errs.append(x.std(axis=1, ddof=1) / np.sqrt(nb))
        sizes.append(nb)
        x = x[:, nb % 2:]
        x = 0.5 * (x[:, 0::2] + x[:, 1::2])
    return np.array(sizes), np.array(errs)


def tail_factor(x, frac):
    """sqrt(error from the whole pooled ACF / error from it cut at lag frac x n), and its jackknife error over seeds.

    Below 1: the correlations beyond the cut are net negative, so runs agree better than the
    correlations at shorter lags (all a run's blocking can resolve) say.
    """
    seeds, n = x.shape
    lag = int(frac * (n - 1))

    def factor(xx):
        c = pooled_acf(xx)
        return acf_error(c, n, n - 1) / acf_error(c, n, lag)

    whole = factor(x)
    jack = np.array([factor(np.delete(x, i, axis=0)) for i in range(seeds)])
    return float(whole), float(np.sqrt((seeds - 1) / seeds * np.sum((jack - jack.mean()) ** 2)))


def segment_ratios(x, pieces):
    """Scatter over seeds / mean reported error, pooled over the run's segments, for each number of pieces."""
    seeds, n = x.shape
    out = []
    for p in pieces:
        m = n // p
        num = den = 0.0
        for j in range(p):
            means, errs, _ = errors_of(x[:, j * m:(j + 1) * m])
            num += means.var(ddof=1)
            den += np.mean(errs ** 2)
        ratio = float(np.sqrt(num / den))
        out.append(dict(pieces=int(p), samples=int(m), ratio=ratio, dof=int(p * (seeds - 1))))
    return out


def circulant(c, n):
    """Eigenvalues of the circulant embedding of autocovariance ``c`` (negative ones set to 0), the covariance they give.

    Also the fraction of the spectrum's weight that was negative (0 for a valid autocovariance).
    """
    row = np.concatenate([c, [0.0], c[:0:-1]])
    lam = np.fft.fft(row).real
    clipped = float(-lam[lam < 0].sum() / np.abs(lam).sum())
    lam = np.clip(lam, 0.0, None)
    return lam, np.fft.ifft(lam).real[:n], clipped


def gaussian_series(lam, n, count, rng):
    """``count`` independent Gaussian series of n samples with the embedding's covariance."""
    m = lam.size
    out = []
    while len(out) < count:
        z = rng.standard_normal(m) + 1j * rng.standard_normal(m)
        y = np.fft.fft(np.sqrt(lam / m) * z)
        out += [y.real[:n], y.imag[:n]]
    return np.array(out[:count])


def group_ratios(means, errs, size):
    """scatter / mean error of consecutive groups of ``size`` runs (the 8-seed groups of calibrate_on_simulator.py)."""
    k = means.size // size
    return np.array([means[i * size:(i + 1) * size].std(ddof=1) / errs[i * size:(i + 1) * size].mean()
                     for i in range(k)])


def replay(c, n, cut, seeds, sets, observed, rng, group=8, observed_groups=None):
    """series_error on Gaussian series with autocovariance ``c`` cut at ``cut`` x n (0: whole).

    ``p_low``: fraction of sets of ``seeds`` runs whose ratio is at most ``observed``;
    ``group_p_low_min``: fraction of sets whose lowest ``group``-run group ratio is at most
    the lowest of ``observed_groups``.
    """
    if cut > 0:
        kc = max(1, int(cut * n))
        c = c * np.clip((2 * kc - np.arange(n)) / kc, 0.0, 1.0)
    lam, c_eff, clipped = circulant(c, n)
    truth = acf_error(c_eff, n, n - 1)
    x = gaussian_series(lam, n, seeds * sets, rng)
    means, errs, _ = errors_of(x)
    r = group_ratios(means, errs, seeds)
    g = None
    if seeds >= 2 * group:      # each set's own groups, as the measured seeds were grouped
        k = seeds // group * group
        g = np.array([group_ratios(means[i * seeds:i * seeds + k], errs[i * seeds:i * seeds + k], group)
                      for i in range(sets)])
    extra = {}
    if g is not None and observed_groups is not None and len(observed_groups):
        extra = dict(group_p_low_min=float(np.mean(g.min(axis=1) <= np.min(observed_groups))),
                     group_ratio_lo68=float(np.percentile(g, 16)), group_ratio_hi68=float(np.percentile(g, 84)))
    return dict(cut=float(cut), runs=int(x.shape[0]), clipped_spectrum=clipped, **extra,
                true_over_mean_err=float(truth / errs.mean()),
                in_0_5_2=float(np.mean((errs > 0.5 * truth) & (errs < 2 * truth))),
                err_cv=float(errs.std(ddof=1) / errs.mean()),
                set_ratio_median=float(np.median(r)), set_ratio_lo68=float(np.percentile(r, 16)),
                set_ratio_hi68=float(np.percentile(r, 84)), p_low=float(np.mean(r <= observed)))


def analyse(strain, series, seeds_list, args, rng):
    rows, segs, acfs, reps, blocking, bands = [], [], [], [], [], {}
    dstrain = float(strain[1] - strain[0])
    for name, x in series.items():
        seeds, n = x.shape
        means, errs, nb = errors_of(x)
        scatter = float(means.std(ddof=1))
        ratio = scatter / float(errs.mean())
        lo, hi = ratio_interval(ratio, seeds - 1)
        blo, bhi = boot_interval(means, errs, rng)
        # per run: the deviation from the seed mean in its own reported errors (sd 1 when calibrated)
        z = (means - means.mean()) / errs
        groups = group_ratios(means, errs, 8) if seeds >= 16 else np.array([])
        lowest = int(np.argmin(groups)) if groups.size else -1
        rest = np.delete(np.arange(seeds), np.arange(lowest * 8, lowest * 8 + 8)) if groups.size else None
        # independent runs: their series, in blocks of 1/160 of the run, own means removed, uncorrelated
        nb160 = max(2, min(160, n // 4))
        blk = x[:, :n // nb160 * nb160].reshape(seeds, nb160, -1).mean(axis=2)
        cc = np.corrcoef(blk - blk.mean(axis=1, keepdims=True))
        y = x - x.mean(axis=0)
        ymeans, yerrs, _ = errors_of(y)
        ratio_y = float(ymeans.std(ddof=1) / (yerrs.mean() * np.sqrt(seeds / (seeds - 1))))
        d, band = drift(strain, x, args.bins)
        d["span_over_mean_err"] = float(d["slope"] * (strain[-1] - strain[0]) / errs.mean())
        bands[name] = band
        levels, counts = np.unique(nb, return_counts=True)
        rows.append(dict(observable=name, seeds=seeds, strain=float(n * dstrain), scatter=scatter,
                         mean_err=float(errs.mean()), ratio=ratio, chi2_lo68=lo, chi2_hi68=hi, boot_lo68=blo,
                         boot_hi68=bhi, err_cv=float(errs.std(ddof=1) / errs.mean()),
                         blocks_used=", ".join(f"{int(a)}x{int(b)}" for a, b in zip(levels, counts)),
                         ratio_common_removed=ratio_y, z_sd=float(z.std(ddof=1)),
                         z_within_1=float(np.mean(np.abs(z) < 1)), z_within_2=float(np.mean(np.abs(z) < 2)),
                         group_ratios=", ".join(f"{v:.2f}" for v in groups),
                         ratio_without_lowest_group=(float(means[rest].std(ddof=1) / errs[rest].mean())
                                                     if rest is not None else float("nan")),
                         seed_pair_corr=float(cc[np.triu_indices(seeds, 1)].mean()),
                         **{f"drift_{k}": v for k, v in d.items()}))
        c = pooled_acf(x)
        acf = dict(observable=name)
        for frac in (1 / 256, 1 / 64, 1 / 32, 1 / 16, 1 / 8, 1 / 4, 1 / 2, 1.0):
            lag = int(frac * (n - 1))
            acf[f"W_{lag * dstrain:.3g}"] = acf_error(c, n, lag)
        acf["scatter"] = scatter
        acf["mean_err"] = float(errs.mean())
        cut_lag = int(args.cut[0] * (n - 1)) if args.cut and args.cut[0] > 0 else n // 8
        # integrated autocorrelation time up to the cut, in strain: var(mean) = 2 tau var / n
        acf["tau_int_strain"] = float(n * acf_error(c, n, cut_lag) ** 2 / (2 * c[0]) * dstrain)
        acf["tail_factor"], acf["tail_factor_err"] = tail_factor(x, cut_lag / (n - 1))
        acfs.append(acf)
        sizes, curve = blocking_curve(x)
        rms = np.sqrt(np.mean(curve ** 2, axis=1))
        for nb_, e in zip(sizes, rms):
            blocking.append(dict(observable=name, block_strain=float(n / nb_ * dstrain), blocks=int(nb_),
                                 rms_err=float(e), scatter_over_rms_err=scatter / float(e)))
        for s in segment_ratios(x, (32, 16, 8, 4, 2, 1)):
            segs.append(dict(observable=name, segment_strain=s["samples"] * dstrain, **s))
        if args.sets > 0:
            for cut in args.cut:
                reps.append(dict(observable=name, observed_ratio=ratio,
                                 **replay(c, n, cut, seeds, args.sets, ratio, rng, observed_groups=groups)))
    return rows, segs, acfs, reps, blocking, bands


def figure(path, bands_by_point):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    points = sorted(bands_by_point)
    fig, axes = plt.subplots(2, len(points), figsize=(4.2 * len(points), 5.6), squeeze=False, sharex="col")
    for j, key in enumerate(points):
        for i, (name, label) in enumerate((("pressure", "p"), ("shear_stress", "sigma"))):
            centre, mean, se = bands_by_point[key][name]
            ax = axes[i, j]
            ax.fill_between(centre, mean - se, mean + se, color="C0", alpha=0.3, lw=0, label="+-1 seed-to-seed error")
            ax.plot(centre, mean, "C0.-", lw=1)
            ax.axhline(mean.mean(), color="k", lw=0.8)
            ax.set_ylabel(f"seed mean of {label}")
            if i == 0:
                ax.set_title(f"phi {key[0]}, rate {key[1]:g}")
            if i == 1:
                ax.set_xlabel("strain since the packing")
    axes[0, 0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _md(rows, keys):
    lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    for r in rows:
        cells = [r.get(k, float("nan")) for k in keys]
        lines.append("| " + " | ".join(format(v, ".3g") if isinstance(v, float) else str(v) for v in cells) + " |")
    return "\n".join(lines)


def quick_store(folder, rng):
    """Two synthetic stored 'state points' of 8 seeds: AR(1) series, one with a drift common to all seeds."""
    from shearjam.analysis.stress import FlowCurve
    os.makedirs(folder, exist_ok=True)
    n, a = 4000, 0.9
    strain = 1.0 + 0.01 * np.arange(1, n + 1)
    for phi, slope in ((0.80, 2e-4), (0.88, 0.0)):
        for seed in range(8):
            e = rng.standard_normal(n) * np.sqrt(1 - a * a)
            x = np.empty(n)
            x[0] = rng.standard_normal()
            for t in range(1, n):
                x[t] = a * x[t - 1] + e[t]
            acc = FlowCurve(rate=0.01)
            acc._rows = [np.column_stack([strain, strain * 100, 1.0 + 1e-3 * x + slope * (strain - strain.mean()),
                                          0.2 + 1e-3 * x[::-1]])]
            with open(os.path.join(folder, f"phi{phi:.4f}_rate1.00e-02_seed{seed}.pkl"), "wb") as fh:
                pickle.dump({"accumulators": {"stress": acc}, "wall_s": 0.0}, fh)
    return [folder]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--store", nargs="+", help="folders of calibrate_on_simulator.py --store pickles")
    ap.add_argument("--quick", action="store_true", help="synthetic stored runs in a temporary folder (seconds)")
    ap.add_argument("--bins", type=int, default=16, help="bins of the seed mean per run (default 16)")
    ap.add_argument("--cut", type=float, nargs="+", default=[0.125, 0.25, 0.0],
                    help="replay cuts, fractions of the run length (0 = the whole function; default 1/8, 1/4, 0)")
    ap.add_argument("--sets", type=int, default=300, help="replayed sets of as many runs as seeds (default 300)")
    ap.add_argument("--seed", type=int, default=2026, help="random seed of the resampling and replays")
    ap.add_argument("--out", help="also write the JSON last line here")
    ap.add_argument("--figure", help="PNG of the seed mean of p and sigma against strain, per state point")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    rng = np.random.default_rng(args.seed)
    if args.quick:
        import tempfile
        with tempfile.TemporaryDirectory(prefix="stress_long_lags_") as tmp:
            args.store = quick_store(tmp, rng)
            args.sets = 10
            data = load_store(args.store)
    elif not args.store:
        print("calibrate_stress_long_lags: give --store FOLDER(S) or --quick", file=sys.stderr)
        return 2
    else:
        data = load_store(args.store)
    if not data:
        print(f"calibrate_stress_long_lags: no stored runs with a stress record in {' '.join(args.store)}",
              file=sys.stderr)
        return 2
    out = dict(benchmark="calibrate_stress_long_lags", rows=[], segments=[], acf=[], replay=[], blocking=[],
               drift_bins=[])
    bands_by_point = {}
    for (phi, rate), (strain, series, seeds) in data.items():
        rows, segs, acfs, reps, blocking, bands = analyse(strain, series, seeds, args, rng)
        tag = dict(phi=phi, rate=rate)
        out["rows"] += [dict(tag, **r) for r in rows]
        out["segments"] += [dict(tag, **r) for r in segs]
        out["acf"] += [dict(tag, **r) for r in acfs]
        out["replay"] += [dict(tag, **r) for r in reps]
        out["blocking"] += [dict(tag, **r) for r in blocking]
        for name, (centre, mean, se) in bands.items():
            out["drift_bins"].append(dict(tag, observable=name, strain=centre.tolist(), mean=mean.tolist(),
                                          se=se.tolist()))
        bands_by_point[(phi, rate)] = bands
    keys = ["phi", "rate", "observable", "seeds", "scatter", "mean_err", "ratio", "chi2_lo68", "chi2_hi68",
            "boot_lo68", "boot_hi68", "err_cv", "blocks_used", "z_sd", "z_within_1", "group_ratios",
            "ratio_without_lowest_group", "seed_pair_corr", "ratio_common_removed", "drift_chi2",
            "drift_chi2_dof", "drift_slope_sigma", "drift_span_over_mean_err"]
    print(_md(out["rows"], keys), "\n")
    print(_md(out["segments"], ["phi", "rate", "observable", "segment_strain", "ratio", "dof"]), "\n")
    print(_md(out["blocking"], ["phi", "rate", "observable", "block_strain", "blocks", "rms_err",
                                "scatter_over_rms_err"]), "\n")
    for r in out["acf"]:
        print(r)
    if out["replay"]:
        print()
        print(_md(out["replay"], ["phi", "rate", "observable", "cut", "runs", "clipped_spectrum",
                                  "true_over_mean_err", "in_0_5_2", "err_cv", "set_ratio_median",
                                  "set_ratio_lo68", "set_ratio_hi68", "observed_ratio", "p_low",
                                  "group_ratio_lo68", "group_ratio_hi68", "group_p_low_min"]))
    if args.figure:
        figure(args.figure, bands_by_point)
        out["figure"] = args.figure
    out.update(wall_s=round(time.perf_counter() - t0, 1), store=args.store, bins=args.bins, cut=args.cut,
               sets=args.sets, seed=args.seed, quick=bool(args.quick))
    line = json.dumps(out, default=float)
    if args.out:
        with open(args.out, "w") as fh:
            fh.write(line + "\n")
    print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
