"""Where the time of the threaded step goes: regions, threads, bands (ns per disk).

Scene: bench_passes' (bench_step's phi = 0.84, rate 1e-4, dt 0.1, 200
relaxation steps, 50 sheared steps, one step).  On that state, with
``--threads`` numba threads:

- the bands of the list: pairs and disks per band, and each thread's share
  of them: in the step of two parallel regions (even bands, then odd, each
  cut between threads at band boundaries: as before the ninth round, the
  first boundary at or past a thread's share of the pairs, and as
  ``_thread_splits`` cuts now, the nearest), and in the one-region step
  (``fused_step_threads``: a run of bands per thread, ``_start_runs``);
- the wall time of the threaded step, of both two-region steps, of an
  empty ``prange`` region; each thread's busy time inside each region
  (time stamps taken in the region by a cycle-counter intrinsic, in ns via
  a calibration against ``time.perf_counter``) and each region's span
  (first start to last end), so the wait of the faster thread for the
  slower one, and the region's cost beyond its busiest thread, can be
  read off;
- a step in a compiled loop of 20 steps on one list (``loop_one_thread``,
  ``loop_threads``, and the two-region steps ``loop_two_regions_before`` /
  ``_now``: no Python call per step, as in ``run_steps``), minimum and
  median; and the 20 steps in one parallel region (``loop_one_region``:
  ``fused_steps_threads``, the threads meeting by flags between steps, as
  ``run_steps`` takes them since the tenth round);
- the one-thread step (``fused_step``) and the time each thread's share of
  the two-region steps takes when run alone on one thread (with a Python
  call, ~0.1-0.2 ns per disk at N = 8192).

With ``--loop-steps S`` also the whole loop (``OverdampedShear.run(S)``)
on one thread and on ``--threads``, its list builds and their serial
cost.  Minimum over ``--reps`` alternating repetitions.  Prints a line per figure
and a JSON object as the last line.

    python benchmarks/bench_threads.py --n 8192 --reps 300 --loop-steps 3000
"""

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
from llvmlite import ir
from numba import njit, prange, types
from numba.extending import intrinsic

HERE = Path(__file__).resolve().parent
sys.path[:0] = [str(HERE.parent), str(HERE)]

from bench_step import _sheared_copies, compile_kernels  # noqa: E402
from shearjam.simulate import _kernels as K  # noqa: E402


@intrinsic
def _cycles(typingctx):
    """The processor's time-stamp counter (llvm.readcyclecounter)."""
    def codegen(context, builder, signature, args):
        fnty = ir.FunctionType(ir.IntType(64), [])
        fn = builder.module.declare_intrinsic("llvm.readcyclecounter", fnty=fnty)
        return builder.call(fn, [])
    return types.int64(), codegen


@njit
def _cycles_now():
    return _cycles()


@njit(parallel=True)
def _empty_region(nthreads, out):
    for t in prange(nthreads):
        out[t] += 1


@njit(parallel=True)
def _one_region(pos, forces, du, pi, pj, pcode, psr, band_pairs, rows, nrows, nbands, shift, k,
                alpha, c, dstrain, lim2, far2, counts, splits, stamps):
    """fused_step_threads (one region, a run of bands per thread), time-stamped per thread."""
    nthreads = splits.shape[1] - 1
    K._clear_counts(counts)
    claims = np.zeros(nthreads * K.FLAG_STRIDE, np.int64)
    nruns = K._start_runs(band_pairs, nbands, nthreads, splits[0], claims)
    for t in prange(nthreads):
        stamps[t, 0] = _cycles()
        K._sweep_run(pos, forces, du, pi, pj, pcode, psr, rows, nrows, nbands, shift, k, alpha,
                     c, dstrain, lim2, far2, counts, t, nruns, splits[0], claims, 0)
        stamps[t, 1] = _cycles()


