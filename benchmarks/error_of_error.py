"""How much does a blocking error scatter about the truth, against what its degrees of freedom say?

A predicted strain ``(A / target)^2`` from a pilot inherits the scatter of
the pilot's error estimate, twice over.  For AR(1) series (coefficient
``a``, correlation time ``(1 + a) / (1 - a)`` samples) of several lengths,
many independent series are analysed with
:func:`shearjam.analysis.uncertainty.series_error`; printed per case: the
mean error over the exact one, the standard deviation of ``log(err)``, and
its ratio to ``sqrt(1 / (2 dof))``, the value for a chi^2 variance with the
error's own degrees of freedom (``ratio``; the library's
``uncertainty.ERROR_SCATTER`` is its typical value).

    python benchmarks/error_of_error.py            # ~1 CPU-minute
    python benchmarks/error_of_error.py --quick    # seconds

Prints a markdown table and a JSON object as the last line.
"""

import argparse
import json
import time

import numpy as np
from scipy.signal import lfilter

from shearjam.analysis.uncertainty import ERROR_SCATTER
from shearjam.analysis.uncertainty import series_error


def case(a, n, runs, seed=1):
    rng = np.random.default_rng(seed)
    errs, dofs = [], []
    burn = int(20 / (1 - a)) if a else 0
    for _ in range(runs):
        x = lfilter([1.0], [1.0, -a], rng.normal(size=n + burn))[burn:]
        r = series_error(x)
        errs.append(r.err)
        dofs.append(r.dof)
    # exact error of the mean of a stationary AR(1) of unit innovations, to leading order in 1/n
    true = np.sqrt((1 + a) / (1 - a) / n / (1 - a * a))
    sd_log = float(np.std(np.log(errs)))
    chi2 = float(np.sqrt(np.mean(1.0 / (2.0 * np.array(dofs)))))
    return {"a": a, "n": n, "correlation_times": n * (1 - a) / (1 + a), "runs": runs,
            "mean_err_over_true": float(np.mean(errs) / true), "sd_log_err": sd_log,
            "chi2_sd_log": chi2, "ratio": sd_log / chi2, "mean_dof": float(np.mean(dofs))}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="two cases, 60 series each")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    grid = [(0.9, 1600), (0.98, 6400)] if args.quick else [(a, n) for a in (0.0, 0.9, 0.98)
                                                          for n in (400, 1600, 6400, 25600)]
    rows = [case(a, n, 60 if args.quick else 300) for a, n in grid]
    keys = ["a", "n", "correlation_times", "runs", "mean_err_over_true", "sd_log_err", "chi2_sd_log", "ratio",
            "mean_dof"]
    print("| " + " | ".join(keys) + " |\n|" + "---|" * len(keys))
    for r in rows:
        print("| " + " | ".join(f"{r[k]:.3g}" for k in keys) + " |")
    ratios = [r["ratio"] for r in rows]
    print(f"\nratio {min(ratios):.2f}-{max(ratios):.2f}, mean {np.mean(ratios):.2f} "
          f"(library ERROR_SCATTER {ERROR_SCATTER})")
    print(json.dumps({"benchmark": "error_of_error", "rows": rows, "mean_ratio": float(np.mean(ratios)),
                      "error_scatter": ERROR_SCATTER, "wall_s": round(time.perf_counter() - t0, 1)}))


if __name__ == "__main__":
    main()
