"""The figures of issue 12 in one run, for a quiet machine (about 5 minutes).

Waits (up to ``--wait`` seconds) for the 1-minute load average to fall below
``--quiet-load`` (the driver's thread rule reads it: above ~1 on two cores
a two-thread run is run on one thread), then runs, each in its own process:

1. ``bench_vs_lammps.py --n 8192 65536 --reps 3 --threads 1 2``: one and
   two threads against LAMMPS on 1 and 2 ranks (targets at N = 8192: one
   thread <= 7.5 ns per particle-step and <= 0.22x LAMMPS; two threads
   >= 1.6x one thread for N >= 8192);
2. ``bench_step.py`` at N = 8192 (3000 steps) and N = 1e6 (200 steps), twice
   each, alternately (target: N = 1e6 at most 1.5x the N = 8192 figure),
   and, with ``--baseline DIR``, the baseline checkout in the same
   alternation;
3. ``bench_passes.py --n 8192 --threads 2``: the one-thread and two-thread
   passes and sweeps alone (where a two-thread step loses);
4. a bandwidth check for the two-thread figure: ``bench_step.py --n 65536``
   on one thread alone, then two such processes at once; if each of the two
   is much slower than the one alone, two threads of this loop are bound by
   the memory shared by the cores, not by the threading.

Prints every figure, the ratios and the load average, and a JSON object as
the last line.  ``--sizes 1024 2048 4096 --quiet-load 99`` is a quick trial.

    python benchmarks/bench_issue12.py --baseline /tmp/kbase
"""

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent


def _run(tree, script, *args):
    """JSON last line of ``benchmarks/script`` of checkout ``tree`` run with ``args``."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    out = subprocess.run([sys.executable, str(Path(tree) / "benchmarks" / script),
                          *map(str, args)], env=env, cwd=tree, capture_output=True, text=True,
                         check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _step(tree, n, steps, threads=1):
    r = _run(tree, "bench_step.py", "--n", n, "--steps", steps, "--threads", threads)
    return {key: r.get(key) for key in ("ns_per_particle_step", "cpu_ns_per_particle_step",
                                        "threads_used", "list_builds", "load_avg_1min")}


def _wait_for_quiet(limit, seconds):
    t0 = time.monotonic()
    while os.getloadavg()[0] > limit and time.monotonic() - t0 < seconds:
        time.sleep(5)
    return os.getloadavg()[0]


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", default=None, help="another checkout timed alongside")
    parser.add_argument("--quiet-load", type=float, default=0.8,
                        help="wait for a 1-minute load average below this")
    parser.add_argument("--wait", type=float, default=120.0, help="longest wait, seconds")
    parser.add_argument("--sizes", type=int, nargs=3, default=[8192, 65536, 1_000_000],
                        metavar=("SMALL", "MID", "LARGE"),
                        help="the N of the three figures (smaller for a trial run)")
    args = parser.parse_args(argv)
    if args.baseline is not None and not (Path(args.baseline) / "benchmarks").is_dir():
        print(f"bench_issue12: error: {args.baseline} is not a shearjam checkout",
              file=sys.stderr)
        return 2
    small, mid, large = args.sizes
    result = {"sizes": args.sizes, "load_at_start": _wait_for_quiet(args.quiet_load, args.wait)}
    print(f"load average at the start: {result['load_at_start']:.2f}")

    lmp = _run(ROOT, "bench_vs_lammps.py", "--n", small, mid, "--reps", 3, "--threads", 1, 2)
    result["vs_lammps"] = lmp
    for row in lmp["rows"]:
        print(f"  {row['code']:9s} N = {row['n']:6d}, {row['ranks_or_threads']} rank(s)/thread(s):"
              f" {row['ns_per_particle_step']:.2f} ns per particle-step"
              + (f" (threads used {row['threads_used']})" if row.get("threads_used") else ""))
    for entry in lmp["ratios"]:
        print(f"  N = {entry['n']}: " + ", ".join(f"{k} {v:.3f}" for k, v in entry.items()
                                                  if k != "n" and v is not None))

    trees = {"new": ROOT} if args.baseline is None else {"new": ROOT, "baseline": args.baseline}
    scaling = {code: {small: [], large: []} for code in trees}
    for _ in range(2):
        for code, tree in trees.items():
            for n, steps in ((small, 3000), (large, 200)):
                scaling[code][n].append(_step(tree, n, steps))
    result["scaling"] = {}
    for code, series in scaling.items():
        best = {n: min(r["ns_per_particle_step"] for r in rs) for n, rs in series.items()}
        result["scaling"][code] = {"series": {str(n): rs for n, rs in series.items()},
                                   "ns_small": best[small], "ns_large": best[large],
                                   "ratio_large_over_small": best[large] / best[small]}
        print(f"  {code:9s} N = {small} {best[small]:.2f}, N = {large} {best[large]:.2f} ns per "
              f"particle-step (min of 2): ratio {best[large] / best[small]:.3f}")

    passes = _run(ROOT, "bench_passes.py", "--n", small, "--reps", 200, "--threads", 2)
    threaded = {name: passes[name] for name in (
        "pair_forces_serial", "pair_forces_threads2", "move_serial", "move_threads2",
        "step_two_passes", "step_one_sweep", "step_one_sweep_threads2")}
    result["passes_two_threads"] = threaded
    print(f"  N = {small} passes, ns per disk wall: " + ", ".join(
        f"{name} {value:.2f}" for name, value in threaded.items()))

    alone = _step(ROOT, mid, 3000)
    procs = [subprocess.Popen([sys.executable, str(HERE / "bench_step.py"), "--n", str(mid),
                               "--steps", "3000"], env=dict(os.environ, PYTHONPATH=str(ROOT)),
                              cwd=ROOT, stdout=subprocess.PIPE, text=True) for _ in range(2)]
    together = [json.loads(p.communicate()[0].strip().splitlines()[-1]) for p in procs]
    slow = [t["ns_per_particle_step"] / alone["ns_per_particle_step"] for t in together]
    result["bandwidth_check"] = {"alone": alone["ns_per_particle_step"],
                                 "two_at_once": [t["ns_per_particle_step"] for t in together],
                                 "slowdown": slow}
    print(f"  N = {mid} one thread alone {alone['ns_per_particle_step']:.2f} ns; two processes "
          f"at once " + ", ".join(f"{t['ns_per_particle_step']:.2f}" for t in together)
          + f" (x{max(slow):.2f})")
    result["load_at_end"] = os.getloadavg()[0]
    print(f"load average at the end: {result['load_at_end']:.2f}")
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
