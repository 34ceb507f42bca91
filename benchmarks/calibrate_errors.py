"""Per-run calibration of the analysis error bars on synthetic runs of known truth.

For every observable and run length, many independent synthetic runs are
analysed with the library's accumulators, and each run's reported error is
compared with the true run-to-run scatter (standard deviation of the
estimates over the runs):

- ``in_0.5_2``  fraction of runs whose reported error is within [0.5, 2] x the scatter
                (asked: >= 0.90),
- ``cover_ci95`` fraction of runs whose 95 % Student-t interval (``*_ci95``)
                contains the truth (asked: 0.93-0.97),
- ``cover_2err`` the same with +-2 reported errors (the only interval main's
                estimators offer),
- ``ratio``      mean reported error / scatter, ``finite`` fraction of runs with an error.

Synthetic truths:

- ``D_over_rate``: independent random walks under affine shear in a
  Lees-Edwards cell with tilt flips (:func:`shearjam.analysis.synthetic.sheared_random_walks`),
  read through :func:`shearjam.analysis.accumulate` (unwrapping), D/rate = 0.35;
- ``xi``: a standing wave ``cos(2 pi x / 20 + phase)`` plus noise on drifting
  particles (frames correlated in time through the positions, the phase and
  an AR(1) noise), box 40 x 20: the minimum of C(x) is at 10 by symmetry;
- ``pressure`` / ``shear_stress``: AR(1) series (correlation times 19 and 3
  frames) fed to :class:`shearjam.analysis.FlowCurve` as frame fields.

The same script runs against main's estimators (``PYTHONPATH=/work/main``):
it only uses attributes both versions have, and reads ``*_ci95`` where present.
Prints a markdown table, then a JSON object as the last line.

    python benchmarks/calibrate_errors.py                 # 60 runs per row
    python benchmarks/calibrate_errors.py --runs 100 --only D_over_rate
    python benchmarks/calibrate_errors.py --runs 400 --first-seed 5000 --rows xi-short
"""

import argparse
import json
import sys
import time

import numpy as np

import shearjam
from shearjam.analysis import FlowCurve, TransverseMSD, VelocityCorrelation, accumulate
from shearjam.analysis.synthetic import sheared_random_walks
from shearjam.frame import Frame

D_OVER_RATE = 0.35
XI_TRUE = 10.0


def run_d_over_rate(seed, n_frames, n_particles=100):
    rate, frame_time = 0.01, 5.0                      # strain 0.05 per frame
    frames = sheared_random_walks(n_particles, n_frames, box_length=12.0, rate=rate,
                                  frame_time=frame_time, diffusivity=D_OVER_RATE * rate, seed=seed)
    acc = TransverseMSD(rate=rate, window=(1.0, 100.0))
    accumulate(frames, acc, rate=rate, timestep=frame_time)
    res = acc.result()
    return res.D_over_rate, res.D_over_rate_err, getattr(res, "D_over_rate_ci95", np.nan)


def run_d_over_rate_200(seed, n_frames):
    return run_d_over_rate(seed, n_frames, n_particles=200)


def _wave_frames(seed, n_frames, n=800, box=(40.0, 20.0, 0.0), wavelength=20.0, noise=1.0, memory=0.8):
    rng = np.random.default_rng(seed)
    pos = np.column_stack([rng.uniform(0, box[0], n), rng.uniform(0, box[1], n)])
    eta = rng.normal(0, noise, n)
    phase = rng.uniform(0, 2 * np.pi)
    for k in range(n_frames):
        if k:
            pos = np.mod(pos + rng.normal(0, 0.5, pos.shape), box[:2])
            eta = memory * eta + np.sqrt(1 - memory ** 2) * rng.normal(0, noise, n)
            phase += rng.normal(0, 0.3)
        vy = np.cos(2 * np.pi * pos[:, 0] / wavelength + phase) + eta
        yield Frame(positions=pos.copy(), box=box, time=float(k), strain=0.1 * k,
                    velocities=np.column_stack([np.zeros(n), vy]))


def run_xi(seed, n_frames):
    acc = VelocityCorrelation(discard_strain=0.0, seed=seed)
    for frame in _wave_frames(seed, n_frames):
        acc.update(frame)
    res = acc.result()
    return res.xi, res.xi_err, getattr(res, "xi_ci95", np.nan)


def _ar1(rng, n, a):
    x = np.empty(n)
    x[0] = rng.normal() / np.sqrt(1 - a * a)
    e = rng.normal(size=n)
    for k in range(1, n):
        x[k] = a * x[k - 1] + e[k]
    return x


def run_stress(seed, n_frames):
    rng = np.random.default_rng(seed)
    p = 1.0 + 0.01 * _ar1(rng, n_frames, 0.9)
    s = 0.2 + 0.01 * _ar1(rng, n_frames, 0.5)
    acc = FlowCurve(discard_strain=0.0)
    pos = np.zeros((1, 2))
    for k in range(n_frames):
        acc.update(Frame(positions=pos, box=(1.0, 1.0, 0.0), strain=0.01 * k, time=float(k),
                         pressure=p[k], shear_stress=s[k]))
    res = acc.result()
    return [(res.pressure, res.pressure_err, getattr(res, "pressure_ci95", np.nan)),
            (res.shear_stress, res.shear_stress_err, getattr(res, "shear_stress_ci95", np.nan))]