@njit(parallel=True)
def _region(pos, forces, du, pi, pj, pcode, psr, rows, nrows, nbands, shift, k, alpha, c,
            dstrain, lim2, far2, counts, splits, which, stamps):
    """One region of fused_step_threads (``which`` 0: even bands, 1: odd), time-stamped."""
    nthreads = splits.shape[1] - 1
    for t in prange(nthreads):
        stamps[t, 0] = _cycles()
        K._fused_bands(pos, forces, du, pi, pj, pcode, psr, rows, nrows, nbands,
                       splits[which, t], splits[which, t + 1], shift, k, alpha, c, dstrain,
                       lim2, far2, counts, t)
        stamps[t, 1] = _cycles()


@njit
def _steps_one_thread(nsteps, pos, forces, du, pi, pj, pcode, psr, rows, nrows, nbands, shift,
                      k, alpha, c, dstrain, lim2, far2, counts):
    """``nsteps`` one-thread steps on one list in a compiled loop (no Python between them)."""
    for _ in range(nsteps):
        K.fused_step(pos, forces, du, pi, pj, pcode, psr, rows, nrows, nbands, shift, k, alpha,
                     c, dstrain, lim2, far2, counts)


@njit
def _steps_threads(nsteps, pos, forces, du, pi, pj, pcode, psr, band_pairs, rows, nrows, nbands,
                   shift, k, alpha, c, dstrain, lim2, far2, counts, splits):
    """``nsteps`` threaded steps on one list in a compiled loop (no Python between them)."""
    for _ in range(nsteps):
        K.fused_step_threads(pos, forces, du, pi, pj, pcode, psr, band_pairs, rows, nrows, nbands,
                             shift, k, alpha, c, dstrain, lim2, far2, counts, splits)


@njit
def _steps_two_regions(nsteps, pos, forces, du, pi, pj, pcode, psr, rows, nrows, nbands, shift,
                       k, alpha, c, dstrain, lim2, far2, counts, splits, stamps):
    """``nsteps`` steps of two regions (even bands, then odd) with the given ``splits``."""
    for _ in range(nsteps):
        K._clear_counts(counts)
        for which in range(2):
            _region(pos, forces, du, pi, pj, pcode, psr, rows, nrows, nbands, shift, k, alpha, c,
                    dstrain, lim2, far2, counts, splits, which, stamps[which])


def _region_steps(nsteps, *args):
    """fused_steps_threads of ``nsteps`` steps; all of them must be taken (no disk gets far)."""
    taken = K.fused_steps_threads(nsteps, *args)
    assert taken == nsteps, (taken, nsteps)


def _ticks_per_ns():
    """Time-stamp counter ticks per nanosecond (calibrated over ~0.2 s)."""
    _cycles_now()
    c0, t0 = _cycles_now(), time.perf_counter_ns()
    time.sleep(0.2)
    c1, t1 = _cycles_now(), time.perf_counter_ns()
    return (c1 - c0) / (t1 - t0)


def _splits_at_or_past(band_pairs, s0, s1, nthreads, splits):
    """The cut of _thread_splits before the ninth round: the first band boundary at or past
    each thread's share of the pairs."""
    lo = band_pairs[s0]
    total = band_pairs[s1] - lo
    splits[0] = s0
    s = s0
    for t in range(1, nthreads):
        target = lo + total * t // nthreads
        while s < s1 and band_pairs[s] < target:
            s += 1
        splits[t] = s
    splits[nthreads] = s1


def _best(funcs, reps, after=None, medians=None):
    """Minimum wall seconds of each of ``funcs`` (dict), called alternately ``reps`` times;
    ``after(name)`` runs after each call (untimed); the medians go into ``medians``."""
    times = {name: [] for name in funcs}
    for f in funcs.values():
        f()
    for _ in range(reps):
        for name, f in funcs.items():
            t0 = time.perf_counter()
            f()
            times[name].append(time.perf_counter() - t0)
            if after is not None:
                after(name)
    if medians is not None:
        medians.update({name: float(np.median(t)) for name, t in times.items()})
    return {name: min(t) for name, t in times.items()}


