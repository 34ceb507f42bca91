"""Time-step accuracy of forward Euler under shear: mean p and sigma against dt.

For each shear rate the same relaxed packing is sheared at a ladder of time
steps dt, dt/2, dt/4, ...; the mean pressure and shear stress over the
production strain (after a discarded warm-up) are compared with those of
the smallest dt, the estimate of the dt -> 0 limit (a Richardson
extrapolation of Euler's first-order error would double the noise).  Each
run is its own chaotic trajectory, so the differences carry statistical
errors: the standard error of block means (blocks of strain 1) of both
runs, combined; ``z`` is the difference in units of it.

It also records the two per-step figures the driver warns about: the strain
per step rate dt and the largest non-affine displacement per step
max |F_i| dt / eta seen at the samples.

Usage::

    python benchmarks/check_step_accuracy.py            # about 3 minutes on one core
    python benchmarks/check_step_accuracy.py --quick    # under a minute, larger errors

Prints a table and, last, one JSON line.
"""

import argparse
import json
import time
import warnings

import numpy as np

from shearjam.errors import ShearjamWarning
from shearjam.simulate import OverdampedShear, SoftDisks, random_packing


def relaxed(n, phi, seed):
    atoms = random_packing(n, phi, seed=seed)
    atoms.calc = SoftDisks()
    OverdampedShear(atoms, 0.0, dt=0.1).run(2000)
    atoms.info["shear_strain"] = 0.0
    return atoms


def sheared_means(start, rate, dt, warmup, strain, sample_strain=0.01):
    atoms = start.copy()
    atoms.calc = SoftDisks()
    dyn = OverdampedShear(atoms, rate, dt=dt)
    rows = []
    umax = [0.0]

    def sample():
        fr = dyn.frame(["pressure", "shear_stress", "forces"])
        if dyn.strain >= warmup - 1e-12:
            rows.append((dyn.strain, fr.pressure, fr.shear_stress))
            umax[0] = max(umax[0], float(np.hypot(*fr.forces.T).max()) * dt / dyn.eta)

    dyn.attach(sample, interval=max(1, int(round(sample_strain / (rate * dt)))))
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ShearjamWarning)     # measuring what the warning is about
        dyn.run_strain(warmup + strain, max_steps=None)
    wall = time.perf_counter() - t0
    a = np.array(rows)
    blocks = np.floor(a[:, 0] - warmup).astype(int)
    blocks = np.minimum(blocks, int(strain) - 1)
    out = {}
    for col, name in ((1, "p"), (2, "sigma")):
        means = np.array([a[blocks == b, col].mean() for b in range(int(strain))])
        out[name] = float(means.mean())
        out[name + "_err"] = float(means.std(ddof=1) / np.sqrt(len(means)))
    out.update(rate=rate, dt=dt, strain_per_step=rate * dt, max_nonaffine_step=umax[0],
               steps=dyn.nsteps, wall_s=wall)
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--rates", type=float, nargs="+", default=[10.0, 1.0, 0.1])
    parser.add_argument("--dts", type=float, nargs="+", default=None,
                        help="time steps, largest first (default 0.1 halved 4 times)")
    parser.add_argument("--n", type=int, default=1024)
    parser.add_argument("--strain", type=float, default=200.0, help="production strain (default 200)")
    parser.add_argument("--phi", type=float, default=0.84)
    args = parser.parse_args(argv)
    strain = 10.0 if args.quick else args.strain
    dts = (0.1, 0.05, 0.025, 0.0125) if args.quick else (0.1, 0.05, 0.025, 0.0125, 0.00625)
    dts = args.dts or dts
    start = relaxed(args.n, args.phi, seed=1)
    results = []
    print(f"N = {args.n}, phi = {args.phi}, production strain {strain} after warm-up 1, k = eta = 1")
    print(f"{'rate':>6} {'dt':>8} {'rate*dt':>8} {'max|F|dt':>9} {'p':>9} {'+-':>7} {'dp/p0':>8} {'z':>5} "
          f"{'sigma':>9} {'+-':>7} {'ds/s0':>8} {'z':>5}")
    for rate in args.rates:
        runs = [sheared_means(start, rate, dt, 1.0, strain) for dt in dts]
        ref = runs[-1]
        for r in runs:
            for key in ("p", "sigma"):
                err = np.hypot(r[key + "_err"], ref[key + "_err"]) if r is not ref else np.nan
                r.update({key + "_ref": ref[key], key + "_rel_dev": r[key] / ref[key] - 1,
                          key + "_z": (r[key] - ref[key]) / err})
            print(f"{rate:6g} {r['dt']:8g} {r['strain_per_step']:8.3g} {r['max_nonaffine_step']:9.3g} "
                  f"{r['p']:9.4g} {r['p_err']:7.2g} {r['p_rel_dev']:+8.2%} {r['p_z']:+5.1f} {r['sigma']:9.4g} "
                  f"{r['sigma_err']:7.2g} {r['sigma_rel_dev']:+8.2%} {r['sigma_z']:+5.1f}")
            results.append(r)
    print(json.dumps({"n": args.n, "phi": args.phi, "strain": strain, "runs": results}))


if __name__ == "__main__":
    main()
