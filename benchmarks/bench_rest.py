"""Where the whole step loop's time goes beyond the steps and the list builds (ns per particle-step).

Scene: bench_step's (phi = 0.84, rate 1e-4, dt 0.1, 200 relaxation steps,
50 sheared steps).  With ``--threads T`` (1: the serial kernels), on one
driver, minimum over ``--reps`` alternating repetitions:

- ``loop``: the whole loop, ``OverdampedShear.run(S)``, as bench_step times
  it, and its list builds (``builds``); ``loop_no_check``: the same on a
  second driver with ``check_stability=False`` (no Gershgorin bound at the
  builds; the same states, so the same builds);
- ``python_us``: ``run(0)``, the driver's Python around the compiled calls
  of one ``run`` (checks, state test, recorder arrays, conversion back to
  atoms), in microseconds; ``run(S)`` pays it once and one more compiled
  call per ``_CHUNK_WORK`` disk-steps;
- ``run_steps``: ``_kernels.run_steps`` called directly for ``--fixed``
  steps on a list that needs no rebuild in them (restored to the same state
  right after a build before each repetition), with the driver's arguments
  and its choice of sweep: the per-step body (recorder masks, image shifts,
  far distance, counts) plus the steps, and one Python call;
- ``compiled_step``: the same steps as a compiled loop of the sweep alone
  (bench_threads' ``_steps_one_thread`` / ``_steps_threads``, on copies of
  that state);
- ``build_ns_per_disk``, ``bound_ns_per_disk``: CPU time of one list build
  (``rebuild``) and of one Gershgorin bound on the final state.

Then the account: loop = steps + builds + bounds + run_steps body + Python
+ remainder (the first steps on a new list, the last pass of each run,
noise), each in ns per particle-step.  Prints a line per figure and a JSON
object as the last line.

    python benchmarks/bench_rest.py --n 8192 --steps 3000 --reps 5 --threads 1
"""

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path[:0] = [str(HERE.parent), str(HERE)]

from bench_passes import _rebuild_cpu  # noqa: E402
from bench_step import _sheared_copies, compile_kernels  # noqa: E402
from bench_threads import _steps_one_thread, _steps_threads  # noqa: E402
from shearjam.simulate import _kernels as K  # noqa: E402
from shearjam.simulate import driver as D  # noqa: E402


def _call_run_steps(dyn, steps, threads):
    """``run_steps`` with the driver's arguments (no recorders), as ``_advance_fast`` calls it."""
    st = dyn._state
    k, alpha = dyn._contact_law()
    Lx, Ly = float(dyn.atoms.cell[0, 0]), float(dyn.atoms.cell[1, 1])
    rec = dyn._recordings().kernel_arrays(len(st.perm), (Lx, Ly), None)
    sweep = threads > 1 or len(st.perm) >= D._SWEEP_MIN_DISKS
    return K.run_steps(steps, dyn.nsteps, st.pos_buf, st.base_buf, st.du, st.forces,
                       st.radii_buf, st.perm_buf, st.iscr, st.cell_start, *st.pairs,
                       st.band_pairs, st.rows, st.shift, st.splits, st.counts, st.fstate, st.istate, Lx, Ly, k, alpha,
                       dyn.dt, dyn.eta, dyn.rate, dyn.skin, 2.0 * float(st.radii.max()),
                       dyn.check_stability, sweep, True, *rec, st.vir)


_STATE_ARRAYS = ("pos_buf", "base_buf", "du", "forces", "radii_buf", "perm_buf", "band_pairs",
                 "rows", "shift", "fstate", "istate")


def _snapshot(st):
    """A function restoring the compiled state ``st`` to what it holds now."""
    saved = {a: getattr(st, a).copy() for a in _STATE_ARRAYS}
    pairs = [a.copy() for a in st.pairs]

    def restore():
        for a in _STATE_ARRAYS:
            getattr(st, a)[...] = saved[a]
        for a, b in zip(st.pairs, pairs):
            a[...] = b
    return restore


