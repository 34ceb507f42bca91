"""Cost of the step loop against the Verlet skin, all skins on one sheared packing.

The packing (phi = 0.84) is relaxed and sheared in once (rate 1e-4, dt 0.1);
each skin then runs on a copy of that state, the skins in turn, ``--reps``
rounds, so machine load hits every skin alike.  Prints, per run, CPU and
wall ns per particle-step, list builds, pairs per disk and the load
average, and the skin ``skin="auto"`` picks for N; JSON last line.

    python benchmarks/bench_skin.py --n 1000000 --steps 100 --skins 0.2 0.3 0.4 0.5
"""

import argparse
import json
import os
import time


def scan(n, steps, skins, reps=2, phi=0.84, rate=1e-4, dt=0.1, seed=0):
    """One row per (rep, skin): dicts of cpu/wall ns per particle-step, builds, pairs/disk."""
    from shearjam.simulate import OverdampedShear, SoftDisks, random_packing
    from shearjam.simulate import _kernels as K
    atoms = random_packing(n, phi, seed=seed)
    atoms.calc = SoftDisks()
    OverdampedShear(atoms, 0.0, dt=dt).run(200)
    OverdampedShear(atoms, rate, dt=dt).run(50)
    rows = []
    for rep in range(reps):
        for skin in skins:
            a = atoms.copy()
            a.calc = SoftDisks()
            dyn = OverdampedShear(a, rate, dt=dt, skin=skin)
            dyn.run(20)                                   # compile, first build
            builds0 = dyn.n_rebuilds
            c0, t0 = time.process_time(), time.perf_counter()
            dyn.run(steps)
            cpu, wall = time.process_time() - c0, time.perf_counter() - t0
            rows.append({"rep": rep, "skin": skin,
                         "cpu_ns_per_particle_step": cpu / (n * steps) * 1e9,
                         "ns_per_particle_step": wall / (n * steps) * 1e9,
                         "list_builds": dyn.n_rebuilds - builds0,
                         "pairs_per_disk": int(dyn._state.istate[K.NPAIRS]) / n,
                         "load_avg_1min": os.getloadavg()[0]})
            r = rows[-1]
            print(f"N {n} skin {skin}: {r['cpu_ns_per_particle_step']:.2f} ns CPU "
                  f"({r['ns_per_particle_step']:.2f} wall), {r['list_builds']} builds in "
                  f"{steps} steps, {r['pairs_per_disk']:.2f} pairs per disk, "
                  f"load {r['load_avg_1min']:.1f}", flush=True)
    return rows


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=8192, help="number of disks")
    parser.add_argument("--steps", type=int, default=1000, help="timed steps per run")
    parser.add_argument("--skins", type=float, nargs="+", default=[0.2, 0.3, 0.4, 0.5])
    parser.add_argument("--reps", type=int, default=2, help="rounds over the skins")
    args = parser.parse_args()
    from shearjam.simulate.pairs import auto_skin
    rows = scan(args.n, args.steps, args.skins, args.reps)
    print(f'skin="auto" picks {auto_skin(args.n)} at N = {args.n}')
    print(json.dumps({"n": args.n, "steps": args.steps, "auto_skin": auto_skin(args.n),
                      "runs": rows}))


if __name__ == "__main__":
    main()
