"""What ``dt="auto"`` costs and gains: its one Lanczos estimate against the steps it saves.

For relaxed packings at phi 0.84 and 0.95, harmonic and Hertzian, k = 1 and
100, prints the step ``auto_time_step`` picks, the explicit-Euler limit, the
wall time of picking it and of one compiled step of the same system, and
(for k != 1) the steps per unit time it saves against the safe fixed choice
dt = 0.1 / k.

Usage::

    python benchmarks/bench_auto_dt.py [--n 1024 8192]

Prints a table and, last, one JSON line.
"""

import argparse
import json
import time

from shearjam.simulate import OverdampedShear, SoftDisks, auto_time_step, check_time_step, random_packing


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, nargs="+", default=[1024, 8192])
    args = parser.parse_args(argv)
    rows = []
    print(f"{'N':>6} {'phi':>5} {'alpha':>5} {'k':>5} {'dt_auto':>9} {'limit':>9} {'auto_ms':>8} "
          f"{'step_ms':>8} {'steps_saved_per_t0':>19}")
    for n in args.n:
        for phi in (0.84, 0.95):
            for alpha in (2.0, 2.5):
                base = random_packing(n, phi, seed=1)
                base.calc = SoftDisks(alpha=alpha)
                OverdampedShear(base, 0.0).run(1000)
                for k in (1.0, 100.0):
                    atoms = base.copy()
                    atoms.calc = SoftDisks(k=k, alpha=alpha)
                    t0 = time.perf_counter()
                    dt = auto_time_step(atoms)
                    auto_s = time.perf_counter() - t0
                    limit = check_time_step(atoms, 1e-12)
                    dyn = OverdampedShear(atoms, 1e-4, dt=dt)
                    dyn.run(10)                    # compile, first list build
                    t0 = time.perf_counter()
                    dyn.run(200)
                    step_s = (time.perf_counter() - t0) / 200
                    saved = 1.0 / (0.1 / k) - 1.0 / dt      # steps per unit time against dt = 0.1/k
                    row = {"n": n, "phi": phi, "alpha": alpha, "k": k, "dt_auto": dt, "euler_limit": limit,
                           "auto_s": auto_s, "step_s": step_s, "steps_saved_per_unit_time": saved}
                    rows.append(row)
                    print(f"{n:6d} {phi:5.2f} {alpha:5.1f} {k:5g} {dt:9.4g} {limit:9.4g} {1e3 * auto_s:8.2f} "
                          f"{1e3 * step_s:8.3f} {saved:19.4g}")
    print(json.dumps({"rows": rows}))


if __name__ == "__main__":
    main()