def _fixed_list(dyn, threads, fixed, reps):
    """ns per disk-step of ``run_steps`` (one call of ``fixed`` steps, no build in them) and of
    the sweep alone in a compiled loop, alternately, on the driver ``dyn``; minima."""
    n = len(dyn.atoms)
    builds = dyn.n_rebuilds
    while dyn.n_rebuilds == builds:             # right after a build: the list lasts a while
        dyn.run(1)
    st = dyn._state
    restore = _snapshot(st)
    m, nbands, nrows = (int(st.istate[i]) for i in (K.NPAIRS, K.NBANDS, K.NROWS))
    Lx, Ly = float(dyn.atoms.cell[0, 0]), float(dyn.atoms.cell[1, 1])
    pairs = [a[:m].copy() for a in st.pairs]
    shift = st.pair_list(Lx, Ly).shifts()
    state = [st.pos.copy().reshape(-1), np.zeros(2 * n), st.du.copy().reshape(-1)]
    counts = np.zeros((threads, 16), np.int64)
    splits = np.zeros((2, threads + 1), np.int64)
    law = (1.0, 2.0, 0.1, 1e-5, 1.0, 0.01)             # k, alpha, c, dstrain, lim2, far2
    bands = st.band_pairs.copy()
    previous = K.set_threads(threads) if threads > 1 else None
    try:
        if threads == 1:
            def compiled():
                _steps_one_thread(fixed, *state, *pairs, st.rows, nrows, nbands, shift, *law,
                                  counts)
        else:
            def compiled():
                _steps_threads(fixed, *state, *pairs, bands, st.rows, nrows, nbands, shift,
                               *law, counts, splits)
        # a window of ``fixed`` steps with one list build in its middle: its time less the
        # window without one is what a build costs inside the loop
        restore()
        steps_to_build = 0
        while int(st.istate[K.NEED_REBUILD]) == 0:
            _call_run_steps(dyn, 1, threads)
            steps_to_build += 1
        restore()
        if steps_to_build > fixed // 2:
            _call_run_steps(dyn, steps_to_build - fixed // 2, threads)
        restore_build = _snapshot(st)
        times = {"run_steps": [], "compiled_step": [], "run_steps_with_build": []}
        for rep in range(reps + 1):                  # the first: compile and warm up
            restore()
            b0 = int(st.istate[K.NREBUILDS])
            t0 = time.perf_counter()
            status, done, _ = _call_run_steps(dyn, fixed, threads)
            t1 = time.perf_counter()
            if status != K.STATUS_OK or done != fixed or int(st.istate[K.NREBUILDS]) != b0:
                raise RuntimeError(f"the list did not last {fixed} steps: use a smaller --fixed")
            t2 = time.perf_counter()
            compiled()
            t3 = time.perf_counter()
            restore_build()
            b0 = int(st.istate[K.NREBUILDS])
            t4 = time.perf_counter()
            _call_run_steps(dyn, fixed, threads)
            t5 = time.perf_counter()
            if int(st.istate[K.NREBUILDS]) != b0 + 1:
                raise RuntimeError(f"not one build in the window of {fixed} steps")
            if rep:
                times["run_steps"].append(t1 - t0)
                times["compiled_step"].append(t3 - t2)
                times["run_steps_with_build"].append(t5 - t4)
    finally:
        if previous is not None:
            K.set_threads(previous)
    out = {name: min(t) / (n * fixed) * 1e9 for name, t in times.items()}
    # ns per disk of one build inside the loop (with its bound and the first step on the list)
    out["build_in_loop_ns_per_disk"] = (out.pop("run_steps_with_build") - out["run_steps"]) * fixed
    return out


def _bound_cpu(dyn):
    """Thread CPU seconds of one Gershgorin bound on the current list of ``dyn``."""
    st = dyn._state
    Lx, Ly = float(dyn.atoms.cell[0, 0]), float(dyn.atoms.cell[1, 1])
    m = int(st.istate[K.NPAIRS])
    shift = st.pair_list(Lx, Ly).shifts()
    k, alpha = dyn._contact_law()
    rowsum = np.empty(len(st.perm))
    t0 = time.thread_time()
    K.gershgorin(st.pos, *st.pairs, m, shift, k, alpha, rowsum)
    return time.thread_time() - t0


def measure_rest(n, steps, threads, reps, fixed=20):
    """The account of the whole loop at n disks (dict of ns per particle-step and counts)."""
    compile_kernels()
    loop, no_check = _sheared_copies(n, 0.84, 1e-4, 0.1, 0, 200, 50, 2)
    no_check.check_stability = False
    for dyn in (loop, no_check):
        dyn.threads = threads
        dyn.run(max(20, min(200, steps // 10)))
    times = {"loop": [], "loop_no_check": [], "python": []}
    builds = []
    for _ in range(reps):
        for name, dyn in (("loop", loop), ("loop_no_check", no_check)):
            b0 = dyn.n_rebuilds
            t0 = time.perf_counter()
            dyn.run(steps)
            times[name].append((time.perf_counter() - t0) / (n * steps) * 1e9)
            if name == "loop":
                builds.append(loop.n_rebuilds - b0)
        t0 = time.perf_counter()
        loop.run(0)
        times["python"].append((time.perf_counter() - t0) * 1e6)
    Lx, Ly = float(loop.atoms.cell[0, 0]), float(loop.atoms.cell[1, 1])
    st = loop._state
    build = min(_rebuild_cpu(K, st, Lx, Ly, float(st.fstate[K.XY]), loop.skin)
                for _ in range(5)) / n * 1e9
    bound = min(_bound_cpu(loop) for _ in range(5)) / n * 1e9
    fixed_times = _fixed_list(loop, threads, fixed, max(reps, 20))
    best = int(np.argmin(times["loop"]))
    out = {"n": n, "steps": steps, "threads": threads, "threads_used": int(loop._threads_used),
           "reps": reps, "loop": min(times["loop"]), "loop_median": float(np.median(times["loop"])),
           "loop_no_check": min(times["loop_no_check"]), "loop_series": times["loop"],
           "builds": builds, "builds_of_best": builds[best], "python_us": min(times["python"]),
           "build_ns_per_disk": build, "bound_ns_per_disk": bound, "fixed_steps": fixed,
           **fixed_times, "load_avg_1min": os.getloadavg()[0]}
    per_step = 1.0 / (n * steps) * 1e9 * 1e-9           # ns of a whole run -> per particle-step
    account = {
        "steps (compiled loop)": out["compiled_step"],
        "run_steps body and its call": out["run_steps"] - out["compiled_step"],
        "list builds (alone)": build * builds[best] / steps,
        "Gershgorin bounds": bound * builds[best] / steps,
        "builds in the loop beyond these": (out["build_in_loop_ns_per_disk"] - build - bound)
        * builds[best] / steps,
        "Python of run()": out["python_us"] * 1e3 * per_step,
    }
    account["remainder"] = out["loop"] - sum(account.values())
    out["account"] = account
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=8192, help="number of disks")
    parser.add_argument("--steps", type=int, default=3000, help="steps of each whole-loop run")
    parser.add_argument("--threads", type=int, default=1, help="threads of the compiled loop")
    parser.add_argument("--reps", type=int, default=5, help="alternating repetitions (min kept)")
    parser.add_argument("--fixed", type=int, default=20,
                        help="steps of the run_steps call on a list that lasts them")
    args = parser.parse_args(argv)
    if args.n < 1024 or args.steps < 1 or args.threads < 1 or args.reps < 1 or args.fixed < 1:
        print("bench_rest: error: need n >= 1024, steps, threads, reps, fixed >= 1",
              file=sys.stderr)
        return 2
    r = measure_rest(args.n, args.steps, args.threads, args.reps, args.fixed)
    print(f"N = {r['n']}, {r['steps']} steps, {r['threads']} thread(s) asked, "
          f"{r['threads_used']} used, min of {r['reps']} (load average {r['load_avg_1min']:.2f})")
    print(f"  whole loop {r['loop']:.3f} (median {r['loop_median']:.3f}; without the stability "
          f"check {r['loop_no_check']:.3f}) ns per particle-step, builds {r['builds']}")
    print(f"  run_steps of {r['fixed_steps']} steps on one list {r['run_steps']:.3f}, the sweep "
          f"in a compiled loop {r['compiled_step']:.3f} ns per disk-step")
    print(f"  one build inside run_steps (window with a build less one without) "
          f"{r['build_in_loop_ns_per_disk']:.1f} ns per disk")
    print(f"  one build {r['build_ns_per_disk']:.1f}, one bound {r['bound_ns_per_disk']:.1f} ns "
          f"CPU per disk; Python of run(0) {r['python_us']:.0f} us")
    for name, value in r["account"].items():
        print(f"  {name:30s} {value:7.3f} ns per particle-step")
    print(json.dumps(r))
    return 0


if __name__ == "__main__":
    sys.exit(main())
