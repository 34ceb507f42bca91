"""
Run a small phi x rate sweep from Python and fit the pressure collapse.
=======================================================================

A phi x rate grid of scenes (N = 256, 6 packing fractions, 3 rates; ``--quick``:
N = 32, 4 x 2), their pressure and shear stress in one table, and the pressure
collapse fitted to it.  The sweep is resumable: run it again and finished scenes
are reused.  Run it::

    python examples/run_small_sweep.py [--out small-sweep] [--quick]
"""

import argparse
import sys

from shearjam.sweep import Sweep, run_sweep


def main():
    parser = argparse.ArgumentParser(description=(__doc__ or "").strip().partition("\n")[0])
    parser.add_argument("--out", default="small-sweep")
    parser.add_argument("--quick", action="store_true", help="a tiny grid (seconds), used by the tests")
    args = parser.parse_args()

    if args.quick:
        n, phis, rates, strain = 32, [0.80, 0.82, 0.86, 0.88], [1e-2, 1e-1], 2.0
    else:
        n, phis, rates, strain = 256, [0.80, 0.82, 0.83, 0.85, 0.86, 0.88], [1e-3, 1e-2, 1e-1], 10.0
    sweep = Sweep(base={"n": n, "observables": ["stress"], "warmup_strain": 0.5,
                        "stress_interval": 0.05, "relax_steps": 2000},
                  phi=phis, rate=rates, seeds=[1], production_strain=strain)
    # a progress bar only on a terminal: in a log (or a gallery page) it is noise
    table = run_sweep(sweep, args.out, workers=1, progress=not args.quick and sys.stderr.isatty())
    print(table[["phi", "rate", "pressure", "pressure_err", "shear_stress", "shear_stress_err"]]
          .to_string(index=False))

    from shearjam.collapse import fit_collapse
    try:
        fit = fit_collapse(table, "pressure", value_col="pressure", error_col="pressure_err", seed=0)
        print(fit.report())
    except ValueError as exc:  # a tiny grid may not constrain the fit
        print(f"pressure collapse not fitted: {exc}")


if __name__ == "__main__":
    main()