def measure_loop(n, steps, threads):
    """The whole loop (``OverdampedShear.run``) on ``threads`` threads against its parts.

    Returns wall ns per particle-step of the run, its list builds, the CPU
    ns per disk of one whole list build on the final state (serial, as in
    the loop) and the per-particle-step share of the builds.
    """
    from bench_passes import _rebuild_cpu
    dyn, = _sheared_copies(n, 0.84, 1e-4, 0.1, 0, 200, 50, 1)
    dyn.threads = threads
    dyn.run(max(20, min(200, steps // 10)))
    builds0 = dyn.n_rebuilds
    t0 = time.perf_counter()
    dyn.run(steps)
    wall = time.perf_counter() - t0
    builds = dyn.n_rebuilds - builds0
    st = dyn._state
    Lx, Ly = float(dyn.atoms.cell[0, 0]), float(dyn.atoms.cell[1, 1])
    build = min(_rebuild_cpu(K, st, Lx, Ly, float(st.fstate[K.XY]), dyn.skin) for _ in range(5))
    return {"loop_ns_per_particle_step": wall / (n * steps) * 1e9, "steps": steps,
            "builds": builds, "threads_used": int(dyn._threads_used),
            "build_cpu_ns_per_disk": build / n * 1e9,
            "builds_ns_per_particle_step": build * builds / (n * steps) * 1e9}


def measure_threads(n, reps, threads):
    """Dict of the breakdown (ns per disk, counts) on bench_passes' scene of n disks."""
    compile_kernels()
    dyn, = _sheared_copies(n, 0.84, 1e-4, 0.1, 0, 200, 50, 1)
    dyn.run(1)
    st = dyn._state
    m = int(st.istate[K.NPAIRS])
    nbands = int(st.istate[K.NBANDS])
    nrows = int(st.istate[K.NROWS])
    Lx, Ly = float(dyn.atoms.cell[0, 0]), float(dyn.atoms.cell[1, 1])
    pi, pj, pcode, psr = (a[:m].copy() for a in st.pairs)
    bands = st.band_pairs.copy()
    rows = st.rows.copy()
    shift = st.pair_list(Lx, Ly).shifts()
    state = [st.pos.copy().reshape(-1), np.zeros(2 * n), st.du.copy().reshape(-1)]
    # rows 128 bytes apart, as the driver's: each thread's counts on cache lines of its own
    # (rows of 3 took ~1 % more in the threaded loop at N = 8192)
    counts = np.zeros((threads, 16), np.int64)
    counts1 = np.zeros((1, 3), np.int64)
    half = (nbands + 1) // 2
    # the two-region step's cuts (list positions), before this round and now
    old_splits = np.zeros((2, threads + 1), np.int64)
    new_splits = np.zeros((2, threads + 1), np.int64)
    for region, (s0, s1) in enumerate(((0, half), (half, nbands))):
        _splits_at_or_past(bands, s0, s1, threads, old_splits[region])
        K._thread_splits(bands, s0, s1, threads, new_splits[region])
    run_splits = np.zeros((2, threads + 1), np.int64)
    nruns = K._start_runs(bands, nbands, threads, run_splits[0], K.flag_slots(threads))
    cuts = run_splits[0].copy()

    def band_of(s):
        return 2 * s if s < half else 2 * (s - half) + 1

    band_info = []
    for b in range(nbands):
        r0, r1 = b * nrows // nbands, (b + 1) * nrows // nbands
        band_info.append({"band": b, "pairs": int(K._pairs_of_band(bands, b, nbands)),
                          "disks": int(rows[r1 - 1, 3] - rows[r0, 2]), "cell_rows": r1 - r0})

    def share(band_list):
        return {"bands": band_list, "pairs": sum(band_info[b]["pairs"] for b in band_list),
                "disks": sum(band_info[b]["disks"] for b in band_list)}

    shares = {"two_regions_before": [], "two_regions_now": [], "one_region": []}
    for key, sp in (("two_regions_before", old_splits), ("two_regions_now", new_splits)):
        for region in (0, 1):
            for t in range(threads):
                shares[key].append(dict(region=region, thread=t, **share(
                    [band_of(s) for s in range(sp[region, t], sp[region, t + 1])])))
    for t in range(nruns):
        shares["one_region"].append(dict(thread=t, **share(list(range(cuts[t], cuts[t + 1])))))

    args = (pi, pj, pcode, psr, rows, nrows, nbands, shift, 1.0, 2.0, 0.1, 1e-5, 1.0, 0.01)
    stamps = {"before": np.zeros((2, threads, 2), np.int64),
              "now": np.zeros((2, threads, 2), np.int64),
              "one": np.zeros((threads, 2), np.int64)}
    empty = np.zeros(threads, np.int64)

    def alone(sp, region, t):
        def run():
            K._fused_bands_plain(*state, pi, pj, pcode, psr, rows, nrows, nbands,
                                 sp[region, t], sp[region, t + 1], shift, 1.0, 2.0,
                                 0.1, 1e-5, 1.0, 0.01, counts, t)
        return run

    def two_regions(sp, key):
        def run():
            for which in (0, 1):
                _region(*state, *args, counts, sp, which, stamps[key][which])
        return run

    # 20 steps in a compiled loop (the list stays valid: the disks move ~1e-4 d0 a step)
    loop_steps = 20
    # the same steps in one region (fused_steps_threads: the threads meet by flags between
    # steps); the driver's scratch: shifts and far2 per step, counts per step and thread
    shifts = np.tile(shift, (loop_steps, 1))
    far2s = np.full(loop_steps, np.inf)      # (the state moves on in every call: no halt)
    ring = np.zeros((loop_steps, K.MAX_RUNS, 16), np.int64)
    region_splits = np.zeros((3, K.MAX_RUNS * K.FLAG_STRIDE), np.int64)
    serial = {"step_one_thread": lambda: K.fused_step(*state, *args, counts1),
              "loop_one_thread": lambda: _steps_one_thread(loop_steps, *state, *args, counts1)}
    for key, sp in (("before", old_splits), ("now", new_splits)):
        for region in (0, 1):
            for t in range(threads):
                serial[f"{key}_r{region}_t{t}_alone"] = alone(sp, region, t)
    medians = {}
    best = _best(serial, reps, medians=medians)
    K.set_threads(threads)
    parallel = {
        "step_threads": lambda: K.fused_step_threads(*state, pi, pj, pcode, psr, bands, rows,
                                                     nrows, nbands, shift, 1.0, 2.0, 0.1, 1e-5,
                                                     1.0, 0.01, counts, run_splits),
        "one_region_stamped": lambda: _one_region(*state, pi, pj, pcode, psr, bands, rows, nrows,
                                                  nbands, shift, 1.0, 2.0, 0.1, 1e-5, 1.0, 0.01,
                                                  counts, run_splits, stamps["one"]),
        "two_regions_before": two_regions(old_splits, "before"),
        "two_regions_now": two_regions(new_splits, "now"),
        "empty_region": lambda: _empty_region(threads, empty),
        "loop_threads": lambda: _steps_threads(loop_steps, *state, pi, pj, pcode, psr, bands,
                                               rows, nrows, nbands, shift, 1.0, 2.0, 0.1, 1e-5,
                                               1.0, 0.01, counts, run_splits),
        "loop_one_region": lambda: _region_steps(loop_steps, *state, pi, pj, pcode, psr, bands,
                                                 rows, nrows, nbands, shifts, 1.0, 2.0, 0.1,
                                                 1e-5, 1.0, far2s, ring, region_splits,
                                                 threads),
        "loop_two_regions_before": lambda: _steps_two_regions(loop_steps, *state, *args, counts,
                                                              old_splits, stamps["before"]),
        "loop_two_regions_now": lambda: _steps_two_regions(loop_steps, *state, *args, counts,
                                                           new_splits, stamps["now"])}
    busy = {key: np.full(a.shape[:-1], np.inf) for key, a in stamps.items()}
    span = {"before": np.full(2, np.inf), "now": np.full(2, np.inf), "one": np.full(1, np.inf)}
    keys = {"one_region_stamped": "one", "two_regions_before": "before",
            "two_regions_now": "now"}

    def after(name):
        key = keys.get(name)
        if key is None:
            return
        a = stamps[key].reshape(-1, threads, 2)
        busy[key] = np.minimum(busy[key], (a[..., 1] - a[..., 0]).reshape(busy[key].shape))
        span[key] = np.minimum(span[key], a[..., 1].max(axis=1) - a[..., 0].min(axis=1))

    best.update(_best(parallel, reps, after, medians))
    tpn = _ticks_per_ns()
    out = {name: t / n * 1e9 for name, t in best.items()}
    loops = [name for name in best if name.startswith("loop_")]
    for name in loops:
        out[name] /= loop_steps
    out["median"] = {name: medians[name] / loop_steps / n * 1e9 for name in loops}
    out["empty_region_us"] = best["empty_region"] * 1e6
    out["busy"] = {key: (v / tpn / n).tolist() for key, v in busy.items()}
    out["span"] = {key: (v / tpn / n).tolist() for key, v in span.items()}
    out.update(n=n, threads=threads, bands=nbands, cell_rows=nrows, pairs=m, band_info=band_info,
               shares=shares, reps=reps, load_avg_1min=os.getloadavg()[0])
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=8192, help="number of disks")
    parser.add_argument("--reps", type=int, default=300, help="alternating repetitions (min kept)")
    parser.add_argument("--threads", type=int, default=2, help="threads (>= 2)")
    parser.add_argument("--loop-steps", type=int, default=0,
                        help="also time the whole loop (run) of this many steps, 1 and "
                             "--threads threads, against its list builds")
    args = parser.parse_args(argv)
    if args.n < 4096 or args.reps < 1 or args.threads < 2:
        print("bench_threads: error: need n >= 4096, reps >= 1 and threads >= 2", file=sys.stderr)
        return 2
    r = measure_threads(args.n, args.reps, args.threads)
    if args.loop_steps > 0:
        r["loop"] = {str(t): measure_loop(args.n, args.loop_steps, t) for t in (1, args.threads)}
    print(f"N = {r['n']}, {r['threads']} threads, {r['bands']} bands of {r['cell_rows']} cell "
          f"rows, min of {r['reps']} (load average {r['load_avg_1min']:.1f})")
    for key, rows in r["shares"].items():
        for s in rows:
            where = f"region {s['region']} " if "region" in s else ""
            print(f"  {key}: {where}thread {s['thread']}: bands {s['bands']}, "
                  f"{s['pairs']} pairs, {s['disks']} disks")
    for name, value in r.items():
        if isinstance(value, float) and name not in ("load_avg_1min", "empty_region_us"):
            print(f"  {name:26s} {value:7.3f} ns per disk")
    for name, value in r["median"].items():
        print(f"  median {name:19s} {value:7.3f} ns per disk")
    for key in ("busy", "span"):
        for name, value in r[key].items():
            print(f"  {key} {name:21s} {np.round(value, 3).tolist()} ns per disk")
    print(f"  empty region {r['empty_region_us']:.2f} us")
    for t, x in r.get("loop", {}).items():
        print(f"  whole loop, {t} thread(s) asked, {x['threads_used']} used: "
              f"{x['loop_ns_per_particle_step']:.3f} ns per particle-step, {x['builds']} builds "
              f"in {x['steps']} steps, {x['build_cpu_ns_per_disk']:.1f} ns CPU per disk each: "
              f"{x['builds_ns_per_particle_step']:.3f} ns per particle-step")
    print(json.dumps(r))
    return 0


if __name__ == "__main__":
    sys.exit(main())
