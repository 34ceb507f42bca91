"""Relaxation of random packings: overdamped steepest descent against ASE's FIRE.

For each (N, phi) a random packing is relaxed by each method and the number
of steps (force evaluations for FIRE) and the wall time to bring the largest
force on a disk, max_i |F_i|, below each tolerance are recorded (one run per
method, tolerances met in passing; the overdamped forces are checked every
``--check`` steps, so its step counts are rounded up to that).  It also
checks whether each end state is a stable start for shear at dt 0.1
(:func:`shearjam.simulate.check_time_step`).

Usage::

    python benchmarks/bench_relax.py                  # N = 1024 and 8192, a few minutes
    python benchmarks/bench_relax.py --n 1024 --quick

Prints a table and, last, one JSON line.
"""

import argparse
import json
import time

from ase.optimize import FIRE

from shearjam.simulate import OverdampedShear, SoftDisks, check_time_step, random_packing
from shearjam.simulate.relax import max_force

TOLS = (1e-1, 1e-2, 1e-3, 1e-4, 1e-5, 1e-6)


def overdamped(atoms, cap, check):
    dyn = OverdampedShear(atoms, 0.0, dt=0.1)
    hits, steps, t0 = {}, 0, time.perf_counter()
    while steps < cap and len(hits) < len(TOLS):
        dyn.run(check)
        steps += check
        f = max_force(atoms)
        for tol in TOLS:
            if f < tol and tol not in hits:
                hits[tol] = (steps, time.perf_counter() - t0)
    return hits, steps, max_force(atoms)


def fire(atoms, cap):
    opt = FIRE(atoms, dt=0.1, logfile=None)
    hits, t0 = {}, time.perf_counter()
    for _ in opt.irun(fmax=min(TOLS), steps=cap):
        f = max_force(atoms)
        for tol in TOLS:
            if f < tol and tol not in hits:
                hits[tol] = (opt.nsteps, time.perf_counter() - t0)
    return hits, opt.nsteps, max_force(atoms)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, nargs="+", default=[1024, 8192])
    parser.add_argument("--phi", type=float, nargs="+", default=[0.84, 0.90])
    parser.add_argument("--cap", type=int, default=20000)
    parser.add_argument("--check", type=int, default=50)
    parser.add_argument("--quick", action="store_true", help="cap 5000 steps")
    args = parser.parse_args(argv)
    cap = 5000 if args.quick else args.cap
    rows = []
    print(f"{'N':>6} {'phi':>5} {'method':>10} " + " ".join(f"{'<' + format(t, 'g'):>16}" for t in TOLS)
          + "   (steps / s to reach max|F| below each tolerance)")
    for n in args.n:
        for phi in args.phi:
            for method in ("overdamped", "fire"):
                atoms = random_packing(n, phi, seed=1)
                atoms.calc = SoftDisks()
                hits, steps, fmax = overdamped(atoms, cap, args.check) if method == "overdamped" \
                    else fire(atoms, cap)
                stable = check_time_step(atoms, 1e-9) > 0.1
                row = {"n": n, "phi": phi, "method": method, "steps": steps, "final_max_force": fmax,
                       "stable_at_dt_0.1": bool(stable),
                       "reached": {format(t, "g"): {"steps": s, "wall_s": w} for t, (s, w) in hits.items()}}
                rows.append(row)
                cells = [f"{hits[t][0]:>7d} /{hits[t][1]:6.2f}s" if t in hits else f"{'-':>16}" for t in TOLS]
                print(f"{n:6d} {phi:5.2f} {method:>10} " + " ".join(cells) + f"   final {fmax:.2g}")
    print(json.dumps({"cap": cap, "check_every": args.check, "rows": rows}))


if __name__ == "__main__":
    main()
