"""Physics checks of the analysis on our simulator, at small N (minutes on one core).

1. D/rate at phi = 0.80 against rate: the paper finds a quasi-static plateau at
   low rate (rate t0 < ~1e-3) and a decrease at high rate.
2. xi against phi at one rate: the rigid-cluster size grows with phi.

Each scene: random packing, relaxation at rate 0, shear with the on-the-fly
accumulators (first strain of 1 discarded).  Prints a table and, last, one
JSON object.  These are small systems with short runs: the numbers carry
their statistical errors and are not the paper's N = 8192 values.

Usage::

    python benchmarks/check_physics_small.py           # about 3-5 minutes
    python benchmarks/check_physics_small.py --quick   # under a minute, larger errors
"""

import argparse
import json
import time

from shearjam.analysis import TransverseMSD, VelocityCorrelation
from shearjam.simulate import OverdampedShear, random_packing

DT = 0.1


def run_scene(n, phi, rate, strain, seed, msd=True, corr=True, frame_strain=0.01):
    atoms = random_packing(n, phi, seed=seed)
    OverdampedShear(atoms, rate=0.0, dt=DT).run(1000)
    dyn = OverdampedShear(atoms, rate=rate, dt=DT)
    interval = max(1, int(round(frame_strain / (rate * DT))))
    accs = {}
    if msd:
        accs["msd"] = TransverseMSD(rate=rate)
        dyn.observe(accs["msd"], interval=interval)
    if corr:
        accs["corr"] = VelocityCorrelation(rate=rate, block_strain=1.0)
        dyn.observe(accs["corr"], interval=max(interval, int(round(0.05 / (rate * DT)))))
    t0 = time.perf_counter()
    dyn.run(int(round(strain / (rate * DT))))
    row = {"N": n, "phi": phi, "rate": rate, "strain": strain, "L": float(atoms.cell[0, 0]),
           "wall_s": time.perf_counter() - t0}
    if msd:
        r = accs["msd"].result()
        row.update(D_over_rate=r.D_over_rate, D_over_rate_err=r.D_over_rate_err,
                   window=list(r.window_used), n_blocks=r.n_blocks)
    if corr:
        c = accs["corr"].result()
        row.update(xi=c.xi, xi_err=c.xi_err, xi_at_half_box=c.xi_at_half_box,
                   xi_significant=c.xi_significant)
    return row


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args(argv)
    if args.quick:
        d_scenes = [(128, 0.80, r, 15.0) for r in (3e-4, 1e-3, 1e-2, 1e-1)]
        xi_scenes = [(256, p, 1e-3, 8.0) for p in (0.80, 0.84, 0.88)]
    else:
        d_scenes = [(256, 0.80, r, 25.0) for r in (1e-4, 3e-4, 1e-3, 1e-2, 1e-1)]
        xi_scenes = [(512, p, 1e-3, 10.0) for p in (0.80, 0.83, 0.86, 0.90)]
    rows_d = [run_scene(n, p, r, s, seed=k, corr=False) for k, (n, p, r, s) in enumerate(d_scenes)]
    rows_xi = [run_scene(n, p, r, s, seed=10 + k, msd=False)
               for k, (n, p, r, s) in enumerate(xi_scenes)]

    print("D/rate at phi = 0.80 (d0^2)")
    print(f"{'N':>5} {'rate':>8} {'strain':>6} {'D/rate':>9} {'err':>8} {'window':>14} {'blocks':>6} {'wall s':>7}")
    for r in rows_d:
        print(f"{r['N']:5d} {r['rate']:8.0e} {r['strain']:6.0f} {r['D_over_rate']:9.4f} "
              f"{r['D_over_rate_err']:8.4f} {r['window'][0]:6.2f}-{r['window'][1]:<6.2f} "
              f"{r['n_blocks']:6d} {r['wall_s']:7.1f}")
    print("\nxi against phi (d0)")
    print(f"{'N':>5} {'phi':>5} {'rate':>8} {'L/2':>6} {'xi':>7} {'err':>6} {'at L/2':>6} {'signif':>6} {'wall s':>7}")
    for r in rows_xi:
        print(f"{r['N']:5d} {r['phi']:5.2f} {r['rate']:8.0e} {r['L'] / 2:6.2f} {r['xi']:7.3f} "
              f"{r['xi_err']:6.3f} {str(r['xi_at_half_box']):>6} {str(r['xi_significant']):>6} "
              f"{r['wall_s']:7.1f}")
    print(json.dumps({"diffusion": rows_d, "xi": rows_xi}))


if __name__ == "__main__":
    main()
