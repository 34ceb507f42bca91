"""Benchmark of shearjam.collapse: one 130-point, 11-curve fit and a 200-sample bootstrap.

Targets (issue 3): fit under 5 s, 200-sample bootstrap under 60 s.  Prints
the timings (best of --repeat), a reference timing of a fixed numpy workload
measured in the same run (so that numbers from a loaded machine can be
compared as ratios), and a JSON object as the last line of stdout.

    python benchmarks/bench_collapse.py [--repeat 3]
"""

import argparse
import json
import os
import time

import numpy as np

from shearjam.collapse import fit_collapse, synthetic_table


def _best(func, repeat):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = func()
        times.append(time.perf_counter() - t0)
    return min(times), out


def _reference():
    """A fixed numpy workload (200 least-squares solves of 130 x 8): the machine's speed now."""
    rng = np.random.default_rng(0)
    A, b = rng.standard_normal((130, 8)), rng.standard_normal(130)
    for _ in range(200):
        np.linalg.lstsq(A, b, rcond=None)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--bootstrap", type=int, default=200)
    args = ap.parse_args(argv)
    df = synthetic_table("diffusion", n_points=130, noise=0.03, seed=1)
    assert df.phi.nunique() == 11 and len(df) == 130
    ref, _ = _best(_reference, args.repeat)
    t_fit, res = _best(lambda: fit_collapse(df, "diffusion", error_col="value_err", seed=0),
                       args.repeat)
    t_boot, res_b = _best(lambda: fit_collapse(df, "diffusion", error_col="value_err", seed=0,
                                               bootstrap=args.bootstrap), 1)
    t_boot_only = t_boot - t_fit
    print(f"fit (130 points, 11 curves, DE + lmfit):  {t_fit:.3f} s   (target < 5 s)")
    print(f"fit + {args.bootstrap}-sample bootstrap:           {t_boot:.3f} s   (target < 60 s)")
    print(f"  of which bootstrap:                      {t_boot_only:.3f} s "
          f"({1e3 * t_boot_only / args.bootstrap:.1f} ms per refit)")
    print(f"reference numpy workload:                  {ref * 1e3:.2f} ms")
    print(f"load average: {os.getloadavg()[0]:.2f}")
    for name, value in res_b.values.items():
        print(f"  {name:7s} = {value:.5g} +/- {res_b.stderr[name]:.2g} (curvature), "
              f"+/- {res_b.stderr_bootstrap[name]:.2g} (bootstrap)")
    print(json.dumps({
        "fit_seconds": t_fit, "fit_target_seconds": 5.0,
        "bootstrap_samples": args.bootstrap, "fit_plus_bootstrap_seconds": t_boot,
        "bootstrap_seconds": t_boot_only, "bootstrap_target_seconds": 60.0,
        "reference_seconds": ref, "fit_over_reference": t_fit / ref,
        "bootstrap_over_reference": t_boot_only / ref, "load_average": os.getloadavg()[0],
        "n_points": res.n_points, "nfev_refine": res.nfev,
        "bootstrap_ok": int(len(res_b.bootstrap)),
    }))


if __name__ == "__main__":
    main()
