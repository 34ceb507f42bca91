"""shearjam against LAMMPS on the same scene: nanoseconds per particle-step.

Scene: phi = 0.84, rate = 1e-4, dt = 0.1, k = eta = 1, harmonic contacts,
after a short relaxation at rate 0.  LAMMPS runs the deck of
:func:`shearjam.simulate.lammps_deck.write_lammps_deck` (``pair_style
harmonic/cut``, ``fix brownian ... rng none``, ``fix deform ... remap x flip
yes``; no dump, sparse thermo) on 1 MPI rank and, when ``mpirun`` works, on
2 ranks; its time is LAMMPS's "Loop time" of the sheared run (setup and the
relaxation run excluded).  shearjam is timed by ``benchmarks/bench_step.py``'s
``measure(n, steps, threads)`` with threads = 1 and 2.  The codes run
alternately, ``--reps`` times each, and the minimum is reported (the machine
may be shared).

Usage::

    python benchmarks/bench_vs_lammps.py --n 1024 8192 --reps 3

``--baseline DIR`` also times another checkout of shearjam (e.g. the code
before a change) in the same alternation, by running its
``benchmarks/bench_step.py`` with ``PYTHONPATH=DIR``; its rows have code
``baseline`` and the ratios shearjam / baseline are printed.

Prints a table, the ratios shearjam-1-thread / LAMMPS-1-rank and
shearjam-2-threads / LAMMPS-2-ranks (below 1: shearjam faster), the load
average, and a JSON object as the last line.
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path[:0] = [str(HERE.parent), str(HERE)]     # this checkout's shearjam; bench_step beside

from bench_step import measure  # noqa: E402
from shearjam import random_packing  # noqa: E402
from shearjam.simulate.lammps_deck import (find_lammps, find_mpirun, run_lammps,  # noqa: E402
                                           write_lammps_deck)

PHI, RATE, DT = 0.84, 1e-4, 0.1


def lammps_deck_for(n, steps, relax_steps, seed, directory):
    """Write the benchmark deck for n disks (a random packing relaxed by LAMMPS)."""
    atoms = random_packing(n, PHI, seed=seed)
    return write_lammps_deck(atoms, directory, rate=RATE, dt=DT, steps=steps, dump_every=0,
                             thermo_every=steps, relax_steps=relax_steps)


def default_steps(n):
    """Steps so that one timing covers about 2e7 particle-steps (>= 500 steps)."""
    return max(500, int(2e7 // n))


def load_average():
    try:
        return list(os.getloadavg())
    except OSError:
        return None


def measure_baseline(tree, n, steps, threads):
    """bench_step.py of another shearjam checkout ``tree``; returns its JSON dict.

    Its scene is bench_step's default (seed 0, 200 relaxation steps), so
    ``--baseline`` refuses other seeds and relaxation lengths.
    """
    cmd = [sys.executable, str(Path(tree) / "benchmarks" / "bench_step.py"), "--n", str(n),
           "--steps", str(steps), "--threads", str(threads)]
    env = dict(os.environ, PYTHONPATH=str(tree))
    out = subprocess.run(cmd, env=env, cwd=tree, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, nargs="+", default=[1024, 8192], help="system sizes")
    parser.add_argument("--steps", type=int, default=None,
                        help="timed steps (default: about 2e7 particle-steps per timing)")
    parser.add_argument("--relax-steps", type=int, default=200,
                        help="relaxation steps at rate 0 (bench_step.measure's default)")
    parser.add_argument("--reps", type=int, default=3, help="alternating repetitions (min reported)")
    parser.add_argument("--seed", type=int, default=0, help="packing seed (same for both codes)")
    parser.add_argument("--no-shearjam", action="store_true", help="time LAMMPS only")
    parser.add_argument("--baseline", default=None,
                        help="another shearjam checkout to time alternately (e.g. before a change)")
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2],
                        help="shearjam thread counts to time")
    args = parser.parse_args(argv)

    if args.baseline and (args.seed != 0 or args.relax_steps != 200):
        print("bench_vs_lammps: error: --baseline runs bench_step's default scene (seed 0, "
              "200 relaxation steps)", file=sys.stderr)
        return 2
    if find_lammps() is None:
        print("LAMMPS executable lmp not found (pip install 'lammps[mpi]')", file=sys.stderr)
        return 2
    ranks = [1, 2] if find_mpirun() is not None else [1]
    threads = [] if args.no_shearjam else args.threads
    baseline = threads if args.baseline else []

    load_before = load_average()
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench_vs_lammps_") as tmp:
        for n in args.n:
            steps = args.steps or default_steps(n)
            decks = {r: lammps_deck_for(n, steps, args.relax_steps, args.seed,
                                        Path(tmp) / f"n{n}_r{r}") for r in ranks}
            times = {("lammps", r): [] for r in ranks}
            times.update({("shearjam", t): [] for t in threads})
            times.update({("baseline", t): [] for t in baseline})
            cpu = {key: [] for key in times if key[0] != "lammps"}
            used = {key: [] for key in cpu}         # threads the driver ran on, per timing
            for _ in range(args.reps):
                for r in ranks:
                    run = run_lammps(decks[r], nprocs=r)
                    times[("lammps", r)].append(run.ns_per_particle_step)
                for t in threads:
                    for code in ("shearjam", "baseline") if args.baseline else ("shearjam",):
                        if code == "shearjam":
                            result = measure(n, steps, t, seed=args.seed,
                                             relax_steps=args.relax_steps)
                        else:
                            result = measure_baseline(args.baseline, n, steps, t)
                        times[(code, t)].append(float(result["ns_per_particle_step"]))
                        cpu[(code, t)].append(float(result["cpu_ns_per_particle_step"]))
                        used[(code, t)].append(result.get("threads_used"))
            for (code, width), values in times.items():
                row = {"code": code, "n": n, "steps": steps,
                       "ranks_or_threads": width, "ns_per_particle_step": min(values),
                       "all_ns_per_particle_step": values}
                if (code, width) in cpu:
                    row["cpu_ns_per_particle_step"] = min(cpu[(code, width)])
                    row["threads_used"] = used[(code, width)]
                rows.append(row)
    load_after = load_average()

    def best(code, n, width):
        for row in rows:
            if (row["code"], row["n"], row["ranks_or_threads"]) == (code, n, width):
                return row["ns_per_particle_step"]
        return None

    ratios = []
    for n in args.n:
        entry = {"n": n}
        for width in (1, 2):
            sj, lmp = best("shearjam", n, width), best("lammps", n, width)
            entry[f"shearjam{width}_over_lammps{width}"] = (sj / lmp) if sj and lmp else None
            base = best("baseline", n, width)
            if base and sj:
                entry[f"shearjam{width}_over_baseline{width}"] = sj / base
        sj1, sj2 = best("shearjam", n, 1), best("shearjam", n, 2)
        entry["shearjam_two_thread_speedup"] = sj1 / sj2 if sj1 and sj2 else None
        ratios.append(entry)

    print(f"{'code':10s} {'N':>7s} {'ranks/threads':>13s} {'steps':>7s} {'ns/particle-step':>17s}"
          "   (all repetitions)")
    for row in rows:
        reps = " ".join(f"{v:.1f}" for v in row["all_ns_per_particle_step"])
        print(f"{row['code']:10s} {row['n']:7d} {row['ranks_or_threads']:13d} {row['steps']:7d} "
              f"{row['ns_per_particle_step']:17.2f}   ({reps})"
              + (f"  CPU {row['cpu_ns_per_particle_step']:.2f}" if "cpu_ns_per_particle_step" in row
                 else "")
              + (f"  threads used {row['threads_used']}" if row.get("threads_used") else ""))
    for entry in ratios:
        text = ", ".join(f"{k} = {v:.3f}" for k, v in entry.items() if k != "n" and v is not None)
        print(f"N = {entry['n']}: {text or 'no shearjam timing'}")
    print(f"load average before {load_before}, after {load_after}")
    print(json.dumps({"rows": rows, "ratios": ratios, "load_before": load_before,
                      "load_after": load_after, "phi": PHI, "rate": RATE, "dt": DT,
                      "relax_steps": args.relax_steps, "reps": args.reps}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
