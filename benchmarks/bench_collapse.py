"""Benchmark of shearjam.collapse: a 130-point fit, a 200-sample bootstrap, and large tables.

Targets (issue 3): fit under 5 s, 200-sample bootstrap under 60 s.  Issue 9:
a table of 100k rows within a minute or two (it ran over 10 minutes before).
Prints the timings (best of --repeat for the small fit), a reference timing
of a fixed numpy workload measured in the same run (so that numbers from a
loaded machine can be compared as ratios), the load average, and a JSON
object as the last line of stdout.

The large tables are synthetic pressure tables (11 curves, ragged rates,
3 % noise) of --sizes rows, each fitted once with the defaults of
``fit_collapse`` (seed 0), and the fitted values are checked against the
truth.  With ``--before PATH`` the same sizes (only those up to
--before-max rows) are also fitted by the shearjam checkout at PATH (e.g.
/work/main before this change), in a subprocess, in the same run.

    python benchmarks/bench_collapse.py [--repeat 3] [--sizes 1000 10000 100000]
    python benchmarks/bench_collapse.py --sizes 1000 10000 --before /work/main
"""

import argparse
import json
import os
import subprocess
import sys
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


def large_table(n_rows):
    """The synthetic pressure table of the scaling measurement (the truth in ``attrs``)."""
    return synthetic_table("pressure", n_points=n_rows, noise=0.03, seed=1)


def time_large(sizes):
    """Seconds of one default fit per size, with the fitted values and their errors."""
    out = {}
    for n in sizes:
        df = large_table(n)
        t0 = time.perf_counter()
        res = fit_collapse(df, "pressure", error_col="value_err", seed=0)
        seconds = time.perf_counter() - t0
        truth = df.attrs["truth"]
        out[str(n)] = {"seconds": seconds, "values": res.values, "stderr": res.stderr,
                       "max_error_over_stderr": max(abs(res.values[k] - truth[k]) / res.stderr[k]
                                                    for k in truth),
                       "valid": bool(getattr(res, "valid", True)), "degree": res.degrees["pressure"]}
        print(f"  {n:7d} rows: {seconds:7.1f} s  phi_J = {res.values['phi_J']:.6f} "
              f"+/- {res.stderr['phi_J']:.1e}  (max |value - truth| / stderr "
              f"{out[str(n)]['max_error_over_stderr']:.2f}), load {os.getloadavg()[0]:.1f}", flush=True)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--bootstrap", type=int, default=200)
    ap.add_argument("--sizes", type=int, nargs="*", default=[1000, 10000, 100000],
                    help="rows of the large tables (none: skip)")
    ap.add_argument("--before", metavar="PATH", default=None,
                    help="also time the large tables with the shearjam checkout at PATH")
    ap.add_argument("--before-max", type=int, default=10000,
                    help="largest table timed with --before (the old code took > 10 min at 100k)")
    ap.add_argument("--large-only", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.large_only:  # the --before subprocess: only the large tables, JSON last
        print(json.dumps(time_large(args.sizes)))
        return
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
    large, before = {}, {}
    if args.sizes:
        print("large tables (pressure, 11 curves, 3 % noise), one default fit each:")
        large = time_large(args.sizes)
    if args.before:
        sizes = [n for n in args.sizes if n <= args.before_max]
        print(f"the same with the code at {args.before}:")
        env = dict(os.environ, PYTHONPATH=os.path.abspath(args.before))
        proc = subprocess.run([sys.executable, __file__, "--large-only", "--sizes", *map(str, sizes)],
                              env=env, capture_output=True, text=True, check=True)
        print("\n".join(proc.stdout.rstrip().splitlines()[:-1]))
        before = json.loads(proc.stdout.rstrip().splitlines()[-1])
    print(json.dumps({
        "fit_seconds": t_fit, "fit_target_seconds": 5.0,
        "bootstrap_samples": args.bootstrap, "fit_plus_bootstrap_seconds": t_boot,
        "bootstrap_seconds": t_boot_only, "bootstrap_target_seconds": 60.0,
        "reference_seconds": ref, "fit_over_reference": t_fit / ref,
        "bootstrap_over_reference": t_boot_only / ref, "load_average": os.getloadavg()[0],
        "n_points": res.n_points, "nfev_refine": res.nfev,
        "bootstrap_ok": int(len(res_b.bootstrap)),
        "large_seconds": {n: r["seconds"] for n, r in large.items()},
        "large_target_seconds": 120.0, "large": large,
        "before": {"path": args.before, "seconds": {n: r["seconds"] for n, r in before.items()},
                   "large": before} if args.before else None,
    }))


if __name__ == "__main__":
    main()