#: row name -> (observable, truth, runner, run length in frames, length label)
ROWS = {
    "D_over_rate-short": ("D_over_rate", D_OVER_RATE, run_d_over_rate, 300, "strain 15"),
    "D_over_rate-long": ("D_over_rate", D_OVER_RATE, run_d_over_rate, 2000, "strain 100"),
    # the case of issue 10: 200 walkers, strain 60
    "D_over_rate-200walkers": ("D_over_rate200", D_OVER_RATE, run_d_over_rate_200, 1200, "strain 60, N 200"),
    "xi-short": ("xi", XI_TRUE, run_xi, 30, "30 frames"),
    "xi-long": ("xi", XI_TRUE, run_xi, 300, "300 frames"),
    "stress-short": ("stress", (1.0, 0.2), run_stress, 1000, "1000 frames"),
    "stress-long": ("stress", (1.0, 0.2), run_stress, 10000, "10000 frames"),
}


def summarise(values, errs, halfs, truth):
    values, errs, halfs = (np.asarray(v, dtype=float) for v in (values, errs, halfs))
    scatter = float(np.std(values, ddof=1))
    finite = np.isfinite(errs)
    ratio_runs = errs / scatter
    out = {"runs": int(values.size), "truth": truth, "mean": float(np.mean(values)),
           "scatter": scatter, "finite": float(np.mean(finite)),
           "ratio": float(np.nanmean(errs) / scatter) if finite.any() else float("nan"),
           "in_0.5_2": float(np.mean(finite & (ratio_runs >= 0.5) & (ratio_runs <= 2.0))),
           "cover_2err": float(np.mean(finite & (np.abs(values - truth) <= 2 * errs)))}
    out["cover_ci95"] = (float(np.mean(np.isfinite(halfs) & (np.abs(values - truth) <= halfs)))
                         if np.isfinite(halfs).any() else float("nan"))
    # binomial standard error of the coverage: 0.018 at 150 runs, so a calibrated 95 % interval
    # lands inside 0.93-0.97 in only ~74 % of 150-run rows; 0.011 at 400 runs
    out["cover_ci95_sd"] = float(np.sqrt(0.95 * 0.05 / values.size))
    out["pass"] = bool(out["in_0.5_2"] >= 0.9 and 0.93 <= out["cover_ci95"] <= 0.97)
    return out


def calibrate(rows, runs, first_seed=0):
    results = {}
    for name in rows:
        obs, truth, runner, n_frames, label = ROWS[name]
        t0 = time.perf_counter()
        draws = [runner(seed, n_frames) for seed in range(first_seed, first_seed + runs)]
        if obs == "stress":
            for i, sub in enumerate(("pressure", "shear_stress")):
                v, e, h = zip(*[d[i] for d in draws])
                results[name.replace("stress", sub, 1)] = dict(
                    summarise(v, e, h, truth[i]), length=label, observable=sub)
        else:
            v, e, h = zip(*draws)
            results[name] = dict(summarise(v, e, h, truth), length=label, observable=obs)
        print(f"# {name}: {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    return results


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=60, help="independent runs per row (default 60)")
    ap.add_argument("--first-seed", type=int, default=0, help="seed of the first run (default 0)")
    ap.add_argument("--only", nargs="*", default=None,
                    help="observables to run (D_over_rate, D_over_rate200, xi, stress); default all")
    ap.add_argument("--rows", nargs="*", default=None, help=f"row names to run (of {', '.join(ROWS)})")
    args = ap.parse_args(argv)
    rows = [r for r in ROWS if (args.only is None or ROWS[r][0] in args.only)
            and (args.rows is None or r in args.rows)]
    t0 = time.perf_counter()
    results = calibrate(rows, args.runs, args.first_seed)
    print(f"shearjam from {shearjam.__file__}")
    print("| row | length | truth | mean | scatter | mean err / scatter | err in [0.5,2] x scatter "
          "| within ci95 (+- binomial sd) | within 2 err | runs with error |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name, r in results.items():
        print(f"| {name} | {r['length']} | {r['truth']:.4g} | {r['mean']:.4g} | {r['scatter']:.3g} | "
              f"{r['ratio']:.2f} | {r['in_0.5_2']:.2f} | {r['cover_ci95']:.3f} +- {r['cover_ci95_sd']:.3f} | {r['cover_2err']:.2f} "
              f"| {r['finite']:.2f} |")
    print(json.dumps({"benchmark": "calibrate_errors", "runs": args.runs, "first_seed": args.first_seed,
                      "shearjam": shearjam.__file__, "wall_s": round(time.perf_counter() - t0, 1),
                      "rows": results}))


if __name__ == "__main__":
    main()
